//! The C ABI (include/st2dgs.h): opaque handles with create/destroy, a
//! status code from every call and the message in `st2dgs_last_error`.
//! Panics are caught at the boundary; null or wrong-size arguments are
//! errors. tests/c_api.rs checks the header against this file.
#![allow(clippy::missing_safety_doc)]
use crate::camera::Camera;
use crate::data::{self, Capture, DataError, Split, TargetImage, View};
use crate::gpu::{Context, ContextOptions};
use crate::mesh::TriMesh;
use crate::mesh::{mesh_at, FusionSettings, MAX_RESOLUTION};
use crate::model::Model;
use crate::run::checkpoint;
use crate::train::{ConfigError, InitError, TrainConfig, TrainError, TrainerSnapshot};
use crate::train::{Session, SessionData, Start};
use std::cell::{RefCell, UnsafeCell};
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

pub const ST2DGS_OK: c_int = 0;
pub const ST2DGS_INVALID_ARGUMENT: c_int = 1;
pub const ST2DGS_IO: c_int = 2;
pub const ST2DGS_DEVICE: c_int = 3;
pub const ST2DGS_CANCELLED: c_int = 4;
pub const ST2DGS_INTERNAL: c_int = 5;
pub const ST2DGS_CONFIG: c_int = 6;
pub const ST2DGS_DATA: c_int = 7;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

struct Failure(c_int, String);

type Outcome = Result<(), Failure>;

fn invalid(message: impl std::fmt::Display) -> Failure {
    Failure(ST2DGS_INVALID_ARGUMENT, message.to_string())
}

fn io(message: impl std::fmt::Display) -> Failure {
    Failure(ST2DGS_IO, message.to_string())
}

fn device(message: impl std::fmt::Display) -> Failure {
    Failure(ST2DGS_DEVICE, message.to_string())
}

impl From<DataError> for Failure {
    /// Files that cannot be read are I/O; files that read but do not make a
    /// dataset are data.
    fn from(e: DataError) -> Self {
        let code = match e {
            DataError::File(_) => ST2DGS_IO,
            _ => ST2DGS_DATA,
        };
        Failure(code, e.to_string())
    }
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure(ST2DGS_CONFIG, e.to_string())
    }
}

impl From<TrainError> for Failure {
    /// The one mapping of what stops training to a status: the config, the
    /// data (its initialisation included), or the device.
    fn from(e: TrainError) -> Self {
        let message = e.to_string();
        let mut cause = &e;
        while let TrainError::Step { source, .. } = cause {
            cause = source;
        }
        let code = match cause {
            TrainError::Config(_) | TrainError::Field(_) | TrainError::NoSuchWarmupFrame { .. } => {
                ST2DGS_CONFIG
            }
            TrainError::Data(DataError::File(_))
            | TrainError::Init(InitError::Data(DataError::File(_))) => ST2DGS_IO,
            TrainError::Data(_) | TrainError::Init(_) | TrainError::NoImages => ST2DGS_DATA,
            TrainError::Finished => ST2DGS_INVALID_ARGUMENT,
            TrainError::Gpu(_)
            | TrainError::TooLargeForDevice { .. }
            | TrainError::Diverged { .. }
            | TrainError::Step { .. } => ST2DGS_DEVICE,
        };
        Failure(code, message)
    }
}

/// Frees a handle its create function returned (NULL is a no-op).
unsafe fn destroy<T>(handle: *mut T) {
    if !handle.is_null() {
        drop(Box::from_raw(handle));
    }
}

/// Runs `body`, records its error (or a caught panic) and returns the status.
fn guard(body: impl FnOnce() -> Outcome) -> c_int {
    let (code, message) = match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => (ST2DGS_OK, String::new()),
        Ok(Err(Failure(code, message))) => (code, message),
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            (ST2DGS_INTERNAL, format!("internal error: {what}"))
        }
    };
    LAST_ERROR.with(|e| {
        *e.borrow_mut() = CString::new(message.replace('\0', " ")).unwrap_or_default();
    });
    code
}

unsafe fn text<'a>(p: *const c_char, what: &str) -> Result<&'a str, Failure> {
    if p.is_null() {
        return Err(invalid(format!("{what} is NULL")));
    }
    CStr::from_ptr(p)
        .to_str()
        .map_err(|_| invalid(format!("{what} is not UTF-8")))
}

unsafe fn handle<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Failure> {
    p.as_mut().ok_or_else(|| invalid(format!("{what} is NULL")))
}

unsafe fn out<T>(p: *mut *mut T, value: T, what: &str) -> Outcome {
    if p.is_null() {
        return Err(invalid(format!("{what} (the output pointer) is NULL")));
    }
    *p = Box::into_raw(Box::new(value));
    Ok(())
}

/// A pinhole camera, OpenCV axes; world_to_camera is row-major 4x4.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct St2dgsCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub world_to_camera: [f64; 16],
}

impl St2dgsCamera {
    fn to_camera(self) -> Result<Camera, Failure> {
        let m = self.world_to_camera;
        let cam = Camera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            world_to_camera: glam::DMat4::from_cols_array(&m).transpose(),
        };
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(invalid(format!(
                "camera size {}x{}",
                self.width, self.height
            )));
        }
        data::check_camera(&cam, std::path::Path::new("<camera>"), "camera")
            .map_err(|e| invalid(e.to_string()))?;
        Ok(cam)
    }

    fn from_camera(c: &Camera) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            world_to_camera: c.world_to_camera.transpose().to_cols_array(),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct St2dgsProgress {
    pub iteration: u64,
    pub total: u64,
    pub loss: f64,
    pub psnr: f64,
    pub surfels: u64,
}

/// Return non-zero to cancel.
pub type St2dgsProgressFn =
    Option<unsafe extern "C" fn(*mut c_void, *const St2dgsProgress) -> c_int>;

pub struct St2dgsContext {
    ctx: Context,
}

pub struct St2dgsDataset {
    ctx: Context,
    views: Vec<View>,
    images: Vec<TargetImage>,
    /// Known for a dataset folder; in-memory views decide it from their times.
    capture: Option<Capture>,
    dir: Option<PathBuf>,
}

/// A trainer handle. `st2dgs_trainer_cancel` may run on another thread
/// while a call holds the handle, so no call forms a `&mut` to the whole
/// handle: cancel touches only the flag, the other calls reach the session
/// through the cell (the header's contract keeps them from overlapping).
pub struct St2dgsTrainer {
    /// A pending cancel: kept until a step sees it.
    cancel: AtomicBool,
    inner: UnsafeCell<TrainerState>,
}

struct TrainerState {
    ctx: Context,
    session: Session,
}

/// The trainer behind `p`: its cancel flag and its state.
unsafe fn trainer<'a>(
    p: *mut St2dgsTrainer,
) -> Result<(&'a AtomicBool, &'a mut TrainerState), Failure> {
    let t = p.as_ref().ok_or_else(|| invalid("trainer is NULL"))?;
    Ok((&t.cancel, &mut *t.inner.get()))
}

pub struct St2dgsModel {
    ctx: Context,
    model: Model,
    snapshot: TrainerSnapshot,
    background: [f32; 3],
}

pub struct St2dgsMesh {
    positions: Vec<f32>,
    triangles: Vec<u32>,
}

#[no_mangle]
pub extern "C" fn st2dgs_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_context_create(
    device_name: *const c_char,
    validation: c_int,
    out_context: *mut *mut St2dgsContext,
) -> c_int {
    guard(|| {
        let mut options = ContextOptions::from_env();
        if !device_name.is_null() {
            options.device = Some(text(device_name, "device")?.to_string());
        }
        options.validation |= validation != 0;
        let ctx = Context::new(&options).map_err(|e| device(e.to_string()))?;
        out(out_context, St2dgsContext { ctx }, "out_context")
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_context_destroy(context: *mut St2dgsContext) {
    destroy(context);
}

impl St2dgsContext {
    /// The training views of the dataset in `dir`, images at most `max_side`
    /// pixels on a side (0: native).
    fn dataset(&self, dir: PathBuf, max_side: u32) -> Result<St2dgsDataset, Failure> {
        let (views, images, capture) = load_training_views(&dir, max_side)?;
        Ok(St2dgsDataset {
            ctx: self.ctx.clone(),
            views,
            images,
            capture: Some(capture),
            dir: Some(dir),
        })
    }
}

fn load_training_views(
    dir: &std::path::Path,
    max_side: u32,
) -> Result<(Vec<View>, Vec<TargetImage>, Capture), Failure> {
    if max_side != 0 && max_side < 16 {
        return Err(invalid(format!(
            "max_side {max_side}: 0 (native resolution) or at least 16 pixels"
        )));
    }
    let capture = data::detect(dir)?;
    let mut views = data::load_views(dir, Split::Train)?;
    data::limit_side(&mut views, max_side);
    let images = data::load_images(&views)?;
    Ok((views, images, capture))
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_open(
    context: *mut St2dgsContext,
    path: *const c_char,
    max_side: u32,
    out_dataset: *mut *mut St2dgsDataset,
) -> c_int {
    guard(|| {
        let c = handle(context, "context")?;
        let dir = PathBuf::from(text(path, "path")?);
        out(out_dataset, c.dataset(dir, max_side)?, "out_dataset")
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_builtin(
    context: *mut St2dgsContext,
    folder: *const c_char,
    out_dataset: *mut *mut St2dgsDataset,
) -> c_int {
    guard(|| {
        let c = handle(context, "context")?;
        let dir = PathBuf::from(text(folder, "folder")?);
        if !dir.join("train_meta.json").exists() {
            let options = crate::synth::SynthOptions {
                format: crate::synth::Format::Panoptic,
                width: 64,
                height: 48,
                frames: 4,
                cameras: 8,
                test_views: 2,
                gt_points: 2000,
                ..crate::synth::SynthOptions::default()
            };
            crate::synth::write_dataset(&dir, &options, &mut |_| {})
                .map_err(|e| io(e.to_string()))?;
        }
        out(out_dataset, c.dataset(dir, 0)?, "out_dataset")
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_create(
    context: *mut St2dgsContext,
    out_dataset: *mut *mut St2dgsDataset,
) -> c_int {
    guard(|| {
        let c = handle(context, "context")?;
        let dataset = St2dgsDataset {
            ctx: c.ctx.clone(),
            views: Vec::new(),
            images: Vec::new(),
            capture: None,
            dir: None,
        };
        out(out_dataset, dataset, "out_dataset")
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_add_view(
    dataset: *mut St2dgsDataset,
    camera: *const St2dgsCamera,
    time: f32,
    rgba: *const u8,
    rgba_len: usize,
    has_mask: c_int,
) -> c_int {
    guard(|| {
        let d = handle(dataset, "dataset")?;
        if d.dir.is_some() {
            return Err(invalid(
                "views can be added to datasets made by st2dgs_dataset_create only",
            ));
        }
        let cam = camera
            .as_ref()
            .ok_or_else(|| invalid("camera is NULL"))?
            .to_camera()?;
        if !(0.0..=1.0).contains(&time) {
            return Err(invalid(format!("time {time} is outside [0, 1]")));
        }
        let need = 4 * cam.width as usize * cam.height as usize;
        if rgba.is_null() {
            return Err(invalid("rgba is NULL"));
        }
        if rgba_len != need {
            return Err(invalid(format!(
                "rgba holds {rgba_len} bytes, a {}x{} RGBA8 image has {need}",
                cam.width, cam.height
            )));
        }
        let pixels = std::slice::from_raw_parts(rgba, rgba_len).to_vec();
        d.images.push(TargetImage {
            width: cam.width,
            height: cam.height,
            rgba: pixels,
            has_mask: has_mask != 0,
        });
        let file_size = (cam.width, cam.height);
        d.views.push(View {
            camera: cam,
            time: time as f64,
            image: PathBuf::from(format!("<memory view {}>", d.views.len())),
            mask: None,
            camera_id: d.views.len(),
            file_size,
            lens: None,
        });
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_view_count(
    dataset: *mut St2dgsDataset,
    out_count: *mut u32,
) -> c_int {
    guard(|| {
        let d = handle(dataset, "dataset")?;
        *out_count
            .as_mut()
            .ok_or_else(|| invalid("out_count is NULL"))? = d.views.len() as u32;
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_camera(
    dataset: *mut St2dgsDataset,
    index: u32,
    out_camera: *mut St2dgsCamera,
) -> c_int {
    guard(|| {
        let d = handle(dataset, "dataset")?;
        let v = d
            .views
            .get(index as usize)
            .ok_or_else(|| invalid(format!("view {index}: the dataset has {}", d.views.len())))?;
        *out_camera
            .as_mut()
            .ok_or_else(|| invalid("out_camera is NULL"))? = St2dgsCamera::from_camera(&v.camera);
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_dataset_destroy(dataset: *mut St2dgsDataset) {
    destroy(dataset);
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_create(
    dataset: *mut St2dgsDataset,
    config_json: *const c_char,
    out_trainer: *mut *mut St2dgsTrainer,
) -> c_int {
    guard(|| {
        let d = handle(dataset, "dataset")?;
        if d.views.is_empty() {
            return Err(invalid("the dataset has no views"));
        }
        let capture = d.capture.unwrap_or_else(|| Capture::of_views(&d.views));
        let default_preset = if d.ctx.info().is_gpu() {
            "paper"
        } else {
            "quick"
        };
        let config = if config_json.is_null() || text(config_json, "config_json")?.trim().is_empty()
        {
            TrainConfig::preset(default_preset, capture)?
        } else {
            let s = text(config_json, "config_json")?;
            let value: serde_json::Value = serde_json::from_str(s)
                .map_err(|e| Failure(ST2DGS_CONFIG, format!("config_json: not valid JSON: {e}")))?;
            TrainConfig::from_json(&value, default_preset, capture, "config_json")?
        };
        let data = SessionData {
            config: &config,
            background: config.background_colour(capture),
            capture,
            views: d.views.clone(),
            images: d.images.clone(),
        };
        let dir = d.dir.as_deref();
        let session = Session::start(&d.ctx, data, Start::New { dir })?;
        let trainer = St2dgsTrainer {
            cancel: AtomicBool::new(false),
            inner: UnsafeCell::new(TrainerState {
                ctx: d.ctx.clone(),
                session,
            }),
        };
        out(out_trainer, trainer, "out_trainer")
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_step(
    trainer: *mut St2dgsTrainer,
    iterations: u32,
    progress: St2dgsProgressFn,
    user_data: *mut c_void,
) -> c_int {
    guard(|| {
        let (cancel, t) = self::trainer(trainer)?;
        let cancelled = |done: u64| {
            Failure(
                ST2DGS_CANCELLED,
                format!("cancelled after iteration {done}"),
            )
        };
        for _ in 0..iterations {
            if t.session.finished() {
                break;
            }
            if cancel.swap(false, Ordering::SeqCst) {
                return Err(cancelled(t.session.iteration()));
            }
            let step = t.session.step()?;
            if let Some(callback) = progress {
                let p = St2dgsProgress {
                    iteration: step.iteration,
                    total: t.session.total(),
                    loss: step.log.loss,
                    psnr: step.log.psnr,
                    surfels: step.log.surfels as u64,
                };
                if callback(user_data, &p) != 0 {
                    return Err(cancelled(step.iteration));
                }
            }
        }
        Ok(())
    })
}

/// Safe from any thread, while `st2dgs_trainer_step` runs on another or
/// before it: the step stops at its next iteration.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_cancel(trainer: *mut St2dgsTrainer) -> c_int {
    guard(|| {
        let t = trainer.as_ref().ok_or_else(|| invalid("trainer is NULL"))?;
        t.cancel.store(true, Ordering::SeqCst);
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_progress(
    trainer: *mut St2dgsTrainer,
    out_done: *mut u64,
    out_total: *mut u64,
) -> c_int {
    guard(|| {
        let (_, t) = self::trainer(trainer)?;
        *out_done
            .as_mut()
            .ok_or_else(|| invalid("out_done is NULL"))? = t.session.iteration();
        *out_total
            .as_mut()
            .ok_or_else(|| invalid("out_total is NULL"))? = t.session.total();
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_model(
    trainer: *mut St2dgsTrainer,
    out_model: *mut *mut St2dgsModel,
) -> c_int {
    guard(|| {
        let (_, t) = self::trainer(trainer)?;
        let snapshot = t.session.snapshot().map_err(|e| device(e.to_string()))?;
        let background = t.session.background();
        let model = snapshot
            .model(&t.ctx, background)
            .map_err(|e| device(e.to_string()))?;
        out(
            out_model,
            St2dgsModel {
                ctx: t.ctx.clone(),
                model,
                snapshot,
                background,
            },
            "out_model",
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_trainer_destroy(trainer: *mut St2dgsTrainer) {
    destroy(trainer);
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_save(model: *mut St2dgsModel, path: *const c_char) -> c_int {
    guard(|| {
        let m = handle(model, "model")?;
        let path = PathBuf::from(text(path, "path")?);
        let meta = serde_json::json!({ "background": m.background });
        checkpoint::write(
            &path,
            &checkpoint::Checkpoint {
                meta,
                trainer: m.snapshot.clone(),
            },
        )
        .map_err(io)
    })
}

/// Loads a model file written by st2dgs_model_save or a run's checkpoint.bin.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_load(
    context: *mut St2dgsContext,
    path: *const c_char,
    out_model: *mut *mut St2dgsModel,
) -> c_int {
    guard(|| {
        let c = handle(context, "context")?;
        let path = PathBuf::from(text(path, "path")?);
        let ck = checkpoint::read(&path).map_err(io)?;
        let background = ck.background();
        let model = ck
            .trainer
            .model(&c.ctx, background)
            .map_err(|e| device(e.to_string()))?;
        out(
            out_model,
            St2dgsModel {
                ctx: c.ctx.clone(),
                model,
                snapshot: ck.trainer,
                background,
            },
            "out_model",
        )
    })
}

/// Renders RGBA (f32, interleaved, alpha = coverage) into `rgba`, which
/// must hold exactly 4 x width x height floats.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_render(
    model: *mut St2dgsModel,
    camera: *const St2dgsCamera,
    time: f32,
    rgba: *mut f32,
    rgba_len: usize,
) -> c_int {
    guard(|| {
        let m = handle(model, "model")?;
        let cam = camera
            .as_ref()
            .ok_or_else(|| invalid("camera is NULL"))?
            .to_camera()?;
        if !(0.0..=1.0).contains(&time) {
            return Err(invalid(format!("time {time} is outside [0, 1]")));
        }
        let n = cam.width as usize * cam.height as usize;
        if rgba.is_null() {
            return Err(invalid("rgba is NULL"));
        }
        if rgba_len != 4 * n {
            return Err(invalid(format!(
                "rgba holds {rgba_len} floats, a {}x{} RGBA image needs {}",
                cam.width,
                cam.height,
                4 * n
            )));
        }
        let maps = m
            .model
            .render(&cam, time)
            .map_err(|e| device(e.to_string()))?;
        let dst = std::slice::from_raw_parts_mut(rgba, rgba_len);
        for p in 0..n {
            for c in 0..4 {
                dst[4 * p + c] = maps[c * n + p];
            }
        }
        Ok(())
    })
}

/// Fuses the dataset's cameras (and interpolated views) rendered at `time`
/// into a mesh with `resolution` voxels along the longest side (0: a voxel
/// of half the views' pixel footprint, as `mesh --resolution auto`).
#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_mesh(
    model: *mut St2dgsModel,
    dataset: *mut St2dgsDataset,
    time: f32,
    resolution: u32,
    out_mesh: *mut *mut St2dgsMesh,
) -> c_int {
    guard(|| {
        let m = handle(model, "model")?;
        let d = handle(dataset, "dataset")?;
        if resolution != 0 && !(8..=MAX_RESOLUTION).contains(&resolution) {
            return Err(invalid(format!(
                "resolution {resolution}: 0 (automatic) or 8..={MAX_RESOLUTION}"
            )));
        }
        if !(0.0..=1.0).contains(&time) {
            return Err(invalid(format!("time {time} is outside [0, 1]")));
        }
        let cams: Vec<Camera> = d.views.iter().map(|v| v.camera.clone()).collect();
        if cams.is_empty() {
            return Err(invalid("the dataset has no cameras"));
        }
        let settings = FusionSettings {
            resolution: (resolution != 0).then_some(resolution),
            ..FusionSettings::default()
        };
        let cameras = settings.cameras(&cams);
        let (mesh, _): (TriMesh, _) =
            mesh_at(&m.ctx, &mut m.model, &cameras, time, &settings, || {}).map_err(device)?;
        out(
            out_mesh,
            St2dgsMesh {
                positions: mesh.positions.iter().flatten().copied().collect(),
                triangles: mesh.triangles.iter().flatten().copied().collect(),
            },
            "out_mesh",
        )
    })
}

/// Borrowed until st2dgs_mesh_destroy: 3 floats per vertex.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_mesh_vertices(
    mesh: *mut St2dgsMesh,
    out_xyz: *mut *const f32,
    out_count: *mut usize,
) -> c_int {
    guard(|| {
        let m = handle(mesh, "mesh")?;
        *out_xyz.as_mut().ok_or_else(|| invalid("out_xyz is NULL"))? = m.positions.as_ptr();
        *out_count
            .as_mut()
            .ok_or_else(|| invalid("out_count is NULL"))? = m.positions.len() / 3;
        Ok(())
    })
}

/// Borrowed until st2dgs_mesh_destroy: 3 vertex indices per triangle.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_mesh_triangles(
    mesh: *mut St2dgsMesh,
    out_indices: *mut *const u32,
    out_count: *mut usize,
) -> c_int {
    guard(|| {
        let m = handle(mesh, "mesh")?;
        *out_indices
            .as_mut()
            .ok_or_else(|| invalid("out_indices is NULL"))? = m.triangles.as_ptr();
        *out_count
            .as_mut()
            .ok_or_else(|| invalid("out_count is NULL"))? = m.triangles.len() / 3;
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_mesh_destroy(mesh: *mut St2dgsMesh) {
    destroy(mesh);
}

/// Writes the surfels deformed to `time` as a 2DGS PLY.
#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_export_ply(
    model: *mut St2dgsModel,
    time: f32,
    path: *const c_char,
) -> c_int {
    guard(|| {
        let m = handle(model, "model")?;
        let path = PathBuf::from(text(path, "path")?);
        if !(0.0..=1.0).contains(&time) {
            return Err(invalid(format!("time {time} is outside [0, 1]")));
        }
        let s = m
            .model
            .surfels_at(time)
            .map_err(|e| device(e.to_string()))?;
        crate::splat::ply::write(&path, &s).map_err(|e| io(e.to_string()))
    })
}

#[no_mangle]
pub unsafe extern "C" fn st2dgs_model_destroy(model: *mut St2dgsModel) {
    destroy(model);
}
