//! The mesh output: the surface `mesh` fuses for a timestamp (the TSDF of
//! depth rendered from around the rig, marching cubes, the largest
//! components), built the first time the page asks for that timestamp and
//! kept for the next asks. It fuses fewer cameras than `mesh` (the server
//! answers nothing while it fuses) and is not simplified, which would take
//! as long again and moves the surface by at most a quarter voxel.
use crate::camera::Camera;
use crate::gpu::{self, Context};
use crate::mesh::{mesh_at, FusionSettings, TriMesh};
use crate::model::Model;
use std::collections::VecDeque;
use std::sync::Arc;

/// Meshes kept (the oldest goes first).
const KEPT: usize = 8;

/// Training cameras fused, with two pseudo views between neighbours: 72
/// views where `mesh` takes 180 (60 cameras), which on lavapipe is 26 s a
/// timestamp for a 400x400, 15K-surfel D-NeRF model.
pub const CAMERAS: usize = 24;

pub struct Meshes {
    /// The views fused: `mesh`'s, from the training cameras.
    views: Vec<Camera>,
    settings: FusionSettings,
    kept: VecDeque<(f64, Arc<TriMesh>)>,
}

impl Meshes {
    /// Meshes fused from views around `cameras` (one per training pose).
    pub fn new(cameras: &[Camera]) -> Self {
        let settings = FusionSettings {
            simplify_voxels: 0.0,
            max_cameras: CAMERAS,
            ..FusionSettings::default()
        };
        Self {
            views: settings.cameras(cameras),
            settings,
            kept: VecDeque::new(),
        }
    }

    /// Forgets every mesh (the model changed).
    pub fn clear(&mut self) {
        self.kept.clear();
    }

    /// `model`'s mesh at `time` and the seconds building it took (0: kept).
    pub fn at(
        &mut self,
        ctx: &Context,
        model: &mut Model,
        time: f64,
    ) -> gpu::Result<(Arc<TriMesh>, f64)> {
        if let Some((_, mesh)) = self.kept.iter().find(|(t, _)| *t == time) {
            return Ok((mesh.clone(), 0.0));
        }
        let start = std::time::Instant::now();
        eprintln!("meshing t = {time:.4} from {} views…", self.views.len());
        let (mesh, report) = mesh_at(ctx, model, &self.views, time as f32, &self.settings, || {})?;
        let seconds = start.elapsed().as_secs_f64();
        eprintln!(
            "  {} triangles in {seconds:.1} s (voxel {:.4}, truncation {:.4})",
            mesh.triangles.len(),
            report.voxel,
            report.trunc
        );
        let mesh = Arc::new(mesh);
        if self.kept.len() == KEPT {
            self.kept.pop_front();
        }
        self.kept.push_back((time, mesh.clone()));
        Ok((mesh, seconds))
    }
}
