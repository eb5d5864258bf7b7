//! `st2dgs-vk mesh`: per-timestamp meshes of a training run, one PLY per
//! timestamp in RUN/meshes with meshes.json.
use super::{options, JobError};
use crate::data::{self, distinct_times};
use crate::fsutil::write_file;
use crate::fsutil::FileError;
use crate::gpu::Context;
use crate::mesh::{mesh_at, FusionSettings, MAX_RESOLUTION};
use crate::progress::Progress;
use crate::run::OpenRun;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct MeshRun {
    pub run: PathBuf,
    /// The run's dataset at a new place (default: where it trained).
    pub data: Option<PathBuf>,
    /// Times in [0, 1]; `None`: every training timestamp.
    pub times: Option<Vec<f64>>,
    pub fusion: FusionSettings,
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
            fusion: FusionSettings::default(),
            out: None,
            quiet: false,
        }
    }
}

pub fn mesh(ctx: &Context, job: &MeshRun) -> Result<Vec<PathBuf>, JobError> {
    if let Some(r) = job
        .fusion
        .resolution
        .filter(|r| !(8..=MAX_RESOLUTION).contains(r))
    {
        return options(format!("--resolution {r}: 8..={MAX_RESOLUTION} or auto"));
    }
    let run = OpenRun::open(&job.run, job.data.as_deref())?;
    let mut model = run.saved.model(ctx)?;
    let views = run.training_views()?;
    let cams = data::pose_cameras(&views);
    let times = match &job.times {
        Some(t) => t.clone(),
        None => distinct_times(&views),
    };
    if let Some(t) = times.iter().find(|t| !(0.0..=1.0).contains(*t)) {
        return options(format!("--times: {t} is outside [0, 1]"));
    }
    let cameras = job.fusion.cameras(&cams);
    let out = job.out.clone().unwrap_or_else(|| job.run.join("meshes"));
    std::fs::create_dir_all(&out).map_err(FileError::at(&out))?;
    if !job.quiet {
        eprintln!(
            "meshing {} timestamps from {} views each ({} cameras{}), {}",
            times.len(),
            cameras.len(),
            cams.len().min(job.fusion.max_cameras),
            if job.fusion.pseudo_views {
                " + pseudo views"
            } else {
                ""
            },
            match job.fusion.resolution {
                Some(r) => format!("{r} voxels on the longest side"),
                None => "voxels of half a pixel's footprint".into(),
            }
        );
    }
    let mut progress = Progress::new((2 * times.len() * cameras.len()) as u64, 0);
    let mut done = 0u64;
    let mut list = Vec::new();
    let mut written = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        let start = std::time::Instant::now();
        let (mesh, report) = mesh_at(ctx, &mut model, &cameras, t as f32, &job.fusion, || {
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
            "fuse_seconds": report.fuse, "extract_seconds": report.extract,
            "simplify_seconds": report.simplify, "voxel": report.voxel, "trunc": report.trunc,
            "voxels": report.voxels, "voxel_bytes": report.bytes,
        }));
        written.push(out.join(&name));
    }
    progress.finish();
    write_file(
        &out.join("meshes.json"),
        format!(
            "{}\n",
            serde_json::to_string_pretty(&Value::Array(list)).unwrap()
        )
        .as_bytes(),
    )?;
    if !job.quiet {
        println!("wrote {} meshes to {}", written.len(), out.display());
    }
    Ok(written)
}
