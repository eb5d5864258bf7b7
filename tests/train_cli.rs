//! `st2dgs-vk train` as a process: what a signal does to it.
use st2dgs_vk::synth::{write_dataset, SynthOptions};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-train-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn log_lines(run: &std::path::Path) -> usize {
    std::fs::read_to_string(run.join("log.jsonl"))
        .map(|s| s.lines().count())
        .unwrap_or(0)
}

#[test]
fn sigint_saves_a_checkpoint_and_exits_130() {
    let root = temp("sigint");
    let data = root.join("data");
    let opts = SynthOptions {
        width: 48,
        height: 36,
        frames: 2,
        cameras: 4,
        test_views: 1,
        gt_points: 100,
        ..SynthOptions::default()
    };
    write_dataset(&data, &opts, &mut |_| {}).unwrap();
    let run = root.join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_st2dgs-vk"))
        .args(["train", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .args(["--preset", "quick", "--set", "random_points=200"])
        .args([
            "--set",
            "warmup_iterations=100000",
            "--set",
            "checkpoint_every=0",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while log_lines(&run) < 3 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "training did not start"
        );
        assert!(child.try_wait().unwrap().is_none(), "train exited early");
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "train did not stop on SIGINT"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("--resume"),
        "says how to continue: {stderr}"
    );
    assert!(run.join("checkpoint.bin").is_file(), "the state is saved");
    assert!(
        !run.join("metrics.json").exists(),
        "no results from an unfinished run"
    );
    let _ = std::fs::remove_dir_all(&root);
}
