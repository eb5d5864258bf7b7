//! Checkpoint files: a JSON header (run metadata, the field's shape, array
//! names and lengths) followed by little-endian f32 arrays. Written
//! atomically; reading checks every length and names the file and the array
//! that is wrong.
//!
//! Layout: `ST2DGS-CHECKPOINT\n`, u32 version, u64 header length, header
//! JSON, the arrays in header order, then (version 3) the FNV-1a 64 of all
//! the bytes before it, so that a changed value is found, not trained on.
use crate::deform::{FieldConfig, OpacityMode};
use crate::fsutil::{fnv1a64, write_atomic, FileError, FNV_START};
use crate::splat::{ColorModel, Surfels};
use crate::train::{AdamSnapshot, FieldSnapshot, Setting, SurfelArrays, TrainerSnapshot};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A checkpoint that cannot be written or read; each names the file.
#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path}: not a usable checkpoint: {problem}")]
    Unusable { path: PathBuf, problem: String },
    #[error("{path}: not written: {array}[{index}] is {value} (training diverged)")]
    Diverged {
        path: PathBuf,
        array: String,
        index: usize,
        value: f32,
    },
    #[error("{path}: cannot write the checkpoint ({source}); {}", if *.previous_intact { "the previous checkpoint there is intact" } else { "there was no checkpoint before" })]
    NotWritten {
        path: PathBuf,
        source: std::io::Error,
        previous_intact: bool,
    },
}

impl CheckpointError {
    fn unusable(path: &Path) -> impl Fn(String) -> Self + '_ {
        move |problem| Self::Unusable {
            path: path.into(),
            problem,
        }
    }
}

const MAGIC: &[u8] = b"ST2DGS-CHECKPOINT\n";
/// 2: the MLP layout pads each head's output bias to 4 floats; 3: a
/// checksum ends the file (version 2 files still load, unchecked).
const VERSION: u32 = 3;
const UNCHECKED_VERSION: u32 = 2;
const CHECKSUM_BYTES: usize = 8;

/// A trainer snapshot plus whatever the run keeps beside it (`meta`: stage,
/// sampler state, config ...).
pub struct Checkpoint {
    pub meta: Value,
    pub trainer: TrainerSnapshot,
}

impl Checkpoint {
    /// The background `meta` records (black when absent).
    pub fn background(&self) -> [f32; 3] {
        self.meta["background"]
            .as_array()
            .and_then(|a| {
                a.iter()
                    .map(|v| v.as_f64().map(|x| x as f32))
                    .collect::<Option<Vec<_>>>()
            })
            .filter(|v| v.len() == 3)
            .map(|v| [v[0], v[1], v[2]])
            .unwrap_or([0.0; 3])
    }
}

pub fn field_config_json(f: &FieldConfig) -> Value {
    json!({
        "channels": f.channels,
        "spatial_resolution": f.spatial_resolution,
        "multires": f.multires,
        "time_resolution": f.time_resolution,
        "width": f.width,
        "opacity_mode": f.opacity_mode.to_json(),
        "aabb_min": f.aabb.0,
        "aabb_max": f.aabb.1,
    })
}

/// The field's shape from a checkpoint header; the error says which entry is wrong.
fn field_config_from_json(v: &Value) -> Result<FieldConfig, String> {
    let u = |k: &str| {
        v.get(k)
            .and_then(Value::as_u64)
            .and_then(|x| u32::try_from(x).ok())
            .ok_or_else(|| format!("field.{k} is missing or not an integer"))
    };
    let vec3 = |k: &str| -> Result<[f32; 3], String> {
        match v.get(k).and_then(Value::as_array).map(|a| a.as_slice()) {
            Some([a, b, c]) => {
                let f = |x: &Value| x.as_f64().map(|x| x as f32);
                match (f(a), f(b), f(c)) {
                    (Some(a), Some(b), Some(c)) => Ok([a, b, c]),
                    _ => Err(format!("field.{k} must hold three numbers")),
                }
            }
            _ => Err(format!("field.{k} must hold three numbers")),
        }
    };
    let multires = v
        .get("multires")
        .and_then(Value::as_array)
        .ok_or("field.multires is missing")?
        .iter()
        .map(|x| {
            x.as_u64()
                .map(|x| x as u32)
                .ok_or("field.multires: integers")
        })
        .collect::<Result<Vec<u32>, _>>()?;
    let mode = v
        .get("opacity_mode")
        .map(OpacityMode::from_json)
        .ok_or("field.opacity_mode is missing")?
        .map_err(|e| format!("field.opacity_mode: {e}"))?;
    let config = FieldConfig {
        channels: u("channels")?,
        spatial_resolution: u("spatial_resolution")?,
        multires,
        time_resolution: u("time_resolution")?,
        width: u("width")?,
        opacity_mode: mode,
        aabb: (vec3("aabb_min")?, vec3("aabb_max")?),
    };
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

fn color_model_name(m: ColorModel) -> &'static str {
    match m {
        ColorModel::Sh => "sh",
        ColorModel::Rgb => "rgb",
    }
}

fn arrays(s: &TrainerSnapshot) -> Vec<(String, &[f32])> {
    let mut out: Vec<(String, &[f32])> = Vec::new();
    for (name, data, _) in s.surfels.arrays() {
        out.push((name.to_string(), data));
    }
    for (i, a) in s.adam.iter().enumerate() {
        out.push((format!("adam{i}.m1"), &a.m1));
        out.push((format!("adam{i}.m2"), &a.m2));
    }
    out.push(("stats".into(), &s.stats));
    if let Some(f) = &s.field {
        out.push(("field.planes".into(), &f.planes));
        out.push(("field.mlp".into(), &f.mlp));
        out.push(("field.adam_planes.m1".into(), &f.adam_planes.m1));
        out.push(("field.adam_planes.m2".into(), &f.adam_planes.m2));
        out.push(("field.adam_mlp.m1".into(), &f.adam_mlp.m1));
        out.push(("field.adam_mlp.m2".into(), &f.adam_mlp.m2));
    }
    out
}

/// Writes `checkpoint` to `path` atomically.
pub fn write(path: &Path, checkpoint: &Checkpoint) -> Result<(), CheckpointError> {
    let s = &checkpoint.trainer;
    let list = arrays(s);
    for (name, data) in &list {
        if let Some(index) = data.iter().position(|v| !v.is_finite()) {
            return Err(CheckpointError::Diverged {
                path: path.into(),
                array: name.clone(),
                index,
                value: data[index],
            });
        }
    }
    let header = json!({
        "meta": checkpoint.meta,
        "surfels": s.surfels.len(),
        "color_model": color_model_name(s.surfels.color_model),
        "iteration": s.iteration,
        "pair_capacity": s.pair_capacity,
        "adam_steps": s.adam.iter().map(|a| a.step).collect::<Vec<_>>(),
        "field": s.field.as_ref().map(|f| json!({
            "config": field_config_json(&f.config),
            "adam_steps": [f.adam_planes.step, f.adam_mlp.step],
        })),
        "arrays": list.iter().map(|(n, d)| json!([n, d.len()])).collect::<Vec<_>>(),
    });
    let header = header.to_string();
    let floats: usize = list.iter().map(|(_, d)| d.len()).sum();
    let mut bytes = Vec::with_capacity(MAGIC.len() + 12 + header.len() + 4 * floats);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&VERSION.to_le_bytes());
    bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for (_, data) in &list {
        for v in *data {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let checksum = fnv1a64(FNV_START, &bytes);
    bytes.extend_from_slice(&checksum.to_le_bytes());
    write_atomic(path, &bytes).map_err(|source| CheckpointError::NotWritten {
        path: path.into(),
        source,
        previous_intact: path.is_file(),
    })
}

/// The bytes the checksum covers (all of a version 2 file), after checking
/// the magic, the version and the checksum.
fn checked_body<'a>(
    file: &'a [u8],
    bad: &dyn Fn(String) -> CheckpointError,
) -> Result<&'a [u8], CheckpointError> {
    if !file.starts_with(MAGIC) {
        return Err(bad("wrong magic bytes".into()));
    }
    let version_at = MAGIC.len()..MAGIC.len() + 4;
    let version = file
        .get(version_at)
        .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
        .ok_or_else(|| bad(format!("truncated at byte {}", MAGIC.len())))?;
    match version {
        VERSION => {
            let body = file
                .len()
                .checked_sub(CHECKSUM_BYTES)
                .filter(|&n| n >= MAGIC.len() + 4);
            let body = body.ok_or_else(|| bad("truncated before its checksum".into()))?;
            let stored = u64::from_le_bytes(file[body..].try_into().unwrap());
            if fnv1a64(FNV_START, &file[..body]) != stored {
                return Err(bad(
                    "the checksum does not match: the file was changed or damaged after it was written"
                        .into(),
                ));
            }
            Ok(&file[..body])
        }
        UNCHECKED_VERSION => Ok(file),
        _ => Err(bad(format!(
            "version {version}, this build reads {UNCHECKED_VERSION} and {VERSION}"
        ))),
    }
}

/// The next `n` bytes at `at`, which moves past them.
fn take_bytes<'a>(
    bytes: &'a [u8],
    at: &mut usize,
    n: usize,
    bad: &dyn Fn(String) -> CheckpointError,
) -> Result<&'a [u8], CheckpointError> {
    let end = at.checked_add(n).filter(|&e| e <= bytes.len());
    let end = end.ok_or_else(|| bad(format!("truncated at byte {at}")))?;
    let s = &bytes[*at..end];
    *at = end;
    Ok(s)
}

/// The arrays the header lists, read from `at` to the end of `bytes`, every
/// value finite.
fn read_arrays(
    bytes: &[u8],
    mut at: usize,
    listed: &[Value],
    bad: &dyn Fn(String) -> CheckpointError,
) -> Result<Arrays, CheckpointError> {
    let mut data = std::collections::HashMap::new();
    for entry in listed {
        let (name, len) = match entry.as_array().map(|a| a.as_slice()) {
            Some([Value::String(n), l]) => (n.clone(), l.as_u64().unwrap_or(u64::MAX) as usize),
            _ => return Err(bad(format!("header.arrays entry {entry}"))),
        };
        let raw = take_bytes(bytes, &mut at, len.saturating_mul(4), bad)?;
        let values: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("array {name} holds a non-finite value at {i}")));
        }
        data.insert(name, values);
    }
    if at != bytes.len() {
        return Err(bad(format!(
            "{} bytes after the last array",
            bytes.len() - at
        )));
    }
    Ok(Arrays { data })
}

/// A checkpoint's arrays by name.
struct Arrays {
    data: std::collections::HashMap<String, Vec<f32>>,
}

impl Arrays {
    /// Array `name`, which must hold `len` floats.
    fn take(
        &mut self,
        name: &str,
        len: usize,
        bad: &dyn Fn(String) -> CheckpointError,
    ) -> Result<Vec<f32>, CheckpointError> {
        let v = self
            .data
            .remove(name)
            .ok_or_else(|| bad(format!("array {name} is missing")))?;
        if v.len() != len {
            return Err(bad(format!(
                "array {name} has {} floats, {len} expected",
                v.len()
            )));
        }
        Ok(v)
    }
}

/// The field's arrays and Adam state for its `config`.
fn field_snapshot(
    config: FieldConfig,
    steps: &[u64],
    arrays: &mut Arrays,
    bad: &dyn Fn(String) -> CheckpointError,
) -> Result<FieldSnapshot, CheckpointError> {
    let (planes, mlp) = (config.plane_floats(), config.mlp_layout().len);
    let mut get = |name: &str, len: usize| arrays.take(name, len, bad);
    Ok(FieldSnapshot {
        planes: get("field.planes", planes)?,
        mlp: get("field.mlp", mlp)?,
        adam_planes: AdamSnapshot {
            m1: get("field.adam_planes.m1", planes)?,
            m2: get("field.adam_planes.m2", planes)?,
            step: *steps.first().unwrap_or(&0),
        },
        adam_mlp: AdamSnapshot {
            m1: get("field.adam_mlp.m1", mlp)?,
            m2: get("field.adam_mlp.m2", mlp)?,
            step: *steps.get(1).unwrap_or(&0),
        },
        config,
    })
}

/// Reads a checkpoint written by `write`.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let file = std::fs::read(path).map_err(FileError::at(path))?;
    let bad = CheckpointError::unusable(path);
    let bytes = checked_body(&file, &bad)?;
    let mut at = MAGIC.len() + 4;
    let header_len =
        u64::from_le_bytes(take_bytes(bytes, &mut at, 8, &bad)?.try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(take_bytes(bytes, &mut at, header_len, &bad)?)
        .map_err(|e| bad(format!("header: {e}")))?;
    let count = header["surfels"]
        .as_u64()
        .ok_or_else(|| bad("header.surfels".into()))? as usize;
    let color_model = match header["color_model"].as_str() {
        Some("sh") => ColorModel::Sh,
        Some("rgb") => ColorModel::Rgb,
        _ => return Err(bad("header.color_model".into())),
    };
    let u64_list = |v: &Value, what: &str| -> Result<Vec<u64>, CheckpointError> {
        v.as_array()
            .and_then(|a| a.iter().map(Value::as_u64).collect::<Option<Vec<_>>>())
            .ok_or_else(|| bad(format!("header.{what}")))
    };
    let adam_steps = u64_list(&header["adam_steps"], "adam_steps")?;
    if adam_steps.len() != 5 {
        return Err(bad("header.adam_steps must hold 5 counts".into()));
    }
    let field = match &header["field"] {
        Value::Null => None,
        f => Some((
            field_config_from_json(&f["config"]).map_err(&bad)?,
            u64_list(&f["adam_steps"], "field.adam_steps")?,
        )),
    };
    let listed = header["arrays"]
        .as_array()
        .ok_or_else(|| bad("header.arrays".into()))?;
    let mut arrays = read_arrays(bytes, at, listed, &bad)?;
    let mut get = |name: &str, len: usize| arrays.take(name, len, &bad);
    let stride = color_model.stride();
    let surfels = Surfels {
        means: get("means", 3 * count)?,
        quats: get("quats", 4 * count)?,
        log_scales: get("log_scales", 2 * count)?,
        opacity_logits: get("opacity_logits", count)?,
        colors: get("colors", stride * count)?,
        color_model,
    };
    let per = SurfelArrays::from_array([3, 4, 2, 1, stride]);
    let mut i = 0;
    let adam = per.try_map(|&per| {
        let moments = AdamSnapshot {
            m1: get(&format!("adam{i}.m1"), per * count)?,
            m2: get(&format!("adam{i}.m2"), per * count)?,
            step: adam_steps[i],
        };
        i += 1;
        Ok::<_, CheckpointError>(moments)
    })?;
    let stats = get("stats", crate::splat::STATS_FLOATS * count)?;
    let field = match field {
        None => None,
        Some((config, steps)) => Some(field_snapshot(config, &steps, &mut arrays, &bad)?),
    };
    Ok(Checkpoint {
        meta: header["meta"].clone(),
        trainer: TrainerSnapshot {
            surfels,
            adam,
            stats,
            field,
            iteration: header["iteration"]
                .as_u64()
                .ok_or_else(|| bad("header.iteration".into()))?,
            pair_capacity: header["pair_capacity"]
                .as_u64()
                .ok_or_else(|| bad("header.pair_capacity".into()))?
                as usize,
        },
    })
}
