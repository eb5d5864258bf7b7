//! The mesh output: the surface `mesh` fuses for a timestamp (the TSDF of
//! depth rendered from around the rig, marching cubes, the largest
//! components), built the first time the page asks for that timestamp and
//! kept for the next asks. It is not simplified: that would take as long as
//! the fusion and changes the surface by at most a quarter voxel.
use crate::camera::Camera;
use crate::gpu::{self, Context};
use crate::mesh::{mesh_at, FusionSettings, TriMesh};
use crate::model::Model;
use std::collections::VecDeque;
use std::sync::Arc;

/// Meshes kept (the oldest goes first).
const KEPT: usize = 8;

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
        eprintln!(
            "meshing t = {time:.4} from {} views ({} voxels on the longest side)…",
            self.views.len(),
            self.settings.resolution
        );
        let (mesh, _) = mesh_at(ctx, model, &self.views, time as f32, &self.settings, || {})?;
        let seconds = start.elapsed().as_secs_f64();
        eprintln!("  {} triangles in {seconds:.1} s", mesh.triangles.len());
        let mesh = Arc::new(mesh);
        if self.kept.len() == KEPT {
            self.kept.pop_front();
        }
        self.kept.push_back((time, mesh.clone()));
        Ok((mesh, seconds))
    }
}
