//! `st2dgs-vk render` end to end: dataset and camera-file views, the files
//! it writes, and its errors.
use st2dgs_vk::data::{camera_json, load_views, Split};
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{ply, RandomSurfels, Surfels};
use st2dgs_vk::synth::{write_dataset, SynthOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-render-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn st2dgs(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_st2dgs-vk"))
        .args(args)
        .env("ST2DGS_VALIDATION", "1")
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn renders_dataset_views_and_camera_files() {
    let root = temp("ok");
    let data = root.join("data");
    let opts = SynthOptions {
        width: 64,
        height: 48,
        frames: 2,
        gt_points: 100,
        ..SynthOptions::default()
    };
    write_dataset(&data, &opts, &mut |_| {}).unwrap();
    let splats = root.join("splats.ply");
    let spec = RandomSurfels {
        half_extent: 0.6,
        scale: (0.05, 0.2),
        ..Default::default()
    };
    ply::write(&splats, &Surfels::random(&mut Pcg32::new(2), 400, &spec)).unwrap();
    let out = root.join("out");
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&splats),
        "--dataset",
        s(&data),
        "--split",
        "test",
        "--views",
        "0,1",
        "--out",
        s(&out),
        "--scale",
        "0.5",
        "--background",
        "white",
    ]);
    assert!(ok, "{text}");
    for view in ["test_0000_", "test_0001_"] {
        for file in [
            "rgb.png",
            "alpha.png",
            "normal.png",
            "depth.png",
            "depth.f32",
            "render.json",
        ] {
            assert!(
                out.join(format!("{view}{file}")).is_file(),
                "{view}{file} missing: {text}"
            );
        }
        let rgb = image::open(out.join(format!("{view}rgb.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!(rgb.dimensions(), (32, 24));
        assert!(
            rgb.pixels().any(|p| p.0 != [255, 255, 255]),
            "{view}: blank render"
        );
        let depth = image::open(out.join(format!("{view}depth.png"))).unwrap();
        assert_eq!(depth.color(), image::ColorType::L16);
        assert_eq!(
            std::fs::metadata(out.join(format!("{view}depth.f32")))
                .unwrap()
                .len(),
            32 * 24 * 4
        );
    }
    // The same camera as a camera file renders the same image.
    let cam = load_views(&data, Split::Test).unwrap()[1]
        .camera
        .scaled(0.5);
    let cam_file = root.join("cam.json");
    std::fs::write(&cam_file, camera_json(&cam)).unwrap();
    let single = root.join("single");
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&splats),
        "--camera",
        s(&cam_file),
        "--out",
        s(&single),
        "--background",
        "white",
    ]);
    assert!(ok, "{text}");
    let a = image::open(single.join("rgb.png")).unwrap().to_rgb8();
    let b = image::open(out.join("test_0001_rgb.png"))
        .unwrap()
        .to_rgb8();
    let differ = a
        .pixels()
        .zip(b.pixels())
        .filter(|(x, y)| x.0.iter().zip(y.0).any(|(u, v)| u.abs_diff(v) > 1))
        .count();
    assert!(
        differ <= 2,
        "{differ} pixels differ between camera file and dataset view"
    );
}

#[test]
fn render_errors_name_the_problem() {
    let root = temp("errors");
    let missing = root.join("none.ply");
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&missing),
        "--camera",
        "x.json",
        "--out",
        s(&root),
    ]);
    assert!(!ok && text.contains("none.ply"), "{text}");
    let splats = root.join("bad.ply");
    std::fs::write(
        &splats,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&splats),
        "--camera",
        "x.json",
        "--out",
        s(&root),
    ]);
    assert!(
        !ok && text.contains("bad.ply") && text.contains("missing"),
        "{text}"
    );
    let good = root.join("good.ply");
    ply::write(
        &good,
        &Surfels::random(&mut Pcg32::new(1), 3, &RandomSurfels::default()),
    )
    .unwrap();
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&good),
        "--camera",
        "/nonexistent/cam.json",
        "--out",
        s(&root),
    ]);
    assert!(!ok && text.contains("/nonexistent/cam.json"), "{text}");
    let (ok, text) = st2dgs(&[
        "render",
        "--splats",
        s(&good),
        "--dataset",
        s(&root),
        "--out",
        s(&root),
    ]);
    assert!(!ok && text.contains("not a dataset folder"), "{text}");
    // A bad background; negative numbers reach the range checks (clap took
    // -1 for a flag); --frames 0 says what is wrong with it.
    for (flag, value, says) in [
        ("--background", "pink", "--background"),
        ("--scale", "-1", "--scale -1: in (0, 16]"),
        ("--time", "-0.5", "--time -0.5: in [0, 1]"),
        (
            "--frames",
            "0",
            "--frames 0: a sequence has at least 1 frame",
        ),
    ] {
        let (ok, text) = st2dgs(&[
            "render",
            "--splats",
            s(&good),
            "--camera",
            "c.json",
            flag,
            value,
            "--out",
            s(&root),
        ]);
        assert!(!ok && text.contains(says), "{flag} {value}: {text}");
    }
}

#[test]
fn profile_prints_every_pass_and_writes_a_chrome_trace() {
    let root = temp("profile");
    let data = root.join("data");
    let opts = SynthOptions {
        format: st2dgs_vk::synth::Format::Panoptic,
        width: 48,
        height: 32,
        frames: 1,
        cameras: 6,
        gt_points: 500,
        ..SynthOptions::default()
    };
    write_dataset(&data, &opts, &mut |_| {}).unwrap();
    let out = root.join("prof");
    let (ok, text) = st2dgs(&[
        "profile",
        "--data",
        s(&data),
        "--steps",
        "3",
        "--warmup",
        "1",
        "--out",
        s(&out),
    ]);
    assert!(ok, "{text}");
    for pass in [
        "step",
        "preprocess",
        "depth sort",
        "tile sort",
        "raster forward",
        "losses",
        "raster backward",
        "adam",
        "densify",
    ] {
        assert!(text.contains(pass), "no {pass} row:\n{text}");
    }
    let trace: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("trace.json")).unwrap()).unwrap();
    let events = trace["traceEvents"].as_array().unwrap();
    assert!(events.iter().filter(|e| e["name"] == "step").count() == 3);
    assert!(events.iter().all(|e| e["dur"].as_f64().unwrap() >= 0.0));
    let profile: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("profile.json")).unwrap()).unwrap();
    assert_eq!(profile["steps"], 3);
    // Joint steps time the field too.
    let (ok, text) = st2dgs(&[
        "profile",
        "--data",
        s(&data),
        "--joint",
        "--steps",
        "2",
        "--warmup",
        "0",
    ]);
    assert!(ok, "{text}");
    for pass in [
        "field forward",
        "field backward",
        "field regularisers",
        "joint",
    ] {
        assert!(text.contains(pass), "no {pass}:\n{text}");
    }
    let (ok, text) = st2dgs(&["profile", "--data", s(&root), "--steps", "2"]);
    assert!(!ok && text.contains("not a dataset folder"), "{text}");
}

/// `train` without --data (the built-in scene), then `render --run` of a
/// time sweep with an orbit, and `profile --run`.
#[test]
fn train_builtin_scene_then_render_and_profile_the_run() {
    let root = temp("train");
    let run = root.join("run");
    let (ok, text) = st2dgs(&[
        "train",
        "--out",
        s(&run),
        "--preset",
        "quick",
        "--set",
        "warmup_iterations=20",
        "--set",
        "iterations=20",
        "--set",
        "time_budget=0",
        "--set",
        "densify_from=10",
        "--set",
        "densify_every=10",
    ]);
    assert!(ok, "{text}");
    assert!(
        text.contains("built-in synthetic scene") && text.contains("test PSNR"),
        "{text}"
    );
    for f in [
        "config.json",
        "checkpoint.bin",
        "log.jsonl",
        "metrics.json",
        "surfels.ply",
        "scene/train_meta.json",
    ] {
        assert!(run.join(f).exists(), "no {f}");
    }
    let seq = root.join("seq");
    let (ok, text) = st2dgs(&[
        "render",
        "--run",
        s(&run),
        "--out",
        s(&seq),
        "--frames",
        "3",
        "--sweep",
        "--orbit",
    ]);
    assert!(ok, "{text}");
    assert!(
        text.contains("t = 0.500") && text.contains("t = 1.000"),
        "{text}"
    );
    for k in 0..3 {
        assert!(seq.join(format!("test_0000_{k:04}_rgb.png")).exists());
    }
    // Orbit frames differ from each other.
    let a = std::fs::read(seq.join("test_0000_0000_rgb.png")).unwrap();
    let b = std::fs::read(seq.join("test_0000_0001_rgb.png")).unwrap();
    assert_ne!(a, b);
    let (ok, text) = st2dgs(&[
        "render",
        "--run",
        s(&run),
        "--out",
        s(&seq),
        "--frames",
        "3",
    ]);
    assert!(!ok && text.contains("--sweep"), "{text}");
    let (ok, text) = st2dgs(&[
        "render",
        "--run",
        s(&run),
        "--out",
        s(&seq),
        "--time",
        "1.5",
    ]);
    assert!(!ok && text.contains("--time"), "{text}");
    // The dataset's views render at their own times unless --time is given.
    let views = root.join("views");
    let times = |text: &str| -> Vec<String> {
        let mut t: Vec<String> = text
            .lines()
            .filter_map(|l| Some(l.split("at t = ").nth(1)?.split(',').next()?.to_string()))
            .collect();
        t.dedup();
        t
    };
    let (ok, text) = st2dgs(&[
        "render",
        "--run",
        s(&run),
        "--out",
        s(&views),
        "--views",
        "all",
    ]);
    assert!(ok && times(&text).len() > 1, "{text}");
    let (ok, text) = st2dgs(&[
        "render",
        "--run",
        s(&run),
        "--out",
        s(&views),
        "--views",
        "all",
        "--time",
        "0.5",
    ]);
    assert!(ok && text.contains("not at its own time"), "{text}");
    assert_eq!(times(&text), ["0.500"], "{text}");
    let (ok, text) = st2dgs(&["profile", "--run", s(&run), "--steps", "1", "--warmup", "0"]);
    assert!(ok && text.contains("field backward"), "{text}");
    let (ok, text) = st2dgs(&["render", "--run", s(&root), "--out", s(&seq)]);
    assert!(!ok && text.contains("checkpoint.bin"), "{text}");
}

/// Sizes nothing could hold are refused at once, naming the limit (the
/// first wrote no answer for minutes, the second grew to ~17 GB).
#[test]
fn sizes_past_the_limits_are_refused_at_once() {
    let root = temp("limits");
    let (ok, text) = st2dgs(&[
        "synth",
        "--out",
        s(&root.join("huge")),
        "--width",
        "100000",
        "--height",
        "100000",
    ]);
    assert!(
        !ok && text.contains("100000x100000") && text.contains("8192"),
        "{text}"
    );
    assert!(!root.join("huge").exists());
    let (ok, text) = st2dgs(&["selftest", "--elements", "4294967295"]);
    assert!(!ok && text.contains("maxStorageBufferRange"), "{text}");
}
