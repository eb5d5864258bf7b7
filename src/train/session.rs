//! A space-time training session: the two stages (canonical warm-up, then
//! joint training with the field), the view sampler and the trainer,
//! stepped one iteration at a time. `train` (run.rs) drives it with logs and
//! checkpoints; the C ABI drives it directly.
use super::run::{distinct_times, field_box, initial_surfels};
use super::{StepLog, StepView, TrainConfig, Trainer, TrainerSnapshot};
use crate::camera::Camera;
use crate::data::{Format, TargetImage, View};
use crate::gpu::Context;
use crate::rng::Pcg32;
use std::path::Path;

struct Stage {
    name: &'static str,
    iterations: u64,
    views: Vec<usize>,
}

pub struct Session {
    pub trainer: Trainer,
    pub config: TrainConfig,
    pub background: [f32; 3],
    cameras: Vec<Camera>,
    views: Vec<View>,
    images: Vec<TargetImage>,
    times: Vec<f64>,
    stages: [Stage; 2],
    /// 0 warm-up, 1 joint, 2 finished.
    stage: usize,
    order: ViewOrder,
    monocular: bool,
}

/// Where a session is, for its checkpoint.
pub struct SessionState {
    pub stage: usize,
}

/// The order in which a stage draws its views: every view once per epoch,
/// shuffled anew each epoch (as 3DGS's viewpoint stack), so no view is
/// over- or under-sampled. A pure function of the seed, the stage and the
/// draw index: a resumed run draws what the uninterrupted one would.
struct ViewOrder {
    seed: u64,
    /// (stage, epoch) of `views`.
    epoch: Option<(usize, u64)>,
    views: Vec<usize>,
}

impl ViewOrder {
    fn new(seed: u64) -> Self {
        Self {
            seed,
            epoch: None,
            views: Vec::new(),
        }
    }

    /// The `draw`-th view (0-based, over the stage) of `stage`'s `views`.
    fn view(&mut self, stage: usize, views: &[usize], draw: u64) -> usize {
        let n = views.len() as u64;
        let epoch = draw / n;
        if self.epoch != Some((stage, epoch)) {
            let mix = (epoch << 1 | stage as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
            let mut rng = Pcg32::new(self.seed ^ mix);
            self.views = views.to_vec();
            for i in (1..self.views.len()).rev() {
                let j = rng.below(i as u32 + 1) as usize;
                self.views.swap(i, j);
            }
            self.epoch = Some((stage, epoch));
        }
        self.views[(draw % n) as usize]
    }
}

fn stages(
    config: &TrainConfig,
    views: &[View],
    times: &[f64],
    monocular: bool,
) -> Result<[Stage; 2], String> {
    let warmup: Vec<usize> = if monocular {
        (0..views.len()).collect()
    } else {
        let t = *times.get(config.warmup_frame).ok_or_else(|| {
            format!(
                "warmup_frame {}: the dataset has {} timestamps",
                config.warmup_frame,
                times.len()
            )
        })?;
        (0..views.len()).filter(|&i| views[i].time == t).collect()
    };
    Ok([
        Stage {
            name: "warmup",
            iterations: config.warmup_iterations,
            views: warmup,
        },
        Stage {
            name: "joint",
            iterations: config.iterations,
            views: (0..views.len()).collect(),
        },
    ])
}

impl Session {
    /// A fresh session; `dir` is the dataset folder (for its point cloud).
    /// Also returns the initialisation used.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Context,
        config: &TrainConfig,
        background: [f32; 3],
        format: Format,
        dir: Option<&Path>,
        views: Vec<View>,
        images: Vec<TargetImage>,
    ) -> Result<(Self, &'static str, usize), String> {
        if views.is_empty() || views.len() != images.len() {
            return Err("a training session needs views with one image each".into());
        }
        let monocular = format == Format::DNerf;
        let times = distinct_times(&views);
        let stages = stages(config, &views, &times, monocular)?;
        let cameras: Vec<Camera> = views.iter().map(|v| v.camera.clone()).collect();
        let mut rng = Pcg32::new(config.seed);
        let warm = &stages[0].views;
        let warm_cams: Vec<Camera> = warm.iter().map(|&i| cameras[i].clone()).collect();
        let warm_imgs: Vec<TargetImage> = warm.iter().map(|&i| images[i].clone()).collect();
        let (initial, method) = initial_surfels(
            &config.init,
            config.random_points,
            format,
            dir,
            &warm_cams,
            &warm_imgs,
            &mut rng,
        )?;
        let trainer = Trainer::new(
            ctx,
            &cameras,
            &initial,
            &config.stage(config.warmup_iterations, background),
        )
        .map_err(|e| e.to_string())?;
        let count = initial.len();
        let session = Self {
            trainer,
            config: config.clone(),
            background,
            cameras,
            views,
            images,
            times,
            stages,
            stage: 0,
            order: ViewOrder::new(config.seed),
            monocular,
        };
        Ok((session, method, count))
    }

    /// A session continuing from a checkpoint's trainer and state.
    #[allow(clippy::too_many_arguments)]
    pub fn restore(
        ctx: &Context,
        config: &TrainConfig,
        background: [f32; 3],
        format: Format,
        views: Vec<View>,
        images: Vec<TargetImage>,
        snapshot: &TrainerSnapshot,
        state: &SessionState,
    ) -> Result<Self, String> {
        let monocular = format == Format::DNerf;
        let times = distinct_times(&views);
        let stages = stages(config, &views, &times, monocular)?;
        let cameras: Vec<Camera> = views.iter().map(|v| v.camera.clone()).collect();
        let stage = state.stage.min(2);
        let iterations = stages[stage.min(1)].iterations;
        let trainer = Trainer::restore(
            ctx,
            &cameras,
            &config.stage(iterations, background),
            snapshot,
        )
        .map_err(|e| e.to_string())?;
        Ok(Self {
            trainer,
            config: config.clone(),
            background,
            cameras,
            views,
            images,
            times,
            stages,
            stage,
            order: ViewOrder::new(config.seed),
            monocular,
        })
    }

    pub fn total(&self) -> u64 {
        self.config.warmup_iterations + self.config.iterations
    }

    /// Iterations done over both stages.
    pub fn iteration(&self) -> u64 {
        match self.stage {
            0 => self.trainer.iteration,
            1 => self.config.warmup_iterations + self.trainer.iteration,
            _ => self.total(),
        }
    }

    pub fn finished(&self) -> bool {
        self.iteration() >= self.total()
    }

    pub fn state(&self) -> SessionState {
        SessionState {
            stage: if self.finished() { 2 } else { self.stage },
        }
    }

    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// One optimiser step (entering the joint stage when the warm-up is
    /// done): the total iteration, the stage's name and the step's log.
    pub fn step(&mut self) -> Result<(u64, &'static str, StepLog), String> {
        loop {
            if self.finished() {
                return Err("the session has finished its iterations".into());
            }
            let stage = &self.stages[self.stage];
            if self.trainer.iteration < stage.iterations
                && (self.stage == 0 || self.trainer.field.is_some())
            {
                break;
            }
            if self.stage == 0 {
                self.stage = 1;
                if self.config.iterations > 0 {
                    // The field over the warm-up's surfels.
                    let surfels = self
                        .trainer
                        .state
                        .params
                        .download()
                        .map_err(|e| e.to_string())?;
                    let field =
                        self.config
                            .field(field_box(&surfels), self.times.len(), self.monocular);
                    self.trainer.config =
                        self.config.stage(self.config.iterations, self.background);
                    self.trainer
                        .enable_field(&field, self.config.seed)
                        .map_err(|e| e.to_string())?;
                }
            } else {
                self.stage = 2;
            }
        }
        let stage = &self.stages[self.stage];
        let first_draw = self.trainer.iteration * self.config.batch as u64;
        let batch: Vec<usize> = (0..self.config.batch as u64)
            .map(|b| self.order.view(self.stage, &stage.views, first_draw + b))
            .collect();
        let step_views: Vec<StepView> = batch
            .iter()
            .map(|&i| StepView {
                camera: &self.cameras[i],
                image: &self.images[i],
                time: self.views[i].time as f32,
                cache_key: i,
            })
            .collect();
        let name = stage.name;
        let result = self.trainer.step_batch(&step_views);
        let entry = result
            .map_err(|e| format!("{name} stage, overall iteration {}: {e}", self.iteration()))?;
        Ok((self.iteration(), name, entry))
    }
}

#[cfg(test)]
mod tests {
    use super::ViewOrder;

    #[test]
    fn each_epoch_draws_every_view_once_in_a_new_order() {
        let views: Vec<usize> = (10..30).collect();
        let mut order = ViewOrder::new(7);
        let epochs: Vec<Vec<usize>> = (0..3)
            .map(|e| (0..20).map(|d| order.view(1, &views, e * 20 + d)).collect())
            .collect();
        for epoch in &epochs {
            let mut sorted = epoch.clone();
            sorted.sort();
            assert_eq!(sorted, views);
        }
        assert_ne!(epochs[0], epochs[1]);
        assert_ne!(epochs[1], epochs[2]);
        // A fresh order (a resumed run) draws the same views at the same indices.
        let mut resumed = ViewOrder::new(7);
        assert_eq!(resumed.view(1, &views, 45), epochs[2][5]);
        assert_eq!(resumed.view(1, &views, 3), epochs[0][3]);
        // Another stage or seed shuffles differently.
        let other_stage: Vec<usize> = (0..20).map(|d| resumed.view(0, &views, d)).collect();
        assert_ne!(other_stage, epochs[0]);
        let mut other_seed = ViewOrder::new(8);
        let reseeded: Vec<usize> = (0..20).map(|d| other_seed.view(1, &views, d)).collect();
        assert_ne!(reseeded, epochs[0]);
    }
}
