//! Own-capture layouts (nerfstudio, COLMAP): `synth` writes each with known
//! cameras, times and lenses; the loaders read them back to within 1e-6,
//! the stored images re-render from what was read, undistorted images match
//! the pinhole camera, and broken variants fail naming the file and field.
use glam::DMat4;
use st2dgs_vk::data::{self, load_image, load_views, Distortion, Split, View};
use st2dgs_vk::synth::{render, render_through, write_dataset, Format, Scene, SynthOptions};
use std::path::{Path, PathBuf};

fn temp_of(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("st2dgs-capture-{}-{name}", std::process::id()))
}

fn temp(name: &str) -> PathBuf {
    let dir = temp_of(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn synth(name: &str, format: Format) -> PathBuf {
    synth_with(name, format, false)
}

fn synth_with(name: &str, format: Format, pinhole: bool) -> PathBuf {
    let dir = temp(name);
    let opts = SynthOptions {
        preset: "simple".into(),
        format,
        width: 48,
        height: 40,
        frames: 3,
        cameras: 4,
        test_views: 2,
        gt_points: 400,
        seed: 1,
        pinhole,
    };
    write_dataset(&dir, &opts, &mut |_| {}).unwrap();
    dir
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn matrix(v: &serde_json::Value) -> DMat4 {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMat4::from_cols_array_2d(&[0, 1, 2, 3].map(|c| [0, 1, 2, 3].map(|r| rows[r][c])))
}

/// Every view of both splits against `gt/cameras.json`: pose, intrinsics
/// and lens within 1e-6, the time.
fn check_cameras(dir: &Path) -> Vec<View> {
    let truth = json(&dir.join("gt/cameras.json"));
    let truth = truth["views"].as_array().unwrap();
    let mut views = load_views(dir, Split::Train).unwrap();
    views.extend(load_views(dir, Split::Test).unwrap());
    assert_eq!(views.len(), truth.len());
    for t in truth {
        let image = dir.join(t["image"].as_str().unwrap());
        let v = views.iter().find(|v| v.image == image).unwrap();
        let cam = &t["camera"];
        let w2c = matrix(&cam["world_to_camera"]);
        let err = (v.camera.world_to_camera - w2c).abs().to_cols_array();
        assert!(
            err.iter().all(|&e| e < 1e-6),
            "{}: pose {err:?}",
            image.display()
        );
        if t["lens"].is_null() {
            assert!(v.lens.is_none());
            let c = &v.camera;
            for (got, key) in [(c.fx, "fx"), (c.fy, "fy"), (c.cx, "cx"), (c.cy, "cy")] {
                assert!((got - cam[key].as_f64().unwrap()).abs() < 1e-6, "{key}");
            }
        } else {
            check_lens(v, &t["lens"]);
        }
        let time = t["time"].as_f64().unwrap();
        assert!(
            (v.time - time).abs() < 1e-9,
            "{}: time {}",
            image.display(),
            v.time
        );
    }
    views
}

/// A view's lens (and mask) against the ground truth's lens.
fn check_lens(v: &View, want: &serde_json::Value) {
    let lens = v.lens.as_ref().expect("synth's lens distorts");
    for (got, key) in [
        (lens.fx, "fx"),
        (lens.fy, "fy"),
        (lens.cx, "cx"),
        (lens.cy, "cy"),
    ] {
        assert!((got - want[key].as_f64().unwrap()).abs() < 1e-6, "{key}");
    }
    let Distortion::RadialTangential { k, p } = lens.distortion else {
        panic!("{:?}", lens.distortion)
    };
    let coefficients = [k[0], k[1], k[2], p[0], p[1]];
    let wanted: Vec<f64> = want["k"]
        .as_array()
        .unwrap()
        .iter()
        .chain(want["p"].as_array().unwrap())
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, b) in coefficients.iter().zip(&wanted) {
        assert!((a - b).abs() < 1e-12);
    }
}

/// Pixels where `v`'s stored mask file and `frame`'s coverage disagree.
fn mask_pixels_off(v: &View, frame: &st2dgs_vk::synth::Frame) -> usize {
    let stored = image::open(v.mask.as_ref().unwrap()).unwrap().to_luma8();
    let (w, h) = v.file_size;
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| (stored.get_pixel(x, y)[0] > 127) != frame.mask_at(x, y))
        .count()
}

/// The stored (distorted) masks re-render through the loaded lens, and the
/// undistorted image's mask matches what the pinhole camera sees.
fn check_images(views: &[View]) {
    let scene = Scene::preset("simple").unwrap();
    for v in views {
        assert!(v.mask.as_ref().is_some_and(|m| m.is_file()));
        let lens = v.lens.as_ref().unwrap();
        let (w, h) = v.file_size;
        let source_camera = st2dgs_vk::camera::Camera {
            fx: lens.fx,
            fy: lens.fy,
            cx: lens.cx,
            cy: lens.cy,
            width: w,
            height: h,
            world_to_camera: v.camera.world_to_camera,
        };
        let frame = render_through(&scene, v.time, &source_camera, Some(lens));
        let wrong = mask_pixels_off(v, &frame);
        assert!(
            wrong <= 2,
            "{}: {wrong} mask pixels differ",
            v.image.display()
        );
        // Undistortion at load: the mask file replaced by the lens's view
        // with 4x4 samples a pixel loads as the pinhole camera's coverage.
        let coverage = |frame: &st2dgs_vk::synth::Frame, x: u32, y: u32| {
            (0..16)
                .filter(|s| frame.mask_at(4 * x + s % 4, 4 * y + s / 4))
                .count() as f64
                / 16.0
        };
        let fine_lens = st2dgs_vk::data::Lens {
            fx: 4.0 * lens.fx,
            fy: 4.0 * lens.fy,
            cx: 4.0 * lens.cx,
            cy: 4.0 * lens.cy,
            distortion: lens.distortion,
        };
        let seen = render_through(&scene, v.time, &source_camera.scaled(4.0), Some(&fine_lens));
        let mask = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([(255.0 * coverage(&seen, x, y)).round() as u8])
        });
        mask.save(v.mask.as_ref().unwrap()).unwrap();
        let loaded = load_image(v).unwrap();
        let pinhole = render(&scene, v.time, &v.camera.scaled(4.0));
        let (mut worst, mut total) = (0.0f64, 0.0);
        for y in 0..h {
            for x in 0..w {
                let alpha = loaded.rgba[4 * (y * w + x) as usize + 3] as f64 / 255.0;
                let e = (alpha - coverage(&pinhole, x, y)).abs();
                worst = worst.max(e);
                total += e;
            }
        }
        let mean = total / (w * h) as f64;
        assert!(
            worst < 0.3 && mean < 0.01,
            "{}: coverage off by {worst} (mean {mean})",
            v.image.display()
        );
    }
}

#[track_caller]
fn error(dir: &Path) -> String {
    match load_views(dir, Split::Train) {
        Ok(_) => panic!("{} loaded", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn nerfstudio_exports_read_back() {
    let dir = synth("nerfstudio", Format::Nerfstudio);
    let capture = data::detect(&dir).unwrap();
    assert_eq!(capture.format, data::Format::Nerfstudio);
    assert!(!capture.monocular, "a rig: every time seen by six cameras");
    let views = check_cameras(&dir);
    assert_eq!(load_views(&dir, Split::Test).unwrap().len(), 3 * 2);
    // One camera id per folder.
    let mut ids: Vec<usize> = views.iter().map(|v| v.camera_id).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 6);
    check_images(&views);
    let cloud = data::point_cloud(&dir, capture.format).unwrap().unwrap();
    assert!(
        cloud.len() > 10
            && cloud
                .iter()
                .all(|p| p[3..].iter().all(|c| (0.0..=1.0).contains(c)))
    );

    // Without times: each camera's frames in name order.
    let file = dir.join("transforms.json");
    let mut t = json(&file);
    for f in t["frames"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("time");
    }
    std::fs::write(&file, t.to_string()).unwrap();
    check_cameras(&dir);
}

#[test]
fn pinhole_exports_have_no_lens_to_undo() {
    for format in [Format::Nerfstudio, Format::Colmap, Format::HyperNerf] {
        let dir = synth_with(&format!("pinhole-{format:?}"), format, true);
        let views = check_cameras(&dir);
        assert!(
            views.iter().all(|v| v.lens.is_none()),
            "{format:?}: zero coefficients read as a pinhole"
        );
        // The images are the pinhole camera's (the masks where there are some).
        let scene = Scene::preset("simple").unwrap();
        for v in views.iter().filter(|v| v.mask.is_some()) {
            let wrong = mask_pixels_off(v, &render(&scene, v.time, &v.camera));
            assert!(
                wrong <= 2,
                "{}: {wrong} mask pixels differ",
                v.image.display()
            );
        }
    }
    let text = std::fs::read_to_string(temp_of("pinhole-Nerfstudio").join("transforms.json"));
    assert!(text.unwrap().contains("\"camera_model\": \"OPENCV\""));
}

#[test]
fn bad_nerfstudio_files_fail_naming_file_and_field() {
    let dir = synth("nerfstudio-bad", Format::Nerfstudio);
    let file = dir.join("transforms.json");
    let good = json(&file);
    let broken = |change: &dyn Fn(&mut serde_json::Value)| {
        let mut t = good.clone();
        change(&mut t);
        std::fs::write(&file, t.to_string()).unwrap();
        error(&dir)
    };
    let e = broken(&|t| t["camera_model"] = "EQUIRECTANGULAR".into());
    assert!(
        e.contains("transforms.json") && e.contains("camera_model \"EQUIRECTANGULAR\""),
        "{e}"
    );
    let e = broken(&|t| t["frames"][2]["time"] = 1.5.into());
    assert!(e.contains("frames[2]") && e.contains("time 1.5"), "{e}");
    let e = broken(&|t| {
        t["frames"][1].as_object_mut().unwrap().remove("time");
    });
    assert!(e.contains("frames[1]") && e.contains("\"time\""), "{e}");
    let e = broken(&|t| {
        t.as_object_mut().unwrap().remove("fl_x");
    });
    assert!(e.contains("frames[0]") && e.contains("\"fl_x\""), "{e}");
    let e = broken(&|t| t["frames"][0]["transform_matrix"] = serde_json::json!([[1, 0], [0, 1]]));
    assert!(
        e.contains("frames[0]") && e.contains("transform_matrix"),
        "{e}"
    );
    let e = broken(&|t| t["train_filenames"][0] = "images/nowhere.jpg".into());
    assert!(e.contains("train_filenames"), "{e}");
    let mut t = good.clone();
    t["ply_file_path"] = "missing.ply".into();
    std::fs::write(&file, t.to_string()).unwrap();
    let e = data::point_cloud(&dir, data::Format::Nerfstudio)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ply_file_path") && e.contains("missing.ply"),
        "{e}"
    );
}

#[test]
fn colmap_models_read_back_in_both_encodings() {
    let binary = synth("colmap", Format::Colmap);
    let text = synth("colmap-text", Format::ColmapText);
    for dir in [&binary, &text] {
        let capture = data::detect(dir).unwrap();
        assert_eq!(capture.format, data::Format::Colmap);
        assert!(!capture.monocular);
        // One image a camera, of frame 0: the cloud shows time 0.
        assert_eq!(capture.cloud_time, Some(0.0));
        let views = check_cameras(dir);
        assert_eq!(views.len(), 4 * 3);
        check_images(&views);
        let cloud = data::point_cloud(dir, capture.format).unwrap().unwrap();
        assert!(cloud.len() > 10);
        // No test split: one held-out camera evaluates.
        let split = data::split_views(dir, capture, 0).unwrap();
        assert_eq!((split.train.len(), split.test.len()), (9, 3));
        assert_eq!(split.evaluated_on, "held-out training cameras");
    }
    let (a, b) = (
        load_views(&binary, Split::Train).unwrap(),
        load_views(&text, Split::Train).unwrap(),
    );
    for (a, b) in a.iter().zip(&b) {
        let e = (a.camera.world_to_camera - b.camera.world_to_camera)
            .abs()
            .to_cols_array()
            .into_iter()
            .fold(0.0, f64::max);
        assert!(e < 1e-12 && a.time == b.time && a.lens == b.lens);
    }
}

#[test]
fn bad_colmap_models_fail_naming_file_and_field() {
    let dir = synth("colmap-bad", Format::Colmap);
    let cameras = dir.join("sparse/0/cameras.bin");
    let good = std::fs::read(&cameras).unwrap();
    std::fs::write(&cameras, &good[..30]).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("cameras.bin") && e.contains("4 cameras declared"),
        "{e}"
    );
    std::fs::write(&cameras, &good[..good.len() - 5]).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("cameras.bin") && e.contains("truncated at byte"),
        "{e}"
    );
    let mut unknown = good.clone();
    unknown[12..16].copy_from_slice(&99i32.to_le_bytes());
    std::fs::write(&cameras, &unknown).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("cameras.bin") && e.contains("camera 1") && e.contains("model id 99"),
        "{e}"
    );
    let mut fov = good.clone();
    fov[12..16].copy_from_slice(&7i32.to_le_bytes());
    std::fs::write(&cameras, &fov).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("camera model FOV") && e.contains("not supported"),
        "{e}"
    );
    std::fs::write(&cameras, &good).unwrap();
    let images = dir.join("sparse/0/images.bin");
    let good_images = std::fs::read(&images).unwrap();
    let mut huge = good_images.clone();
    huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&images, &huge).unwrap();
    let e = error(&dir);
    assert!(e.contains("images.bin") && e.contains("declared"), "{e}");
    std::fs::write(&images, &good_images).unwrap();
    std::fs::remove_dir_all(dir.join("images/cam02")).unwrap();
    let e = error(&dir);
    assert!(e.contains("images/cam02"), "{e}");

    let dir = synth("colmap-text-bad", Format::ColmapText);
    let images = dir.join("sparse/0/images.txt");
    let text = std::fs::read_to_string(&images).unwrap();
    std::fs::write(&images, text.replacen(" 1 cam00/", " 9 cam00/", 1)).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("images.txt") && e.contains("camera 9 is not in the cameras file"),
        "{e}"
    );
    std::fs::write(&images, text.replacen("\n1 ", "\n1 nan ", 1)).unwrap();
    let e = error(&dir);
    assert!(e.contains("images.txt") && e.contains("line 4"), "{e}");
    // Without the 2D points line after each image, every other image would
    // be taken for points: refused, naming the line.
    let image_lines: String = text
        .lines()
        .filter(|l| l.starts_with('#') || l.contains("cam"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(image_lines.lines().filter(|l| l.contains("cam")).count() >= 2);
    std::fs::write(&images, image_lines).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("images.txt") && e.contains("line 5") && e.contains("2D points"),
        "{e}"
    );
}

#[test]
fn a_colmap_model_of_one_moving_camera_is_monocular() {
    // Images without camera folders: each its own moment, in name order.
    let dir = synth("colmap-video", Format::ColmapText);
    let images = dir.join("sparse/0/images.txt");
    let text = std::fs::read_to_string(&images).unwrap();
    let mut renamed = String::new();
    for line in text.lines() {
        if let Some(at) = line.find(" cam") {
            let id = &line[at + 4..at + 6];
            renamed += &format!("{} frame_{id}.jpg\n", &line[..at]);
            std::fs::rename(
                dir.join(format!("images/cam{id}/00000.jpg")),
                dir.join(format!("images/frame_{id}.jpg")),
            )
            .unwrap();
        } else {
            renamed += &format!("{line}\n");
        }
    }
    std::fs::write(&images, renamed).unwrap();
    let capture = data::detect(&dir).unwrap();
    assert!(capture.monocular && capture.cloud_time.is_none());
    let views = load_views(&dir, Split::Train).unwrap();
    assert_eq!(views.len(), 4);
    let times: Vec<f64> = views.iter().map(|v| v.time).collect();
    assert_eq!(times, [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
}

/// `train` end to end on each own-capture layout (a few steps on lavapipe):
/// the dataset is found, undistorted, trained, evaluated and written.
#[test]
fn each_layout_trains_end_to_end() {
    for format in [
        Format::Nerfstudio,
        Format::Colmap,
        Format::N3dv,
        Format::HyperNerf,
    ] {
        let dir = synth(&format!("train-{format:?}"), format);
        let out = dir.join("run");
        let result = std::process::Command::new(env!("CARGO_BIN_EXE_st2dgs-vk"))
            .args(["train", "--data"])
            .arg(&dir)
            .arg("--out")
            .arg(&out)
            .args([
                "--set",
                "warmup_iterations=20",
                "--set",
                "iterations=20",
                "--set",
                "time_budget=0",
            ])
            .args(["--set", "checkpoint_every=0", "--set", "random_points=300"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(result.status.success(), "{format:?}: {stderr}");
        let metrics = json(&out.join("metrics.json"));
        let psnr = metrics["test_psnr"].as_f64().unwrap();
        assert!(psnr > 10.0, "{format:?}: PSNR {psnr}");
        assert!(out.join("checkpoint.bin").is_file());
        // Its evaluation views render (COLMAP's are held-out cameras).
        let renders = out.join("renders");
        let (ok, text) = cli(&[
            "render".as_ref(),
            "--run".as_ref(),
            out.as_os_str(),
            "--split".as_ref(),
            "test".as_ref(),
            "--views".as_ref(),
            "0".as_ref(),
            "--out".as_ref(),
            renders.as_os_str(),
        ]);
        assert!(
            ok && renders.join("test_0000_rgb.png").is_file(),
            "{format:?}: {text}"
        );
    }
}

#[test]
fn n3dv_videos_decode_and_read_back() {
    let dir = synth("n3dv", Format::N3dv);
    let capture = data::detect(&dir).unwrap();
    assert_eq!(
        (capture.format, capture.monocular),
        (data::Format::N3dv, false)
    );
    let views = check_cameras(&dir);
    // cam00 is the test split; the four training cameras train.
    let test = load_views(&dir, Split::Test).unwrap();
    assert_eq!((views.len(), test.len()), (5 * 3, 3));
    assert!(test
        .iter()
        .all(|v| v.image.starts_with(dir.join("frames/cam00"))));
    // Lossless video: the decoded frames are the rendered ones.
    let scene = Scene::preset("simple").unwrap();
    for v in &views {
        let decoded = image::open(&v.image).unwrap().to_rgb8();
        let frame = render(&scene, v.time, &v.camera);
        assert!(decoded.as_raw() == &frame.rgb(), "{}", v.image.display());
    }
    // Decoded once: a second load reuses the frames.
    let stamp = std::fs::metadata(&views[0].image)
        .unwrap()
        .modified()
        .unwrap();
    load_views(&dir, Split::Train).unwrap();
    let again = std::fs::metadata(&views[0].image).unwrap().modified();
    assert_eq!(again.unwrap(), stamp);
}

#[test]
fn bad_n3dv_folders_fail_naming_file_and_field() {
    let dir = synth("n3dv-bad", Format::N3dv);
    let poses = dir.join("poses_bounds.npy");
    let good = std::fs::read(&poses).unwrap();
    let with_shape = |shape: &str, rows: usize| {
        let mut b = good.clone();
        let header = String::from_utf8_lossy(&b[10..128]).replace("(5, 17)", shape);
        b[10..128].copy_from_slice(header.as_bytes());
        b.truncate(128 + rows * 17 * 8);
        std::fs::write(&poses, &b).unwrap();
        error(&dir)
    };
    let e = with_shape("(4, 17)", 4);
    assert!(
        e.contains("poses_bounds.npy") && e.contains("4 camera rows") && e.contains("5 camNN.mp4"),
        "{e}"
    );
    let e = with_shape("(17, 5)", 5);
    assert!(
        e.contains("poses_bounds.npy") && e.contains("N x 17"),
        "{e}"
    );
    std::fs::write(&poses, &good).unwrap();
    let _ = std::fs::remove_dir_all(dir.join("frames"));
    std::fs::write(dir.join("cam03.mp4"), b"not a video").unwrap();
    let e = error(&dir);
    assert!(
        e.contains("cam03.mp4") && e.contains("ffmpeg failed"),
        "{e}"
    );
    assert!(!dir.join("frames/cam03").exists(), "no partial frames");
    // Without ffmpeg: a clear error naming it (in a child process: the
    // variable would reach this binary's other tests).
    let _ = std::fs::remove_dir_all(dir.join("frames"));
    let result = std::process::Command::new(env!("CARGO_BIN_EXE_st2dgs-vk"))
        .env("ST2DGS_FFMPEG", "/nonexistent/ffmpeg")
        .args(["train", "--data"])
        .arg(&dir)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success());
    assert!(
        e.contains("cam00.mp4")
            && e.contains("needs ffmpeg")
            && e.contains("apt-get install ffmpeg"),
        "{e}"
    );
}

/// The camera a lens view's image file was taken with (the lens's
/// intrinsics at the file's size).
fn source_camera(v: &View) -> st2dgs_vk::camera::Camera {
    let lens = v.lens.as_ref().unwrap();
    st2dgs_vk::camera::Camera {
        fx: lens.fx,
        fy: lens.fy,
        cx: lens.cx,
        cy: lens.cy,
        width: v.file_size.0,
        height: v.file_size.1,
        world_to_camera: v.camera.world_to_camera,
    }
}

#[test]
fn hypernerf_captures_read_back() {
    let dir = synth("hypernerf", Format::HyperNerf);
    let capture = data::detect(&dir).unwrap();
    assert_eq!(
        (capture.format, capture.monocular),
        (data::Format::HyperNerf, true)
    );
    let views = check_cameras(&dir);
    assert_eq!(load_views(&dir, Split::Test).unwrap().len(), 2);
    // rgb/2x: the camera files' sizes halved.
    assert!(views.iter().all(|v| v.file_size == (48, 40)));
    // The stored images re-render through the loaded lens (lossless PNG).
    let scene = Scene::preset("simple").unwrap();
    for v in &views {
        let stored = image::open(&v.image).unwrap().to_rgb8();
        let frame = render_through(&scene, v.time, &source_camera(v), v.lens.as_ref());
        let differ = stored
            .as_raw()
            .iter()
            .zip(frame.rgb())
            .filter(|(a, b)| a.abs_diff(*b) > 1)
            .count();
        assert!(differ <= 3, "{}: {differ} values differ", v.image.display());
    }
    // points.npy, normalised by scene.json, lies on the scene at frame 0.
    let cloud = data::point_cloud(&dir, capture.format).unwrap().unwrap();
    assert!(cloud.len() > 10);
    for p in &cloud {
        let p = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let distance = scene
            .objects
            .iter()
            .filter(|o| o.visible(0.0))
            .map(|o| o.world_sdf(&o.pose(0.0), p).abs())
            .fold(f64::MAX, f64::min);
        assert!(distance < 1e-4, "{p}: {distance} from the surface");
    }
}

#[test]
fn bad_hypernerf_files_fail_naming_file_and_field() {
    let dir = synth("hypernerf-bad", Format::HyperNerf);
    let camera = dir.join("camera/t_0001.json");
    let good = json(&camera);
    let mut skewed = good.clone();
    skewed["skew"] = 0.5.into();
    std::fs::write(&camera, skewed.to_string()).unwrap();
    let e = error(&dir);
    assert!(e.contains("t_0001.json") && e.contains("skew 0.5"), "{e}");
    let mut flat = good.clone();
    flat["orientation"] = serde_json::json!([1, 0, 0]);
    std::fs::write(&camera, flat.to_string()).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("t_0001.json") && e.contains("orientation"),
        "{e}"
    );
    std::fs::remove_file(&camera).unwrap();
    assert!(error(&dir).contains("t_0001.json"), "{}", error(&dir));
    std::fs::write(&camera, good.to_string()).unwrap();
    let metadata = dir.join("metadata.json");
    let good_metadata = json(&metadata);
    let mut m = good_metadata.clone();
    m.as_object_mut().unwrap().remove("t_0002");
    std::fs::write(&metadata, m.to_string()).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("metadata.json") && e.contains("\"t_0002\""),
        "{e}"
    );
    std::fs::write(&metadata, good_metadata.to_string()).unwrap();
    let dataset = dir.join("dataset.json");
    let good_dataset = json(&dataset);
    let mut d = good_dataset.clone();
    d["train_ids"][0] = "elsewhere".into();
    std::fs::write(&dataset, d.to_string()).unwrap();
    let e = error(&dir);
    assert!(
        e.contains("dataset.json") && e.contains("train_ids lists \"elsewhere\""),
        "{e}"
    );
    std::fs::write(&dataset, good_dataset.to_string()).unwrap();
    std::fs::rename(dir.join("rgb/2x"), dir.join("rgb/half")).unwrap();
    assert!(error(&dir).contains("rgb/<N>x"), "{}", error(&dir));
}

/// `st2dgs-vk ARGS`: (success, stdout + stderr).
fn cli(args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_st2dgs-vk"))
        .args(args)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn data_check_reports_the_capture_and_every_problem() {
    let dir = synth("check", Format::Colmap);
    let rig = dir.join("rig.png");
    let (ok, text) = cli(&[
        "data".as_ref(),
        "check".as_ref(),
        dir.as_os_str(),
        "--rig".as_ref(),
        rig.as_os_str(),
    ]);
    assert!(ok, "{text}");
    for want in [
        "Colmap layout, a rig of 4 cameras",
        "views: 9 training, 3 evaluation (held-out training cameras)",
        "timestamps: 3 over [0.0000, 1.0000]",
        "image sizes: 48x40 (12)",
        "lens distortion: 12 of 12 views",
        "mask files: 12 of 12 views",
        "of time 0.0000",
        "no problems found",
    ] {
        assert!(text.contains(want), "{want:?} in {text}");
    }
    let picture = image::open(&rig).unwrap().to_rgb8();
    assert_eq!(picture.dimensions(), (800, 800));
    let blue = picture.pixels().filter(|p| p.0 == [40, 90, 220]).count();
    let grey = picture.pixels().filter(|p| p.0 == [150, 150, 150]).count();
    assert!(blue > 100 && grey > 20, "frusta {blue}, points {grey}");

    // Two broken files and a missing frame: both named, exit status 1, and
    // `train` refuses to start.
    std::fs::write(dir.join("masks/cam01/00002.jpg.png"), b"garbage").unwrap();
    let small = image::RgbImage::new(20, 20);
    small.save(dir.join("images/cam03/00001.jpg")).unwrap();
    std::fs::remove_file(dir.join("images/cam02/00001.jpg")).unwrap();
    let (ok, text) = cli(&["data".as_ref(), "check".as_ref(), dir.as_os_str()]);
    assert!(!ok, "{text}");
    assert!(text.contains("2 problems:"), "{text}");
    assert!(
        text.contains("cam01/00002.jpg.png: cannot read the mask"),
        "{text}"
    );
    assert!(
        text.contains("cam03/00001.jpg: the image is 20x20, the dataset gives the view 48x40"),
        "{text}"
    );
    assert!(
        text.contains("1 timestamps are seen by fewer than all 4 cameras"),
        "{text}"
    );
    let out = dir.join("run");
    let (ok, text) = cli(&[
        "train".as_ref(),
        "--data".as_ref(),
        dir.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(
        !ok && text.contains("2 problem(s) with the dataset's files"),
        "{text}"
    );
    assert!(
        !out.join("config.json").exists(),
        "nothing of the run written"
    );
}

/// A copy of the real HyperNeRF-layout files (dycheck's iPhone capture of
/// paper-windmill and HyperNeRF's test camera; `fixtures/capture/SOURCES.md`)
/// with `ids` cut to the camera files kept and an empty `rgb/2x`.
fn real_hypernerf(name: &str, ids: &[&str], train: &[&str]) -> PathBuf {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/capture/hypernerf");
    let dir = temp(name);
    std::fs::create_dir_all(dir.join("camera")).unwrap();
    std::fs::create_dir_all(dir.join("rgb/2x")).unwrap();
    let windmill = source.join("dycheck-paper-windmill");
    for file in ["metadata.json", "scene.json"] {
        std::fs::copy(windmill.join(file), dir.join(file)).unwrap();
    }
    for id in ids {
        let from = match *id {
            "hypernerf" => source.join("camera.json"),
            _ => windmill.join(format!("camera/{id}.json")),
        };
        std::fs::copy(from, dir.join(format!("camera/{id}.json"))).unwrap();
    }
    let val: Vec<&&str> = ids.iter().filter(|i| !train.contains(i)).collect();
    let dataset = serde_json::json!({"count": ids.len(), "num_exemplars": train.len(), "ids": ids, "train_ids": train, "val_ids": val});
    std::fs::write(dir.join("dataset.json"), dataset.to_string()).unwrap();
    dir
}

#[test]
fn real_hypernerf_files_load() {
    let dir = real_hypernerf(
        "real-hypernerf",
        &["0_00000", "1_00000", "2_00077"],
        &["0_00000", "2_00077"],
    );
    let train = load_views(&dir, Split::Train).unwrap();
    let test = load_views(&dir, Split::Test).unwrap();
    assert_eq!((train.len(), test.len()), (2, 1));
    // 0_00000: no distortion, at rgb/2x half of 720x960; its centre
    // normalised by scene.json, (p - center) x scale.
    let v = &train[0];
    assert!(v.lens.is_none());
    assert_eq!(v.file_size, (360, 480));
    assert!((v.camera.fx - 719.9471435546875 / 2.0).abs() < 1e-9);
    assert!((v.camera.cy - 484.92236328125 / 2.0).abs() < 1e-9);
    let (center, scale) = (
        glam::DVec3::new(
            -0.20061972737312317,
            0.1705830693244934,
            -1.1717479228973389,
        ),
        0.2715916376300303,
    );
    let expected = (glam::DVec3::new(0.0, 4.656612873077393e-10, 0.0) - center) * scale;
    assert!((v.camera.centre() - expected).length() < 1e-9);
    // Its orientation diag(1, -1, -1): the camera looks down world -z.
    let forward = v.camera.camera_to_world().z_axis.truncate();
    assert!((forward - glam::DVec3::NEG_Z).length() < 1e-12);
    // warp_id 77 is the latest of the ids kept: time 1.
    assert_eq!((v.time, train[1].time), (0.0, 1.0));
    assert_eq!(test[0].time, 0.0);

    // HyperNeRF's own test camera spells the tangential terms "tangential".
    let dir = real_hypernerf("real-hypernerf-camera", &["hypernerf"], &["hypernerf"]);
    let mut meta = json(&dir.join("metadata.json"));
    meta["hypernerf"] = serde_json::json!({"warp_id": 0, "appearance_id": 0, "camera_id": 0});
    std::fs::write(dir.join("metadata.json"), meta.to_string()).unwrap();
    let v = &load_views(&dir, Split::Train).unwrap()[0];
    let lens = v.lens.as_ref().expect("it distorts");
    assert_eq!(v.file_size, (1224, 1632));
    assert!((lens.fx - 2691.1703975975283 / 2.0).abs() < 1e-9);
    assert!((lens.fy - 2691.1703975975283 * 1.0010612377729717 / 2.0).abs() < 1e-9);
    let Distortion::RadialTangential { k, p } = lens.distortion else {
        panic!("{:?}", lens.distortion)
    };
    let want = [
        0.10042443556128597,
        -0.20908508396511707,
        0.0,
        0.001109850269091041,
        -2.5733278797779516e-05,
    ];
    for (got, want) in k.iter().chain(&p).zip(want) {
        // serde_json parses to within an ulp or so.
        assert!((got - want).abs() <= 1e-15, "{got} {want}");
    }
}
