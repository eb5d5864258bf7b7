//! `st2dgs-vk profile`: training steps timed per pass on the GPU, from a
//! run's checkpoint (its config, surfels and stage) or fresh from a dataset
//! with a preset. Opacity resets are off and one densification runs at the
//! last measured step, so every step but that one sees the same surfels.
use super::{options, JobError};
use crate::data::{self, distinct_times, Views};
use crate::fsutil::write_file;
use crate::fsutil::FileError;
use crate::gpu::{chrome_trace, json_string, Context, Profile, ScopeTime};
use crate::rng::Pcg32;
use crate::run::{self, SavedRun};
use crate::train::{field_box, initial_surfels, StepView, TrainConfig, Trainer};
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
    let (mut trainer, views) = prepare(ctx, p)?;
    let cameras: Vec<_> = views.train.iter().map(|v| v.camera.clone()).collect();
    let mut rng = Pcg32::new(1);
    let mut profile = Profile::default();
    let mut frames = Vec::new();
    let mut host_ms = Vec::new();
    let mut barriers = 0;
    for i in 0..p.warmup + p.steps {
        let v = rng.below(cameras.len() as u32) as usize;
        let start = std::time::Instant::now();
        let view = StepView {
            camera: &cameras[v],
            image: &views.train_images[v],
            time: views.train[v].time as f32,
            cache_key: v,
        };
        let before = trainer.barriers();
        trainer.step_batch(&[view])?;
        if i >= p.warmup {
            barriers += trainer.barriers() - before;
            host_ms.push(start.elapsed().as_secs_f64() * 1e3);
            profile.add_frame(&trainer.last_times);
            frames.push(trainer.last_times.clone());
        }
    }
    let mean_host = host_ms.iter().sum::<f64>() / host_ms.len().max(1) as f64;
    let barriers = barriers as f64 / p.steps.max(1) as f64;
    report(
        ctx,
        p,
        &trainer,
        &cameras,
        &profile,
        &frames,
        (mean_host, barriers),
    )
}

/// The trainer to time (from the run's checkpoint, or fresh) and its views.
fn prepare(ctx: &Context, p: &ProfileRun) -> Result<(Trainer, Views), JobError> {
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
    let background = config.background_colour(capture);
    let views = run::load_views(&data_dir, capture, &config, config.max_side)?;
    let cameras: Vec<_> = views.train.iter().map(|v| v.camera.clone()).collect();
    // One densification, at the last measured step, so its passes show.
    let mut stage = config.stage(p.warmup + p.steps, background, p.joint);
    stage.densify_from = p.warmup + p.steps;
    stage.densify_every = p.warmup + p.steps;
    stage.densify_until = u64::MAX;
    stage.opacity_reset_every = 0;
    let mut trainer = match &saved {
        Some(saved) => {
            let c = &saved.checkpoint;
            let mut t = Trainer::restore(ctx, &cameras, &stage, &c.trainer)?;
            t.iteration = 0;
            t
        }
        None => {
            let mut rng = Pcg32::new(config.seed);
            let (initial, _) = initial_surfels(
                config.init,
                config.random_points,
                capture,
                Some(&data_dir),
                &cameras,
                &views.train_images,
                &mut rng,
            )?;
            let mut t = Trainer::new(ctx, &cameras, &initial, &stage)?;
            if p.joint {
                let times = distinct_times(&views.train).len();
                let field = config.field(field_box(&initial), times, capture.monocular);
                t.enable_field(&field, config.seed)?;
            }
            t
        }
    };
    let times = distinct_times(&views.train).len();
    trainer.fit_to_device(&config.field_sizes(times, capture.monocular));
    // Late-schedule losses (distortion, normals) on, as in most of a run.
    trainer.config.distortion_start = 0.0;
    trainer.config.normal_start = 0.0;
    Ok((trainer, views))
}

/// The per-pass table, and with `--out` profile.json and trace.json.
fn report(
    ctx: &Context,
    p: &ProfileRun,
    trainer: &Trainer,
    cameras: &[crate::camera::Camera],
    profile: &Profile,
    frames: &[Vec<ScopeTime>],
    (mean_host, barriers): (f64, f64),
) -> Result<(), JobError> {
    let cam = &cameras[0];
    let stage_name = if trainer.field.is_some() {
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
        trainer.state.count(),
        trainer.last_pairs
    );
    print!("{}", profile.table());
    println!("host time per step (submit to results, incl. GPU): {mean_host:.1} ms");
    println!("barriers per step (placed from the passes' declared accesses): {barriers:.1}");
    if let Some(out) = &p.out {
        std::fs::create_dir_all(out).map_err(FileError::at(out))?;
        let json = format!(
            "{{\"device\": {}, \"stage\": {}, \"steps\": {}, \"width\": {}, \"height\": {}, \"surfels\": {}, \"pairs\": {}, \"host_ms_mean\": {mean_host:.3}, \"barriers_per_step\": {barriers:.2}, \"gpu\": {}}}\n",
            json_string(&ctx.info().name),
            json_string(stage_name),
            p.steps,
            cam.width,
            cam.height,
            trainer.state.count(),
            trainer.last_pairs,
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
