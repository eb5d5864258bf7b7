//! The space-time trainer's options: presets, a JSON config file (every
//! key validated, unknown keys rejected) and `key=value` overrides, resolved
//! into the training step's schedule (`StaticConfig`) and the field's shape
//! (`FieldConfig`). The resolved config is written into each run folder and
//! reads back to the same run.
use super::StaticConfig;
use crate::data::Format;
use crate::deform::{FieldConfig, OpacityMode, RegulariserWeights};
use crate::loss::{DepthSource, LossWeights};
use crate::render::parse_colour;
use serde_json::{Map, Value};

/// Every option; `KEYS` documents them.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    pub preset: String,
    pub max_side: u32,
    pub background: String,
    pub init: String,
    pub random_points: usize,
    pub holdout: usize,
    /// None: the middle timestamp.
    pub warmup_frame: Option<usize>,
    pub warmup_iterations: u64,
    pub iterations: u64,
    pub batch: u32,
    pub densify_from: u64,
    pub densify_until: u64,
    pub densify_every: u64,
    pub densify_grad_threshold: f64,
    pub max_surfels_per_pixel: f64,
    pub opacity_reset_every: u64,
    pub sh_degree_every: u64,
    pub lambda_ssim: f64,
    pub lambda_distortion: f64,
    pub lambda_normal: f64,
    pub lambda_mask: f64,
    pub distortion_start: f64,
    pub normal_start: f64,
    pub regularisers: bool,
    pub mask_loss: bool,
    pub mask_decay: bool,
    pub time_curriculum: f64,
    pub coarse_to_fine: f64,
    pub depth: String,
    pub opacity_mode: String,
    pub field_channels: u32,
    pub field_width: u32,
    pub field_resolution: u32,
    pub field_multires: Vec<u32>,
    pub field_time_resolution: u32,
    pub plane_spatial_smoothness: f64,
    pub plane_time_smoothness: f64,
    pub plane_time_l1: f64,
    pub lr_position: [f64; 2],
    pub lr_planes: [f64; 2],
    pub lr_mlp: [f64; 2],
    pub lr_sh_dc: f64,
    pub lr_opacity: f64,
    pub lr_scaling: f64,
    pub lr_rotation: f64,
    pub checkpoint_every: u64,
    pub eval_every: u64,
    pub time_budget: f64,
    pub seed: u64,
}

/// (key, description) of every config key, in file order.
pub const KEYS: &[(&str, &str)] = &[
    ("preset", "quick (lavapipe-sized) or paper (the paper's settings); the base the other keys change"),
    ("max_side", "longest image side in pixels after downscaling (0 = native resolution)"),
    ("background", "auto (white for D-NeRF, black otherwise), black, white or \"r,g,b\""),
    ("init", "auto (dataset point cloud when the warm-up fits the first timestamp or the data is monocular, else the visual hull for multi-view data with masks, else random), points, hull (for monocular data it keeps what at least half the views call foreground) or random"),
    ("random_points", "surfels of a random initialisation"),
    ("holdout", "evaluate on this many held-out training cameras instead of the test split (0 = test split)"),
    ("warmup_frame", "multi-view data: the timestamp index the canonical warm-up fits, or \"middle\" (the middle timestamp: no frame is more than half the sequence away from the canonical)"),
    ("warmup_iterations", "canonical warm-up iterations (no deformation)"),
    ("iterations", "joint iterations of surfels and deformation field (0: a static 2DGS fit of the warm-up views)"),
    ("batch", "images per optimiser step"),
    ("densify_from", "first iteration of densification (each stage)"),
    ("densify_until", "last iteration of densification (each stage)"),
    ("densify_every", "iterations between densifications"),
    ("densify_grad_threshold", "mean screen-space gradient that clones or splits a surfel"),
    ("max_surfels_per_pixel", "densification grows the surfels to at most this many per pixel of the largest training image, raising the gradient threshold as needed (0 = no limit)"),
    ("opacity_reset_every", "iterations between opacity resets (0 = never)"),
    ("sh_degree_every", "iterations per added SH degree (up to 3)"),
    ("lambda_ssim", "weight of 1 - SSIM in the photometric loss (L1 gets 1 - lambda_ssim)"),
    ("lambda_distortion", "depth-distortion weight"),
    ("lambda_normal", "normal-consistency weight"),
    ("lambda_mask", "mask-loss weight (decays linearly to 0 when mask_decay)"),
    ("distortion_start", "fraction of the joint stage after which the distortion loss is on (2DGS: 3K of 30K iterations); the warm-up has none"),
    ("normal_start", "fraction of the joint stage after which normal consistency is on (2DGS: 7K of 30K iterations); the warm-up has none"),
    ("regularisers", "geometry regularisers (distortion and normal consistency) on or off"),
    ("mask_loss", "mask loss on or off (used only where the data has masks)"),
    ("mask_decay", "decay the mask weight linearly to 0 over each stage"),
    ("time_curriculum", "multi-view data: fraction of the joint stage over which the timestamps it trains on widen from the warm-up's to all of them (0 = all from the start)"),
    ("coarse_to_fine", "fraction of the joint stage trained on downscaled images: its first half at 1/4 of the resolution, its second at 1/2, then full resolution (0 = full resolution throughout)"),
    ("depth", "surface depth for normal consistency: median or expected"),
    ("opacity_mode", "opacity deformation: composition, addition, multiplication or none"),
    ("field_channels", "features per plane texel and level (multiple of 4)"),
    ("field_width", "decoder MLP width (multiple of 4, at most 128)"),
    ("field_resolution", "spatial plane resolution of the first level"),
    ("field_multires", "resolution multipliers of the levels, e.g. [1, 2]"),
    ("field_time_resolution", "time texels (0 = automatic: half the timestamps for monocular data, all of them for multi-view, at most iterations x batch / 140, within 8..150)"),
    ("plane_spatial_smoothness", "weight of the planes' spatial smoothness"),
    ("plane_time_smoothness", "weight of the time planes' smoothness"),
    ("plane_time_l1", "weight of mean |1 - time plane|"),
    ("lr_position", "[start, end] position learning rate, times the scene extent"),
    ("lr_planes", "[start, end] feature-plane learning rate, times the scene extent"),
    ("lr_mlp", "[start, end] decoder learning rate, times the scene extent"),
    ("lr_sh_dc", "SH DC learning rate (higher degrees get 1/20)"),
    ("lr_opacity", "opacity learning rate"),
    ("lr_scaling", "log-scale learning rate"),
    ("lr_rotation", "rotation learning rate"),
    ("checkpoint_every", "iterations between checkpoints (0 = only at the end and on Ctrl-C)"),
    ("eval_every", "iterations between evaluations of the model on the evaluation views, appended to evaluation.jsonl with the training time (0 = only at the end)"),
    ("time_budget", "minutes of wall time the whole train command may take (0 = none): each stage ends where it runs out (the warm-up may take a quarter), its schedule compressed to fit, and densification stops adding surfels while the budget affords fewer of a stage's iterations than configured or twice densify_until, whichever is less"),
    ("seed", "random seed: same seed and data, same run"),
];

/// Training views per time texel that the automatic time resolution allows.
const SAMPLES_PER_TIME_TEXEL: u64 = 140;

impl TrainConfig {
    /// The paper's settings (NOTES §2, §3) for `format`.
    pub fn paper(format: Format) -> Self {
        let dnerf = format == Format::DNerf;
        let s = StaticConfig::default();
        Self {
            preset: "paper".into(),
            max_side: if dnerf { 800 } else { 0 },
            background: "auto".into(),
            init: "auto".into(),
            random_points: 100_000,
            holdout: 0,
            warmup_frame: Some(0),
            warmup_iterations: 3_000,
            iterations: 30_000,
            batch: 1,
            densify_from: s.densify_from,
            densify_until: s.densify_until,
            densify_every: s.densify_every,
            densify_grad_threshold: s.densify.grad_threshold as f64,
            max_surfels_per_pixel: s.densify.max_per_pixel as f64,
            opacity_reset_every: s.opacity_reset_every,
            sh_degree_every: s.sh_degree_every,
            lambda_ssim: s.weights.ssim as f64,
            lambda_distortion: s.weights.distortion as f64,
            lambda_normal: s.weights.normal as f64,
            lambda_mask: s.weights.mask as f64,
            distortion_start: 0.1,
            normal_start: 7.0 / 30.0,
            regularisers: true,
            mask_loss: true,
            mask_decay: true,
            time_curriculum: 0.0,
            coarse_to_fine: 0.0,
            depth: "median".into(),
            opacity_mode: "composition".into(),
            field_channels: if dnerf { 32 } else { 16 },
            field_width: if dnerf { 64 } else { 128 },
            field_resolution: 64,
            field_multires: vec![1, 2],
            field_time_resolution: 0,
            plane_spatial_smoothness: 1e-4,
            plane_time_smoothness: 1e-2,
            plane_time_l1: 1e-4,
            lr_position: [s.lr_position.0, s.lr_position.1],
            lr_planes: [1.6e-3, if dnerf { 1.6e-5 } else { 1.6e-4 }],
            lr_mlp: [1.6e-4, if dnerf { 1.6e-6 } else { 1.6e-5 }],
            lr_sh_dc: s.lr_sh_dc,
            lr_opacity: s.lr_opacity,
            lr_scaling: s.lr_scaling,
            lr_rotation: s.lr_rotation,
            checkpoint_every: 1_000,
            eval_every: 0,
            time_budget: 0.0,
            seed: 0,
        }
    }

    /// Sized for lavapipe: images at most 200 pixels on a side, fewer
    /// iterations with the schedule compressed in proportion, a smaller field
    /// (monocular D-NeRF data keeps the paper's decoder width 64: its large
    /// motion needs it, measured on hellwarrior +1.8 dB and standup +1.0 dB
    /// over width 24; multi-view data gets 24, not the paper's 128).
    pub fn quick(format: Format) -> Self {
        let paper = Self::paper(format);
        Self {
            preset: "quick".into(),
            max_side: 200,
            random_points: 2_000,
            warmup_iterations: 500,
            iterations: 2_000,
            densify_from: 200,
            densify_until: 800,
            densify_every: 100,
            opacity_reset_every: 1_000,
            sh_degree_every: 500,
            distortion_start: 0.25,
            normal_start: 0.5,
            // Multi-view motion within the budget (issue 24, walkers preset):
            // the canonical at the middle timestamp, the trained times
            // widening from it, the first half of the joint stage at lower
            // resolution. Monocular data keeps the plain schedule (the
            // curriculum does not apply to it; coarse-to-fine is unmeasured there).
            warmup_frame: None,
            time_curriculum: 0.4,
            coarse_to_fine: if format == Format::DNerf { 0.0 } else { 0.5 },
            field_channels: 16,
            field_width: if format == Format::DNerf { 64 } else { 24 },
            field_resolution: 32,
            field_multires: vec![1, 2],
            checkpoint_every: 500,
            time_budget: 20.0,
            ..paper
        }
    }

    pub fn preset(name: &str, format: Format) -> Result<Self, String> {
        match name {
            "quick" => Ok(Self::quick(format)),
            "paper" => Ok(Self::paper(format)),
            _ => Err(format!("preset {name:?}: quick or paper")),
        }
    }

    /// A config file's object on top of its preset (`preset` in the file,
    /// else `default_preset`). `origin` names the file in errors.
    pub fn from_json(
        value: &Value,
        default_preset: &str,
        format: Format,
        origin: &str,
    ) -> Result<Self, String> {
        let obj = value
            .as_object()
            .ok_or_else(|| format!("{origin}: the config must be a JSON object"))?;
        let preset = match obj.get("preset") {
            Some(Value::String(p)) => p.as_str(),
            Some(_) => return Err(format!("{origin}: \"preset\" must be a string")),
            None => default_preset,
        };
        let mut config = Self::preset(preset, format).map_err(|e| format!("{origin}: {e}"))?;
        const LEGACY_STARTS: [&str; 2] = ["distortion_from", "normal_from"];
        for (key, v) in obj {
            if key != "preset" && !LEGACY_STARTS.contains(&key.as_str()) {
                config
                    .set(key, v)
                    .map_err(|e| format!("{origin}: key {key:?}: {e}"))?;
            }
        }
        // Runs and files from before the starts were fractions: the joint
        // stage's start iteration becomes its fraction of the stage.
        for key in LEGACY_STARTS {
            if let Some(v) = obj.get(key) {
                let from = v
                    .as_u64()
                    .ok_or_else(|| format!("{origin}: key {key:?}: expected an iteration"))?;
                let fraction = (from as f64 / config.iterations.max(1) as f64).min(1.0);
                if key == "distortion_from" {
                    config.distortion_start = fraction;
                } else {
                    config.normal_start = fraction;
                }
            }
        }
        config.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(config)
    }

    /// `key=value` (value as JSON, or a bare string).
    pub fn apply_override(&mut self, spec: &str) -> Result<(), String> {
        let (key, raw) = spec
            .split_once('=')
            .ok_or_else(|| format!("--set {spec:?}: expected key=value"))?;
        let (key, raw) = (key.trim(), raw.trim());
        if key == "preset" {
            return Err("--set preset: use --preset".into());
        }
        let value = serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.into()));
        self.set(key, &value)
            .map_err(|e| format!("--set {key}: {e}"))
    }

    fn set(&mut self, key: &str, v: &Value) -> Result<(), String> {
        fn uint(v: &Value) -> Result<u64, String> {
            v.as_u64()
                .ok_or_else(|| format!("expected a non-negative integer, got {v}"))
        }
        fn num(v: &Value) -> Result<f64, String> {
            match v.as_f64() {
                Some(x) if x.is_finite() => Ok(x),
                _ => Err(format!("expected a number, got {v}")),
            }
        }
        fn boolean(v: &Value) -> Result<bool, String> {
            match v {
                Value::Bool(b) => Ok(*b),
                Value::String(s) if s == "on" || s == "true" => Ok(true),
                Value::String(s) if s == "off" || s == "false" => Ok(false),
                _ => Err(format!("expected true or false, got {v}")),
            }
        }
        fn string(v: &Value) -> Result<String, String> {
            v.as_str()
                .map(str::to_string)
                .ok_or_else(|| format!("expected a string, got {v}"))
        }
        fn pair(v: &Value) -> Result<[f64; 2], String> {
            match v.as_array().map(|a| a.as_slice()) {
                Some([a, b]) => Ok([num(a)?, num(b)?]),
                _ => Err(format!("expected [start, end], got {v}")),
            }
        }
        fn u32_of(v: &Value) -> Result<u32, String> {
            u32::try_from(uint(v)?).map_err(|_| format!("{v} is too large"))
        }
        match key {
            "max_side" => self.max_side = u32_of(v)?,
            "background" => self.background = string(v)?,
            "init" => self.init = string(v)?,
            "random_points" => self.random_points = uint(v)? as usize,
            "holdout" => self.holdout = uint(v)? as usize,
            "warmup_frame" => {
                self.warmup_frame =
                    match v.as_str() {
                        Some("middle") => None,
                        _ => Some(uint(v).map_err(|_| {
                            format!("expected a timestamp index or \"middle\", got {v}")
                        })? as usize),
                    }
            }
            "warmup_iterations" => self.warmup_iterations = uint(v)?,
            "iterations" => self.iterations = uint(v)?,
            "batch" => self.batch = u32_of(v)?,
            "densify_from" => self.densify_from = uint(v)?,
            "densify_until" => self.densify_until = uint(v)?,
            "densify_every" => self.densify_every = uint(v)?,
            "densify_grad_threshold" => self.densify_grad_threshold = num(v)?,
            "max_surfels_per_pixel" => self.max_surfels_per_pixel = num(v)?,
            "opacity_reset_every" => self.opacity_reset_every = uint(v)?,
            "sh_degree_every" => self.sh_degree_every = uint(v)?,
            "lambda_ssim" => self.lambda_ssim = num(v)?,
            "lambda_distortion" => self.lambda_distortion = num(v)?,
            "lambda_normal" => self.lambda_normal = num(v)?,
            "lambda_mask" => self.lambda_mask = num(v)?,
            "distortion_start" => self.distortion_start = num(v)?,
            "normal_start" => self.normal_start = num(v)?,
            "distortion_from" | "normal_from" => {
                return Err(format!(
                    "{key} is now {}_start, a fraction of the joint stage",
                    key.trim_end_matches("_from")
                ))
            }
            "regularisers" => self.regularisers = boolean(v)?,
            "mask_loss" => self.mask_loss = boolean(v)?,
            "time_curriculum" => self.time_curriculum = num(v)?,
            "coarse_to_fine" => self.coarse_to_fine = num(v)?,
            "mask_decay" => self.mask_decay = boolean(v)?,
            "depth" => self.depth = string(v)?,
            "opacity_mode" => self.opacity_mode = string(v)?,
            "field_channels" => self.field_channels = u32_of(v)?,
            "field_width" => self.field_width = u32_of(v)?,
            "field_resolution" => self.field_resolution = u32_of(v)?,
            "field_multires" => {
                self.field_multires = v
                    .as_array()
                    .ok_or_else(|| format!("expected a list of integers, got {v}"))?
                    .iter()
                    .map(u32_of)
                    .collect::<Result<_, _>>()?
            }
            "field_time_resolution" => self.field_time_resolution = u32_of(v)?,
            "plane_spatial_smoothness" => self.plane_spatial_smoothness = num(v)?,
            "plane_time_smoothness" => self.plane_time_smoothness = num(v)?,
            "plane_time_l1" => self.plane_time_l1 = num(v)?,
            "lr_position" => self.lr_position = pair(v)?,
            "lr_planes" => self.lr_planes = pair(v)?,
            "lr_mlp" => self.lr_mlp = pair(v)?,
            "lr_sh_dc" => self.lr_sh_dc = num(v)?,
            "lr_opacity" => self.lr_opacity = num(v)?,
            "lr_scaling" => self.lr_scaling = num(v)?,
            "lr_rotation" => self.lr_rotation = num(v)?,
            "checkpoint_every" => self.checkpoint_every = uint(v)?,
            "eval_every" => self.eval_every = uint(v)?,
            "time_budget" => self.time_budget = num(v)?,
            "seed" => self.seed = uint(v)?,
            _ => {
                return Err(format!(
                    "unknown key (known: {})",
                    KEYS.iter().map(|k| k.0).collect::<Vec<_>>().join(", ")
                ))
            }
        }
        Ok(())
    }

    /// The background colour: `auto` is white for D-NeRF, black otherwise.
    pub fn background_colour(&self, format: Format) -> Result<[f32; 3], String> {
        match self.background.as_str() {
            "auto" if format == Format::DNerf => Ok([1.0; 3]),
            "auto" => Ok([0.0; 3]),
            s => parse_colour(s).map_err(|e| format!("key \"background\": {e}")),
        }
    }

    /// Checks ranges and names; every problem names its key.
    pub fn validate(&self) -> Result<(), String> {
        let check = |ok: bool, key: &str, what: &str| {
            if ok {
                Ok(())
            } else {
                Err(format!("key {key:?}: {what}"))
            }
        };
        self.background_colour(Format::Panoptic)?;
        check(
            ["auto", "points", "hull", "random"].contains(&self.init.as_str()),
            "init",
            "auto, points, hull or random",
        )?;
        check(
            self.max_side == 0 || self.max_side >= 16,
            "max_side",
            "0 or at least 16",
        )?;
        check(self.random_points > 0, "random_points", "at least 1")?;
        check(
            self.time_budget >= 0.0,
            "time_budget",
            "0 (none) or positive minutes",
        )?;
        check((1..=64).contains(&self.batch), "batch", "between 1 and 64")?;
        for (value, key) in [
            (self.distortion_start, "distortion_start"),
            (self.normal_start, "normal_start"),
            (self.time_curriculum, "time_curriculum"),
            (self.coarse_to_fine, "coarse_to_fine"),
        ] {
            check((0.0..=1.0).contains(&value), key, "a fraction in [0, 1]")?;
        }
        check(self.densify_every > 0, "densify_every", "at least 1")?;
        check(self.sh_degree_every > 0, "sh_degree_every", "at least 1")?;
        check(
            self.densify_grad_threshold > 0.0,
            "densify_grad_threshold",
            "positive",
        )?;
        check(
            self.max_surfels_per_pixel >= 0.0,
            "max_surfels_per_pixel",
            "0 (no limit) or positive",
        )?;
        check(
            (0.0..=1.0).contains(&self.lambda_ssim),
            "lambda_ssim",
            "in [0, 1]",
        )?;
        for (key, v) in [
            ("lambda_distortion", self.lambda_distortion),
            ("lambda_normal", self.lambda_normal),
            ("lambda_mask", self.lambda_mask),
            ("plane_spatial_smoothness", self.plane_spatial_smoothness),
            ("plane_time_smoothness", self.plane_time_smoothness),
            ("plane_time_l1", self.plane_time_l1),
        ] {
            check(v >= 0.0, key, "not negative")?;
        }
        for (key, v) in [
            ("lr_sh_dc", self.lr_sh_dc),
            ("lr_opacity", self.lr_opacity),
            ("lr_scaling", self.lr_scaling),
            ("lr_rotation", self.lr_rotation),
        ] {
            check(v > 0.0, key, "positive")?;
        }
        for (key, [a, b]) in [
            ("lr_position", self.lr_position),
            ("lr_planes", self.lr_planes),
            ("lr_mlp", self.lr_mlp),
        ] {
            check(a > 0.0 && b > 0.0, key, "both rates positive")?;
        }
        check(
            ["median", "expected"].contains(&self.depth.as_str()),
            "depth",
            "median or expected",
        )?;
        check(
            OpacityMode::parse(&self.opacity_mode).is_some(),
            "opacity_mode",
            "composition, addition, multiplication or none",
        )?;
        check(
            self.field_time_resolution == 0 || self.field_time_resolution >= 2,
            "field_time_resolution",
            "0 (automatic) or at least 2",
        )?;
        check(self.field_resolution >= 2, "field_resolution", "at least 2")?;
        self.field(([-1.0; 3], [1.0; 3]), 2, false)
            .validate()
            .map_err(|e| format!("field: {e}"))
    }

    /// The training step's schedule for a stage of `iterations`: the
    /// canonical warm-up (`joint` false) or the joint stage. Distortion and
    /// normal consistency act in the joint stage only (as 2DGS's 3K / 7K
    /// starts did in the paper's 3K-iteration warm-up).
    pub fn stage(&self, iterations: u64, background: [f32; 3], joint: bool) -> StaticConfig {
        let defaults = StaticConfig::default();
        let geometry = if self.regularisers { 1.0 } else { 0.0 };
        StaticConfig {
            iterations,
            background,
            weights: LossWeights {
                ssim: self.lambda_ssim as f32,
                normal: (self.lambda_normal * geometry) as f32,
                mask: if self.mask_loss {
                    self.lambda_mask as f32
                } else {
                    0.0
                },
                distortion: (self.lambda_distortion * geometry) as f32,
            },
            distortion_start: if joint {
                self.distortion_start as f32
            } else {
                1.0
            },
            normal_start: if joint { self.normal_start as f32 } else { 1.0 },
            mask_decay: self.mask_decay,
            depth: if self.depth == "expected" {
                DepthSource::Expected
            } else {
                DepthSource::Median
            },
            densify_from: self.densify_from,
            densify_until: self.densify_until,
            densify_every: self.densify_every,
            opacity_reset_every: self.opacity_reset_every,
            sh_degree_every: self.sh_degree_every,
            densify: super::DensifySettings {
                grad_threshold: self.densify_grad_threshold as f32,
                max_per_pixel: self.max_surfels_per_pixel as f32,
                ..defaults.densify
            },
            lr_position: (self.lr_position[0], self.lr_position[1]),
            lr_sh_dc: self.lr_sh_dc,
            lr_opacity: self.lr_opacity,
            lr_scaling: self.lr_scaling,
            lr_rotation: self.lr_rotation,
            lr_planes: (self.lr_planes[0], self.lr_planes[1]),
            lr_mlp: (self.lr_mlp[0], self.lr_mlp[1]),
            regularisers: RegulariserWeights {
                spatial_smoothness: self.plane_spatial_smoothness as f32,
                time_smoothness: self.plane_time_smoothness as f32,
                time_l1: self.plane_time_l1 as f32,
            },
            seed: self.seed,
        }
    }

    /// The field for a scene box and `timestamps` distinct training times.
    /// The timestamp index the warm-up fits among `timestamps`.
    pub fn warmup_index(&self, timestamps: usize) -> usize {
        self.warmup_frame.unwrap_or(timestamps / 2)
    }

    pub fn field(
        &self,
        aabb: ([f32; 3], [f32; 3]),
        timestamps: usize,
        monocular: bool,
    ) -> FieldConfig {
        let time_resolution = match self.field_time_resolution {
            0 => {
                // NOTES §3's per-scene D-NeRF values are half the training
                // timestamps (lego 50 → 25, jumpingjacks 200 → 100).
                let t = if monocular {
                    timestamps / 2
                } else {
                    timestamps
                };
                // Each step trains the two time texels around its time: a
                // short schedule gets fewer texels, each seeing about
                // SAMPLES_PER_TIME_TEXEL views (measured on jumpingjacks: with
                // 1,500 joint iterations 100 texels 23.4 dB, 16 texels 26.4 dB;
                // with 2,000, 20 texels 27.2-27.5 dB, 14 texels 27.8 dB).
                let samples = self.iterations * self.batch as u64;
                let trainable = (samples / SAMPLES_PER_TIME_TEXEL) as usize;
                t.min(trainable).clamp(8, 150) as u32
            }
            t => t,
        };
        FieldConfig {
            channels: self.field_channels,
            spatial_resolution: self.field_resolution,
            multires: self.field_multires.clone(),
            time_resolution,
            width: self.field_width,
            opacity_mode: OpacityMode::parse(&self.opacity_mode)
                .unwrap_or(OpacityMode::Composition),
            aabb,
        }
    }

    /// The config as a JSON object holding every key.
    pub fn to_json(&self) -> Value {
        let mut m = Map::new();
        let mut put = |k: &str, v: Value| {
            m.insert(k.to_string(), v);
        };
        put("preset", self.preset.clone().into());
        put("max_side", self.max_side.into());
        put("background", self.background.clone().into());
        put("init", self.init.clone().into());
        put("random_points", self.random_points.into());
        put("holdout", self.holdout.into());
        put(
            "warmup_frame",
            self.warmup_frame.map_or("middle".into(), Value::from),
        );
        put("warmup_iterations", self.warmup_iterations.into());
        put("iterations", self.iterations.into());
        put("batch", self.batch.into());
        put("densify_from", self.densify_from.into());
        put("densify_until", self.densify_until.into());
        put("densify_every", self.densify_every.into());
        put("densify_grad_threshold", self.densify_grad_threshold.into());
        put("max_surfels_per_pixel", self.max_surfels_per_pixel.into());
        put("opacity_reset_every", self.opacity_reset_every.into());
        put("sh_degree_every", self.sh_degree_every.into());
        put("lambda_ssim", self.lambda_ssim.into());
        put("lambda_distortion", self.lambda_distortion.into());
        put("lambda_normal", self.lambda_normal.into());
        put("lambda_mask", self.lambda_mask.into());
        put("distortion_start", self.distortion_start.into());
        put("normal_start", self.normal_start.into());
        put("regularisers", self.regularisers.into());
        put("mask_loss", self.mask_loss.into());
        put("mask_decay", self.mask_decay.into());
        put("time_curriculum", self.time_curriculum.into());
        put("coarse_to_fine", self.coarse_to_fine.into());
        put("depth", self.depth.clone().into());
        put("opacity_mode", self.opacity_mode.clone().into());
        put("field_channels", self.field_channels.into());
        put("field_width", self.field_width.into());
        put("field_resolution", self.field_resolution.into());
        put("field_multires", self.field_multires.clone().into());
        put("field_time_resolution", self.field_time_resolution.into());
        put(
            "plane_spatial_smoothness",
            self.plane_spatial_smoothness.into(),
        );
        put("plane_time_smoothness", self.plane_time_smoothness.into());
        put("plane_time_l1", self.plane_time_l1.into());
        put("lr_position", self.lr_position.to_vec().into());
        put("lr_planes", self.lr_planes.to_vec().into());
        put("lr_mlp", self.lr_mlp.to_vec().into());
        put("lr_sh_dc", self.lr_sh_dc.into());
        put("lr_opacity", self.lr_opacity.into());
        put("lr_scaling", self.lr_scaling.into());
        put("lr_rotation", self.lr_rotation.into());
        put("checkpoint_every", self.checkpoint_every.into());
        put("eval_every", self.eval_every.into());
        put("time_budget", self.time_budget.into());
        put("seed", self.seed.into());
        Value::Object(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn time_resolution(config: &TrainConfig, timestamps: usize, monocular: bool) -> u32 {
        config
            .field(([-1.0; 3], [1.0; 3]), timestamps, monocular)
            .time_resolution
    }

    #[test]
    fn automatic_time_resolution_follows_data_and_schedule() {
        let paper = TrainConfig::paper(Format::DNerf);
        // NOTES §3's D-NeRF values: half the timestamps.
        assert_eq!(time_resolution(&paper, 50, true), 25);
        assert_eq!(time_resolution(&paper, 200, true), 100);
        assert_eq!(time_resolution(&paper, 300, false), 150);
        // A short schedule gets fewer texels, never fewer than 8.
        let quick = TrainConfig::quick(Format::DNerf);
        assert_eq!(time_resolution(&quick, 200, true), 14);
        assert_eq!(time_resolution(&quick, 24, false), 14);
        assert_eq!(time_resolution(&quick, 12, true), 8);
        let mut batched = quick.clone();
        batched.batch = 4;
        assert_eq!(time_resolution(&batched, 200, true), 57);
        let mut explicit = quick;
        explicit.field_time_resolution = 40;
        assert_eq!(time_resolution(&explicit, 200, true), 40);
    }

    #[test]
    fn configs_from_before_fractional_starts_still_load() {
        let old = serde_json::json!({
            "preset": "paper", "iterations": 30000, "distortion_from": 3000, "normal_from": 7000
        });
        let c = TrainConfig::from_json(&old, "quick", Format::DNerf, "old.json").unwrap();
        assert!((c.distortion_start - 0.1).abs() < 1e-12);
        assert!((c.normal_start - 7.0 / 30.0).abs() < 1e-12);
        let bad = serde_json::json!({"distortion_from": "soon"});
        let e = TrainConfig::from_json(&bad, "quick", Format::DNerf, "old.json").unwrap_err();
        assert!(
            e.contains("old.json") && e.contains("distortion_from"),
            "{e}"
        );
        let mut quick = TrainConfig::quick(Format::DNerf);
        let e = quick.apply_override("normal_from=10").unwrap_err();
        assert!(e.contains("normal_start"), "{e}");
    }
}
