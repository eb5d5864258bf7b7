//! A bad-input corpus, grown from a seed: malformed variants of every file
//! the program reads (surfel and mesh PLY, camera JSON, D-NeRF transforms,
//! Panoptic meta, npz point clouds, PNG and JPEG images, checkpoints,
//! config files): truncations at many offsets, flipped bytes, numbers
//! replaced by NaN, infinities, huge counts, negative values or values of
//! the wrong type. Each must end in `Ok` or in an error naming the file (for
//! truncations and for files with a checksum: an error), without a panic,
//! within a time bound, and without changing any file of the dataset. More
//! cases: raise `VARIANTS` (or set ST2DGS_CORPUS_VARIANTS).
use st2dgs_vk::camera::Camera;
use st2dgs_vk::data::{self, camera_json, load_images, load_views, point_cloud, Split};
use st2dgs_vk::deform::{init_params, FieldConfig, OpacityMode};
use st2dgs_vk::mesh::TriMesh;
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::run::checkpoint::{self, Checkpoint};
use st2dgs_vk::run::resolve_config;
use st2dgs_vk::splat::{ply, RandomSurfels, Surfels, STATS_FLOATS};
use st2dgs_vk::synth::{write_dataset, Format, SynthOptions};
use st2dgs_vk::train::{AdamSnapshot, FieldSnapshot, SurfelArrays, TrainerSnapshot};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Random variants per mutation kind and file.
const VARIANTS: usize = 12;
/// The longest a reader may take on one variant.
const TIME_BOUND: Duration = Duration::from_secs(20);
/// What a number in a text file is replaced by.
const ODD_NUMBERS: &[&str] = &[
    "NaN",
    "Infinity",
    "-Infinity",
    "1e400",
    "-1",
    "0",
    "4294967295",
    "18446744073709551615",
    "1e300",
    "\"x\"",
    "[]",
    "null",
    "{}",
];

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-corpus-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    Truncated,
    FlippedByte,
    OddNumber,
}

/// One malformed variant of `bytes`.
struct Variant {
    kind: Kind,
    what: String,
    bytes: Vec<u8>,
}

/// Truncations (at the ends and at random offsets), flipped bytes and, for
/// text, numbers replaced by `ODD_NUMBERS`.
fn variants(bytes: &[u8], text: bool, rng: &mut Pcg32, count: usize) -> Vec<Variant> {
    let n = bytes.len();
    let mut out = Vec::new();
    let mut offsets = vec![0, 1, n / 2, n.saturating_sub(1)];
    offsets.extend((0..count).map(|_| rng.below(n as u32) as usize));
    for at in offsets {
        out.push(Variant {
            kind: Kind::Truncated,
            what: format!("truncated to {at} of {n} bytes"),
            bytes: bytes[..at].to_vec(),
        });
    }
    for _ in 0..count {
        let at = rng.below(n as u32) as usize;
        let mut b = bytes.to_vec();
        b[at] ^= 1 + rng.below(255) as u8;
        out.push(Variant {
            kind: Kind::FlippedByte,
            what: format!("byte {at} of {n} changed to {:#04x}", b[at]),
            bytes: b,
        });
    }
    if text {
        // Spans of number characters: each a place to put an odd value.
        let s = String::from_utf8_lossy(bytes).to_string();
        let is_num = |c: u8| c.is_ascii_digit() || c == b'.' || c == b'-' || c == b'e';
        let mut spans = Vec::new();
        let mut i = 0;
        let sb = s.as_bytes();
        while i < sb.len() {
            if sb[i].is_ascii_digit() {
                let start = i;
                while i < sb.len() && is_num(sb[i]) {
                    i += 1;
                }
                spans.push((start, i));
            } else {
                i += 1;
            }
        }
        for _ in 0..count.min(spans.len()) {
            let (a, b) = spans[rng.below(spans.len() as u32) as usize];
            let odd = ODD_NUMBERS[rng.below(ODD_NUMBERS.len() as u32) as usize];
            let mut t = s[..a].to_string();
            t.push_str(odd);
            t.push_str(&s[b..]);
            out.push(Variant {
                kind: Kind::OddNumber,
                what: format!("{:?} at byte {a} replaced by {odd}", &s[a..b]),
                bytes: t.into_bytes(),
            });
        }
    }
    out
}

/// Every file under `dir` with its contents, to see that nothing changed.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// Which variants a reader must refuse.
#[derive(Clone, Copy, PartialEq)]
enum Refuse {
    /// Every one: the file carries a checksum.
    All,
    /// Truncations that cut more than whitespace (structured files).
    Truncations,
    /// None: a decoder may keep what it could read (images).
    Nothing,
}

#[derive(Default)]
struct Tally {
    cases: usize,
    errors: usize,
    accepted: usize,
}

/// Writes each variant of `file` (inside `dir`, restored afterwards), runs
/// `read` and checks the outcome.
fn check_file(
    tally: &mut Tally,
    dir: &Path,
    file: &Path,
    text: bool,
    refuse: Refuse,
    rng: &mut Pcg32,
    read: &dyn Fn() -> Result<(), String>,
) {
    let count = std::env::var("ST2DGS_CORPUS_VARIANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(VARIANTS);
    let original = std::fs::read(file).unwrap();
    let name = file.file_name().unwrap().to_str().unwrap().to_string();
    for v in variants(&original, text, rng, count) {
        std::fs::write(file, &v.bytes).unwrap();
        let before = snapshot(dir);
        let start = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(read));
        let took = start.elapsed();
        let case = format!("{name}, {}", v.what);
        assert!(took < TIME_BOUND, "{case}: took {took:?}");
        match outcome {
            Err(_) => panic!("{case}: the reader panicked"),
            Ok(Ok(())) => {
                let cut = &original[v.bytes.len().min(original.len())..];
                let cut_content = cut.iter().any(|b| !b.is_ascii_whitespace());
                let must_refuse = match refuse {
                    Refuse::All => true,
                    Refuse::Truncations => v.kind == Kind::Truncated && cut_content,
                    Refuse::Nothing => false,
                };
                assert!(!must_refuse, "{case}: accepted");
                tally.accepted += 1;
            }
            Ok(Err(e)) => {
                let names_it = e.contains(&name) || e.contains(dir.to_str().unwrap());
                assert!(names_it, "{case}: the error does not name the file: {e}");
                tally.errors += 1;
            }
        }
        assert!(snapshot(dir) == before, "{case}: files changed");
        tally.cases += 1;
    }
    std::fs::write(file, &original).unwrap();
}

fn synth(name: &str, format: Format) -> PathBuf {
    let dir = temp(name);
    let opts = SynthOptions {
        preset: "simple".into(),
        format,
        width: 32,
        height: 24,
        frames: 2,
        cameras: 3,
        test_views: 1,
        gt_points: 50,
        seed: 3,
        pinhole: false,
    };
    write_dataset(&dir, &opts, &mut |_| {}).unwrap();
    dir
}

/// A checkpoint with a field, built on the host (no training needed).
fn checkpoint_of(rng: &mut Pcg32) -> Checkpoint {
    let surfels = Surfels::random(rng, 20, &RandomSurfels::default());
    let n = surfels.len();
    let per = SurfelArrays::from_array([3, 4, 2, 1, surfels.color_model.stride()]);
    let adam = per.map(|&per| AdamSnapshot {
        m1: vec![0.01; per * n],
        m2: vec![0.02; per * n],
        step: 5,
    });
    let config = FieldConfig {
        channels: 4,
        spatial_resolution: 4,
        multires: vec![1],
        time_resolution: 3,
        width: 8,
        opacity_mode: OpacityMode::Composition,
        aabb: ([-1.0; 3], [1.0; 3]),
    };
    let (planes, mlp) = init_params(&config, rng);
    let field = FieldSnapshot {
        adam_planes: AdamSnapshot {
            m1: vec![0.0; planes.len()],
            m2: vec![0.0; planes.len()],
            step: 5,
        },
        adam_mlp: AdamSnapshot {
            m1: vec![0.0; mlp.len()],
            m2: vec![0.0; mlp.len()],
            step: 5,
        },
        planes,
        mlp,
        config,
    };
    Checkpoint {
        meta: serde_json::json!({"stage": 1, "iteration": 5}),
        trainer: TrainerSnapshot {
            surfels,
            adam,
            stats: vec![0.0; STATS_FLOATS * n],
            field: Some(field),
            iteration: 5,
            pair_capacity: 100,
        },
    }
}

#[test]
fn malformed_inputs_are_refused_by_name_without_panics() {
    let mut rng = Pcg32::new(2026);
    let mut tally = Tally::default();
    let err = |e: &dyn std::fmt::Display| e.to_string();

    // Surfel PLY (binary) and mesh PLY.
    let dir = temp("ply");
    let surfels = dir.join("surfels.ply");
    ply::write(
        &surfels,
        &Surfels::random(&mut rng, 30, &RandomSurfels::default()),
    )
    .unwrap();
    check_file(
        &mut tally,
        &dir,
        &surfels,
        false,
        Refuse::Truncations,
        &mut rng,
        &|| ply::read(&surfels).map(|_| ()).map_err(|e| err(&e)),
    );
    let mesh = dir.join("mesh.ply");
    let tri = TriMesh {
        positions: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ],
        normals: vec![[0.0, 0.0, 1.0]; 4],
        colors: vec![[200, 100, 50]; 4],
        triangles: vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]],
    };
    tri.write_ply(&mesh).unwrap();
    check_file(
        &mut tally,
        &dir,
        &mesh,
        false,
        Refuse::Truncations,
        &mut rng,
        &|| ply::read_mesh(&mesh).map(|_| ()).map_err(|e| err(&e)),
    );

    // Camera JSON.
    let camera = dir.join("camera.json");
    let cam = Camera::look_at(
        glam::DVec3::new(0.0, -4.0, 1.0),
        glam::DVec3::ZERO,
        glam::DVec3::Z,
        64,
        48,
        1.0,
    );
    std::fs::write(&camera, camera_json(&cam)).unwrap();
    check_file(
        &mut tally,
        &dir,
        &camera,
        true,
        Refuse::Truncations,
        &mut rng,
        &|| data::read_camera(&camera).map(|_| ()).map_err(|e| err(&e)),
    );

    // Dataset files: the loaders read the whole split, images included.
    let load = |dir: &Path| -> Result<(), String> {
        let views = load_views(dir, Split::Train).map_err(|e| err(&e))?;
        load_images(&views).map(|_| ()).map_err(|e| err(&e))
    };
    let dnerf = synth("dnerf", Format::DNerf);
    let transforms = dnerf.join("transforms_train.json");
    check_file(
        &mut tally,
        &dnerf,
        &transforms,
        true,
        Refuse::Truncations,
        &mut rng,
        &|| load(&dnerf),
    );
    let png = load_views(&dnerf, Split::Train).unwrap()[1].image.clone();
    check_file(
        &mut tally,
        &dnerf,
        &png,
        false,
        Refuse::Nothing,
        &mut rng,
        &|| load(&dnerf),
    );

    let panoptic = synth("panoptic", Format::Panoptic);
    let meta = panoptic.join("train_meta.json");
    check_file(
        &mut tally,
        &panoptic,
        &meta,
        true,
        Refuse::Truncations,
        &mut rng,
        &|| load(&panoptic),
    );
    let jpg = load_views(&panoptic, Split::Train).unwrap()[2]
        .image
        .clone();
    check_file(
        &mut tally,
        &panoptic,
        &jpg,
        false,
        Refuse::Nothing,
        &mut rng,
        &|| load(&panoptic),
    );
    let npz = panoptic.join("init_pt_cld.npz");
    check_file(
        &mut tally,
        &panoptic,
        &npz,
        false,
        Refuse::Truncations,
        &mut rng,
        &|| {
            point_cloud(&panoptic, st2dgs_vk::data::Format::Panoptic)
                .map(|_| ())
                .map_err(|e| err(&e))
        },
    );

    // Checkpoints: the checksum refuses every change.
    let dir = temp("checkpoint");
    let path = dir.join("checkpoint.bin");
    checkpoint::write(&path, &checkpoint_of(&mut rng)).unwrap();
    check_file(
        &mut tally,
        &dir,
        &path,
        false,
        Refuse::All,
        &mut rng,
        &|| {
            checkpoint::read(&path)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );

    // Config files.
    let config = dir.join("my.json");
    std::fs::write(
        &config,
        r#"{"iterations": 300, "warmup_iterations": 50, "lr_planes": [0.0016, 0.00016], "field_multires": [1, 2], "lambda_distortion": 100.0, "time_budget": 1.5}"#,
    )
    .unwrap();
    check_file(
        &mut tally,
        &dir,
        &config,
        true,
        Refuse::Truncations,
        &mut rng,
        &|| {
            resolve_config(None, Some(&config), &[], data::Capture::PANOPTIC, false)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );

    eprintln!(
        "corpus: {} variants, {} refused by name, {} accepted",
        tally.cases, tally.errors, tally.accepted
    );
    assert!(
        tally.errors > tally.cases / 2,
        "most variants must be refused"
    );
}
