//! A run paused in the warm-up and in the joint stage and resumed twice
//! ends in exactly the state of the uninterrupted run. Bit-exact needs a
//! deterministic device: lavapipe with one thread (float atomics then land
//! in one order), so this binary holds only this test.
mod common;
use common::run::{dataset, job, temp, SHORT};
use st2dgs_vk::jobs::train::{train, TrainRun};
use st2dgs_vk::run::checkpoint;
use std::path::Path;

#[test]
fn resume_continues_exactly() {
    // Before the first Vulkan call (llvmpipe reads it when the device opens).
    std::env::set_var("LP_NUM_THREADS", "1");
    let ctx = common::context();
    let data = dataset("resume");
    let whole = temp("resume-whole");
    train(&ctx, &job(&data, &whole, SHORT)).unwrap();
    // The same run paused in the warm-up, then in the joint stage, then finished.
    let parts = temp("resume-parts");
    let mut first = job(&data, &parts, SHORT);
    first.pause_at = Some(35);
    assert!(train(&ctx, &first).unwrap().interrupted);
    let resume = |pause_at| TrainRun {
        data: None,
        out: parts.clone(),
        resume: true,
        pause_at,
        quiet: true,
        ..TrainRun::default()
    };
    assert!(train(&ctx, &resume(Some(90))).unwrap().interrupted);
    let log = std::fs::read_to_string(parts.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 90);
    assert!(!train(&ctx, &resume(None)).unwrap().interrupted);
    let a = checkpoint::read(&whole.join("checkpoint.bin")).unwrap();
    let b = checkpoint::read(&parts.join("checkpoint.bin")).unwrap();
    assert_eq!(a.trainer.iteration, 60);
    assert!(a.trainer.field.is_some());
    assert!(
        a.trainer == b.trainer,
        "resumed run differs from the uninterrupted one"
    );
    assert_eq!(
        std::fs::read(whole.join("surfels.ply")).unwrap(),
        std::fs::read(parts.join("surfels.ply")).unwrap()
    );
    // The log of the resumed run matches too (times aside).
    let strip = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p.join("log.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = v.as_object_mut().unwrap();
                o.remove("step_ms");
                o.remove("elapsed_s");
                v.to_string()
            })
            .collect()
    };
    assert_eq!(strip(&whole), strip(&parts));
}
