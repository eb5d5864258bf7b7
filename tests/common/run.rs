//! A tiny synthetic multi-view dataset and train jobs on it.
#![allow(dead_code)]
use st2dgs_vk::jobs::train::TrainRun;
use st2dgs_vk::synth::{write_dataset, Format, SynthOptions};
use std::path::{Path, PathBuf};

pub fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("st2dgs-run-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// 8 cameras x 4 timestamps at 64x48, 2 test cameras.
pub fn dataset(name: &str) -> PathBuf {
    let dir = temp(&format!("data-{name}"));
    let options = SynthOptions {
        format: Format::Panoptic,
        width: 64,
        height: 48,
        frames: 4,
        cameras: 8,
        test_views: 2,
        gt_points: 2000,
        ..SynthOptions::default()
    };
    write_dataset(&dir, &options, &mut |_| {}).unwrap();
    dir
}

/// A quick-preset run of `overrides` without the preset's time budget (a
/// budget plans stages from measured step times: the tests that want one
/// set it).
pub fn job(data: &Path, out: &Path, overrides: &[&str]) -> TrainRun {
    TrainRun {
        data: Some(data.to_path_buf()),
        out: out.to_path_buf(),
        preset: Some("quick".into()),
        overrides: ["time_budget=0"]
            .iter()
            .chain(overrides)
            .map(|s| s.to_string())
            .collect(),
        quiet: true,
        ..TrainRun::default()
    }
}

pub const SHORT: &[&str] = &[
    "warmup_iterations=60",
    "iterations=60",
    "densify_from=20",
    "densify_every=20",
    "densify_until=50",
    "opacity_reset_every=0",
    "distortion_start=0.5",
    "normal_start=0.5",
    "checkpoint_every=0",
];
