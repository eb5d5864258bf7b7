//! The synthetic scene generator: cameras and ground truth agree, the two
//! formats carry the documented fields, the output is deterministic.
use glam::{DMat4, DVec3, DVec4};
use serde_json::Value;
use st2dgs_vk::synth::{write_dataset, Format, Scene, SynthOptions, PRESETS};
use std::path::{Path, PathBuf};

fn options(preset: &str, format: Format, seed: u64) -> SynthOptions {
    SynthOptions {
        preset: preset.into(),
        format,
        width: 64,
        height: 48,
        frames: 3,
        cameras: 4,
        test_views: 2,
        gt_points: 3_000,
        seed,
        pinhole: false,
    }
}

fn generate(name: &str, opts: &SynthOptions) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-synth-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, opts, &mut |_| {}).unwrap();
    dir
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn matrix(v: &Value) -> DMat4 {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 4);
    DMat4::from_cols_array_2d(&[
        [rows[0][0], rows[1][0], rows[2][0], rows[3][0]],
        [rows[0][1], rows[1][1], rows[2][1], rows[3][1]],
        [rows[0][2], rows[1][2], rows[2][2], rows[3][2]],
        [rows[0][3], rows[1][3], rows[2][3], rows[3][3]],
    ])
}

fn read_ply_points(path: &Path) -> Vec<(DVec3, DVec3)> {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    let floats: Vec<f64> = bytes[end..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
        .collect();
    assert_eq!(floats.len(), count * 6);
    floats
        .chunks(6)
        .map(|f| (DVec3::new(f[0], f[1], f[2]), DVec3::new(f[3], f[4], f[5])))
        .collect()
}

fn mask(path: &Path) -> image::GrayAlphaImage {
    image::open(path).unwrap().to_luma_alpha8()
}

/// Every ground-truth point projects into the foreground (alpha or seg mask):
/// on its own pixel, or for points on a silhouette edge, a neighbouring one.
fn check_projection(
    points: &[(DVec3, DVec3)],
    k: [[f64; 3]; 3],
    w2c: DMat4,
    image: &image::GrayAlphaImage,
    use_alpha: bool,
) {
    let fg = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < image.width() as i64 && y < image.height() as i64 && {
            let p = image.get_pixel(x as u32, y as u32);
            (if use_alpha { p[1] } else { p[0] }) > 127
        }
    };
    let (mut exact, mut inside) = (0, 0);
    for (p, n) in points {
        assert!((n.length() - 1.0).abs() < 1e-3, "normals are unit length");
        let q = w2c * DVec4::new(p.x, p.y, p.z, 1.0);
        assert!(q.z > 0.0, "points are in front of every camera");
        let (u, v) = (k[0][0] * q.x / q.z + k[0][2], k[1][1] * q.y / q.z + k[1][2]);
        let (x, y) = (u.floor() as i64, v.floor() as i64);
        if x < 0 || y < 0 || x >= image.width() as i64 || y >= image.height() as i64 {
            continue;
        }
        inside += 1;
        if fg(x, y) {
            exact += 1;
        } else {
            assert!(
                (-1..=1).any(|dx| (-1..=1).any(|dy| fg(x + dx, y + dy))),
                "point {p} far from the mask"
            );
        }
    }
    assert!(
        inside > points.len() / 2,
        "most points are in view ({inside} of {})",
        points.len()
    );
    // At 64x48 thin parts are about a pixel wide: many points sit on silhouette edges.
    assert!(
        exact as f64 >= 0.85 * inside as f64,
        "{exact} of {inside} on mask pixels"
    );
}

#[test]
fn dnerf_cameras_and_ground_truth_agree() {
    for preset in PRESETS {
        let opts = options(preset, Format::DNerf, 1);
        let dir = generate(&format!("dnerf-{preset}"), &opts);
        let train = json(&dir.join("transforms_train.json"));
        let angle = train["camera_angle_x"].as_f64().unwrap();
        let frames = train["frames"].as_array().unwrap();
        assert_eq!(frames.len(), opts.frames as usize);
        let index = json(&dir.join("gt/frames.json"));
        for (i, f) in frames.iter().enumerate() {
            let time = f["time"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&time));
            assert_eq!(
                index["frames"][i]["time"].as_f64().unwrap(),
                time,
                "GT frame {i} is at the view's time"
            );
            let file = dir.join(format!("{}.png", f["file_path"].as_str().unwrap()));
            let c2w_gl = matrix(&f["transform_matrix"]);
            let w2c = (c2w_gl * DMat4::from_diagonal(DVec4::new(1.0, -1.0, -1.0, 1.0))).inverse();
            let focal = 0.5 * opts.width as f64 / (0.5 * angle).tan();
            let k = [
                [focal, 0.0, opts.width as f64 / 2.0],
                [0.0, focal, opts.height as f64 / 2.0],
                [0.0, 0.0, 1.0],
            ];
            let points = read_ply_points(&dir.join(index["frames"][i]["points"].as_str().unwrap()));
            check_projection(&points, k, w2c, &mask(&file), true);
        }
        for split in ["val", "test"] {
            let s = json(&dir.join(format!("transforms_{split}.json")));
            assert_eq!(
                s["frames"].as_array().unwrap().len(),
                opts.test_views as usize
            );
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn panoptic_layout_has_the_documented_fields_and_agrees_with_ground_truth() {
    let opts = options("occlusion", Format::Panoptic, 2);
    let dir = generate("panoptic", &opts);
    let index = json(&dir.join("gt/frames.json"));
    for (meta_name, cams) in [
        ("train_meta.json", opts.cameras),
        ("test_meta.json", opts.test_views),
    ] {
        let meta = json(&dir.join(meta_name));
        assert_eq!(meta["w"].as_u64().unwrap(), opts.width as u64);
        assert_eq!(meta["h"].as_u64().unwrap(), opts.height as u64);
        for key in ["k", "w2c", "fn", "cam_id"] {
            let per_time = meta[key].as_array().unwrap();
            assert_eq!(
                per_time.len(),
                opts.frames as usize,
                "{meta_name} {key} has one row per timestamp"
            );
            assert!(per_time
                .iter()
                .all(|r| r.as_array().unwrap().len() == cams as usize));
        }
        for t in 0..opts.frames as usize {
            let points = read_ply_points(&dir.join(index["frames"][t]["points"].as_str().unwrap()));
            for c in 0..cams as usize {
                let name = meta["fn"][t][c].as_str().unwrap();
                assert_eq!(name, format!("{}/{t:06}.jpg", meta["cam_id"][t][c]));
                assert!(dir.join("ims").join(name).is_file());
                let kk = &meta["k"][t][c];
                let k: Vec<[f64; 3]> = (0..3)
                    .map(|r| [0, 1, 2].map(|j| kk[r][j].as_f64().unwrap()))
                    .collect();
                let seg = dir.join("seg").join(name.replace(".jpg", ".png"));
                check_projection(
                    &points,
                    [k[0], k[1], k[2]],
                    matrix(&meta["w2c"][t][c]),
                    &mask(&seg),
                    false,
                );
            }
        }
    }
    // init_pt_cld.npz: a zip holding data.npy, float32, shape (N, 7).
    let npz = std::fs::read(dir.join("init_pt_cld.npz")).unwrap();
    assert_eq!(&npz[..4], b"PK\x03\x04");
    let header = String::from_utf8_lossy(&npz[..200]).into_owned();
    assert!(
        header.contains("data.npy") && header.contains("'descr': '<f4'") && header.contains(", 7)"),
        "{header}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn ground_truth_points_lie_on_the_traced_surface() {
    let scene = Scene::preset("thin").unwrap();
    let mut rng = st2dgs_vk::rng::Pcg32::new(3);
    for object in &scene.objects {
        for t in [0.0, 0.37, 1.0] {
            let pose = object.pose(t);
            for (p, n) in object.surface_samples(t, 200, &mut rng) {
                assert!(object.world_sdf(&pose, p).abs() < 1e-6, "on the surface");
                assert!(
                    object.world_sdf(&pose, p + n * 1e-3) > 0.0,
                    "normal points outwards"
                );
            }
        }
    }
}

#[test]
fn walkers_limbs_stay_on_their_figure_and_travel_across_the_scene() {
    let scene = Scene::preset("walkers").unwrap();
    assert_eq!(scene.objects.len(), 18, "three figures of six parts");
    for figure in scene.objects.chunks(6) {
        let torso = &figure[0];
        for t in [0.0, 0.21, 0.5, 0.83, 1.0] {
            let travel =
                torso.pose(t).to_world(DVec3::ZERO) - torso.pose(0.0).to_world(DVec3::ZERO);
            assert!((travel.length() - 1.8 * t).abs() < 1e-9, "walks 1.8 units");
            for limb in &figure[2..] {
                let pose = limb.pose(t);
                // The limb's top end (its pivot) moves with the torso, whatever the swing.
                let pivot = limb.motion.swing.pivot;
                let moved = pose.to_world(pivot) - limb.pose(0.0).to_world(pivot);
                assert!((moved - travel).length() < 1e-9, "pivot follows the figure");
            }
        }
        // The legs swing: the foot moves relative to the hip.
        let leg = &figure[2];
        let foot = |t: f64| {
            let p = leg.pose(t);
            p.to_world(-leg.motion.swing.pivot) - p.to_world(leg.motion.swing.pivot)
        };
        assert!((foot(0.1) - foot(0.0)).length() > 0.05, "legs swing");
    }
    // Ground truth lies on the union's surface: on one part, inside none.
    let opts = SynthOptions {
        gt_points: 3000,
        ..options("walkers", Format::Panoptic, 3)
    };
    let dir = generate("walkers", &opts);
    let index = json(&dir.join("gt/frames.json"));
    for (f, t) in [(0usize, 0.0), (2, 1.0)] {
        let points = read_ply_points(&dir.join(index["frames"][f]["points"].as_str().unwrap()));
        assert!(
            points.len() > 2000 && points.len() < 3000,
            "{}",
            points.len()
        );
        for (p, _) in points {
            let sdf: Vec<f64> = scene
                .objects
                .iter()
                .map(|o| o.world_sdf(&o.pose(t), p))
                .collect();
            let min = sdf.iter().copied().fold(f64::MAX, f64::min);
            assert!(min.abs() < 1e-5, "on a surface: {min}");
            assert!(sdf.iter().all(|&d| d > -1e-6), "inside no part");
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn same_seed_same_bytes_and_clear_errors() {
    let opts = options("simple", Format::Panoptic, 9);
    let a = generate("det-a", &opts);
    let b = generate("det-b", &opts);
    let files = |d: &Path| {
        let mut out = Vec::new();
        let mut stack = vec![d.to_path_buf()];
        while let Some(p) = stack.pop() {
            for e in std::fs::read_dir(&p).unwrap() {
                let path = e.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else {
                    out.push((
                        path.strip_prefix(d).unwrap().to_path_buf(),
                        std::fs::read(&path).unwrap(),
                    ));
                }
            }
        }
        out.sort();
        out
    };
    assert_eq!(files(&a), files(&b));
    let c = generate(
        "det-c",
        &SynthOptions {
            seed: 10,
            ..opts.clone()
        },
    );
    assert_ne!(files(&a), files(&c), "another seed gives other samples");
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
    let err = write_dataset(
        Path::new("/tmp/unused"),
        &SynthOptions {
            preset: "nope".into(),
            ..opts
        },
        &mut |_| {},
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("simple, occlusion, thin, walkers"),
        "{err}"
    );
}
