//! A training run's folder as every command sees it: the files it holds
//! (resolved config, checkpoint, logs, lock), the checkpoint format, how
//! the config resolves (preset, file, overrides), where the run's dataset
//! is, and a saved run opened for render, mesh, eval, profile, resume and
//! the C ABI.
pub mod checkpoint;

use crate::data::{self, Capture, DataError, Views};
use crate::fsutil::{write_atomic, FileError};
use crate::gpu::{json_string, Context, GpuError};
use crate::model::Model;
use crate::train::{ConfigError, TrainConfig, CONFIG_KEYS};
use crate::train::{SessionState, Stage};
use checkpoint::{Checkpoint, CheckpointError};
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// What can go wrong with a run folder or the dataset it names.
#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("{checkpoint}: the checkpoint names no dataset")]
    NoDatasetRecorded { checkpoint: PathBuf },
    #[error(
        "{checkpoint}: the run's dataset {recorded} is not there any more; if it moved, give \
         its new place with {flag}"
    )]
    DatasetGone {
        checkpoint: PathBuf,
        recorded: PathBuf,
        flag: String,
    },
    #[error(
        "{given}: not the dataset the run in {run} trained on ({recorded}): their camera files differ"
    )]
    NotTheDataset {
        given: PathBuf,
        run: PathBuf,
        recorded: PathBuf,
    },
    #[error(
        "{recorded}: the run's dataset changed since training (its camera files differ); give \
         the original with {flag}"
    )]
    DatasetChanged { recorded: PathBuf, flag: String },
    #[error(
        "{dir}: another st2dgs-vk train is using this run folder ({LOCK} is locked); wait for it \
         to finish or stop it first"
    )]
    Locked { dir: PathBuf },
    #[error("{path}: meta.{field} {problem}")]
    Meta {
        path: PathBuf,
        field: &'static str,
        problem: &'static str,
    },
}

pub const CHECKPOINT: &str = "checkpoint.bin";
pub const CONFIG: &str = "config.json";
pub const LOG: &str = "log.jsonl";
pub const EVALUATION_LOG: &str = "evaluation.jsonl";
pub const LOCK: &str = "train.lock";

/// The resolved config: preset, then the file, then the overrides.
pub fn resolve_config(
    preset: Option<&str>,
    file: Option<&Path>,
    overrides: &[String],
    capture: Capture,
    gpu_device: bool,
) -> Result<TrainConfig, RunError> {
    let default_preset = if gpu_device { "paper" } else { "quick" };
    let mut config = match file {
        Some(path) => {
            let mut value = data::json::read(path)?;
            if let (Some(p), Some(obj)) = (preset, value.as_object_mut()) {
                obj.insert("preset".into(), Value::String(p.into()));
            }
            TrainConfig::from_json(&value, default_preset, capture, &path.display().to_string())?
        }
        None => TrainConfig::preset(preset.unwrap_or(default_preset), capture)?,
    };
    for o in overrides {
        config.apply_override(o)?;
    }
    config.validate()?;
    Ok(config)
}

/// Resolved config as pretty JSON in `KEYS` order.
pub fn config_text(config: &TrainConfig) -> String {
    let v = config.to_json();
    let lines: Vec<String> = CONFIG_KEYS
        .iter()
        .map(|(k, _)| format!("  {}: {}", json_string(k), v[*k]))
        .collect();
    format!("{{\n{}\n}}\n", lines.join(",\n"))
}

/// A dataset folder as an absolute path, as a run records it.
pub fn absolute_dataset(dir: &Path) -> Result<PathBuf, RunError> {
    data::detect_format(dir)?;
    Ok(std::fs::canonicalize(dir).map_err(FileError::at(dir))?)
}

/// The dataset of the run whose checkpoint (at `checkpoint`) holds `meta`:
/// `given` when the user names one (a moved copy: its fingerprint must be
/// the recorded one), else the recorded absolute path, which must still hold
/// the same dataset. `flag` is the option that names a new place.
pub fn run_dataset(
    meta: &Value,
    checkpoint: &Path,
    given: Option<&Path>,
    flag: &str,
) -> Result<PathBuf, RunError> {
    let recorded =
        meta["data"]
            .as_str()
            .map(PathBuf::from)
            .ok_or_else(|| RunError::NoDatasetRecorded {
                checkpoint: checkpoint.into(),
            })?;
    let dir = match given {
        Some(d) => absolute_dataset(d)?,
        None if recorded.is_dir() => recorded.clone(),
        None => {
            return Err(RunError::DatasetGone {
                checkpoint: checkpoint.into(),
                recorded,
                flag: flag.into(),
            })
        }
    };
    // Runs from before fingerprints were recorded are taken on trust.
    if let Some(expected) = meta["data_fingerprint"].as_str() {
        if data::fingerprint(&dir)? != expected {
            return Err(match given {
                Some(d) => RunError::NotTheDataset {
                    given: d.into(),
                    run: checkpoint.parent().unwrap_or(checkpoint).into(),
                    recorded,
                },
                None => RunError::DatasetChanged {
                    recorded,
                    flag: flag.into(),
                },
            });
        }
    }
    Ok(dir)
}

/// One line of evaluation.jsonl.
pub fn append_evaluation(
    path: &Path,
    iteration: u64,
    elapsed: f64,
    psnr: f64,
    ssim: f64,
) -> Result<(), RunError> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(FileError::at(path))?;
    writeln!(
        file,
        "{{\"iteration\": {iteration}, \"elapsed_s\": {elapsed:.2}, \"test_psnr\": {psnr:.4}, \"test_ssim\": {ssim:.5}}}"
    )
    .map_err(FileError::at(path))?;
    Ok(())
}

/// Keeps the log's lines up to `iteration` (a resumed run rewrites the rest).
pub fn truncate_log(path: &Path, iteration: u64) -> Result<(), RunError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<Value>(l)
                .ok()
                .and_then(|v| v["iteration"].as_u64())
                .is_some_and(|i| i <= iteration)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    Ok(write_atomic(path, kept.as_bytes()).map_err(FileError::at(path))?)
}

/// Holds `dir/train.lock` for the life of the returned file: a second trainer
/// on the same folder (a `--resume` while the first still runs) would
/// overwrite its checkpoint and log. The OS drops the lock when the process
/// ends, crashes included, so it never goes stale.
pub fn lock(dir: &Path) -> Result<std::fs::File, RunError> {
    let path = dir.join(LOCK);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(FileError::at(&path))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(RunError::Locked { dir: dir.into() }),
        Err(std::fs::TryLockError::Error(e)) => Err(FileError::at(&path)(e).into()),
    }
}

/// A run folder's checkpoint, read whole.
pub struct SavedRun {
    pub dir: PathBuf,
    pub checkpoint: Checkpoint,
}

impl SavedRun {
    pub fn read(dir: &Path) -> Result<Self, RunError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            checkpoint: checkpoint::read(&dir.join(CHECKPOINT))?,
        })
    }

    pub fn meta(&self) -> &Value {
        &self.checkpoint.meta
    }

    /// The run's dataset: `given` (a moved copy, named by option `flag`)
    /// or where it trained; see `run_dataset`.
    pub fn dataset(&self, given: Option<&Path>, flag: &str) -> Result<PathBuf, RunError> {
        run_dataset(self.meta(), &self.dir.join(CHECKPOINT), given, flag)
    }

    /// The run's config, read as `capture`'s defaults complete it.
    pub fn config(&self, capture: Capture) -> Result<TrainConfig, RunError> {
        let path = self.dir.join(CHECKPOINT);
        Ok(TrainConfig::from_json(
            &self.meta()["config"],
            "quick",
            capture,
            &path.display().to_string(),
        )?)
    }

    pub fn background(&self) -> [f32; 3] {
        self.checkpoint.background()
    }

    /// What orbits turn around: the rig's centre and up direction (the
    /// origin and +z for runs that did not record them).
    pub fn orbit(&self) -> ([f64; 3], [f64; 3]) {
        let vec3 = |key: &str, default: [f64; 3]| -> [f64; 3] {
            self.meta()[key]
                .as_array()
                .and_then(|a| a.iter().map(|v| v.as_f64()).collect::<Option<Vec<_>>>())
                .filter(|v| v.len() == 3)
                .map(|v| [v[0], v[1], v[2]])
                .unwrap_or(default)
        };
        (
            vec3("orbit_centre", [0.0; 3]),
            vec3("orbit_up", [0.0, 0.0, 1.0]),
        )
    }

    /// The trained model on the GPU.
    pub fn model(&self, ctx: &Context) -> Result<Model, RunError> {
        Ok(self.checkpoint.trainer.model(ctx, self.background())?)
    }
}

/// A saved run with its dataset: what mesh, eval and profile start from.
pub struct OpenRun {
    pub saved: SavedRun,
    pub data: PathBuf,
    pub capture: Capture,
    pub config: TrainConfig,
}

impl OpenRun {
    /// The run in `dir` and its dataset (`data`: where it moved to).
    pub fn open(dir: &Path, data: Option<&Path>) -> Result<Self, RunError> {
        let saved = SavedRun::read(dir)?;
        let data = saved.dataset(data, "--data")?;
        let capture = data::detect(&data)?;
        let config = saved.config(capture)?;
        Ok(Self {
            saved,
            data,
            capture,
            config,
        })
    }

    /// The training views as the run saw them (scaled as in training).
    pub fn training_views(&self) -> Result<Vec<data::View>, DataError> {
        let mut views = data::load_views(&self.data, data::Split::Train)?;
        data::limit_side(&mut views, self.config.max_side);
        Ok(views)
    }
}

/// What a checkpoint records beside the trainer, besides the session's
/// state: where the data is, the background and the rig.
pub struct RunRecord {
    /// The dataset's absolute path.
    pub data: PathBuf,
    pub data_fingerprint: String,
    pub capture: Capture,
    pub background: [f32; 3],
    /// The rig's centre and up direction (what orbits turn around).
    pub orbit: ([f64; 3], [f64; 3]),
}

impl RunRecord {
    /// The checkpoint's `meta`; `session_state` reads it back.
    pub fn meta(
        &self,
        config: &TrainConfig,
        state: &SessionState,
        iteration: u64,
        elapsed_s: f64,
    ) -> Value {
        let [a, b] = state.rng;
        json!({
            "data": self.data.display().to_string(),
            "data_fingerprint": self.data_fingerprint,
            "format": format!("{:?}", self.capture.format),
            "config": config.to_json(),
            "stage": state.stage.index(),
            "stage_iterations": state.stage_iterations,
            "iteration": iteration,
            "rng": [a.to_string(), b.to_string()],
            "elapsed_s": elapsed_s,
            "background": self.background,
            "orbit_centre": self.orbit.0,
            "orbit_up": self.orbit.1,
        })
    }
}

/// The session state and iteration a checkpoint's `meta` (at `path`)
/// records, every field checked; `has_field`: whether the checkpoint holds
/// a field (the joint stage's).
pub fn session_state(
    meta: &Value,
    path: &Path,
    config: &TrainConfig,
    has_field: bool,
) -> Result<(SessionState, u64), RunError> {
    let field_error = |field: &'static str, problem: &'static str| RunError::Meta {
        path: path.into(),
        field,
        problem,
    };
    let decimal = |v: &Value| v.as_str().and_then(|s| s.parse::<u64>().ok());
    let rng = match meta["rng"].as_array() {
        None => return Err(field_error("rng", "is missing")),
        Some(parts) => match parts
            .iter()
            .map(decimal)
            .collect::<Option<Vec<_>>>()
            .as_deref()
        {
            Some(&[state, inc]) if inc % 2 == 1 => [state, inc],
            _ => {
                return Err(field_error(
                    "rng",
                    "must be two decimal u64 strings, the second odd",
                ))
            }
        },
    };
    let stage_iterations = match meta["stage_iterations"].as_array().map(|a| a.as_slice()) {
        None => [config.warmup_iterations, config.iterations],
        Some([w, j]) if w.is_u64() && j.is_u64() => [w.as_u64().unwrap(), j.as_u64().unwrap()],
        Some(_) => {
            return Err(field_error(
                "stage_iterations",
                "must be two iteration counts",
            ))
        }
    };
    let stage = meta["stage"]
        .as_u64()
        .and_then(Stage::from_index)
        .ok_or_else(|| field_error("stage", "must be 0 (warm-up), 1 (joint) or 2 (finished)"))?;
    let done = meta["iteration"]
        .as_u64()
        .filter(|&i| i <= stage_iterations[0] + stage_iterations[1])
        .ok_or_else(|| field_error("iteration", "is missing or past the stages' iterations"))?;
    let field_expected = match stage {
        Stage::Warmup => false,
        Stage::Joint => true,
        Stage::Done => stage_iterations[1] > 0,
    };
    if field_expected != has_field {
        return Err(field_error(
            "stage",
            "disagrees with the checkpoint: the field exists in the joint stage only",
        ));
    }
    let state = SessionState {
        stage,
        rng,
        stage_iterations,
    };
    Ok((state, done))
}

/// A run's views and images, at most `max_side` pixels a side: the split
/// its `holdout` gives; a static fit of multi-view data (`iterations` 0) is
/// scored at the timestamp it fits.
pub fn load_views(
    dir: &Path,
    capture: Capture,
    config: &TrainConfig,
    max_side: u32,
) -> Result<Views, DataError> {
    let mut split = data::split_views(dir, capture, config.holdout)?;
    if !capture.monocular && config.iterations == 0 {
        let times = data::distinct_times(&split.train);
        if let Some(&t) = times.get(config.warmup_index(times.len())) {
            split.evaluate_at(t, dir)?;
        }
    }
    split.load(max_side)
}
