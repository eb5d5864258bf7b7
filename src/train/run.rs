//! `st2dgs-vk train`: a dataset (or the built-in synthetic scene) to a run
//! folder holding the resolved config, checkpoints, a JSON-lines log, the
//! canonical surfels, test renders, metrics and optionally per-timestamp
//! deformed surfels.
//!
//! Stages (paper §3, NOTES §2): a canonical warm-up without deformation (all
//! frames of monocular data, one timestamp of multi-view data), then joint
//! training of surfels and deformation field on random (camera, time) views.
use super::checkpoint::{self, Checkpoint};
use super::session::{Session, SessionState};
use super::{camera_extent, init_from_points, random_init, visual_hull, TrainConfig, Trainer};
use crate::camera::Camera;
use crate::cli::parse_background;
use crate::data::{self, load_images, point_cloud, Format, Split, TargetImage, View};
use crate::fsutil::write_atomic;
use crate::gpu::{json_string, Context};
use crate::model::Model;
use crate::progress::Progress;
use crate::render::{write_images, DepthKind, RenderedImage};
use crate::rng::Pcg32;
use crate::splat::{ply, Surfels};
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the command line asks for.
#[derive(Clone, Debug, Default)]
pub struct TrainRun {
    /// Dataset folder; `None` trains on the built-in synthetic scene.
    pub data: Option<PathBuf>,
    pub out: PathBuf,
    /// quick or paper; `None`: the config file's, else quick on CPU devices
    /// and paper on GPUs.
    pub preset: Option<String>,
    pub config_file: Option<PathBuf>,
    /// `key=value` overrides, applied last.
    pub overrides: Vec<String>,
    pub resume: bool,
    pub export_frames: bool,
    /// Stop after this (total) iteration with a checkpoint, as Ctrl-C does.
    pub pause_at: Option<u64>,
    /// Print progress (the tests turn it off).
    pub quiet: bool,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub test_psnr: f64,
    pub test_ssim: f64,
    pub surfels: usize,
    pub iterations: u64,
    pub wall_seconds: f64,
    /// Set when the run stopped early on request (Ctrl-C); a checkpoint holds its state.
    pub interrupted: bool,
}

pub const CHECKPOINT: &str = "checkpoint.bin";
pub const CONFIG: &str = "config.json";
pub const LOG: &str = "log.jsonl";
pub const EVALUATION_LOG: &str = "evaluation.jsonl";
pub const LOCK: &str = "train.lock";

/// The built-in scene: the synthetic multi-view generator's `simple` preset
/// (ground-truth surfaces included), written into the run folder.
fn builtin_scene(out: &Path) -> Result<PathBuf, String> {
    let dir = out.join("scene");
    if dir.join("train_meta.json").exists() {
        return Ok(dir);
    }
    let options = crate::synth::SynthOptions {
        preset: "simple".into(),
        format: crate::synth::Format::Panoptic,
        width: 128,
        height: 96,
        frames: 8,
        cameras: 12,
        test_views: 4,
        gt_points: 20_000,
        seed: 0,
    };
    crate::synth::write_dataset(&dir, &options, &mut |_| {}).map_err(|e| e.to_string())?;
    Ok(dir)
}

/// The resolved config: preset, then the file, then the overrides.
pub fn resolve_config(
    run: &TrainRun,
    format: Format,
    gpu_device: bool,
) -> Result<TrainConfig, String> {
    let default_preset = if gpu_device { "paper" } else { "quick" };
    let mut config = match &run.config_file {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let value: Value = serde_json::from_str(&text)
                .map_err(|e| format!("{}: not valid JSON: {e}", path.display()))?;
            let mut value = value;
            if let (Some(p), Some(obj)) = (&run.preset, value.as_object_mut()) {
                obj.insert("preset".into(), Value::String(p.clone()));
            }
            TrainConfig::from_json(&value, default_preset, format, &path.display().to_string())?
        }
        None => TrainConfig::preset(run.preset.as_deref().unwrap_or(default_preset), format)?,
    };
    for o in &run.overrides {
        config.apply_override(o)?;
    }
    config.validate()?;
    Ok(config)
}

/// Resolved config as pretty JSON in `KEYS` order.
pub fn config_text(config: &TrainConfig) -> String {
    let v = config.to_json();
    let lines: Vec<String> = super::CONFIG_KEYS
        .iter()
        .map(|(k, _)| format!("  {}: {}", json_string(k), v[*k]))
        .collect();
    format!("{{\n{}\n}}\n", lines.join(",\n"))
}

/// Distinct times in increasing order.
pub(crate) fn distinct_times(views: &[View]) -> Vec<f64> {
    let mut t: Vec<f64> = views.iter().map(|v| v.time).collect();
    t.sort_by(f64::total_cmp);
    t.dedup();
    t
}

/// A dataset folder as an absolute path, as a run records it.
pub fn absolute_dataset(dir: &Path) -> Result<PathBuf, String> {
    data::detect_format(dir).map_err(|e| e.to_string())?;
    std::fs::canonicalize(dir).map_err(|e| format!("{}: {e}", dir.display()))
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
) -> Result<PathBuf, String> {
    let recorded = meta["data"]
        .as_str()
        .map(PathBuf::from)
        .ok_or_else(|| format!("{}: the checkpoint names no dataset", checkpoint.display()))?;
    let dir = match given {
        Some(d) => absolute_dataset(d)?,
        None if recorded.is_dir() => recorded.clone(),
        None => {
            return Err(format!(
                "{}: the run's dataset {} is not there any more; if it moved, give its new place with {flag}",
                checkpoint.display(),
                recorded.display()
            ))
        }
    };
    // Runs from before fingerprints were recorded are taken on trust.
    if let Some(expected) = meta["data_fingerprint"].as_str() {
        if data::fingerprint(&dir).map_err(|e| e.to_string())? != expected {
            return Err(match given {
                Some(d) => format!(
                    "{}: not the dataset the run in {} trained on ({}): their camera files differ",
                    d.display(),
                    checkpoint.parent().unwrap_or(checkpoint).display(),
                    recorded.display()
                ),
                None => format!(
                    "{}: the run's dataset changed since training (its camera files differ); give the original with {flag}",
                    recorded.display()
                ),
            });
        }
    }
    Ok(dir)
}

/// The point nearest to every camera's optical axis (least squares) and the
/// mean image-up direction: what orbits turn around.
pub(crate) fn rig_centre_and_up(cameras: &[Camera]) -> ([f64; 3], [f64; 3]) {
    let mut a = glam::DMat3::ZERO;
    let mut b = glam::DVec3::ZERO;
    let mut up = glam::DVec3::ZERO;
    for c in cameras {
        let c2w = c.camera_to_world();
        let d = c2w.z_axis.truncate().normalize();
        let m = glam::DMat3::IDENTITY - glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * c.centre();
        up -= c2w.y_axis.truncate();
    }
    let centre = if a.determinant().abs() > 1e-9 {
        a.inverse() * b
    } else {
        glam::DVec3::ZERO
    };
    let up = up.try_normalize().unwrap_or(glam::DVec3::Z);
    (centre.to_array(), up.to_array())
}

/// The initial surfels: `config.init` resolved against what the data offers.
pub fn initial_surfels(
    method: &str,
    random_points: usize,
    format: Format,
    dir: Option<&Path>,
    cameras: &[Camera],
    images: &[TargetImage],
    rng: &mut Pcg32,
) -> Result<(Surfels, &'static str), String> {
    let cloud = match dir {
        Some(d) => point_cloud(d).map_err(|e| e.to_string())?,
        None => None,
    };
    let masks = images.iter().all(|i| i.has_mask) && cameras.len() >= 3;
    let method = match method {
        "auto" if cloud.is_some() => "points",
        "auto" if masks && format == Format::Panoptic => "hull",
        "auto" => "random",
        "points" => "points",
        "hull" => "hull",
        "random" => "random",
        other => return Err(format!("init {other:?}: auto, points, hull or random")),
    };
    let surfels = match method {
        "points" => {
            let pts = cloud.ok_or("init points: the dataset has no init_pt_cld.npz")?;
            init_from_points(&pts, rng).map_err(|e| e.to_string())?
        }
        "hull" => {
            // Monocular video sees each pose once: keep what at least half the views call foreground.
            let min_foreground = if format == Format::DNerf { 0.5 } else { 1.0 };
            visual_hull(cameras, images, 96, 3, min_foreground, rng)
                .map_err(|e| e.to_string())?
                .0
        }
        _ => {
            // D-NeRF's box (NOTES §2), else the region every camera looks at.
            let (lo, hi) = if format == Format::DNerf {
                ([-1.3; 3], [1.3; 3])
            } else {
                let e = camera_extent(cameras) as f32 * 0.3;
                ([-e; 3], [e; 3])
            };
            random_init(random_points, lo, hi, rng).map_err(|e| e.to_string())?
        }
    };
    Ok((surfels, method))
}

/// The field's box: the canonical surfel centres' 1st..99th percentiles per
/// axis, padded by 20% of their span (points outside clamp to the border).
pub(crate) fn field_box(surfels: &Surfels) -> ([f32; 3], [f32; 3]) {
    let n = surfels.len();
    let mut lo = [-1.0f32; 3];
    let mut hi = [1.0f32; 3];
    if n == 0 {
        return (lo, hi);
    }
    for axis in 0..3 {
        let mut v: Vec<f32> = (0..n).map(|i| surfels.means[3 * i + axis]).collect();
        v.sort_by(f32::total_cmp);
        let (a, b) = (v[n / 100], v[(n - 1) - n / 100]);
        let pad = 0.2 * (b - a).max(1e-3);
        lo[axis] = a - pad;
        hi[axis] = b + pad;
    }
    (lo, hi)
}

/// Training and evaluation views, scaled, with their images.
pub(crate) struct Views {
    pub train: Vec<View>,
    pub test: Vec<View>,
    pub train_images: Vec<TargetImage>,
    pub test_images: Vec<TargetImage>,
    pub evaluated_on: &'static str,
}

pub(crate) fn load_views(
    dir: &Path,
    format: Format,
    config: &TrainConfig,
) -> Result<Views, String> {
    let mut train = data::load_views(dir, Split::Train).map_err(|e| e.to_string())?;
    let mut test = data::load_views(dir, Split::Test).map_err(|e| e.to_string())?;
    let mut evaluated_on = "test split";
    if config.holdout > 0 {
        // Held-out cameras (multi-view: the whole camera at every timestamp;
        // monocular: every k-th frame).
        let ids: Vec<usize> = if format == Format::DNerf {
            (0..train.len()).collect()
        } else {
            let mut ids: Vec<usize> = train.iter().map(|v| v.camera_id).collect();
            ids.sort();
            ids.dedup();
            ids
        };
        if config.holdout >= ids.len() {
            return Err(format!(
                "holdout {}: only {} training cameras",
                config.holdout,
                ids.len()
            ));
        }
        let step = ids.len() / config.holdout;
        let held: Vec<usize> = (0..config.holdout)
            .map(|i| ids[i * step + step / 2])
            .collect();
        let is_held = |i: usize, v: &View| {
            if format == Format::DNerf {
                held.contains(&i)
            } else {
                held.contains(&v.camera_id)
            }
        };
        let (a, b): (Vec<_>, Vec<_>) = train
            .into_iter()
            .enumerate()
            .partition(|(i, v)| !is_held(*i, v));
        train = a.into_iter().map(|x| x.1).collect();
        test = b.into_iter().map(|x| x.1).collect();
        evaluated_on = "held-out training cameras";
    }
    if train.is_empty() {
        return Err(format!("{}: no training views", dir.display()));
    }
    if format != Format::DNerf && config.iterations == 0 {
        // A static fit of one timestamp (the warm-up alone) is scored there.
        let times = distinct_times(&train);
        if let Some(&t) = times.get(config.warmup_index(times.len())) {
            test.retain(|v| (v.time - t).abs() < 1e-9);
            if test.is_empty() {
                return Err(format!(
                    "{}: no evaluation views at t = {t}, the timestamp a static fit (iterations 0) fits",
                    dir.display()
                ));
            }
        }
    }
    data::limit_side(&mut train, config.max_side);
    data::limit_side(&mut test, config.max_side);
    let train_images = load_images(&train).map_err(|e| e.to_string())?;
    let test_images = load_images(&test).map_err(|e| e.to_string())?;
    Ok(Views {
        train,
        test,
        train_images,
        test_images,
        evaluated_on,
    })
}

/// One line of evaluation.jsonl.
fn append_evaluation(
    path: &Path,
    iteration: u64,
    elapsed: f64,
    psnr: f64,
    ssim: f64,
) -> Result<(), String> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    writeln!(
        file,
        "{{\"iteration\": {iteration}, \"elapsed_s\": {elapsed:.2}, \"test_psnr\": {psnr:.4}, \"test_ssim\": {ssim:.5}}}"
    )
    .map_err(|e| format!("{}: {e}", path.display()))
}

/// Keeps the log's lines up to `iteration` (a resumed run rewrites the rest).
fn truncate_log(path: &Path, iteration: u64) -> Result<(), String> {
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
    write_atomic(path, kept.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Holds `dir/train.lock` for the life of the returned file: a second trainer
/// on the same folder (a `--resume` while the first still runs) would
/// overwrite its checkpoint and log. The OS drops the lock when the process
/// ends, crashes included, so it never goes stale.
fn lock_run_folder(dir: &Path) -> Result<std::fs::File, String> {
    let path = dir.join(LOCK);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(format!(
            "{}: another st2dgs-vk train is using this run folder ({LOCK} is locked); wait for it to finish or stop it first",
            dir.display()
        )),
        Err(std::fs::TryLockError::Error(e)) => Err(format!("{}: {e}", path.display())),
    }
}

pub fn train(ctx: &Context, run: &TrainRun) -> Result<RunSummary, String> {
    let command_start = std::time::Instant::now();
    if run.pause_at == Some(0) {
        return Err("--pause-at 0: iterations count from 1, so the run would never pause".into());
    }
    std::fs::create_dir_all(&run.out).map_err(|e| format!("{}: {e}", run.out.display()))?;
    let _lock = lock_run_folder(&run.out)?;
    let ckpt_path = run.out.join(CHECKPOINT);
    let resumed = if run.resume {
        if run.config_file.is_some() || !run.overrides.is_empty() || run.preset.is_some() {
            return Err(
                "--resume continues a run with its own config: drop --config, --preset and --set"
                    .into(),
            );
        }
        Some(checkpoint::read(&ckpt_path)?)
    } else {
        if ckpt_path.exists() {
            return Err(format!(
                "{} already holds a run (checkpoint.bin): continue it with --resume or choose another --out",
                run.out.display()
            ));
        }
        None
    };
    let meta = resumed.as_ref().map(|c| c.meta.clone());
    let data_dir = match (&run.data, &meta) {
        (given, Some(m)) => run_dataset(m, &ckpt_path, given.as_deref(), "--data")?,
        (Some(d), None) => absolute_dataset(d)?,
        (None, None) => {
            if !run.quiet {
                eprintln!("no --data: training on the built-in synthetic scene");
            }
            absolute_dataset(&builtin_scene(&run.out)?)?
        }
    };
    let data_fingerprint = data::fingerprint(&data_dir).map_err(|e| e.to_string())?;
    let format = data::detect_format(&data_dir).map_err(|e| e.to_string())?;
    let config = match &meta {
        Some(m) => TrainConfig::from_json(
            &m["config"],
            "quick",
            format,
            &ckpt_path.display().to_string(),
        )?,
        None => resolve_config(run, format, ctx.info().is_gpu())?,
    };
    let background = parse_background(&config.background, format)?;
    write_atomic(&run.out.join(CONFIG), config_text(&config).as_bytes())
        .map_err(|e| format!("{}: {e}", run.out.display()))?;
    let views = load_views(&data_dir, format, &config)?;
    let cameras: Vec<Camera> = views.train.iter().map(|v| v.camera.clone()).collect();
    let (centre, up) = rig_centre_and_up(&cameras);
    let log_path = run.out.join(LOG);
    let eval_path = run.out.join(EVALUATION_LOG);

    let (mut session, elapsed_before) = match &resumed {
        Some(c) => {
            let m = &c.meta;
            let field_error =
                |field: &str, what: &str| format!("{}: meta.{field} {what}", ckpt_path.display());
            let decimal = |v: &Value| v.as_str().and_then(|s| s.parse::<u64>().ok());
            let rng = match m["rng"].as_array() {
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
            let stage_iterations = match m["stage_iterations"].as_array().map(|a| a.as_slice()) {
                None => [config.warmup_iterations, config.iterations],
                Some([w, j]) if w.is_u64() && j.is_u64() => {
                    [w.as_u64().unwrap(), j.as_u64().unwrap()]
                }
                Some(_) => {
                    return Err(field_error(
                        "stage_iterations",
                        "must be two iteration counts",
                    ))
                }
            };
            let stage = match m["stage"].as_u64() {
                Some(s @ 0..=2) => s as usize,
                _ => {
                    return Err(field_error(
                        "stage",
                        "must be 0 (warm-up), 1 (joint) or 2 (finished)",
                    ))
                }
            };
            let done = m["iteration"]
                .as_u64()
                .filter(|&i| i <= stage_iterations[0] + stage_iterations[1])
                .ok_or_else(|| {
                    field_error("iteration", "is missing or past the stages' iterations")
                })?;
            let has_field = match stage {
                0 => false,
                1 => true,
                _ => stage_iterations[1] > 0,
            };
            if has_field != c.trainer.field.is_some() {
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
            let session = Session::restore(
                ctx,
                &config,
                background,
                format,
                views.train.clone(),
                views.train_images.clone(),
                &c.trainer,
                &state,
            )?;
            truncate_log(&log_path, done)?;
            truncate_log(&eval_path, done)?;
            (session, m["elapsed_s"].as_f64().unwrap_or(0.0))
        }
        None => {
            let (session, method, count) = Session::new(
                ctx,
                &config,
                background,
                format,
                Some(&data_dir),
                views.train.clone(),
                views.train_images.clone(),
            )?;
            if !run.quiet {
                eprintln!(
                    "{} training views ({} timestamps), {} evaluation views; {count} initial surfels ({method}); preset {}",
                    views.train.len(),
                    session.times().len(),
                    views.test.len(),
                    config.preset
                );
            }
            let _ = std::fs::remove_file(&log_path);
            let _ = std::fs::remove_file(&eval_path);
            (session, 0.0)
        }
    };
    let done_before = session.iteration();
    if let Some(n) = run
        .pause_at
        .filter(|&n| n <= done_before || n > session.total())
    {
        return Err(format!(
            "--pause-at {n}: this run goes from iteration {} to {}, so it would never pause there",
            done_before + 1,
            session.total()
        ));
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| format!("{}: {e}", log_path.display()))?;
    let mut progress = Progress::new(session.total(), done_before);
    crate::interrupt::install();
    let session_start = std::time::Instant::now();
    // Training time excludes the periodic evaluations.
    let mut eval_seconds = 0.0;
    let mut interrupted = false;
    let mut budget_noted = false;

    let save = |session: &Session, elapsed: f64| -> Result<(), String> {
        let state = session.state();
        let [a, b] = state.rng;
        let meta = json!({
            "data": data_dir.display().to_string(),
            "data_fingerprint": data_fingerprint,
            "format": format!("{format:?}"),
            "config": config.to_json(),
            "stage": state.stage,
            "stage_iterations": state.stage_iterations,
            "iteration": session.iteration(),
            "rng": [a.to_string(), b.to_string()],
            "elapsed_s": elapsed,
            "background": background,
            "orbit_centre": centre,
            "orbit_up": up,
        });
        let snapshot = session.trainer.snapshot().map_err(|e| e.to_string())?;
        checkpoint::write(
            &ckpt_path,
            &Checkpoint {
                meta,
                trainer: snapshot,
            },
        )
    };

    while !session.finished() {
        let (iteration, stage, entry) = match session.step() {
            Ok(e) => e,
            Err(e) => {
                progress.finish();
                return Err(format!(
                    "{e}; the last checkpoint ({}) is intact",
                    ckpt_path.display()
                ));
            }
        };
        let elapsed = elapsed_before + session_start.elapsed().as_secs_f64() - eval_seconds;
        writeln!(
            log,
            "{{\"iteration\": {iteration}, \"stage\": \"{stage}\", \"time\": {:.4}, \"loss\": {:.6}, \"photometric\": {:.6}, \"psnr\": {:.3}, \"surfels\": {}, \"step_ms\": {:.2}, \"elapsed_s\": {elapsed:.2}}}",
            entry.time, entry.loss, entry.photometric, entry.psnr, entry.surfels, entry.step_ms
        )
        .map_err(|e| format!("{}: {e}", log_path.display()))?;
        if !run.quiet {
            progress.update(
                iteration,
                &format!(
                    "{stage}  loss {:.4}  PSNR {:.2}  surfels {}",
                    entry.loss, entry.psnr, entry.surfels
                ),
            );
        }
        if config.time_budget > 0.0 {
            let budget_s = config.time_budget * 60.0;
            let spent_s = elapsed_before + command_start.elapsed().as_secs_f64();
            // What follows training: the evaluation renders and exports, at
            // about half a training step each, and a margin.
            let finishing = views.test.len()
                + if run.export_frames {
                    session.times().len()
                } else {
                    0
                };
            let reserve_s =
                10.0 + finishing as f64 * session.recent_step_ms().unwrap_or(0.0) * 0.5e-3;
            if let Some(planned) = session.fit_to_budget(budget_s, spent_s, reserve_s) {
                progress.set_total(session.total());
                if !run.quiet && !budget_noted {
                    budget_noted = true;
                    eprintln!(
                        "\ntime budget {}: {stage} stage planned to {planned} iterations at {:.0} ms per step",
                        crate::progress::format_duration(budget_s),
                        session.recent_step_ms().unwrap_or(0.0)
                    );
                }
            }
        }
        if crate::interrupt::requested() || run.pause_at == Some(iteration) {
            interrupted = true;
            save(&session, elapsed)?;
            break;
        }
        if config.checkpoint_every > 0 && iteration.is_multiple_of(config.checkpoint_every) {
            save(&session, elapsed)?;
        }
        // The last iteration's evaluation is finish_run's.
        if config.eval_every > 0
            && iteration.is_multiple_of(config.eval_every)
            && !session.finished()
        {
            let start = std::time::Instant::now();
            let snapshot = session.trainer.snapshot().map_err(|e| e.to_string())?;
            let mut model = Model::new(ctx, &snapshot.surfels, snapshot.field.as_ref(), background)
                .map_err(|e| e.to_string())?;
            let (psnr, ssim, _) = evaluate_views(
                &mut model,
                &views.test,
                &views.test_images,
                background,
                None,
            )?;
            append_evaluation(&eval_path, iteration, elapsed, psnr, ssim)?;
            eval_seconds += start.elapsed().as_secs_f64();
        }
    }
    progress.finish();
    let elapsed = elapsed_before + session_start.elapsed().as_secs_f64() - eval_seconds;
    if interrupted {
        if !run.quiet {
            eprintln!(
                "interrupted: state saved in {}; continue with --resume",
                ckpt_path.display()
            );
        }
        return Ok(RunSummary {
            test_psnr: f64::NAN,
            test_ssim: f64::NAN,
            surfels: session.trainer.state.count(),
            iterations: session.iteration(),
            wall_seconds: elapsed,
            interrupted: true,
        });
    }
    save(&session, elapsed)?;
    finish_run(
        ctx,
        run,
        &config,
        &views,
        session.times(),
        &session.trainer,
        session.iteration(),
        background,
        elapsed,
    )
}

/// PSNR and SSIM of `model` on `views` (each at its time) against their
/// images on `background`: means and one JSON object per view; renders go to
/// `renders` when given.
pub fn evaluate_views(
    model: &mut Model,
    views: &[View],
    images: &[TargetImage],
    background: [f32; 3],
    renders: Option<&Path>,
) -> Result<(f64, f64, Vec<Value>), String> {
    let mut per_view = Vec::new();
    let (mut psnr_sum, mut ssim_sum) = (0.0, 0.0);
    for (i, (view, image)) in views.iter().zip(images).enumerate() {
        let maps = model
            .render(&view.camera, view.time as f32)
            .map_err(|e| e.to_string())?;
        let (w, h) = (view.camera.width as usize, view.camera.height as usize);
        let target = image.planes(background);
        let p = crate::metrics::psnr(&maps, &target, w * h);
        let s = crate::metrics::ssim(&maps, &target, w, h);
        psnr_sum += p;
        ssim_sum += s;
        per_view.push(json!({
            "view": i, "camera": view.camera_id, "time": view.time,
            "psnr": (p * 1e4).round() / 1e4, "ssim": (s * 1e5).round() / 1e5,
            "masked": image.has_mask,
        }));
        if let Some(dir) = renders {
            let rendered = RenderedImage {
                width: view.camera.width,
                height: view.camera.height,
                maps: &maps,
            };
            write_images(dir, &format!("{i:03}_"), &rendered, DepthKind::Median)?;
        }
    }
    let n = views.len().max(1) as f64;
    Ok((psnr_sum / n, ssim_sum / n, per_view))
}

/// Final outputs: canonical surfels, test renders and metrics, exported frames.
#[allow(clippy::too_many_arguments)]
fn finish_run(
    ctx: &Context,
    run: &TrainRun,
    config: &TrainConfig,
    views: &Views,
    times: &[f64],
    trainer: &Trainer,
    iterations: u64,
    background: [f32; 3],
    train_seconds: f64,
) -> Result<RunSummary, String> {
    let snapshot = trainer.snapshot().map_err(|e| e.to_string())?;
    ply::write(&run.out.join("surfels.ply"), &snapshot.surfels).map_err(|e| e.to_string())?;
    let mut model = Model::new(ctx, &snapshot.surfels, snapshot.field.as_ref(), background)
        .map_err(|e| e.to_string())?;
    if !run.quiet {
        eprintln!("rendering {} evaluation views", views.test.len());
    }
    let (test_psnr, test_ssim, per_view) = evaluate_views(
        &mut model,
        &views.test,
        &views.test_images,
        background,
        Some(&run.out.join("test")),
    )?;
    if config.eval_every > 0 && iterations.is_multiple_of(config.eval_every) {
        let path = run.out.join(EVALUATION_LOG);
        append_evaluation(&path, iterations, train_seconds, test_psnr, test_ssim)?;
    }
    if views.train_images.iter().all(|i| i.has_mask)
        && views.test_images.iter().any(|i| !i.has_mask)
    {
        eprintln!(
            "warning: training targets are masked foregrounds but some evaluation views have no mask, so their \
             PSNR compares against the full image (background included); holdout=N evaluates on masked training cameras"
        );
    }
    let metrics = json!({
        "test_psnr": test_psnr,
        "test_ssim": test_ssim,
        "evaluated_on": views.evaluated_on,
        "views": views.test.len(),
        "timestamps": distinct_times(&views.test),
        "per_view": per_view,
        "iterations": iterations,
        "configured_iterations": config.warmup_iterations + config.iterations,
        "surfels": snapshot.surfels.len(),
        "train_seconds": train_seconds,
        "preset": config.preset,
        "device": ctx.info().name,
    });
    write_atomic(
        &run.out.join("metrics.json"),
        format!("{}\n", serde_json::to_string_pretty(&metrics).unwrap()).as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    if run.export_frames {
        let dir = run.out.join("frames");
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut list = Vec::new();
        for (k, &t) in times.iter().enumerate() {
            let s = model.surfels_at(t as f32).map_err(|e| e.to_string())?;
            let name = format!("frame_{k:04}.ply");
            ply::write(&dir.join(&name), &s).map_err(|e| e.to_string())?;
            list.push(json!({"file": name, "time": t}));
        }
        write_atomic(
            &dir.join("frames.json"),
            format!("{}\n", Value::Array(list)).as_bytes(),
        )
        .map_err(|e| e.to_string())?;
    }
    if !run.quiet {
        println!(
            "test PSNR {test_psnr:.2} dB, SSIM {test_ssim:.4} over {} views ({}); {} surfels; {} training; results in {}",
            views.test.len(),
            views.evaluated_on,
            snapshot.surfels.len(),
            crate::progress::format_duration(train_seconds),
            run.out.display()
        );
    }
    Ok(RunSummary {
        test_psnr,
        test_ssim,
        surfels: snapshot.surfels.len(),
        iterations,
        wall_seconds: train_seconds,
        interrupted: false,
    })
}
