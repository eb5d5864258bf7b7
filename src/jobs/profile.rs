//! `st2dgs-vk profile`: training steps timed per pass on the GPU, from a
//! run's checkpoint (its config, surfels and stage) or fresh from a dataset
//! with a preset: a session started to profile one stage (`Start::Profile`:
//! opacity resets off and one densification at the last measured step, so
//! every step but that one sees the same surfels).
use super::{options, JobError};
use crate::bench;
use crate::camera::Camera;
use crate::data;
use crate::fsutil::write_file;
use crate::fsutil::FileError;
use crate::gpu::{chrome_trace, json_string, Context, Limits, Profile, ScopeTime};
use crate::run::{self, SavedRun};
use crate::train::{Session, SessionData, Start, TrainConfig};
use std::path::PathBuf;

pub struct ProfileRun {
    /// A run folder to continue from (its checkpoint and config).
    pub run: Option<PathBuf>,
    /// A dataset to start fresh on (with `preset` and `overrides`).
    pub data: Option<PathBuf>,
    pub preset: Option<String>,
    pub overrides: Vec<String>,
    /// Fresh start: time the joint stage (field on) instead of the warm-up.
    pub joint: bool,
    pub out: Option<PathBuf>,
    pub steps: u64,
    /// Steps run first and not measured.
    pub warmup: u64,
}

pub fn profile(ctx: &Context, p: &ProfileRun) -> Result<(), JobError> {
    let (mut session, cameras) = prepare(ctx, p)?;
    // Kernels tally their FLOPs and bytes (glsl/include/work.glsl) in every step.
    ctx.count_work(true);
    let mut profile = Profile::default();
    let mut frames = Vec::new();
    let mut host_ms = Vec::new();
    let mut barriers = 0;
    for i in 0..p.warmup + p.steps {
        let start = std::time::Instant::now();
        let before = session.barriers();
        session.step()?;
        if i >= p.warmup {
            barriers += session.barriers() - before;
            host_ms.push(start.elapsed().as_secs_f64() * 1e3);
            profile.add_frame(session.last_times());
            frames.push(session.last_times().to_vec());
        }
    }
    ctx.count_work(false);
    let limits = Limits {
        gflops: bench::fma_peak_gflops(ctx)?,
        gbytes_per_s: bench::copy_bandwidth_gbs(ctx)?,
    };
    let mean_host = host_ms.iter().sum::<f64>() / host_ms.len().max(1) as f64;
    let barriers = barriers as f64 / p.steps.max(1) as f64;
    report(
        ctx,
        p,
        &session,
        &cameras,
        &profile,
        &frames,
        (mean_host, barriers, limits),
    )
}

/// The session to time (from the run's checkpoint, or fresh) and its
/// training cameras.
fn prepare(ctx: &Context, p: &ProfileRun) -> Result<(Session, Vec<Camera>), JobError> {
    let saved = p.run.as_deref().map(SavedRun::read).transpose()?;
    let data_dir = match (&p.data, &saved) {
        (given, Some(saved)) => saved.dataset(given.as_deref(), "--data")?,
        (Some(d), None) => d.clone(),
        _ => return options("give --run or --data"),
    };
    let capture = data::detect(&data_dir)?;
    let config: TrainConfig = match &saved {
        Some(saved) => saved.config(capture)?,
        None => run::resolve_config(
            p.preset.as_deref(),
            None,
            &p.overrides,
            capture,
            ctx.info().is_gpu(),
        )?,
    };
    let views = run::load_views(&data_dir, capture, &config, config.max_side)?;
    let cameras = views.train.iter().map(|v| v.camera.clone()).collect();
    let data = SessionData {
        config: &config,
        background: config.background_colour(capture),
        capture,
        views: views.train,
        images: views.train_images,
    };
    let start = Start::Profile {
        from: saved.as_ref().map(|s| &s.checkpoint.trainer),
        dir: Some(&data_dir),
        joint: p.joint,
        steps: p.warmup + p.steps,
    };
    Ok((Session::start(ctx, data, start)?, cameras))
}

/// The per-pass table, and with `--out` profile.json and trace.json.
fn report(
    ctx: &Context,
    p: &ProfileRun,
    session: &Session,
    cameras: &[Camera],
    profile: &Profile,
    frames: &[Vec<ScopeTime>],
    (mean_host, barriers, limits): (f64, f64, Limits),
) -> Result<(), JobError> {
    let cam = &cameras[0];
    let stage_name = if session.has_field() {
        "joint (field on)"
    } else {
        "warm-up (no field)"
    };
    println!(
        "device: {} ({}); {} {stage_name} steps at {}x{} on {} views, {} surfels, {} surfel-tile pairs in the last frame",
        ctx.info().name,
        ctx.info().driver,
        p.steps,
        cam.width,
        cam.height,
        cameras.len(),
        session.surfel_count(),
        session.last_pairs()
    );
    print!("{}", profile.table(Some(limits)));
    println!(
        "per call: MFLOP and MB the kernels counted; peak, bw: their rates as shares of {:.1} GFLOP/s (FMA chains) and {:.1} GB/s (a streaming copy), measured here",
        limits.gflops, limits.gbytes_per_s
    );
    println!("host time per step (submit to results, incl. GPU): {mean_host:.1} ms");
    println!("barriers per step (placed from the passes' declared accesses): {barriers:.1}");
    if let Some(out) = &p.out {
        std::fs::create_dir_all(out).map_err(FileError::at(out))?;
        let json = format!(
            "{{\"device\": {}, \"stage\": {}, \"steps\": {}, \"width\": {}, \"height\": {}, \"surfels\": {}, \"pairs\": {}, \"host_ms_mean\": {mean_host:.3}, \"barriers_per_step\": {barriers:.2}, \"fma_peak_gflops\": {:.3}, \"copy_bandwidth_gbs\": {:.3}, \"gpu\": {}}}\n",
            json_string(&ctx.info().name),
            json_string(stage_name),
            p.steps,
            cam.width,
            cam.height,
            session.surfel_count(),
            session.last_pairs(),
            limits.gflops,
            limits.gbytes_per_s,
            profile.to_json()
        );
        write_file(&out.join("profile.json"), json.as_bytes())?;
        write_file(&out.join("trace.json"), chrome_trace(frames).as_bytes())?;
        println!(
            "wrote {} and {}",
            out.join("profile.json").display(),
            out.join("trace.json").display()
        );
    }
    Ok(())
}
