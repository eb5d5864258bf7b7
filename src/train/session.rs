//! A space-time training session: the two stages (canonical warm-up, then
//! joint training with the field), the view sampler and the trainer,
//! stepped one iteration at a time. The one way to train: `Session::start`
//! builds it (a new run, a resumed one, or one stage to profile), and
//! `train` (`jobs/train.rs`), `profile` and the C ABI differ only in what
//! they do with its steps.
use super::trainer::{surfel_floats, StepView, Trainer};
use super::{
    field_box, initial_surfels, Init, Schedule, Stage, StepLog, TrainConfig, TrainError,
    TrainerSnapshot,
};
use crate::camera::Camera;
use crate::data::{distinct_times, Capture, TargetImage, View};
use crate::gpu::{self, Context, ScopeTime};
use crate::model::ModelSnapshot;
use crate::rng::Pcg32;
use crate::splat::Surfels;
use std::path::Path;

/// What a session trains on.
pub struct SessionData<'a> {
    pub config: &'a TrainConfig,
    /// The colour renders composite over (`TrainConfig::background_colour`).
    pub background: [f32; 3],
    pub capture: Capture,
    pub views: Vec<View>,
    /// One per view.
    pub images: Vec<TargetImage>,
}

/// Where a session starts.
pub enum Start<'a> {
    /// A new run: the initial surfels from the data (`dir`: the dataset
    /// folder, for its point cloud), the warm-up first.
    New { dir: Option<&'a Path> },
    /// A checkpoint's trainer and session state: the run continues exactly.
    Resume {
        trainer: &'a TrainerSnapshot,
        state: &'a SessionState,
    },
    /// `steps` steps of one stage over all the views, for `profile`: of a
    /// checkpoint's trainer (its stage), or new (`dir` as for `New`) in the
    /// warm-up or, with `joint`, with the field on from the first step. The
    /// schedule is `Schedule::for_profiling`'s.
    Profile {
        from: Option<&'a TrainerSnapshot>,
        dir: Option<&'a Path>,
        joint: bool,
        steps: u64,
    },
}

/// How a new session's surfels began.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Initialisation {
    /// The method `auto` (or the config) chose: points, hull or random.
    pub method: &'static str,
    pub surfels: usize,
}

/// One step of a session.
#[derive(Clone, Debug)]
pub struct SessionStep {
    /// The iteration over both stages, from 1.
    pub iteration: u64,
    /// The stage the step trained in.
    pub stage: Stage,
    pub log: StepLog,
}

/// A stage's length changed by a time budget (`Session::fit_to_budget`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Replan {
    /// The stage's iterations as planned now.
    pub iterations: u64,
    /// The joint stage's plan, when this replan made it.
    pub plan: Option<BudgetPlan>,
}

/// One stage's length and the views it samples.
struct StagePlan {
    iterations: u64,
    views: Vec<usize>,
    /// The joint stage on multi-view data: the warm-up's time, from which
    /// the trained times widen (`time_curriculum`).
    grows_from: Option<f64>,
}

pub struct Session {
    trainer: Trainer,
    config: TrainConfig,
    background: [f32; 3],
    cameras: Vec<Camera>,
    views: Vec<View>,
    images: Vec<TargetImage>,
    times: Vec<f64>,
    /// The views at resolution level k >= 1, the images at 1/2^k of their
    /// loaded side: the side the warm-up trains at when they were loaded at
    /// twice it (`base`), and the levels of `coarse_to_fine` below the side
    /// a stage trains at (`top`).
    smaller: Vec<Vec<(Camera, TargetImage)>>,
    /// The level at `max_side`: 1 when the images were loaded at twice it
    /// for a time budget that may train there (`budget_resolution`), else 0.
    base: usize,
    /// The level the current stage trains at (its finest): `base`, until
    /// the joint stage's plan chooses the loaded side.
    top: usize,
    /// The resolution level of the last step.
    level: usize,
    /// The warm-up's and the joint stage's.
    stages: [StagePlan; 2],
    stage: Stage,
    rng: Pcg32,
    monocular: bool,
    /// Step times (ms) and PSNRs of the current stage's last steps, for the
    /// budget.
    recent: std::collections::VecDeque<(f64, f64)>,
    /// The warm-up's step time at its resolution (ms) and its mean squared
    /// error there, once it ended in this process: the budget's estimate of
    /// the joint stage's finer levels, and the fit a finer side is weighed
    /// against.
    warmup_step_ms: Option<f64>,
    warmup_mse: Option<f64>,
    /// The most iterations the budget may give the joint stage: configured,
    /// until a plan early in the stage grows it (`budget_growth`).
    joint_ceiling: u64,
    /// Whether the joint stage's length has been planned.
    joint_planned: bool,
    /// The joint stage's plan, when this process made one that grew the
    /// stage or weighed a finer side.
    plan: Option<BudgetPlan>,
    /// How the surfels began, for a new session.
    initialisation: Option<Initialisation>,
}

/// A time budget's plan of the joint stage, made once early in it, when it
/// grew the stage or weighed a finer side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BudgetPlan {
    /// Joint iterations as configured and as planned.
    pub configured: u64,
    pub planned: u64,
    /// Estimated mean step time over the stage (ms).
    pub step_ms: f64,
    /// The longest image side the stage trains at.
    pub side: u32,
    /// The side the images were loaded at, twice `max_side`, when the plan
    /// weighed it.
    pub finer: Option<FinerSide>,
}

/// What a plan weighed for training the joint stage at the images' loaded
/// side, twice `max_side`: it pays when the images lose more detail at
/// `max_side` than the warm-up's fit there errs, and is chosen when it also
/// affords the configured iterations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FinerSide {
    pub side: u32,
    /// PSNR (dB) of the images at `max_side` (2x2 means) against themselves
    /// at `side`: the detail `max_side` loses.
    pub detail_db: f64,
    /// The warm-up's PSNR (dB) over its last steps.
    pub fit_db: f64,
    /// Whether the budget affords the configured joint iterations at `side`.
    pub affordable: bool,
    pub chosen: bool,
}

/// Where a session is, for its checkpoint.
pub struct SessionState {
    pub stage: Stage,
    pub rng: [u64; 2],
    /// Each stage's length, as configured or as a time budget cut it.
    pub stage_iterations: [u64; 2],
}

/// Steps a stage runs before its measured step time plans it.
const BUDGET_WARMUP_STEPS: usize = 10;
/// Step times the budget averages.
const BUDGET_WINDOW: usize = 32;
/// The share of a time budget the canonical warm-up may take.
const BUDGET_WARMUP_SHARE: f64 = 0.25;
/// The joint stage is planned longer only within its first steps, before
/// any part of its schedule (densification, curriculum) has moved on.
const BUDGET_PLAN_WITHIN: u64 = 64;
/// The share of the time left that a grown joint stage is planned to fill
/// (its later steps cost more as the surfels grow).
const BUDGET_PLAN_FILL: f64 = 0.9;

fn stages(
    config: &TrainConfig,
    views: &[View],
    times: &[f64],
    monocular: bool,
) -> Result<[StagePlan; 2], TrainError> {
    let warmup_time = if monocular {
        None
    } else {
        let index = config.warmup_index(times.len());
        Some(*times.get(index).ok_or(TrainError::NoSuchWarmupFrame {
            index,
            timestamps: times.len(),
        })?)
    };
    let warmup: Vec<usize> = match warmup_time {
        None => (0..views.len()).collect(),
        Some(t) => (0..views.len()).filter(|&i| views[i].time == t).collect(),
    };
    Ok([
        StagePlan {
            iterations: config.warmup_iterations,
            views: warmup,
            grows_from: None,
        },
        StagePlan {
            iterations: config.iterations,
            views: (0..views.len()).collect(),
            grows_from: warmup_time.filter(|_| config.time_curriculum > 0.0),
        },
    ])
}

/// The coarsest level of the coarse-to-fine schedule (images at 1/2^k).
const COARSEST_LEVEL: usize = 2;

/// The resolution level (0 full, k at 1/2^k) of a joint step at `progress`
/// (0..1) through the stage: the first `coarse_to_fine` of it splits evenly
/// between the levels, coarsest first.
fn resolution_level(coarse_to_fine: f64, progress: f64) -> usize {
    if progress >= coarse_to_fine {
        return 0;
    }
    let part = (progress / coarse_to_fine * COARSEST_LEVEL as f64) as usize;
    COARSEST_LEVEL - part.min(COARSEST_LEVEL - 1)
}

/// The level of `max_side` among images loaded with `cameras`: 1 when they
/// were loaded at twice it for a budget that may train there
/// (`TrainConfig::load_side`), else 0.
fn base_level(config: &TrainConfig, cameras: &[Camera]) -> usize {
    let loaded = cameras.iter().map(|c| c.width.max(c.height)).max();
    let raised = config.load_side() > config.max_side;
    usize::from(raised && loaded == Some(config.load_side()))
}

/// A view at resolution level `level` (> 0): its side at 1/2^level.
fn at_level(camera: &Camera, image: &TargetImage, level: usize) -> (Camera, TargetImage) {
    let small = camera.scaled(0.5f64.powi(level as i32));
    let image = image.resized(small.width, small.height);
    (small, image)
}

/// Each view at levels 1..=`levels`.
fn smaller_levels(
    levels: usize,
    cameras: &[Camera],
    images: &[TargetImage],
) -> Vec<Vec<(Camera, TargetImage)>> {
    (1..=levels)
        .map(|level| {
            cameras
                .iter()
                .zip(images)
                .map(|(camera, image)| at_level(camera, image, level))
                .collect()
        })
        .collect()
}

/// Pixels of the largest view at `level`.
fn level_pixels(cameras: &[Camera], smaller: &[Vec<(Camera, TargetImage)>], level: usize) -> usize {
    let pixels = |c: &Camera| (c.width * c.height) as usize;
    match level {
        0 => cameras.iter().map(pixels).max(),
        _ => smaller[level - 1].iter().map(|(c, _)| pixels(c)).max(),
    }
    .unwrap_or(1)
}

/// Mean squared error of `images` against their own 2x2 means (in the
/// colours over `background` that training compares): the detail that half
/// their side loses. Every `stride`-th image.
fn detail_mse(images: &[TargetImage], background: [f32; 3], stride: usize) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for image in images.iter().step_by(stride.max(1)) {
        let (w, h) = (image.width as usize, image.height as usize);
        let planes = image.planes(background);
        for plane in planes.chunks_exact(w * h).take(3) {
            for y in (0..h - h % 2).step_by(2) {
                for x in (0..w - w % 2).step_by(2) {
                    let block = [
                        plane[y * w + x],
                        plane[y * w + x + 1],
                        plane[(y + 1) * w + x],
                        plane[(y + 1) * w + x + 1],
                    ];
                    let mean = block.iter().sum::<f32>() / 4.0;
                    sum += block
                        .iter()
                        .map(|v| ((v - mean) as f64).powi(2))
                        .sum::<f64>();
                    count += 4;
                }
            }
        }
    }
    sum / count.max(1) as f64
}

/// How far from the warm-up's time `t0` a step trains at `progress` (0..1)
/// through the curriculum: at least to the nearest other timestamp, growing
/// linearly to the farthest; None once it is over.
fn curriculum_reach(times: &[f64], t0: f64, progress: f64) -> Option<f64> {
    if progress >= 1.0 {
        return None;
    }
    let distance = |t: &f64| (t - t0).abs();
    let farthest = times.iter().map(distance).fold(0.0, f64::max);
    let nearest = times
        .iter()
        .map(distance)
        .filter(|&d| d > 0.0)
        .fold(f64::MAX, f64::min);
    Some((progress * farthest).max(nearest) + 1e-9)
}

/// Refuses, before anything is allocated, a config whose buffers the
/// device cannot hold: the random initialisation's surfels (their field
/// activations or SH colours, the largest per-surfel buffers) and the
/// field's feature planes.
fn check_fits_device(
    ctx: &Context,
    config: &TrainConfig,
    timestamps: usize,
    monocular: bool,
) -> Result<(), TrainError> {
    let range = ctx.info().max_storage_buffer_range;
    let too_big = |what: String, bytes: u64| TrainError::TooLargeForDevice {
        what,
        bytes,
        device: ctx.info().name.clone(),
        range,
    };
    let field = config.field_sizes(timestamps, monocular);
    let surfels = config.random_points as u64 * 4 * surfel_floats(&field) as u64;
    if surfels > range {
        return Err(too_big(
            format!(
                "random_points {}: their field activations or colours",
                config.random_points
            ),
            surfels,
        ));
    }
    field.validate()?;
    let planes = field.plane_floats() as u64 * 4;
    if planes > range {
        return Err(too_big(
            format!(
                "field_resolution {}, field_channels {}, field_multires {:?}: the feature planes",
                config.field_resolution, config.field_channels, config.field_multires
            ),
            planes,
        ));
    }
    Ok(())
}

/// Switches `trainer`'s field on over its surfels as they are now (the
/// field's box is theirs).
fn enable_field(
    trainer: &mut Trainer,
    config: &TrainConfig,
    timestamps: usize,
    monocular: bool,
) -> Result<(), TrainError> {
    let surfels = trainer.download_surfels()?;
    let field = config.field(field_box(&surfels), timestamps, monocular);
    Ok(trainer.enable_field(&field, config.seed)?)
}

/// What a session is built from besides its trainer: the views and their
/// cameras, times and stages.
struct Parts {
    cameras: Vec<Camera>,
    views: Vec<View>,
    images: Vec<TargetImage>,
    times: Vec<f64>,
    stages: [StagePlan; 2],
    monocular: bool,
}

impl Parts {
    fn new(data: SessionData) -> Result<Self, TrainError> {
        let SessionData {
            config,
            capture,
            views,
            images,
            ..
        } = data;
        if views.is_empty() || views.len() != images.len() {
            return Err(TrainError::NoImages);
        }
        let monocular = capture.monocular;
        let times = distinct_times(&views);
        let stages = stages(config, &views, &times, monocular)?;
        let cameras = views.iter().map(|v| v.camera.clone()).collect();
        Ok(Self {
            cameras,
            views,
            images,
            times,
            stages,
            monocular,
        })
    }

    /// A new run's trainer following `schedule`: its initial surfels
    /// (`initial_surfels`), how they were made, and the generator after
    /// drawing them.
    fn new_trainer(
        &self,
        ctx: &Context,
        config: &TrainConfig,
        capture: Capture,
        dir: Option<&Path>,
        schedule: Schedule,
    ) -> Result<(Trainer, Initialisation, Pcg32), TrainError> {
        check_fits_device(ctx, config, self.times.len(), self.monocular)?;
        let mut rng = Pcg32::new(config.seed);
        let (initial, initialisation) = self.initial_surfels(config, capture, dir, &mut rng)?;
        let trainer = Trainer::new(ctx, &self.cameras, &initial, schedule)?;
        Ok((trainer, initialisation, rng))
    }

    /// A new run's initial surfels, from the warm-up's views at the side it
    /// trains at, and how they were made.
    fn initial_surfels(
        &self,
        config: &TrainConfig,
        capture: Capture,
        dir: Option<&Path>,
        rng: &mut Pcg32,
    ) -> Result<(Surfels, Initialisation), TrainError> {
        let base = base_level(config, &self.cameras);
        let (warm_cams, warm_imgs): (Vec<Camera>, Vec<TargetImage>) = self.stages[0]
            .views
            .iter()
            .map(|&i| match base {
                0 => (self.cameras[i].clone(), self.images[i].clone()),
                _ => at_level(&self.cameras[i], &self.images[i], base),
            })
            .unzip();
        // A point cloud of one moment of a rig's video (Dynamic 3D Gaussians'
        // frame 0): `auto` takes it only when the warm-up fits that moment.
        let warm_time = self.times.get(config.warmup_index(self.times.len()));
        let cloud_fits = match capture.cloud_time {
            Some(t) => self.monocular || warm_time.is_some_and(|w| (t - w).abs() < 1e-9),
            None => true,
        };
        let cloud_dir = dir.filter(|_| cloud_fits || config.init != Init::Auto);
        let (initial, method) = initial_surfels(
            config.init,
            config.random_points,
            capture,
            cloud_dir,
            &warm_cams,
            &warm_imgs,
            rng,
        )?;
        let surfels = initial.len();
        Ok((initial, Initialisation { method, surfels }))
    }

    /// The session around `trainer`, in `stage`.
    fn session(
        self,
        trainer: Trainer,
        config: &TrainConfig,
        background: [f32; 3],
        stage: Stage,
        rng: Pcg32,
    ) -> Session {
        let base = base_level(config, &self.cameras);
        let coarse = if config.coarse_to_fine > 0.0 {
            COARSEST_LEVEL
        } else {
            0
        };
        let smaller = smaller_levels(base + coarse, &self.cameras, &self.images);
        let joint = self.stages[1].iterations;
        let mut trainer = trainer;
        trainer.fit_to_device(&config.field_sizes(self.times.len(), self.monocular));
        trainer.set_image_pixels(level_pixels(&self.cameras, &smaller, base));
        Session {
            warmup_step_ms: None,
            warmup_mse: None,
            joint_ceiling: joint.max(config.iterations),
            joint_planned: stage == Stage::Done || joint > config.iterations,
            plan: None,
            initialisation: None,
            trainer,
            config: config.clone(),
            background,
            cameras: self.cameras,
            views: self.views,
            images: self.images,
            times: self.times,
            smaller,
            base,
            top: base,
            level: base,
            stages: self.stages,
            stage,
            rng,
            monocular: self.monocular,
            recent: Default::default(),
        }
    }
}

impl Session {
    /// The session `start` names, on `data`.
    pub fn start(ctx: &Context, data: SessionData, start: Start) -> Result<Self, TrainError> {
        let (config, background, capture) = (data.config, data.background, data.capture);
        let mut parts = Parts::new(data)?;
        match start {
            Start::New { dir } => {
                let schedule = config.schedule(Stage::Warmup, config.warmup_iterations, background);
                let (trainer, initialisation, rng) =
                    parts.new_trainer(ctx, config, capture, dir, schedule)?;
                let mut session = parts.session(trainer, config, background, Stage::Warmup, rng);
                session.initialisation = Some(initialisation);
                Ok(session)
            }
            Start::Resume { trainer, state } => {
                for (stage, &iterations) in parts.stages.iter_mut().zip(&state.stage_iterations) {
                    stage.iterations = iterations;
                }
                let iterations = parts.stages[state.stage.index().min(1)].iterations;
                let schedule = config.schedule(state.stage, iterations, background);
                let trainer = Trainer::restore(ctx, &parts.cameras, schedule, trainer)?;
                let rng = Pcg32::from_parts(state.rng);
                Ok(parts.session(trainer, config, background, state.stage, rng))
            }
            Start::Profile {
                from,
                dir,
                joint,
                steps,
            } => {
                let mut config = config.clone();
                config.coarse_to_fine = 0.0;
                config.time_curriculum = 0.0;
                let stage = match from.map_or(joint, |s| s.field.is_some()) {
                    true => Stage::Joint,
                    false => Stage::Warmup,
                };
                let schedule = config
                    .schedule(stage, steps, background)
                    .for_profiling(steps);
                let (mut trainer, rng) = match from {
                    Some(snapshot) => (
                        Trainer::restore(ctx, &parts.cameras, schedule, snapshot)?,
                        Pcg32::new(config.seed),
                    ),
                    None => {
                        let (mut trainer, _, rng) =
                            parts.new_trainer(ctx, &config, capture, dir, schedule)?;
                        if joint {
                            let timestamps = parts.times.len();
                            enable_field(&mut trainer, &config, timestamps, parts.monocular)?;
                        }
                        (trainer, rng)
                    }
                };
                // The profiled stage: `steps` long, every view.
                for plan in &mut parts.stages {
                    plan.iterations = 0;
                    plan.views = (0..parts.views.len()).collect();
                    plan.grows_from = None;
                }
                parts.stages[stage.index()].iterations = steps;
                trainer.restart_count();
                Ok(parts.session(trainer, &config, background, stage, rng))
            }
        }
    }

    /// Iterations of both stages (as a time budget may have cut them).
    pub fn total(&self) -> u64 {
        self.stages[0].iterations + self.stages[1].iterations
    }

    /// Iterations done over both stages.
    pub fn iteration(&self) -> u64 {
        match self.stage {
            Stage::Warmup => self.trainer.iteration(),
            Stage::Joint => self.stages[0].iterations + self.trainer.iteration(),
            Stage::Done => self.total(),
        }
    }

    /// The stage the next step trains in (`Done` once finished).
    pub fn stage(&self) -> Stage {
        if self.finished() {
            Stage::Done
        } else {
            self.stage
        }
    }

    /// The current stage's plan.
    fn current(&self) -> &StagePlan {
        &self.stages[self.stage.index().min(1)]
    }

    /// The resolved config it trains with (`max_side` the side a budget's
    /// plan chose).
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    pub fn background(&self) -> [f32; 3] {
        self.background
    }

    /// The joint stage's budget plan, when this process made one.
    pub fn plan(&self) -> Option<BudgetPlan> {
        self.plan
    }

    /// How a new session's surfels began (None when resumed).
    pub fn initialisation(&self) -> Option<Initialisation> {
        self.initialisation
    }

    pub fn surfel_count(&self) -> usize {
        self.trainer.surfel_count()
    }

    /// Whether the field is on (the joint stage).
    pub fn has_field(&self) -> bool {
        self.trainer.has_field()
    }

    /// GPU scope times of the last step, per pass.
    pub fn last_times(&self) -> &[ScopeTime] {
        self.trainer.last_times()
    }

    /// Surfel-tile pairs of the last step's last view.
    pub fn last_pairs(&self) -> u32 {
        self.trainer.last_pairs()
    }

    /// Barriers placed so far.
    pub fn barriers(&self) -> u64 {
        self.trainer.barriers()
    }

    /// Everything that decides the next steps, on the host (a checkpoint's
    /// trainer).
    pub fn snapshot(&self) -> gpu::Result<TrainerSnapshot> {
        self.trainer.snapshot()
    }

    /// The model as it is now (what a viewer shows while training runs).
    pub fn model_snapshot(&self) -> gpu::Result<ModelSnapshot> {
        self.trainer.model_snapshot()
    }

    /// Mean time of the current stage's recent steps (ms), once measured.
    pub fn recent_step_ms(&self) -> Option<f64> {
        self.recent_mean(|(ms, _)| ms)
    }

    /// The mean of `f` over the current stage's recent steps, once measured.
    fn recent_mean(&self, f: impl Fn((f64, f64)) -> f64) -> Option<f64> {
        let n = self.recent.len();
        (n >= BUDGET_WARMUP_STEPS)
            .then(|| self.recent.iter().copied().map(f).sum::<f64>() / n as f64)
    }

    /// The longest image side the current stage trains at.
    pub fn train_side(&self) -> u32 {
        self.side_at(self.top)
    }

    /// The longest image side at resolution level `level`.
    fn side_at(&self, level: usize) -> u32 {
        let side = |c: &Camera| c.width.max(c.height);
        match level {
            0 => self.cameras.iter().map(side).max(),
            _ => self.smaller[level - 1].iter().map(|(c, _)| side(c)).max(),
        }
        .unwrap_or(0)
    }

    /// Fits the current stage into a wall-clock budget of `budget_s`, of
    /// which `spent_s` is gone and `reserve_s` must stay for what follows
    /// training (evaluation, exports). From the measured step time the stage
    /// ends where the budget runs out, and its schedule (learning-rate and
    /// mask decay) compresses to the new length; densification stops growing
    /// the surfels while the budget affords fewer iterations than the
    /// stage's configured length or twice its densification window,
    /// whichever is less (so that at least as many steps refine the model as
    /// densify it: a bigger model would only get fewer steps). The warm-up
    /// may take a quarter of the budget and never runs longer than
    /// configured. The joint stage is planned once, within its first steps:
    /// when the budget affords more of it, it grows (up to `budget_growth`
    /// times) to fill the time, its whole schedule stretched (`stage`).
    /// Returns the stage's planned length when it changed, and the plan when
    /// it grew the stage.
    pub fn fit_to_budget(&mut self, budget_s: f64, spent_s: f64, reserve_s: f64) -> Option<Replan> {
        let ms = self.recent_step_ms()?;
        let joint = match self.stage {
            Stage::Warmup => false,
            Stage::Joint if self.trainer.has_field() => true,
            _ => return None,
        };
        let (configured, left_s) = if !joint {
            (
                self.config.warmup_iterations,
                BUDGET_WARMUP_SHARE * budget_s - spent_s,
            )
        } else {
            (self.config.iterations, budget_s - spent_s - reserve_s)
        };
        let done = self.trainer.iteration();
        let left_ms = left_s.max(0.0) * 1e3;
        let mut plan = None;
        if joint && !self.joint_planned && done <= BUDGET_PLAN_WITHIN {
            self.joint_planned = true;
            plan = self.plan_joint(ms, BUDGET_PLAN_FILL * left_ms);
        }
        let ceiling = if joint {
            self.joint_ceiling
        } else {
            configured
        };
        let planned = self.affordable(self.top, ms, left_ms, done, ceiling);
        let growth_needs = configured.min(2 * self.config.densify_until);
        self.trainer.set_surfel_growth(planned >= growth_needs);
        let stage = &mut self.stages[self.stage.index()];
        if planned == stage.iterations && plan.is_none() {
            return None;
        }
        stage.iterations = planned;
        let schedule = self.config.schedule(self.stage, planned, self.background);
        self.trainer.set_schedule(schedule);
        Some(Replan {
            iterations: planned,
            plan,
        })
    }

    /// The joint stage's plan, from the recent step time `ms`, within
    /// `fill_ms`: at the loaded side where that pays and affords the
    /// configured iterations (`FinerSide`), then as long as the time
    /// affords, up to `budget_growth` times the configured iterations.
    fn plan_joint(&mut self, ms: f64, fill_ms: f64) -> Option<BudgetPlan> {
        let configured = self.config.iterations;
        let done = self.trainer.iteration();
        let finer = self.weigh_finer_side(ms, fill_ms);
        if finer.is_some_and(|f| f.chosen) {
            self.top = 0;
            self.config.max_side = self.train_side();
            self.trainer
                .set_image_pixels(level_pixels(&self.cameras, &self.smaller, 0));
        }
        let ceiling = (configured as f64 * self.config.budget_growth) as u64;
        let planned = self.affordable(self.top, ms, fill_ms, configured.max(done), ceiling);
        self.joint_ceiling = planned.max(configured);
        let step_ms = self.stage_cost_ms(self.top, ms, planned) / (planned - done).max(1) as f64;
        self.plan = (planned > configured || finer.is_some()).then(|| BudgetPlan {
            configured,
            planned,
            step_ms,
            side: self.train_side(),
            finer,
        });
        self.plan
    }

    /// The loaded side as the joint stage's, weighed when the images were
    /// loaded at twice `max_side` and the warm-up's fit was measured here.
    fn weigh_finer_side(&self, ms: f64, fill_ms: f64) -> Option<FinerSide> {
        let fit_mse = self.warmup_mse.filter(|_| self.top == 1)?;
        // Up to 32 images, spread over the views.
        let detail = detail_mse(&self.images, self.background, self.images.len() / 32);
        let configured = self.config.iterations.max(self.trainer.iteration());
        let affordable = self.stage_cost_ms(0, ms, configured) <= fill_ms;
        Some(FinerSide {
            side: self.side_at(0),
            detail_db: crate::metrics::psnr_of_mse(detail),
            fit_db: crate::metrics::psnr_of_mse(fit_mse),
            affordable,
            chosen: affordable && detail >= fit_mse,
        })
    }

    /// The longest the current stage can run with its finest level `top`,
    /// between `least` and `most` iterations, with its steps from here
    /// costing at most `left_ms`.
    fn affordable(&self, top: usize, ms: f64, left_ms: f64, least: u64, most: u64) -> u64 {
        if most <= least || self.stage_cost_ms(top, ms, least) > left_ms {
            return least.min(most).max(self.trainer.iteration());
        }
        let (mut lo, mut hi) = (least, most);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if self.stage_cost_ms(top, ms, mid) <= left_ms {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        lo
    }

    /// Estimated time (ms) of the current stage's steps from here to the end
    /// were it `iterations` long with its finest level `top`, from `ms`, the
    /// recent step time at the current level. Other levels (coarse-to-fine's,
    /// a finer side) cost the field's share of `ms` plus the rasterizer's at
    /// their size: the warm-up's step time scaled by pixels (without a
    /// warm-up measured here, `ms` scaled by pixels).
    fn stage_cost_ms(&self, top: usize, ms: f64, iterations: u64) -> f64 {
        let done = self.trainer.iteration();
        if self.stage != Stage::Joint {
            return iterations.saturating_sub(done) as f64 * ms;
        }
        let pixels = |level: usize| 0.25f64.powi(level as i32);
        let raster = |level: usize| match self.warmup_step_ms {
            Some(w) => w * pixels(level) / pixels(self.base),
            None => ms * pixels(level) / pixels(self.level),
        };
        let field = (ms - raster(self.level)).max(0.0);
        (done..iterations)
            .map(|i| {
                let progress = (i + 1) as f64 / iterations.max(1) as f64;
                field + raster(top + self.coarse_level(progress))
            })
            .sum()
    }

    /// The coarse-to-fine level (0 the stage's finest) of a joint step at
    /// `progress` through the stage.
    fn coarse_level(&self, progress: f64) -> usize {
        match self.config.coarse_to_fine {
            c if c > 0.0 => resolution_level(c, progress),
            _ => 0,
        }
    }

    /// The times the current step may train on, as (centre, reach); None
    /// when every time is open.
    fn time_window(&self) -> Option<(f64, f64)> {
        let stage = self.current();
        let t0 = stage.grows_from?;
        let span = self.config.time_curriculum * stage.iterations as f64;
        let progress = (self.trainer.iteration() + 1) as f64 / span.max(1.0);
        curriculum_reach(&self.times, t0, progress).map(|reach| (t0, reach))
    }

    pub fn finished(&self) -> bool {
        self.iteration() >= self.total()
    }

    pub fn state(&self) -> SessionState {
        SessionState {
            stage: self.stage(),
            rng: self.rng.parts(),
            stage_iterations: [self.stages[0].iterations, self.stages[1].iterations],
        }
    }

    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Moves on to the next stage while the current one is done (the field
    /// starts over the warm-up's surfels); an error once all are.
    fn enter_due_stage(&mut self) -> Result<(), TrainError> {
        loop {
            if self.finished() {
                return Err(TrainError::Finished);
            }
            let in_stage = self.trainer.iteration() < self.current().iterations;
            match self.stage {
                Stage::Warmup if in_stage => break,
                Stage::Joint if in_stage && self.trainer.has_field() => break,
                Stage::Warmup => {
                    self.warmup_step_ms = self.recent_step_ms();
                    self.warmup_mse = self.recent_mean(|(_, psnr)| 10f64.powf(-psnr / 10.0));
                    self.recent.clear();
                    self.stage = Stage::Joint;
                    let iterations = self.stages[1].iterations;
                    if iterations > 0 {
                        let schedule =
                            self.config
                                .schedule(Stage::Joint, iterations, self.background);
                        self.trainer.set_schedule(schedule);
                        let timestamps = self.times.len();
                        enable_field(&mut self.trainer, &self.config, timestamps, self.monocular)?;
                    }
                }
                Stage::Joint | Stage::Done => {
                    self.recent.clear();
                    self.stage = Stage::Done;
                }
            }
        }
        Ok(())
    }

    /// One optimiser step (entering the joint stage when the warm-up is
    /// done).
    pub fn step(&mut self) -> Result<SessionStep, TrainError> {
        self.enter_due_stage()?;
        let window = self.time_window();
        let stage = &self.stages[self.stage.index()];
        let views: Vec<usize> = match window {
            Some((t0, reach)) => stage
                .views
                .iter()
                .copied()
                .filter(|&i| (self.views[i].time - t0).abs() <= reach)
                .collect(),
            None => stage.views.clone(),
        };
        let batch: Vec<usize> = (0..self.config.batch)
            .map(|_| views[self.rng.below(views.len() as u32) as usize])
            .collect();
        let level = match self.stage {
            Stage::Joint => {
                let progress =
                    (self.trainer.iteration() + 1) as f64 / stage.iterations.max(1) as f64;
                self.top + self.coarse_level(progress)
            }
            _ => self.top,
        };
        if level != self.level {
            // Steps at another resolution take another time: the budget
            // measures them afresh.
            self.recent.clear();
            self.level = level;
        }
        let step_views: Vec<StepView> = batch
            .iter()
            .map(|&i| {
                let (camera, image) = match level {
                    0 => (&self.cameras[i], &self.images[i]),
                    _ => {
                        let (camera, image) = &self.smaller[level - 1][i];
                        (camera, image)
                    }
                };
                StepView {
                    camera,
                    image,
                    time: self.views[i].time as f32,
                    cache_key: i + level * self.views.len(),
                }
            })
            .collect();
        let stage = self.stage;
        let result = self.trainer.step_batch(&step_views);
        let log = result.map_err(|source| TrainError::Step {
            stage: stage.name(),
            iteration: self.iteration(),
            source: Box::new(source),
        })?;
        if self.recent.len() == BUDGET_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back((log.step_ms, log.psnr));
        Ok(SessionStep {
            iteration: self.iteration(),
            stage,
            log,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{curriculum_reach, resolution_level};
    use crate::data::Capture;
    use crate::train::trainer::surfel_capacity;
    use crate::train::TrainConfig;

    #[test]
    fn the_surfel_capacity_follows_the_largest_per_surfel_buffer() {
        // lavapipe's 128 MiB: the quick field's activations (16 channels x 2
        // levels + 5 x 64 + 4 = 356 floats) bind at 94,254 surfels.
        let mut config = TrainConfig::quick(Capture::DNERF);
        let field = config.field_sizes(50, true);
        assert_eq!(field.activation_floats(), 356);
        assert_eq!(surfel_capacity(128 << 20, &field), 94_254);
        // A small field: the 48 SH floats bind.
        config.field_width = 4;
        config.field_channels = 4;
        config.field_multires = vec![1];
        let small = config.field_sizes(50, true);
        assert!(small.activation_floats() < 48);
        assert_eq!(surfel_capacity(128 << 20, &small), (128 << 20) / 192);
    }

    #[test]
    fn coarse_to_fine_runs_coarsest_first_then_full_resolution() {
        let levels: Vec<usize> = (0..10)
            .map(|i| resolution_level(0.4, i as f64 / 10.0))
            .collect();
        assert_eq!(levels, [2, 2, 1, 1, 0, 0, 0, 0, 0, 0]);
        assert_eq!(resolution_level(0.0, 0.0), 0);
        assert_eq!(resolution_level(1.0, 0.999), 1);
    }

    #[test]
    fn the_curriculum_widens_from_the_warmup_time_to_all_times() {
        let times: Vec<f64> = (0..11).map(|i| i as f64 / 10.0).collect();
        let open = |t0: f64, progress: f64| -> Vec<f64> {
            let reach = curriculum_reach(&times, t0, progress);
            times
                .iter()
                .copied()
                .filter(|t| reach.is_none_or(|r| (t - t0).abs() <= r))
                .collect()
        };
        // First the warm-up time and its neighbours, never fewer.
        assert_eq!(open(0.0, 0.0), vec![0.0, 0.1]);
        assert_eq!(open(0.5, 0.01), vec![0.4, 0.5, 0.6]);
        // Halfway: half the distance to the farthest time.
        assert_eq!(open(0.0, 0.5).len(), 6);
        assert_eq!(open(0.5, 0.5), vec![0.3, 0.4, 0.5, 0.6, 0.7]);
        // Done: everything.
        assert_eq!(open(0.0, 1.0).len(), 11);
        assert_eq!(curriculum_reach(&times, 0.0, 1.0), None);
        // One timestamp: nothing to widen to.
        assert!(curriculum_reach(&[0.0], 0.0, 0.0).unwrap() > 1.0);
    }
}
