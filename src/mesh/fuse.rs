//! One timestamp's surface from a trained model: depth and colour rendered
//! from cameras around the rig (with interpolated pseudo views), fused into
//! a TSDF on the GPU, marching cubes, the largest connected components,
//! quadric simplification.
use super::decimate::decimate;
use super::extract::extract;
use super::{BlockMarks, TriMesh};
use crate::camera::{rig_centre_and_up, Camera};
use crate::gpu::{self, Context, Recorder};
use crate::model::Model;
use crate::render::DepthKind;
use crate::splat::Surfels;
use glam::{DMat3, DMat4, DQuat, DVec3};

/// How a timestamp is fused and cleaned.
#[derive(Clone, Debug)]
pub struct FusionSettings {
    /// Voxels along the longest side of the surfels' box.
    pub resolution: u32,
    /// Truncation in voxels (at least a pixel's footprint: `truncation`).
    pub trunc_voxels: f32,
    /// Keep this many largest connected components (0: all).
    pub keep_components: usize,
    /// Simplification tolerance in voxels (0: none).
    pub simplify_voxels: f32,
    pub depth: DepthKind,
    /// Training cameras used at most (evenly spread around the rig).
    pub max_cameras: usize,
    /// Two interpolated views between each pair of neighbouring cameras.
    pub pseudo_views: bool,
}

impl Default for FusionSettings {
    fn default() -> Self {
        Self {
            resolution: 256,
            trunc_voxels: 5.0,
            keep_components: 50,
            simplify_voxels: 0.25,
            depth: DepthKind::Median,
            max_cameras: 60,
            pseudo_views: true,
        }
    }
}

impl FusionSettings {
    /// The views fused from the training cameras `cams`: `fusion_cameras`.
    pub fn cameras(&self, cams: &[Camera]) -> Vec<Camera> {
        fusion_cameras(cams, self.max_cameras, self.pseudo_views)
    }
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

/// The truncation (world units): `trunc_voxels` voxels, and at least the
/// footprint of a pixel at the box's centre `centre` in the coarsest of
/// `cameras`. A voxel reads the depth of the pixel it falls in, up to a pixel
/// from its own; with voxels finer than that, a narrower band leaves voxels
/// beside the surface unobserved in every view: holes.
pub fn truncation(voxel: f32, trunc_voxels: f32, cameras: &[Camera], centre: DVec3) -> f32 {
    let footprint = cameras
        .iter()
        .map(|c| (c.centre() - centre).length() / c.fx.min(c.fy))
        .fold(0.0, f64::max);
    (trunc_voxels * voxel).max(footprint as f32)
}

/// What meshing one timestamp took: seconds of each part and the volume.
#[derive(Clone, Copy, Debug, Default)]
pub struct MeshReport {
    /// Rendering the views, marking and allocating the band, fusing the
    /// views into it (GPU), downloading it.
    pub fuse: f64,
    /// Marching cubes and the connected components (CPU).
    pub extract: f64,
    /// Quadric simplification (CPU).
    pub simplify: f64,
    /// Voxel side (world units); coarser than asked when the band at the
    /// asked resolution would not fit the device's buffers.
    pub voxel: f32,
    /// Truncation (world units).
    pub trunc: f32,
    /// Allocated voxels.
    pub voxels: usize,
    /// Bytes of the allocated voxels on the device.
    pub bytes: usize,
}

/// Fuses `cameras` rendered by `model` at `time` and extracts the surface.
/// `on_view` is called twice per camera: once per pass.
pub fn mesh_at(
    ctx: &Context,
    model: &mut Model,
    cameras: &[Camera],
    time: f32,
    settings: &FusionSettings,
    mut on_view: impl FnMut(),
) -> gpu::Result<(TriMesh, MeshReport)> {
    let start = std::time::Instant::now();
    let surfels = model.surfels_at(time)?;
    let Some((lo, hi, mut voxel)) = fusion_box(&surfels, settings.resolution) else {
        return Ok((TriMesh::default(), MeshReport::default()));
    };
    let mut rec = Recorder::new(ctx)?;
    let centre = DVec3::from_array([0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]) as f64));
    let volume = loop {
        let trunc = truncation(voxel, settings.trunc_voxels, cameras, centre);
        let marks = BlockMarks::new(ctx, lo, hi, voxel, trunc)?;
        for cam in cameras {
            let maps = model.render_on_gpu(cam, time)?;
            marks.record_mark(&mut rec, maps, cam, settings.depth)?;
            rec.submit()?;
            on_view();
        }
        match marks.allocate(ctx)? {
            Ok(volume) => break volume,
            // The band's blocks grow as the inverse square of the voxel.
            Err(too_large) => {
                voxel *= 1.05 * (too_large.blocks as f32 / too_large.capacity as f32).sqrt()
            }
        }
    };
    for cam in cameras {
        let maps = model.render_on_gpu(cam, time)?;
        volume.record_integrate(&mut rec, maps, cam, settings.depth)?;
        rec.submit()?;
        on_view();
    }
    let grid = volume.download()?;
    let fused = std::time::Instant::now();
    let mesh = extract(&grid).keep_largest_components(settings.keep_components);
    let extracted = std::time::Instant::now();
    let mesh = if settings.simplify_voxels > 0.0 {
        decimate(&mesh, settings.simplify_voxels * voxel)
    } else {
        mesh
    };
    let report = MeshReport {
        fuse: (fused - start).as_secs_f64(),
        extract: (extracted - fused).as_secs_f64(),
        simplify: extracted.elapsed().as_secs_f64(),
        voxel,
        trunc: volume.trunc,
        voxels: volume.voxels(),
        bytes: grid.voxel_bytes(),
    };
    Ok((mesh, report))
}
