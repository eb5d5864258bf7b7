//! A space-time training session: the two stages (canonical warm-up, then
//! joint training with the field), the view sampler and the trainer,
//! stepped one iteration at a time. `train` (run.rs) drives it with logs and
//! checkpoints; the C ABI drives it directly.
use super::{
    field_box, initial_surfels, Init, StepLog, StepView, TrainConfig, TrainError, Trainer,
    TrainerSnapshot,
};
use crate::camera::Camera;
use crate::data::{distinct_times, Capture, TargetImage, View};
use crate::gpu::Context;
use crate::rng::Pcg32;
use std::path::Path;

struct Stage {
    name: &'static str,
    iterations: u64,
    views: Vec<usize>,
    /// The joint stage on multi-view data: the warm-up's time, from which
    /// the trained times widen (`time_curriculum`).
    grows_from: Option<f64>,
}

pub struct Session {
    pub trainer: Trainer,
    pub config: TrainConfig,
    pub background: [f32; 3],
    cameras: Vec<Camera>,
    views: Vec<View>,
    images: Vec<TargetImage>,
    times: Vec<f64>,
    /// The views downscaled for `coarse_to_fine`: level k (1, 2) at 1/2^k,
    /// empty when the schedule is off.
    coarse: Vec<Vec<(Camera, TargetImage)>>,
    /// The resolution level of the last step.
    level: usize,
    stages: [Stage; 2],
    /// 0 warm-up, 1 joint, 2 finished.
    stage: usize,
    rng: Pcg32,
    monocular: bool,
    /// Step times (ms) of the current stage's last steps, for the budget.
    recent_ms: std::collections::VecDeque<f64>,
    /// The warm-up's step time at full resolution (ms), once it ended in this
    /// process: the budget's estimate of the joint stage's finer levels.
    warmup_step_ms: Option<f64>,
    /// The most iterations the budget may give the joint stage: configured,
    /// until a plan early in the stage grows it (`budget_growth`).
    joint_ceiling: u64,
    /// Whether the joint stage's length has been planned.
    joint_planned: bool,
}

/// A time budget's plan that grew the joint stage, made once early in it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BudgetPlan {
    /// Joint iterations as configured and as planned.
    pub configured: u64,
    pub planned: u64,
    /// Estimated mean step time over the stage (ms).
    pub step_ms: f64,
}

/// Where a session is, for its checkpoint.
pub struct SessionState {
    pub stage: usize,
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
) -> Result<[Stage; 2], TrainError> {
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
        Stage {
            name: "warmup",
            iterations: config.warmup_iterations,
            views: warmup,
            grows_from: None,
        },
        Stage {
            name: "joint",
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

/// Each view at every coarse level, when the schedule is on.
fn coarse_levels(
    config: &TrainConfig,
    cameras: &[Camera],
    images: &[TargetImage],
) -> Vec<Vec<(Camera, TargetImage)>> {
    if config.coarse_to_fine <= 0.0 {
        return Vec::new();
    }
    (1..=COARSEST_LEVEL)
        .map(|level| {
            let factor = 0.5f64.powi(level as i32);
            cameras
                .iter()
                .zip(images)
                .map(|(camera, image)| {
                    let small = camera.scaled(factor);
                    let image = image.resized(small.width, small.height);
                    (small, image)
                })
                .collect()
        })
        .collect()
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
    let surfels = config.random_points as u64 * 4 * super::trainer::surfel_floats(&field) as u64;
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

/// What a session is built from besides its trainer: the views and their
/// cameras, times and stages.
struct Parts {
    cameras: Vec<Camera>,
    views: Vec<View>,
    images: Vec<TargetImage>,
    times: Vec<f64>,
    stages: [Stage; 2],
    monocular: bool,
}

impl Parts {
    fn new(
        config: &TrainConfig,
        capture: Capture,
        views: Vec<View>,
        images: Vec<TargetImage>,
    ) -> Result<Self, TrainError> {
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

    /// The session around `trainer`, in `stage`.
    fn session(
        self,
        trainer: Trainer,
        config: &TrainConfig,
        background: [f32; 3],
        stage: usize,
        rng: Pcg32,
    ) -> Session {
        let coarse = coarse_levels(config, &self.cameras, &self.images);
        let joint = self.stages[1].iterations;
        Session {
            warmup_step_ms: None,
            joint_ceiling: joint.max(config.iterations),
            joint_planned: stage > 1 || joint > config.iterations,
            trainer,
            config: config.clone(),
            background,
            cameras: self.cameras,
            views: self.views,
            images: self.images,
            times: self.times,
            coarse,
            level: 0,
            stages: self.stages,
            stage,
            rng,
            monocular: self.monocular,
            recent_ms: Default::default(),
        }
    }
}

impl Session {
    /// A fresh session; `dir` is the dataset folder (for its point cloud).
    /// Also returns the initialisation used.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Context,
        config: &TrainConfig,
        background: [f32; 3],
        capture: Capture,
        dir: Option<&Path>,
        views: Vec<View>,
        images: Vec<TargetImage>,
    ) -> Result<(Self, &'static str, usize), TrainError> {
        if views.is_empty() || views.len() != images.len() {
            return Err(TrainError::NoImages);
        }
        let parts = Parts::new(config, capture, views, images)?;
        let (times, monocular) = (parts.times.len(), parts.monocular);
        check_fits_device(ctx, config, times, monocular)?;
        let mut rng = Pcg32::new(config.seed);
        let warm = &parts.stages[0].views;
        let warm_cams: Vec<Camera> = warm.iter().map(|&i| parts.cameras[i].clone()).collect();
        let warm_imgs: Vec<TargetImage> = warm.iter().map(|&i| parts.images[i].clone()).collect();
        // A point cloud of one moment of a rig's video (Dynamic 3D Gaussians'
        // frame 0): `auto` takes it only when the warm-up fits that moment.
        let warm_time = parts.times[config.warmup_index(times)];
        let cloud_fits = match capture.cloud_time {
            Some(t) => monocular || (t - warm_time).abs() < 1e-9,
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
            &mut rng,
        )?;
        let mut trainer = Trainer::new(
            ctx,
            &parts.cameras,
            &initial,
            &config.stage(config.warmup_iterations, background, false),
        )?;
        trainer.fit_to_device(&config.field_sizes(times, monocular));
        let count = initial.len();
        Ok((
            parts.session(trainer, config, background, 0, rng),
            method,
            count,
        ))
    }

    /// A session continuing from a checkpoint's trainer and state.
    #[allow(clippy::too_many_arguments)]
    pub fn restore(
        ctx: &Context,
        config: &TrainConfig,
        background: [f32; 3],
        capture: Capture,
        views: Vec<View>,
        images: Vec<TargetImage>,
        snapshot: &TrainerSnapshot,
        state: &SessionState,
    ) -> Result<Self, TrainError> {
        let mut parts = Parts::new(config, capture, views, images)?;
        for (stage, &iterations) in parts.stages.iter_mut().zip(&state.stage_iterations) {
            stage.iterations = iterations;
        }
        let stage = state.stage.min(2);
        let iterations = parts.stages[stage.min(1)].iterations;
        let mut trainer = Trainer::restore(
            ctx,
            &parts.cameras,
            &config.stage(iterations, background, stage >= 1),
            snapshot,
        )?;
        trainer.fit_to_device(&config.field_sizes(parts.times.len(), parts.monocular));
        let rng = Pcg32::from_parts(state.rng);
        Ok(parts.session(trainer, config, background, stage, rng))
    }

    /// Iterations of both stages (as a time budget may have cut them).
    pub fn total(&self) -> u64 {
        self.stages[0].iterations + self.stages[1].iterations
    }

    /// Iterations done over both stages.
    pub fn iteration(&self) -> u64 {
        match self.stage {
            0 => self.trainer.iteration,
            1 => self.stages[0].iterations + self.trainer.iteration,
            _ => self.total(),
        }
    }

    /// Mean time of the current stage's recent steps (ms), once measured.
    pub fn recent_step_ms(&self) -> Option<f64> {
        (self.recent_ms.len() >= BUDGET_WARMUP_STEPS)
            .then(|| self.recent_ms.iter().sum::<f64>() / self.recent_ms.len() as f64)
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
    pub fn fit_to_budget(
        &mut self,
        budget_s: f64,
        spent_s: f64,
        reserve_s: f64,
    ) -> Option<(u64, Option<BudgetPlan>)> {
        let ms = self.recent_step_ms()?;
        if self.stage > 1 || (self.stage == 1 && self.trainer.field.is_none()) {
            return None;
        }
        let (configured, left_s) = if self.stage == 0 {
            (
                self.config.warmup_iterations,
                BUDGET_WARMUP_SHARE * budget_s - spent_s,
            )
        } else {
            (self.config.iterations, budget_s - spent_s - reserve_s)
        };
        let done = self.trainer.iteration;
        let left_ms = left_s.max(0.0) * 1e3;
        let mut plan = None;
        if self.stage == 1 && !self.joint_planned && done <= BUDGET_PLAN_WITHIN {
            self.joint_planned = true;
            let ceiling = (configured as f64 * self.config.budget_growth) as u64;
            let fill = BUDGET_PLAN_FILL * left_ms;
            let planned = self.affordable(ms, fill, configured.max(done), ceiling);
            self.joint_ceiling = planned.max(configured);
            plan = (planned > configured).then(|| BudgetPlan {
                configured,
                planned,
                step_ms: self.stage_cost_ms(ms, planned) / (planned - done).max(1) as f64,
            });
        }
        let ceiling = if self.stage == 1 {
            self.joint_ceiling
        } else {
            configured
        };
        let planned = self.affordable(ms, left_ms, done, ceiling);
        let growth_needs = configured.min(2 * self.config.densify_until);
        self.trainer.surfel_growth = planned >= growth_needs;
        let stage = &mut self.stages[self.stage];
        if planned == stage.iterations && plan.is_none() {
            return None;
        }
        stage.iterations = planned;
        self.trainer.config = self.config.stage(planned, self.background, self.stage == 1);
        Some((planned, plan))
    }

    /// The longest the current stage can run, between `least` and `most`
    /// iterations, with its steps from here costing at most `left_ms`.
    fn affordable(&self, ms: f64, left_ms: f64, least: u64, most: u64) -> u64 {
        if most <= least || self.stage_cost_ms(ms, least) > left_ms {
            return least.min(most).max(self.trainer.iteration);
        }
        let (mut lo, mut hi) = (least, most);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if self.stage_cost_ms(ms, mid) <= left_ms {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        lo
    }

    /// Estimated time (ms) of the current stage's steps from here to the end
    /// were it `iterations` long, from `ms`, the recent step time at the
    /// current resolution level. Finer levels of the coarse-to-fine schedule
    /// cost the field's share of `ms` plus the rasterizer's at their size:
    /// the warm-up's full-resolution step time scaled by pixels (without a
    /// warm-up measured here, `ms` scaled by pixels).
    fn stage_cost_ms(&self, ms: f64, iterations: u64) -> f64 {
        let done = self.trainer.iteration;
        if self.stage != 1 || self.coarse.is_empty() {
            return iterations.saturating_sub(done) as f64 * ms;
        }
        let pixels = |level: usize| 0.25f64.powi(level as i32);
        let raster = |level: usize| match self.warmup_step_ms {
            Some(w) => w * pixels(level),
            None => ms * pixels(level) / pixels(self.level),
        };
        let field = (ms - raster(self.level)).max(0.0);
        (done..iterations)
            .map(|i| {
                let progress = (i + 1) as f64 / iterations.max(1) as f64;
                field + raster(resolution_level(self.config.coarse_to_fine, progress))
            })
            .sum()
    }

    /// The times the current step may train on, as (centre, reach); None
    /// when every time is open.
    fn time_window(&self) -> Option<(f64, f64)> {
        let stage = &self.stages[self.stage];
        let t0 = stage.grows_from?;
        let span = self.config.time_curriculum * stage.iterations as f64;
        let progress = (self.trainer.iteration + 1) as f64 / span.max(1.0);
        curriculum_reach(&self.times, t0, progress).map(|reach| (t0, reach))
    }

    pub fn finished(&self) -> bool {
        self.iteration() >= self.total()
    }

    pub fn state(&self) -> SessionState {
        SessionState {
            stage: if self.finished() { 2 } else { self.stage },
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
            let stage = &self.stages[self.stage];
            if self.trainer.iteration < stage.iterations
                && (self.stage == 0 || self.trainer.field.is_some())
            {
                break;
            }
            if self.stage == 0 {
                self.warmup_step_ms = self.recent_step_ms();
            }
            self.recent_ms.clear();
            if self.stage == 0 {
                self.stage = 1;
                if self.stages[1].iterations > 0 {
                    // The field over the warm-up's surfels.
                    let surfels = self.trainer.state.params.download()?;
                    let field =
                        self.config
                            .field(field_box(&surfels), self.times.len(), self.monocular);
                    self.trainer.config =
                        self.config
                            .stage(self.stages[1].iterations, self.background, true);
                    self.trainer.enable_field(&field, self.config.seed)?;
                }
            } else {
                self.stage = 2;
            }
        }
        Ok(())
    }

    /// One optimiser step (entering the joint stage when the warm-up is
    /// done): the total iteration, the stage's name and the step's log.
    pub fn step(&mut self) -> Result<(u64, &'static str, StepLog), TrainError> {
        self.enter_due_stage()?;
        let stage = &self.stages[self.stage];
        let window = self.time_window();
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
            1 if !self.coarse.is_empty() => {
                let progress = (self.trainer.iteration + 1) as f64 / stage.iterations.max(1) as f64;
                resolution_level(self.config.coarse_to_fine, progress)
            }
            _ => 0,
        };
        if level != self.level {
            // Steps at another resolution take another time: the budget
            // measures them afresh.
            self.recent_ms.clear();
            self.level = level;
        }
        let step_views: Vec<StepView> = batch
            .iter()
            .map(|&i| {
                let (camera, image) = match level {
                    0 => (&self.cameras[i], &self.images[i]),
                    _ => {
                        let (camera, image) = &self.coarse[level - 1][i];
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
        let name = stage.name;
        let result = self.trainer.step_batch(&step_views);
        let entry = result.map_err(|source| TrainError::Step {
            stage: name,
            iteration: self.iteration(),
            source: Box::new(source),
        })?;
        if self.recent_ms.len() == BUDGET_WINDOW {
            self.recent_ms.pop_front();
        }
        self.recent_ms.push_back(entry.step_ms);
        Ok((self.iteration(), name, entry))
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
