//! `st2dgs-vk mesh` and `st2dgs-vk eval` on a training run folder.
use super::chamfer::{chamfer, Chamfer};
use super::decimate::decimate;
use super::extract::extract;
use super::{TriMesh, TsdfVolume};
use crate::camera::Camera;
use crate::data::{self, Format, Split, View};
use crate::fsutil::write_atomic;
use crate::gpu::{Context, Recorder};
use crate::model::Model;
use crate::progress::Progress;
use crate::render::DepthKind;
use crate::rng::Pcg32;
use crate::splat::Surfels;
use crate::train::run::{distinct_times, evaluate_views, load_views, rig_centre_and_up};
use crate::train::TrainConfig;
use glam::{DMat3, DMat4, DQuat, DVec3};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct MeshRun {
    pub run: PathBuf,
    /// The run's dataset at a new place (default: where it trained).
    pub data: Option<PathBuf>,
    /// Times in [0, 1]; `None`: every training timestamp.
    pub times: Option<Vec<f64>>,
    /// Voxels along the longest side of the surfels' box.
    pub resolution: u32,
    /// Truncation in voxels.
    pub trunc_voxels: f32,
    /// Two interpolated views between each pair of neighbouring cameras.
    pub pseudo_views: bool,
    /// Training cameras used at most (evenly spread around the rig).
    pub max_cameras: usize,
    /// Keep this many largest connected components (0: all).
    pub keep_components: usize,
    /// Simplification tolerance in voxels (0: none).
    pub simplify_voxels: f32,
    pub depth: DepthKind,
    /// Output folder (default RUN/meshes).
    pub out: Option<PathBuf>,
    pub quiet: bool,
}

impl MeshRun {
    pub fn new(run: &Path) -> Self {
        Self {
            run: run.to_path_buf(),
            data: None,
            times: None,
            resolution: 256,
            trunc_voxels: 5.0,
            pseudo_views: true,
            max_cameras: 60,
            keep_components: 50,
            simplify_voxels: 0.25,
            depth: DepthKind::Median,
            out: None,
            quiet: false,
        }
    }
}

/// A run's model, config and dataset, as saved in its checkpoint.
struct RunInfo {
    model: Model,
    config: TrainConfig,
    data: PathBuf,
    format: Format,
}

/// `data`: the run's dataset at a new place (default: where it trained).
fn open_run(ctx: &Context, dir: &Path, data: Option<&Path>) -> Result<RunInfo, String> {
    let (model, meta) = Model::load_run(ctx, dir)?;
    let checkpoint = dir.join(crate::train::run::CHECKPOINT);
    let data = crate::train::run::run_dataset(&meta, &checkpoint, data, "--data")?;
    let format = data::detect_format(&data).map_err(|e| e.to_string())?;
    let config = TrainConfig::from_json(&meta["config"], "quick", format, "checkpoint")?;
    Ok(RunInfo {
        model,
        config,
        data,
        format,
    })
}

/// The training cameras the run saw (scaled as in training), one per pose.
fn training_cameras(info: &RunInfo) -> Result<(Vec<Camera>, Vec<View>), String> {
    let mut views = data::load_views(&info.data, Split::Train).map_err(|e| e.to_string())?;
    data::limit_side(&mut views, info.config.max_side);
    let mut cams: Vec<Camera> = Vec::new();
    if info.format == Format::DNerf {
        cams = views.iter().map(|v| v.camera.clone()).collect();
    } else {
        let mut seen = Vec::new();
        for v in &views {
            if !seen.contains(&v.camera_id) {
                seen.push(v.camera_id);
                cams.push(v.camera.clone());
            }
        }
    }
    Ok((cams, views))
}

/// Cameras ordered by angle around the rig's up axis, at most `max`, each
/// neighbouring pair (cyclically) with two interpolated views between.
pub fn fusion_cameras(cams: &[Camera], max: usize, pseudo: bool) -> Vec<Camera> {
    let (centre, up) = rig_centre_and_up(cams);
    let (centre, up) = (DVec3::from_array(centre), DVec3::from_array(up));
    let x = up.any_orthonormal_vector();
    let y = up.cross(x);
    let mut order: Vec<(f64, usize)> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let d = c.centre() - centre;
            (d.dot(y).atan2(d.dot(x)), i)
        })
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let step = (order.len() as f64 / max.max(1) as f64).max(1.0);
    let chosen: Vec<&Camera> = (0..order.len().min(max.max(1)))
        .map(|k| &cams[order[(k as f64 * step) as usize].1])
        .collect();
    let mut out = Vec::new();
    for (k, a) in chosen.iter().enumerate() {
        out.push((*a).clone());
        if pseudo && chosen.len() > 1 {
            let b = chosen[(k + 1) % chosen.len()];
            for t in [1.0 / 3.0, 2.0 / 3.0] {
                out.push(interpolate(a, b, t));
            }
        }
    }
    out
}

/// A camera between `a` and `b`: centre and rotation interpolated, a's intrinsics.
fn interpolate(a: &Camera, b: &Camera, t: f64) -> Camera {
    let (ra, rb) = (a.camera_to_world(), b.camera_to_world());
    let qa = DQuat::from_mat3(&DMat3::from_mat4(ra));
    let qb = DQuat::from_mat3(&DMat3::from_mat4(rb));
    let q = qa.slerp(qb, t);
    let c = a.centre().lerp(b.centre(), t);
    let c2w = DMat4::from_rotation_translation(q, c);
    Camera {
        world_to_camera: c2w.inverse(),
        ..a.clone()
    }
}

/// The box to fuse over: the centres of the surfels that show (opacity >
/// 0.05), padded by three times their largest scale and two voxels.
fn fusion_box(s: &Surfels, resolution: u32) -> Option<([f32; 3], [f32; 3], f32)> {
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    let mut pad = 0.0f32;
    let mut any = false;
    for i in 0..s.len() {
        let o = 1.0 / (1.0 + (-s.opacity_logits[i]).exp());
        if o < 0.05 {
            continue;
        }
        any = true;
        for a in 0..3 {
            lo[a] = lo[a].min(s.means[3 * i + a]);
            hi[a] = hi[a].max(s.means[3 * i + a]);
        }
        pad = pad.max(3.0 * s.log_scales[2 * i].max(s.log_scales[2 * i + 1]).exp());
    }
    if !any {
        return None;
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let pad = pad.min(0.1 * extent);
    let side = extent + 2.0 * pad;
    let voxel = side / resolution as f32;
    let pad = pad + 2.0 * voxel;
    Some((
        [0, 1, 2].map(|a| lo[a] - pad),
        [0, 1, 2].map(|a| hi[a] + pad),
        voxel,
    ))
}

/// Seconds of each part of meshing one timestamp.
#[derive(Clone, Copy, Debug, Default)]
pub struct MeshSeconds {
    /// Rendering the views and fusing them into the TSDF (GPU), downloading it.
    pub fuse: f64,
    /// Marching cubes and the connected components (CPU).
    pub extract: f64,
    /// Quadric simplification (CPU).
    pub simplify: f64,
}

/// Fuses `cameras` rendered by `model` at `time` and extracts the surface.
pub fn mesh_at(
    ctx: &Context,
    model: &mut Model,
    cameras: &[Camera],
    time: f32,
    job: &MeshRun,
    mut on_view: impl FnMut(),
) -> Result<(TriMesh, MeshSeconds), String> {
    let start = std::time::Instant::now();
    let surfels = model.surfels_at(time).map_err(|e| e.to_string())?;
    let Some((lo, hi, voxel)) = fusion_box(&surfels, job.resolution) else {
        return Ok((TriMesh::default(), MeshSeconds::default()));
    };
    let volume =
        TsdfVolume::new(ctx, lo, hi, voxel, job.trunc_voxels * voxel).map_err(|e| e.to_string())?;
    let mut rec = Recorder::new(ctx).map_err(|e| e.to_string())?;
    for cam in cameras {
        let maps = model.render_on_gpu(cam, time).map_err(|e| e.to_string())?;
        volume
            .record_integrate(&mut rec, maps, cam, job.depth)
            .map_err(|e| e.to_string())?;
        rec.submit().map_err(|e| e.to_string())?;
        on_view();
    }
    let grid = volume.download().map_err(|e| e.to_string())?;
    let fused = std::time::Instant::now();
    let mesh = extract(&grid).keep_largest_components(job.keep_components);
    let extracted = std::time::Instant::now();
    let mesh = if job.simplify_voxels > 0.0 {
        decimate(&mesh, job.simplify_voxels * voxel)
    } else {
        mesh
    };
    let seconds = MeshSeconds {
        fuse: (fused - start).as_secs_f64(),
        extract: (extracted - fused).as_secs_f64(),
        simplify: extracted.elapsed().as_secs_f64(),
    };
    Ok((mesh, seconds))
}

pub fn mesh(ctx: &Context, job: &MeshRun) -> Result<Vec<PathBuf>, String> {
    if job.resolution < 8 || job.resolution > 1024 {
        return Err(format!("--resolution {}: 8..=1024", job.resolution));
    }
    let mut info = open_run(ctx, &job.run, job.data.as_deref())?;
    let (cams, views) = training_cameras(&info)?;
    let times = match &job.times {
        Some(t) => t.clone(),
        None => distinct_times(&views),
    };
    if let Some(t) = times.iter().find(|t| !(0.0..=1.0).contains(*t)) {
        return Err(format!("--times: {t} is outside [0, 1]"));
    }
    let cameras = fusion_cameras(&cams, job.max_cameras, job.pseudo_views);
    let out = job.out.clone().unwrap_or_else(|| job.run.join("meshes"));
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    if !job.quiet {
        eprintln!(
            "meshing {} timestamps from {} views each ({} cameras{}), {} voxels on the longest side",
            times.len(),
            cameras.len(),
            cams.len().min(job.max_cameras),
            if job.pseudo_views { " + pseudo views" } else { "" },
            job.resolution
        );
    }
    let mut progress = Progress::new((times.len() * cameras.len()) as u64, 0);
    let mut done = 0u64;
    let mut list = Vec::new();
    let mut written = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        let start = std::time::Instant::now();
        let (mesh, parts) = mesh_at(ctx, &mut info.model, &cameras, t as f32, job, || {
            done += 1;
            if !job.quiet {
                progress.update(done, &format!("frame {}/{}", k + 1, times.len()));
            }
        })?;
        let name = format!("frame_{k:04}.ply");
        mesh.write_ply(&out.join(&name))?;
        list.push(json!({
            "file": name, "time": t, "vertices": mesh.positions.len(),
            "triangles": mesh.triangles.len(), "seconds": start.elapsed().as_secs_f64(),
            "fuse_seconds": parts.fuse, "extract_seconds": parts.extract,
            "simplify_seconds": parts.simplify,
        }));
        written.push(out.join(&name));
    }
    progress.finish();
    write_atomic(
        &out.join("meshes.json"),
        format!(
            "{}\n",
            serde_json::to_string_pretty(&Value::Array(list)).unwrap()
        )
        .as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    if !job.quiet {
        println!("wrote {} meshes to {}", written.len(), out.display());
    }
    Ok(written)
}

#[derive(Clone, Debug)]
pub struct EvalRun {
    pub run: PathBuf,
    /// The run's dataset at a new place (default: where it trained).
    pub data: Option<PathBuf>,
    /// Per-frame meshes (meshes.json); default RUN/meshes.
    pub meshes: Option<PathBuf>,
    /// Ground truth: gt/frames.json with point clouds; default the dataset's gt/.
    pub gt: Option<PathBuf>,
    /// Points sampled on each mesh.
    pub points: usize,
    /// Millimetres per scene unit (adds mm figures).
    pub mm_per_unit: Option<f64>,
    pub quiet: bool,
}

/// Geometry of one frame.
#[derive(Clone, Debug)]
pub struct FrameGeometry {
    pub time: f64,
    pub chamfer: Chamfer,
}

pub struct EvalReport {
    pub psnr: f64,
    pub ssim: f64,
    pub frames: Vec<FrameGeometry>,
    pub mean: Option<Chamfer>,
}

fn read_json(path: &Path) -> Result<Value, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: not valid JSON: {e}", path.display()))
}

pub fn eval(ctx: &Context, job: &EvalRun) -> Result<EvalReport, String> {
    if let Some(mm) = job.mm_per_unit.filter(|mm| !(mm.is_finite() && *mm > 0.0)) {
        return Err(format!(
            "--mm-per-unit must be a positive number of millimetres, not {mm}"
        ));
    }
    // Folders given explicitly must hold what they are for; the defaults
    // may be absent (no meshes yet, no ground truth for real data).
    if let Some(dir) = job
        .meshes
        .as_ref()
        .filter(|d| !d.join("meshes.json").is_file())
    {
        return Err(format!(
            "{}: no meshes.json (`st2dgs-vk mesh` writes one)",
            dir.display()
        ));
    }
    if let Some(dir) = job.gt.as_ref().filter(|d| !d.join("frames.json").is_file()) {
        return Err(format!(
            "{}: no frames.json (ground truth as `st2dgs-vk synth` writes it under gt/)",
            dir.display()
        ));
    }
    let mut info = open_run(ctx, &job.run, job.data.as_deref())?;
    // Image metrics on the run's evaluation views.
    let views = load_views(&info.data, info.format, &info.config)?;
    let background = crate::cli::parse_background(&info.config.background, info.format)?;
    let (psnr, ssim, per_view) = evaluate_views(
        &mut info.model,
        &views.test,
        &views.test_images,
        background,
        None,
    )?;
    // Geometry against ground truth where there is some.
    let gt_dir = job.gt.clone().unwrap_or_else(|| info.data.join("gt"));
    let meshes_dir = job.meshes.clone().unwrap_or_else(|| job.run.join("meshes"));
    let mut frames = Vec::new();
    if gt_dir.join("frames.json").exists() && meshes_dir.join("meshes.json").exists() {
        let gt = read_json(&gt_dir.join("frames.json"))?;
        let gt_frames = gt["frames"].as_array().ok_or_else(|| {
            format!(
                "{}: no \"frames\" list",
                gt_dir.join("frames.json").display()
            )
        })?;
        let meshes = read_json(&meshes_dir.join("meshes.json"))?;
        let list = meshes
            .as_array()
            .ok_or_else(|| format!("{}: not a list", meshes_dir.join("meshes.json").display()))?;
        let mut rng = Pcg32::new(7);
        for m in list {
            let time = m["time"]
                .as_f64()
                .ok_or("meshes.json: an entry without time")?;
            let file = m["file"]
                .as_str()
                .ok_or("meshes.json: an entry without file")?;
            let nearest = gt_frames
                .iter()
                .filter_map(|f| Some((f["time"].as_f64()?, f["points"].as_str()?)))
                .min_by(|a, b| (a.0 - time).abs().total_cmp(&(b.0 - time).abs()))
                .ok_or("gt/frames.json lists no frames")?;
            let (positions, triangles) =
                crate::splat::ply::read_mesh(&meshes_dir.join(file)).map_err(|e| e.to_string())?;
            let mesh = TriMesh {
                positions,
                triangles,
                ..TriMesh::default()
            };
            let predicted = if mesh.triangles.is_empty() {
                mesh.positions.clone()
            } else {
                mesh.sample_points(job.points, &mut rng)
            };
            // frames.json names files relative to the dataset root (gt/..).
            let root = gt_dir.parent().unwrap_or(&gt_dir);
            let (truth, _) =
                crate::splat::ply::read_mesh(&root.join(nearest.1)).map_err(|e| e.to_string())?;
            frames.push(FrameGeometry {
                time,
                chamfer: chamfer(&predicted, &truth),
            });
        }
    }
    let mean = (!frames.is_empty()).then(|| {
        let n = frames.len() as f64;
        let avg = |f: fn(&Chamfer) -> f64| frames.iter().map(|g| f(&g.chamfer)).sum::<f64>() / n;
        Chamfer {
            accuracy: avg(|c| c.accuracy),
            completeness: avg(|c| c.completeness),
            overall: avg(|c| c.overall),
        }
    });
    let mm = job.mm_per_unit;
    let geometry = |c: &Chamfer| {
        let mut v =
            json!({"accuracy": c.accuracy, "completeness": c.completeness, "overall": c.overall});
        if let Some(s) = mm {
            v["accuracy_mm"] = json!(c.accuracy * s);
            v["completeness_mm"] = json!(c.completeness * s);
            v["overall_mm"] = json!(c.overall * s);
        }
        v
    };
    let report = json!({
        "psnr": psnr, "ssim": ssim, "views": views.test.len(), "evaluated_on": views.evaluated_on,
        "per_view": per_view,
        "geometry": {
            "frames": frames.iter().map(|f| { let mut v = geometry(&f.chamfer); v["time"] = json!(f.time); v }).collect::<Vec<_>>(),
            "mean": mean.as_ref().map(geometry),
            "points_per_mesh": job.points,
        },
    });
    write_atomic(
        &job.run.join("eval.json"),
        format!("{}\n", serde_json::to_string_pretty(&report).unwrap()).as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    if !job.quiet {
        println!(
            "images: PSNR {psnr:.2} dB, SSIM {ssim:.4} over {} views ({})",
            views.test.len(),
            views.evaluated_on
        );
        if frames.is_empty() {
            println!(
                "geometry: no ground truth ({}) or meshes ({}) to compare",
                gt_dir.display(),
                meshes_dir.display()
            );
        } else {
            let unit = if mm.is_some() { "mm" } else { "units" };
            let s = mm.unwrap_or(1.0);
            println!(
                "{:>8} {:>12} {:>12} {:>12}   ({unit})",
                "time", "accuracy", "completeness", "overall"
            );
            for f in &frames {
                let c = &f.chamfer;
                println!(
                    "{:>8.3} {:>12.5} {:>12.5} {:>12.5}",
                    f.time,
                    c.accuracy * s,
                    c.completeness * s,
                    c.overall * s
                );
            }
            if let Some(c) = &mean {
                println!(
                    "{:>8} {:>12.5} {:>12.5} {:>12.5}",
                    "mean",
                    c.accuracy * s,
                    c.completeness * s,
                    c.overall * s
                );
            }
        }
        println!("wrote {}", job.run.join("eval.json").display());
    }
    Ok(EvalReport {
        psnr,
        ssim,
        frames,
        mean,
    })
}
