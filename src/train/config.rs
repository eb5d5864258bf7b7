//! The space-time trainer's options: presets, a JSON config file (every
//! key validated, unknown keys rejected) and `key=value` overrides, resolved
//! into each stage's schedule (`Schedule`) and the field's shape
//! (`FieldConfig`). The resolved config is written into each run folder and
//! reads back to the same run.
use super::setting::{BadValue, Named, Setting};
use super::{DensifySettings, Schedule, Stage};
use crate::data::Capture;
use crate::deform::{FieldConfig, OpacityMode, RegulariserWeights, UnsupportedField};
use crate::loss::{DepthSource, LossWeights};
use crate::render::parse_colour;
use serde_json::{Map, Value};
use thiserror::Error;

/// A config that cannot be used; every variant names the key (and the file
/// or the `--set` it came from).
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("preset {0:?}: quick or paper")]
    UnknownPreset(String),
    #[error("the config must be a JSON object")]
    NotAnObject,
    #[error("\"preset\" must be a string")]
    PresetNotAString,
    #[error(transparent)]
    Value(#[from] BadValue),
    #[error("key {key:?}: {source}")]
    Key {
        key: String,
        source: Box<ConfigError>,
    },
    #[error("unknown key (known: {})", KEYS.iter().map(|k| k.0).collect::<Vec<_>>().join(", "))]
    UnknownKey,
    #[error("{key} is now {base}_start, a fraction of the joint stage")]
    Renamed { key: String, base: String },
    #[error("key {key:?}: {problem}")]
    OutOfRange {
        key: &'static str,
        problem: &'static str,
    },
    #[error("field: {0}")]
    Field(#[from] UnsupportedField),
    #[error("--set {0:?}: expected key=value")]
    OverrideSyntax(String),
    #[error("--set preset: use --preset")]
    OverridePreset,
    #[error("--set {key}: {source}")]
    Override {
        key: String,
        source: Box<ConfigError>,
    },
    #[error("{origin}: {source}")]
    In {
        origin: String,
        source: Box<ConfigError>,
    },
}

impl ConfigError {
    /// The same error, naming the file or flag it came from.
    pub fn in_file(self, origin: &str) -> Self {
        Self::In {
            origin: origin.into(),
            source: Box::new(self),
        }
    }
}

/// Declares `TrainConfig` once: each key's field, its type (a `Setting`:
/// how it reads from and writes to JSON) and its doc comment, which is the
/// key's help text. From that come `KEYS`, `set_key` and `to_json`.
macro_rules! train_config {
    ($($(#[doc = $doc:literal])+ $key:ident: $ty:ty,)+) => {
        /// Every option; `KEYS` documents them.
        #[derive(Clone, Debug, PartialEq)]
        pub struct TrainConfig {
            $($(#[doc = $doc])+ pub $key: $ty,)+
        }

        /// (key, description) of every config key, in file order; each
        /// description is the doc comment's text with its leading space.
        pub const KEYS: &[(&str, &str)] = &[$((stringify!($key), concat!($($doc),+)),)+];

        impl TrainConfig {
            fn set_key(&mut self, key: &str, v: &Value) -> Result<(), ConfigError> {
                match key {
                    $(stringify!($key) => self.$key = Setting::from_json(v)?,)+
                    _ => return Err(ConfigError::UnknownKey),
                }
                Ok(())
            }

            /// The config as a JSON object holding every key.
            pub fn to_json(&self) -> Value {
                let mut m = Map::new();
                $(m.insert(stringify!($key).into(), self.$key.to_json());)+
                Value::Object(m)
            }
        }
    };
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Quick,
    Paper,
}

impl Named for Preset {
    const NAMES: &'static [(&'static str, Self)] =
        &[("quick", Self::Quick), ("paper", Self::Paper)];
}

/// Where the initial surfels come from (`init::initial_surfels`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Init {
    Auto,
    Points,
    Hull,
    Random,
}

impl Named for Init {
    const NAMES: &'static [(&'static str, Self)] = &[
        ("auto", Self::Auto),
        ("points", Self::Points),
        ("hull", Self::Hull),
        ("random", Self::Random),
    ];
}

impl Named for DepthSource {
    const NAMES: &'static [(&'static str, Self)] =
        &[("median", Self::Median), ("expected", Self::Expected)];
}

impl Named for OpacityMode {
    const NAMES: &'static [(&'static str, Self)] = &[
        ("composition", Self::Composition),
        ("addition", Self::Addition),
        ("multiplication", Self::Multiplication),
        ("none", Self::None),
    ];
}

/// The background the renders composite over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Background {
    /// White for D-NeRF, black otherwise.
    Auto,
    Colour([f32; 3]),
}

impl Setting for Background {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        match v.as_str() {
            Some("auto") => Ok(Self::Auto),
            Some(s) => parse_colour(s)
                .map(Self::Colour)
                .map_err(|e| BadValue(e.to_string())),
            None => Err(BadValue(format!("expected a string, got {v}"))),
        }
    }
    fn to_json(&self) -> Value {
        match *self {
            Self::Auto => "auto".into(),
            Self::Colour([0.0, 0.0, 0.0]) => "black".into(),
            Self::Colour([1.0, 1.0, 1.0]) => "white".into(),
            Self::Colour([r, g, b]) => format!("{r},{g},{b}").into(),
        }
    }
}

/// The timestamp the canonical warm-up fits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WarmupFrame {
    /// No frame is more than half the sequence away from the canonical.
    Middle,
    Index(usize),
}

impl Setting for WarmupFrame {
    fn from_json(v: &Value) -> Result<Self, BadValue> {
        match v.as_str() {
            Some("middle") => Ok(Self::Middle),
            _ => usize::from_json(v).map(Self::Index).map_err(|_| {
                BadValue(format!("expected a timestamp index or \"middle\", got {v}"))
            }),
        }
    }
    fn to_json(&self) -> Value {
        match *self {
            Self::Middle => "middle".into(),
            Self::Index(i) => i.into(),
        }
    }
}

train_config! {
    /// quick (lavapipe-sized) or paper (the paper's settings); the base the other keys change
    preset: Preset,
    /// longest image side in pixels after downscaling (0 = native resolution)
    max_side: u32,
    /// auto (white for D-NeRF, black otherwise), black, white or "r,g,b"
    background: Background,
    /// auto (dataset point cloud when the warm-up fits the first timestamp or the data is
    /// monocular, else the visual hull for multi-view data with masks, else random), points,
    /// hull (for monocular data it keeps what at least half the views call foreground) or
    /// random
    init: Init,
    /// surfels of a random initialisation
    random_points: usize,
    /// evaluate on this many held-out training cameras instead of the test split (0 = test
    /// split)
    holdout: usize,
    /// multi-view data: the timestamp index the canonical warm-up fits, or "middle" (the middle
    /// timestamp: no frame is more than half the sequence away from the canonical)
    warmup_frame: WarmupFrame,
    /// canonical warm-up iterations (no deformation)
    warmup_iterations: u64,
    /// joint iterations of surfels and deformation field (0: a static 2DGS fit of the warm-up
    /// views)
    iterations: u64,
    /// images per optimiser step
    batch: u32,
    /// first iteration of densification (each stage)
    densify_from: u64,
    /// last iteration of densification (each stage)
    densify_until: u64,
    /// iterations between densifications
    densify_every: u64,
    /// mean screen-space gradient that clones or splits a surfel
    densify_grad_threshold: f64,
    /// densification grows the surfels to at most this many per pixel of the largest training
    /// image, raising the gradient threshold as needed (0 = no limit); never past what the
    /// device's largest buffer holds (the field's activations: 94K surfels with the quick
    /// preset's field on lavapipe)
    max_surfels_per_pixel: f64,
    /// iterations between opacity resets (0 = never)
    opacity_reset_every: u64,
    /// iterations per added SH degree (up to 3)
    sh_degree_every: u64,
    /// weight of 1 - SSIM in the photometric loss (L1 gets 1 - lambda_ssim)
    lambda_ssim: f64,
    /// depth-distortion weight
    lambda_distortion: f64,
    /// normal-consistency weight
    lambda_normal: f64,
    /// mask-loss weight (decays linearly to 0 when mask_decay)
    lambda_mask: f64,
    /// fraction of the joint stage after which the distortion loss is on (2DGS: 3K of 30K
    /// iterations); the warm-up has none
    distortion_start: f64,
    /// fraction of the joint stage after which normal consistency is on (2DGS: 7K of 30K
    /// iterations); the warm-up has none
    normal_start: f64,
    /// geometry regularisers (distortion and normal consistency) on or off
    regularisers: bool,
    /// mask loss on or off (used only where the data has masks)
    mask_loss: bool,
    /// decay the mask weight linearly to 0 over each stage
    mask_decay: bool,
    /// multi-view data: fraction of the joint stage over which the timestamps it trains on
    /// widen from the warm-up's to all of them (0 = all from the start)
    time_curriculum: f64,
    /// fraction of the joint stage trained on downscaled images: its first half at 1/4 of the
    /// resolution, its second at 1/2, then full resolution (0 = full resolution throughout)
    coarse_to_fine: f64,
    /// surface depth for normal consistency: median or expected
    depth: DepthSource,
    /// opacity deformation: composition, addition, multiplication or none
    opacity_mode: OpacityMode,
    /// features per plane texel and level (multiple of 4)
    field_channels: u32,
    /// decoder MLP width (multiple of 4, at most 128)
    field_width: u32,
    /// spatial plane resolution of the first level
    field_resolution: u32,
    /// resolution multipliers of the levels, e.g. [1, 2]
    field_multires: Vec<u32>,
    /// time texels (0 = automatic: half the timestamps for monocular data, all of them for
    /// multi-view, at most iterations x batch / 140, within 8..150)
    field_time_resolution: u32,
    /// weight of the planes' spatial smoothness
    plane_spatial_smoothness: f64,
    /// weight of the time planes' smoothness
    plane_time_smoothness: f64,
    /// weight of mean |1 - time plane|
    plane_time_l1: f64,
    /// [start, end] position learning rate, times the scene extent
    lr_position: [f64; 2],
    /// [start, end] feature-plane learning rate, times the scene extent
    lr_planes: [f64; 2],
    /// [start, end] decoder learning rate, times the scene extent
    lr_mlp: [f64; 2],
    /// SH DC learning rate (higher degrees get 1/20)
    lr_sh_dc: f64,
    /// opacity learning rate
    lr_opacity: f64,
    /// log-scale learning rate
    lr_scaling: f64,
    /// rotation learning rate
    lr_rotation: f64,
    /// iterations between checkpoints (0 = only at the end and on Ctrl-C)
    checkpoint_every: u64,
    /// iterations between evaluations of the model on the evaluation views, appended to
    /// evaluation.jsonl with the training time (0 = only at the end)
    eval_every: u64,
    /// minutes of wall time the whole train command may take (0 = none): each stage ends where
    /// it runs out (the warm-up may take a quarter), its schedule compressed to fit, and
    /// densification stops adding surfels while the budget affords fewer of a stage's
    /// iterations than configured or twice densify_until, whichever is less; a joint stage the
    /// budget affords more of is planned longer from its measured step time (budget_growth)
    time_budget: f64,
    /// the most a time budget may stretch the joint stage: its iterations and, in proportion,
    /// its densification, opacity-reset and SH-degree steps (1 = never longer than configured)
    budget_growth: f64,
    /// a time budget may train the joint stage at twice max_side (the images loaded that large
    /// when the data has them): chosen where the budget affords the configured joint iterations
    /// there and the images hold more detail than the model's warm-up error at max_side
    budget_resolution: bool,
    /// random seed: same seed and data, same run
    seed: u64,
}

/// `v` as the f32 the kernels take: the defaults of keys the GPU reads in
/// f32 are written at that value (as the run folders' config.json files
/// have always recorded them).
fn as_f32(v: f32) -> f64 {
    v as f64
}

/// Training views per time texel that the automatic time resolution allows.
const SAMPLES_PER_TIME_TEXEL: u64 = 140;

impl TrainConfig {
    /// The paper's settings (docs/method.md §2, §3) for `capture`: every
    /// default of the trainer, written here once (`quick` changes some).
    pub fn paper(capture: Capture) -> Self {
        let monocular = capture.monocular;
        Self {
            preset: Preset::Paper,
            max_side: if monocular { 800 } else { 0 },
            background: Background::Auto,
            init: Init::Auto,
            random_points: 100_000,
            holdout: 0,
            warmup_frame: WarmupFrame::Index(0),
            warmup_iterations: 3_000,
            iterations: 30_000,
            batch: 1,
            densify_from: 500,
            densify_until: 15_000,
            densify_every: 100,
            densify_grad_threshold: as_f32(2e-4),
            max_surfels_per_pixel: 0.0,
            opacity_reset_every: 3_000,
            sh_degree_every: 1_000,
            lambda_ssim: as_f32(0.2),
            lambda_distortion: 1000.0,
            lambda_normal: as_f32(0.05),
            lambda_mask: 1.0,
            distortion_start: 0.1,
            normal_start: 7.0 / 30.0,
            regularisers: true,
            mask_loss: true,
            mask_decay: true,
            time_curriculum: 0.0,
            coarse_to_fine: 0.0,
            depth: DepthSource::Median,
            opacity_mode: OpacityMode::Composition,
            field_channels: if monocular { 32 } else { 16 },
            field_width: if monocular { 64 } else { 128 },
            field_resolution: 64,
            field_multires: vec![1, 2],
            field_time_resolution: 0,
            plane_spatial_smoothness: 1e-4,
            plane_time_smoothness: 1e-2,
            plane_time_l1: 1e-4,
            lr_position: [1.6e-4, 1.6e-6],
            lr_planes: [1.6e-3, if monocular { 1.6e-5 } else { 1.6e-4 }],
            lr_mlp: [1.6e-4, if monocular { 1.6e-6 } else { 1.6e-5 }],
            lr_sh_dc: 2.5e-3,
            lr_opacity: 0.05,
            lr_scaling: 5e-3,
            lr_rotation: 1e-3,
            checkpoint_every: 1_000,
            eval_every: 0,
            time_budget: 0.0,
            budget_growth: 4.0,
            budget_resolution: true,
            seed: 0,
        }
    }

    /// Sized for lavapipe: images at most 200 pixels on a side, fewer
    /// iterations with the schedule compressed in proportion, a smaller field
    /// (monocular D-NeRF data keeps the paper's decoder width 64: its large
    /// motion needs it, measured on hellwarrior +1.8 dB and standup +1.0 dB
    /// over width 24; multi-view data gets 24, not the paper's 128).
    ///
    /// Multi-view motion within the budget (issue 24, walkers preset): the
    /// canonical at the middle timestamp, the trained times widening from it,
    /// the first half of the joint stage at lower resolution. Monocular data
    /// keeps the plain schedule (the curriculum does not apply to it;
    /// coarse-to-fine is unmeasured there).
    pub fn quick(capture: Capture) -> Self {
        let monocular = capture.monocular;
        let changes = serde_json::json!({
            "preset": "quick",
            "max_side": 200,
            "random_points": 2_000,
            "warmup_iterations": 500,
            "iterations": 2_000,
            "densify_from": 200,
            "densify_until": 800,
            "densify_every": 100,
            "opacity_reset_every": 1_000,
            "sh_degree_every": 500,
            "distortion_start": 0.25,
            "normal_start": 0.5,
            "warmup_frame": "middle",
            "time_curriculum": 0.4,
            "coarse_to_fine": if monocular { 0.0 } else { 0.5 },
            "field_channels": 16,
            "field_width": if monocular { 64 } else { 24 },
            "field_resolution": 32,
            "field_multires": [1, 2],
            "checkpoint_every": 500,
            "time_budget": 20.0,
        });
        let mut config = Self::paper(capture);
        for (key, v) in changes.as_object().unwrap() {
            config
                .set_key(key, v)
                .unwrap_or_else(|e| panic!("the quick preset's {key}: {e}"));
        }
        config
    }

    pub fn preset(name: &str, capture: Capture) -> Result<Self, ConfigError> {
        match Preset::from_json(&Value::from(name)) {
            Ok(Preset::Quick) => Ok(Self::quick(capture)),
            Ok(Preset::Paper) => Ok(Self::paper(capture)),
            Err(_) => Err(ConfigError::UnknownPreset(name.into())),
        }
    }

    /// A config file's object on top of its preset (`preset` in the file,
    /// else `default_preset`). `origin` names the file in errors.
    pub fn from_json(
        value: &Value,
        default_preset: &str,
        capture: Capture,
        origin: &str,
    ) -> Result<Self, ConfigError> {
        Self::from_object(value, default_preset, capture).map_err(|e| e.in_file(origin))
    }

    fn from_object(
        value: &Value,
        default_preset: &str,
        capture: Capture,
    ) -> Result<Self, ConfigError> {
        let obj = value.as_object().ok_or(ConfigError::NotAnObject)?;
        let preset = match obj.get("preset") {
            Some(Value::String(p)) => p.as_str(),
            Some(_) => return Err(ConfigError::PresetNotAString),
            None => default_preset,
        };
        let mut config = Self::preset(preset, capture)?;
        const LEGACY_STARTS: [&str; 2] = ["distortion_from", "normal_from"];
        for (key, v) in obj {
            if key != "preset" && !LEGACY_STARTS.contains(&key.as_str()) {
                config.set(key, v).map_err(|e| ConfigError::Key {
                    key: key.clone(),
                    source: Box::new(e),
                })?;
            }
        }
        // Runs and files from before the starts were fractions: the joint
        // stage's start iteration becomes its fraction of the stage.
        for key in LEGACY_STARTS {
            if let Some(v) = obj.get(key) {
                let from = v.as_u64().ok_or_else(|| ConfigError::Key {
                    key: key.into(),
                    source: Box::new(BadValue("expected an iteration".into()).into()),
                })?;
                let fraction = (from as f64 / config.iterations.max(1) as f64).min(1.0);
                if key == "distortion_from" {
                    config.distortion_start = fraction;
                } else {
                    config.normal_start = fraction;
                }
            }
        }
        config.validate()?;
        Ok(config)
    }

    /// `key=value` (value as JSON, or a bare string).
    pub fn apply_override(&mut self, spec: &str) -> Result<(), ConfigError> {
        let (key, raw) = spec
            .split_once('=')
            .ok_or_else(|| ConfigError::OverrideSyntax(spec.into()))?;
        let (key, raw) = (key.trim(), raw.trim());
        if key == "preset" {
            return Err(ConfigError::OverridePreset);
        }
        let value = serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.into()));
        self.set(key, &value).map_err(|e| ConfigError::Override {
            key: key.into(),
            source: Box::new(e),
        })
    }

    fn set(&mut self, key: &str, v: &Value) -> Result<(), ConfigError> {
        if let Some(base) = key
            .strip_suffix("_from")
            .filter(|b| ["distortion", "normal"].contains(b))
        {
            return Err(ConfigError::Renamed {
                key: key.into(),
                base: base.into(),
            });
        }
        self.set_key(key, v)
    }

    /// The background colour: `auto` is white for D-NeRF, black otherwise.
    pub fn background_colour(&self, capture: Capture) -> [f32; 3] {
        match self.background {
            Background::Auto => capture.default_background(),
            Background::Colour(c) => c,
        }
    }

    /// Checks ranges and names; every problem names its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let check = |ok: bool, key: &'static str, problem: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange { key, problem })
            }
        };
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
        check(self.budget_growth >= 1.0, "budget_growth", "at least 1")?;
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
            self.field_time_resolution == 0 || self.field_time_resolution >= 2,
            "field_time_resolution",
            "0 (automatic) or at least 2",
        )?;
        check(self.field_resolution >= 2, "field_resolution", "at least 2")?;
        Ok(self.field(([-1.0; 3], [1.0; 3]), 2, false).validate()?)
    }

    /// The schedule of `stage` were it `iterations` long. Distortion and
    /// normal consistency act in the joint stage only (as 2DGS's 3K / 7K
    /// starts did in the paper's 3K-iteration warm-up).
    ///
    /// A stage planned longer than configured (`budget_growth`) stretches
    /// its densification, opacity-reset and SH-degree steps in proportion.
    pub fn schedule(&self, stage: Stage, iterations: u64, background: [f32; 3]) -> Schedule {
        let joint = stage != Stage::Warmup;
        let configured = if joint {
            self.iterations
        } else {
            self.warmup_iterations
        };
        let stretch = (iterations as f64 / configured.max(1) as f64).max(1.0);
        let stretched = |steps: u64| (steps as f64 * stretch).round() as u64;
        let geometry = if self.regularisers { 1.0 } else { 0.0 };
        Schedule {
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
            depth: self.depth,
            densify_from: stretched(self.densify_from),
            densify_until: stretched(self.densify_until),
            densify_every: stretched(self.densify_every),
            opacity_reset_every: stretched(self.opacity_reset_every),
            sh_degree_every: stretched(self.sh_degree_every),
            densify: DensifySettings::new(
                self.densify_grad_threshold as f32,
                self.max_surfels_per_pixel as f32,
            ),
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
        }
    }

    /// The longest side the training images are loaded at: twice
    /// `max_side` where a time budget may train there (`budget_resolution`),
    /// else `max_side` (0: native).
    pub fn load_side(&self) -> u32 {
        let may_raise =
            self.time_budget > 0.0 && self.budget_growth > 1.0 && self.budget_resolution;
        match self.max_side {
            side if side > 0 && may_raise => 2 * side,
            side => side,
        }
    }

    /// The timestamp index the warm-up fits among `timestamps`.
    pub fn warmup_index(&self, timestamps: usize) -> usize {
        match self.warmup_frame {
            WarmupFrame::Middle => timestamps / 2,
            WarmupFrame::Index(i) => i,
        }
    }

    /// The field of `field` with a unit box: its sizes, which the box does
    /// not change (buffer sizes, the device's surfel capacity).
    pub fn field_sizes(&self, timestamps: usize, monocular: bool) -> FieldConfig {
        self.field(([0.0; 3], [1.0; 3]), timestamps, monocular)
    }

    /// The field for a scene box and `timestamps` distinct training times.
    pub fn field(
        &self,
        aabb: ([f32; 3], [f32; 3]),
        timestamps: usize,
        monocular: bool,
    ) -> FieldConfig {
        let time_resolution = match self.field_time_resolution {
            0 => {
                // docs/method.md §3's per-scene D-NeRF values are half the training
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
            opacity_mode: self.opacity_mode,
            aabb,
        }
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
        let paper = TrainConfig::paper(Capture::DNERF);
        // docs/method.md §3's D-NeRF values: half the timestamps.
        assert_eq!(time_resolution(&paper, 50, true), 25);
        assert_eq!(time_resolution(&paper, 200, true), 100);
        assert_eq!(time_resolution(&paper, 300, false), 150);
        // A short schedule gets fewer texels, never fewer than 8.
        let quick = TrainConfig::quick(Capture::DNERF);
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
    fn a_grown_stage_stretches_its_schedule_and_a_cut_one_does_not() {
        let quick = TrainConfig::quick(Capture::DNERF);
        let as_configured = quick.schedule(Stage::Joint, quick.iterations, [0.0; 3]);
        let grown = quick.schedule(Stage::Joint, 3 * quick.iterations, [0.0; 3]);
        let cut = quick.schedule(Stage::Joint, quick.iterations / 2, [0.0; 3]);
        assert_eq!(as_configured.densify_until, quick.densify_until);
        assert_eq!(cut.densify_until, quick.densify_until);
        for (stretched, base) in [
            (grown.densify_from, quick.densify_from),
            (grown.densify_until, quick.densify_until),
            (grown.densify_every, quick.densify_every),
            (grown.opacity_reset_every, quick.opacity_reset_every),
            (grown.sh_degree_every, quick.sh_degree_every),
        ] {
            assert_eq!(stretched, 3 * base);
        }
        // The warm-up stretches against its own configured length.
        let warmup = quick.schedule(Stage::Warmup, 2 * quick.warmup_iterations, [0.0; 3]);
        assert_eq!(warmup.densify_until, 2 * quick.densify_until);
    }

    #[test]
    fn configs_from_before_fractional_starts_still_load() {
        let old = serde_json::json!({
            "preset": "paper", "iterations": 30000, "distortion_from": 3000, "normal_from": 7000
        });
        let c = TrainConfig::from_json(&old, "quick", Capture::DNERF, "old.json").unwrap();
        assert!((c.distortion_start - 0.1).abs() < 1e-12);
        assert!((c.normal_start - 7.0 / 30.0).abs() < 1e-12);
        let bad = serde_json::json!({"distortion_from": "soon"});
        let e = TrainConfig::from_json(&bad, "quick", Capture::DNERF, "old.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("old.json") && e.contains("distortion_from"),
            "{e}"
        );
        let mut quick = TrainConfig::quick(Capture::DNERF);
        let e = quick
            .apply_override("normal_from=10")
            .unwrap_err()
            .to_string();
        assert!(e.contains("normal_start"), "{e}");
    }

    #[test]
    fn every_key_reads_back_from_the_json_it_writes() {
        for capture in [Capture::DNERF, Capture::PANOPTIC] {
            for mut config in [TrainConfig::paper(capture), TrainConfig::quick(capture)] {
                config.background = Background::Colour([0.5, 0.25, 1.0]);
                config.warmup_frame = WarmupFrame::Index(3);
                config.opacity_mode = OpacityMode::Multiplication;
                let json = config.to_json();
                assert_eq!(json.as_object().unwrap().len(), KEYS.len());
                assert_eq!(json["background"], "0.5,0.25,1");
                let back = TrainConfig::from_json(&json, "paper", capture, "c.json").unwrap();
                assert_eq!(back, config);
            }
        }
    }

    #[test]
    fn choices_are_checked_by_name() {
        let mut c = TrainConfig::quick(Capture::PANOPTIC);
        let e = c.apply_override("depth=deepest").unwrap_err().to_string();
        assert!(e.contains("expected median or expected"), "{e}");
        let e = c.apply_override("init=7").unwrap_err().to_string();
        assert!(
            e.contains("expected auto, points, hull or random, got 7"),
            "{e}"
        );
        c.apply_override("depth=expected").unwrap();
        assert_eq!(
            c.schedule(Stage::Joint, 10, [0.0; 3]).depth,
            DepthSource::Expected
        );
        c.apply_override("background=white").unwrap();
        assert_eq!(c.background_colour(Capture::DNERF), [1.0; 3]);
        c.apply_override("warmup_frame=middle").unwrap();
        assert_eq!(c.warmup_index(9), 4);
        assert!(c.apply_override("warmup_frame=-1").is_err());
    }
}
