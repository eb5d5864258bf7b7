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
    /// Voxels along the longest side of the surfels' box (None: a voxel of
    /// half a pixel's footprint, `voxel_and_truncation`).
    pub resolution: Option<u32>,
    /// Truncation in voxels, at least a pixel's footprint (None: six
    /// pixels' footprints).
    pub trunc_voxels: Option<f32>,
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
            resolution: None,
            trunc_voxels: None,
            keep_components: 50,
            simplify_voxels: 0.25,
            depth: DepthKind::Median,
            max_cameras: 60,
            pseudo_views: true,
        }
    }
}

/// The most voxels along the box's longest side.
pub const MAX_RESOLUTION: u32 = 2048;
/// The automatic truncation, in pixel footprints (issue 38, Chamfer against
/// the truncation in footprints. Walkers at 200 px, t = 0.52: 1.8: 36.4 mm,
/// 2.5: 32.7, 3.6: 28.7, 7.1: 27.3, 10.7: 44.5 mm, where it starts to merge
/// the two sides of limbs. At 400 px, 4 / 6 / 8 footprints: walkers seed 0
/// 22.6 / 20.0 / 18.6 mm, seed 1 24.4 / 21.4 / 19.5 mm, occlusion 43.5 /
/// 41.9 / 40.6 mm. Six gains at both sides without nearing the merge; the
/// voxel mattered far less).
const TRUNC_FOOTPRINTS: f64 = 6.0;
/// The automatic voxel, in pixel footprints.
const VOXEL_FOOTPRINTS: f64 = 0.5;

/// World size of a pixel at `centre`: the median over `cameras` of the
/// distance over the focal length.
pub fn pixel_footprint(cameras: &[Camera], centre: DVec3) -> f64 {
    let mut sizes: Vec<f64> = cameras
        .iter()
        .map(|c| (c.centre() - centre).length() / c.fx.min(c.fy))
        .collect();
    sizes.sort_by(f64::total_cmp);
    sizes.get(sizes.len() / 2).copied().unwrap_or(0.0)
}

/// The voxel and the truncation (world units) for a box whose longest side
/// is `side`, seen with pixels of `footprint`. The truncation is at least
/// one footprint: a voxel reads the depth of the pixel it falls in, up to a
/// pixel from its own, and with voxels finer than that a narrower band
/// leaves voxels beside the surface unobserved in every view (holes). The
/// depth a trained model renders is noisy on the scale of its pixels, and a
/// band of a few footprints averages the views' disagreement away.
pub fn voxel_and_truncation(settings: &FusionSettings, side: f32, footprint: f64) -> (f32, f32) {
    let finest = side / MAX_RESOLUTION as f32;
    let voxel = match settings.resolution {
        Some(r) => side / r as f32,
        None => ((VOXEL_FOOTPRINTS * footprint) as f32).max(finest),
    };
    let trunc = match settings.trunc_voxels {
        Some(t) => (t * voxel).max(footprint as f32),
        None => ((TRUNC_FOOTPRINTS * footprint) as f32).max(2.0 * voxel),
    };
    (voxel, trunc)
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
/// 0.05), padded by three times their largest scale (at most a tenth of
/// the box); `mesh_at` pads it by two voxels more.
fn fusion_box(s: &Surfels) -> Option<([f32; 3], [f32; 3])> {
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
    Some((
        [0, 1, 2].map(|a| lo[a] - pad),
        [0, 1, 2].map(|a| hi[a] + pad),
    ))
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
    let Some((lo, hi)) = fusion_box(&surfels) else {
        return Ok((TriMesh::default(), MeshReport::default()));
    };
    let side = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let centre = DVec3::from_array([0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]) as f64));
    let footprint = pixel_footprint(cameras, centre);
    let mut auto = settings.clone();
    let mut rec = Recorder::new(ctx)?;
    let (volume, voxel) = loop {
        let (voxel, trunc) = voxel_and_truncation(&auto, side, footprint);
        let pad = 2.0 * voxel;
        let marks = BlockMarks::new(ctx, lo.map(|v| v - pad), hi.map(|v| v + pad), voxel, trunc)?;
        for cam in cameras {
            let maps = model.render_on_gpu(cam, time)?;
            marks.record_mark(&mut rec, maps, cam, settings.depth)?;
            rec.submit()?;
            on_view();
        }
        match marks.allocate(ctx)? {
            Ok(volume) => break (volume, voxel),
            // A band of fixed width holds blocks as the inverse cube of the
            // voxel, one of a fixed number of voxels as the inverse square.
            Err(too_large) => {
                let coarser = 1.05 * (too_large.blocks as f32 / too_large.capacity as f32).sqrt();
                let now = (side / voxel) as u32;
                auto.resolution = Some(((now as f32 / coarser) as u32).min(now - 1).max(8));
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
        trunc: volume.grid.trunc,
        voxels: volume.voxels(),
        bytes: grid.voxel_bytes(),
    };
    Ok((mesh, report))
}

#[cfg(test)]
mod tests {
    use super::{voxel_and_truncation, FusionSettings, MAX_RESOLUTION};

    #[test]
    fn automatic_voxels_and_truncation_follow_the_pixel_footprint() {
        let auto = FusionSettings::default();
        // Half a footprint, six footprints.
        assert_eq!(voxel_and_truncation(&auto, 2.0, 0.01), (0.005, 0.06));
        // Never finer than MAX_RESOLUTION voxels on the side.
        let (voxel, trunc) = voxel_and_truncation(&auto, 2.0, 1e-6);
        assert_eq!(voxel, 2.0 / MAX_RESOLUTION as f32);
        assert_eq!(trunc, 2.0 * voxel);
        // Explicit voxels: the truncation in voxels, at least a footprint.
        let fixed = FusionSettings {
            resolution: Some(200),
            trunc_voxels: Some(5.0),
            ..FusionSettings::default()
        };
        let (voxel, trunc) = voxel_and_truncation(&fixed, 2.0, 0.01);
        assert_eq!(voxel, 0.01);
        assert!((trunc - 0.05).abs() < 1e-6);
        assert_eq!(voxel_and_truncation(&fixed, 2.0, 0.08), (0.01, 0.08));
    }
}
