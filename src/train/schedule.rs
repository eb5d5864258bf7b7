//! One stage's schedule, as the training step follows it: its length, the
//! loss weights and when they switch on, densification and opacity-reset
//! steps, SH degrees and learning rates. `TrainConfig::schedule` makes it
//! from the config (whose presets hold every default); nothing else does.
use super::DensifySettings;
use crate::deform::RegulariserWeights;
use crate::loss::{DepthSource, LossWeights};

/// Where a session is: fitting the canonical surfels alone (the warm-up),
/// surfels and field together, or done.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Warmup,
    Joint,
    Done,
}

impl Stage {
    /// The name logs and `metrics.json` use.
    pub fn name(self) -> &'static str {
        match self {
            Self::Warmup => "warmup",
            Self::Joint => "joint",
            Self::Done => "done",
        }
    }

    /// 0, 1, 2: the number a checkpoint records.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The stage a checkpoint's number names.
    pub fn from_index(index: u64) -> Option<Self> {
        [Self::Warmup, Self::Joint, Self::Done]
            .get(index as usize)
            .copied()
    }
}

/// A stage's schedule (docs/method.md §2); see `TrainConfig::schedule`.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    pub iterations: u64,
    pub background: [f32; 3],
    pub weights: LossWeights,
    /// Distortion and normal consistency switch on after these fractions
    /// of the stage's iterations.
    pub distortion_start: f32,
    pub normal_start: f32,
    /// The mask weight decays linearly to 0 by the end.
    pub mask_decay: bool,
    pub depth: DepthSource,
    pub densify_from: u64,
    pub densify_until: u64,
    pub densify_every: u64,
    pub opacity_reset_every: u64,
    pub sh_degree_every: u64,
    pub densify: DensifySettings,
    /// Learning rates (position ones are multiplied by the scene extent).
    pub lr_position: (f64, f64),
    pub lr_sh_dc: f64,
    pub lr_opacity: f64,
    pub lr_scaling: f64,
    pub lr_rotation: f64,
    /// Field learning rates, start → end, multiplied by the scene extent.
    pub lr_planes: (f64, f64),
    pub lr_mlp: (f64, f64),
    pub regularisers: RegulariserWeights,
}

impl Schedule {
    /// The loss weights at iteration `it`: the regularisers off before their
    /// starts, the mask weight decayed when asked.
    pub(super) fn weights_at(&self, it: u64) -> LossWeights {
        let mut weights = self.weights;
        let started = |fraction: f32| it as f64 >= fraction as f64 * self.iterations as f64;
        if !started(self.distortion_start) {
            weights.distortion = 0.0;
        }
        if !started(self.normal_start) {
            weights.normal = 0.0;
        }
        if self.mask_decay {
            weights.mask *= 1.0 - (it as f32 / self.iterations.max(1) as f32);
        }
        weights
    }

    /// The SH degree at iteration `it` (from 1): one more every
    /// `sh_degree_every` steps, up to 3.
    pub(super) fn sh_degree_at(&self, it: u64) -> u32 {
        ((it - 1) / self.sh_degree_every.max(1)).min(3) as u32
    }

    /// The same stage for `steps` steps timed by `profile`: the late-schedule
    /// losses (distortion, normals) on from the start, as in most of a run;
    /// no opacity reset; one densification, at the last step, so its passes
    /// show and every other step sees the same surfels.
    pub(super) fn for_profiling(self, steps: u64) -> Self {
        Self {
            iterations: steps,
            distortion_start: 0.0,
            normal_start: 0.0,
            densify_from: steps,
            densify_every: steps,
            densify_until: u64::MAX,
            opacity_reset_every: 0,
            ..self
        }
    }
}
