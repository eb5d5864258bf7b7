//! Faults during training: a run killed with SIGKILL at any moment resumes
//! from its last checkpoint and finishes as a whole; a checkpoint that
//! cannot be written (a full disk) leaves the previous one intact and says
//! so.
mod common;
use common::run::{dataset, temp};
use st2dgs_vk::run::checkpoint;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_st2dgs-vk");
const ITERATIONS: usize = 80;

fn log_lines(run: &Path) -> usize {
    std::fs::read_to_string(run.join("log.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// `train` on `data` into `run` (fresh, or `--resume` once a checkpoint is
/// there), through `wrap` (a shell prefix) when given.
fn train(data: &Path, run: &Path, wrap: Option<&str>) -> Command {
    let mut cmd = match wrap {
        Some(prefix) => {
            let mut c = Command::new("bash");
            c.args(["-c", &format!("{prefix}; exec \"$0\" \"$@\""), BIN]);
            c
        }
        None => Command::new(BIN),
    };
    cmd.arg("train").arg("--out").arg(run);
    if run.join("checkpoint.bin").is_file() {
        cmd.arg("--resume");
    } else {
        cmd.arg("--data").arg(data).args(["--preset", "quick"]);
        for set in [
            "warmup_iterations=40",
            "iterations=40",
            "time_budget=0",
            "checkpoint_every=7",
            "densify_from=10",
            "densify_every=10",
        ] {
            cmd.args(["--set", set]);
        }
    }
    cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    cmd
}

fn wait(child: &mut Child, limit: Duration) -> (std::process::ExitStatus, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(start.elapsed() < limit, "train did not finish in {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (status, stderr)
}

#[test]
fn a_run_killed_at_any_moment_resumes_from_its_last_checkpoint() {
    let data = dataset("kill");
    let run = temp("kill");
    // Killed in the warm-up, at the stage change and in the joint stage
    // (log lines are written per step, checkpoints every 7).
    for kill_at in [9, 41, 66] {
        let mut child = train(&data, &run, None).spawn().unwrap();
        let start = Instant::now();
        while log_lines(&run) < kill_at && child.try_wait().unwrap().is_none() {
            assert!(start.elapsed() < Duration::from_secs(300), "no progress");
            std::thread::sleep(Duration::from_millis(5));
        }
        child.kill().unwrap();
        let (status, stderr) = wait(&mut child, Duration::from_secs(60));
        assert!(!status.success(), "killed at line {kill_at}: {stderr}");
        // Whatever the moment, the checkpoint is whole.
        let saved = checkpoint::read(&run.join("checkpoint.bin")).unwrap();
        assert!(saved.trainer.iteration > 0);
    }
    let (status, stderr) = wait(
        &mut train(&data, &run, None).spawn().unwrap(),
        Duration::from_secs(300),
    );
    assert!(status.success(), "{stderr}");
    assert_eq!(log_lines(&run), ITERATIONS, "one log line per iteration");
    assert!(run.join("metrics.json").is_file());
}

#[test]
fn a_checkpoint_that_cannot_be_written_leaves_the_previous_one() {
    let data = dataset("full");
    let run = temp("full");
    let mut child = train(&data, &run, None)
        .arg("--pause-at")
        .arg("20")
        .spawn()
        .unwrap();
    let (status, stderr) = wait(&mut child, Duration::from_secs(300));
    assert!(status.success(), "{stderr}");
    let path = run.join("checkpoint.bin");
    let before = std::fs::read(&path).unwrap();
    // The checkpoint's temporary file (named after the process, which exec
    // keeps) is /dev/full: its writes fail with ENOSPC, as on a full disk.
    // (A file-size limit cannot stand in: lavapipe's memory is memfd-backed.)
    let full = format!(
        "ln -s /dev/full \"{}/.checkpoint.bin.tmp$$\"",
        run.display()
    );
    let (status, stderr) = wait(
        &mut train(&data, &run, Some(&full)).spawn().unwrap(),
        Duration::from_secs(300),
    );
    assert!(!status.success(), "{stderr}");
    assert!(
        stderr.contains("cannot write the checkpoint")
            && stderr.contains("No space left on device")
            && stderr.contains("intact"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read(&path).unwrap(),
        before,
        "the checkpoint changed"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // With room again the run goes on from the checkpoint.
    let (status, stderr) = wait(
        &mut train(&data, &run, None).spawn().unwrap(),
        Duration::from_secs(300),
    );
    assert!(status.success(), "{stderr}");
    assert_eq!(log_lines(&run), ITERATIONS);
}
