//! Dataset loaders: synthetic datasets re-render exactly from the loaded
//! cameras, the shared real datasets load (when present), bad input fails
//! with the file and field named.
use st2dgs_vk::data::{self, load_views, Split};
use st2dgs_vk::synth::{render, write_dataset, Format, Scene, SynthOptions};
use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-data-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn synth(name: &str, format: Format) -> PathBuf {
    let dir = temp(name);
    let opts = SynthOptions {
        preset: "simple".into(),
        format,
        width: 48,
        height: 40,
        frames: 3,
        cameras: 4,
        test_views: 2,
        gt_points: 100,
        seed: 1,
        pinhole: false,
    };
    write_dataset(&dir, &opts, &mut |_| {}).unwrap();
    dir
}

/// Re-rendering the scene with the loaded camera and time gives the stored image.
fn check_rerender(dir: &Path, split: Split) {
    let scene = Scene::preset("simple").unwrap();
    let views = load_views(dir, split).unwrap();
    assert!(!views.is_empty());
    for v in &views {
        assert!((0.0..=1.0).contains(&v.time));
        let stored = image::open(&v.image).unwrap().to_rgba8();
        let frame = render(&scene, v.time, &v.camera);
        let diff = stored
            .as_raw()
            .iter()
            .zip(&frame.rgba)
            .filter(|(a, b)| a.abs_diff(**b) > 8)
            .count();
        // JPEG (Panoptic) is lossy; a wrong camera moves the object and
        // differs in far more pixels.
        assert!(
            diff < frame.rgba.len() / 100,
            "{}: {diff} bytes differ",
            v.image.display()
        );
    }
}

#[test]
fn synthetic_dnerf_cameras_reproduce_their_images() {
    let dir = synth("dnerf", Format::DNerf);
    check_rerender(&dir, Split::Train);
    check_rerender(&dir, Split::Test);
}

#[test]
fn synthetic_panoptic_cameras_reproduce_their_images() {
    let dir = synth("panoptic", Format::Panoptic);
    let views = load_views(&dir, Split::Train).unwrap();
    assert_eq!(views.len(), 3 * 4);
    assert!(views
        .iter()
        .all(|v| v.mask.as_ref().is_some_and(|m| m.is_file())));
    // Panoptic images are JPEG: compare masks instead of colours.
    let scene = Scene::preset("simple").unwrap();
    for v in &views {
        let mask = image::open(v.mask.as_ref().unwrap()).unwrap().to_luma8();
        let frame = render(&scene, v.time, &v.camera);
        let wrong = (0..mask.height())
            .flat_map(|y| (0..mask.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| (mask.get_pixel(x, y)[0] > 127) != frame.mask_at(x, y))
            .count();
        assert!(
            wrong <= 2,
            "{}: {wrong} mask pixels differ",
            v.image.display()
        );
    }
}

/// The real datasets beside the repository (`ST2DGS_SHARED_DATA`, default
/// `../shared/data`). Their tests are ignored by default, so a clone without
/// them cannot pass by skipping; `.ci/test` runs them where the folder is.
fn shared_data(name: &str) -> PathBuf {
    let root = std::env::var_os("ST2DGS_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let dir = root.join(name);
    assert!(
        dir.is_dir(),
        "{} is missing: set ST2DGS_SHARED_DATA to the folder holding {name}",
        dir.display()
    );
    dir
}

#[test]
#[ignore = "needs the real D-NeRF data (ST2DGS_SHARED_DATA); .ci/test runs it when present"]
fn real_dnerf_scene_loads() {
    let jj = shared_data("dnerf/jumpingjacks");
    let test = load_views(&jj, Split::Test).unwrap();
    assert!(!test.is_empty());
    assert_eq!((test[0].camera.width, test[0].camera.height), (800, 800));
    assert!(test.iter().all(|v| v.image.is_file()));
}

#[test]
#[ignore = "needs the real Panoptic clip (ST2DGS_SHARED_DATA); .ci/test runs it when present"]
fn real_panoptic_clip_loads() {
    let pan = shared_data("panoptic-basketball-24");
    let train = load_views(&pan, Split::Train).unwrap();
    assert_eq!(train.len(), 24 * 27);
    assert!(train.iter().all(|v| v.image.is_file() && v.mask.is_some()));
    let test = load_views(&pan, Split::Test).unwrap();
    assert_eq!(test.len(), 24 * 4);
}

fn error(dir: &Path) -> String {
    load_views(dir, Split::Train).unwrap_err().to_string()
}

#[test]
fn bad_datasets_fail_naming_file_and_field() {
    let e = error(Path::new("/nonexistent/scene"));
    assert!(e.contains("/nonexistent/scene"), "{e}");
    let empty = temp("empty");
    assert!(
        error(&empty).contains("not a dataset folder"),
        "{}",
        error(&empty)
    );

    let dir = synth("broken-dnerf", Format::DNerf);
    let file = dir.join("transforms_train.json");
    std::fs::write(&file, "{\"camera_angle_x\": 0.7, \"frames\": [").unwrap();
    let e = error(&dir);
    assert!(
        e.contains("transforms_train.json") && e.contains("not valid JSON"),
        "{e}"
    );
    std::fs::write(
        &file,
        r#"{"camera_angle_x": 0.7, "frames": [{"file_path": "./train/r_000", "time": 0}]}"#,
    )
    .unwrap();
    let e = error(&dir);
    assert!(
        e.contains("frames[0]") && e.contains("transform_matrix"),
        "{e}"
    );
    std::fs::write(&file, r#"{"camera_angle_x": 0.7, "frames": [{"file_path": "./train/r_000", "time": 0, "transform_matrix": [[1,0,0],[0,1,0],[0,0,1]]}]}"#).unwrap();
    assert!(error(&dir).contains("not a 4x4 matrix"), "{}", error(&dir));
    std::fs::write(&file, r#"{"camera_angle_x": 0.7, "frames": [{"file_path": "./train/missing", "time": 0, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#).unwrap();
    let e = error(&dir);
    assert!(e.contains("missing.png"), "{e}");

    let dir = synth("broken-panoptic", Format::Panoptic);
    let file = dir.join("train_meta.json");
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    meta["w2c"][1][2] = serde_json::json!([[1, 0], [0, 1]]);
    std::fs::write(&file, meta.to_string()).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("timestamp 1 camera 2") && e.contains("w2c"),
        "{e}"
    );
    meta.as_object_mut().unwrap().remove("k");
    std::fs::write(&file, meta.to_string()).unwrap();
    assert!(
        error(&dir).contains("missing field \"k\""),
        "{}",
        error(&dir)
    );

    let cam = temp("camera").join("cam.json");
    std::fs::write(&cam, r#"{"width": 10, "height": 10, "fx": -5, "fy": 5, "cx": 5, "cy": 5, "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}"#).unwrap();
    let e = data::read_camera(&cam).unwrap_err().to_string();
    assert!(e.contains("cam.json") && e.contains("intrinsics"), "{e}");
    // Finite but absurd: a focal length of 1e300 pixels.
    std::fs::write(&cam, r#"{"width": 10, "height": 10, "fx": 1e300, "fy": 5, "cx": 5, "cy": 5, "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}"#).unwrap();
    let e = data::read_camera(&cam).unwrap_err().to_string();
    assert!(e.contains("cam.json") && e.contains("implausible"), "{e}");
}

use st2dgs_vk::data::{load_images, point_cloud, scale_views};

#[test]
fn images_decode_with_masks_and_scale_with_their_cameras() {
    let dir = synth("images-dnerf", Format::DNerf);
    let mut views = load_views(&dir, Split::Train).unwrap();
    scale_views(&mut views, 0.5);
    let images = load_images(&views).unwrap();
    assert_eq!(images.len(), views.len());
    for (v, img) in views.iter().zip(&images) {
        assert_eq!((img.width, img.height), (v.camera.width, v.camera.height));
        assert_eq!((img.width, img.height), (24, 20));
        assert!(img.has_mask);
        let planes = img.planes([1.0, 1.0, 1.0]);
        let n = (img.width * img.height) as usize;
        // Background pixels (mask 0) are the background colour.
        for p in 0..n {
            if planes[3 * n + p] == 0.0 {
                assert!((0..3).all(|c| planes[c * n + p] == 1.0));
            }
        }
        assert!(planes[3 * n..].iter().any(|&m| m > 0.5), "no foreground");
    }
    let dir = synth("images-panoptic", Format::Panoptic);
    let views = load_views(&dir, Split::Test).unwrap();
    let images = load_images(&views).unwrap();
    assert!(images.iter().all(|i| i.has_mask));
    let cloud = point_cloud(&dir, data::Format::Panoptic)
        .unwrap()
        .expect("the synthetic Panoptic set has init_pt_cld.npz");
    assert!(cloud.len() > 10 && cloud.iter().all(|p| p.iter().all(|v| v.is_finite())));
    // Corrupt files name themselves.
    std::fs::write(&views[0].image, b"not a jpeg").unwrap();
    let e = load_images(&views).unwrap_err().to_string();
    assert!(
        e.contains(views[0].image.to_str().unwrap()) && e.contains("decode"),
        "{e}"
    );
    std::fs::write(dir.join("init_pt_cld.npz"), b"PK\x03\x04short").unwrap();
    let e = point_cloud(&dir, data::Format::Panoptic)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("init_pt_cld.npz") && e.contains("not a readable .npz"),
        "{e}"
    );
}

/// A 24x20 grey PNG (half the synthetic views' size) at `path`.
fn write_small_png(path: &Path) {
    image::RgbaImage::from_pixel(24, 20, image::Rgba([128, 128, 128, 255]))
        .save(path)
        .unwrap();
}

#[test]
fn images_of_another_size_than_the_dataset_gives_are_refused() {
    // D-NeRF: a frame other than the first (whose size the split takes).
    let dir = synth("size-dnerf", Format::DNerf);
    let views = load_views(&dir, Split::Train).unwrap();
    write_small_png(&views[1].image);
    let e = load_images(&views).unwrap_err().to_string();
    assert!(
        e.contains(views[1].image.to_str().unwrap()) && e.contains("24x20") && e.contains("48x40"),
        "{e}"
    );
    // Panoptic: a mask of another size, then meta w/h disagreeing with every image.
    let dir = synth("size-panoptic", Format::Panoptic);
    let views = load_views(&dir, Split::Train).unwrap();
    let mask = views[2]
        .mask
        .clone()
        .expect("synthetic Panoptic views have masks");
    write_small_png(&mask);
    let e = load_images(&views).unwrap_err().to_string();
    assert!(
        e.contains(mask.to_str().unwrap()) && e.contains("24x20"),
        "{e}"
    );
    let file = dir.join("train_meta.json");
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    meta["w"] = serde_json::json!(96);
    meta["h"] = serde_json::json!(80);
    std::fs::write(&file, meta.to_string()).unwrap();
    let views = load_views(&dir, Split::Train).unwrap();
    let e = load_images(&views).unwrap_err().to_string();
    assert!(e.contains("48x40") && e.contains("96x80"), "{e}");
}

/// .npz files numpy itself wrote (tests/fixtures/npz/README.md): savez's
/// zip64 local headers and savez_compressed's deflated entries both read
/// (neither did with the hand-written reader before).
#[test]
fn point_clouds_numpy_writes_read_back() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/npz");
    for file in ["savez_f32.npz", "savez_compressed_f64.npz"] {
        let dir = temp(&format!("npz-{file}"));
        std::fs::copy(fixtures.join(file), dir.join("init_pt_cld.npz")).unwrap();
        let cloud = point_cloud(&dir, data::Format::Panoptic)
            .unwrap()
            .expect("the cloud is there");
        assert_eq!(cloud.len(), 5, "{file}");
        for (r, point) in cloud.iter().enumerate() {
            for (c, &v) in point.iter().enumerate() {
                let want = r as f32 + c as f32 / 10.0;
                assert!(
                    (v - want).abs() < 1e-6,
                    "{file}: [{r}][{c}] = {v}, not {want}"
                );
            }
        }
    }
}
