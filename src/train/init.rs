//! Initial surfels (docs/method.md §2): from a point cloud (scales from the mean
//! distance to the 3 nearest neighbours), random points in a box, or a visual
//! hull carved from foreground masks when a dataset has neither.
use super::camera_extent;
use super::{Init, Named};
use crate::camera::Camera;
use crate::data::{point_cloud, Capture, DataError, TargetImage};
use crate::rng::Pcg32;
use crate::splat::{ColorModel, Surfels, SH_C0, SH_FLOATS};
use glam::DVec3;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum InitError {
    #[error("initialisation: {0}")]
    Invalid(String),
    #[error(transparent)]
    Data(#[from] DataError),
}

const INIT_OPACITY: f32 = 0.1;

/// Mean distance to the 3 nearest neighbours of every point (uniform grid).
fn knn3_distance(points: &[[f32; 3]]) -> Vec<f32> {
    let n = points.len();
    if n < 2 {
        return vec![0.01; n];
    }
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let extent = (0..3)
        .map(|k| (hi[k] - lo[k]).max(1e-6))
        .fold(0.0f32, f32::max);
    let cell = (extent / (n as f32).cbrt()).max(1e-6) * 1.5;
    let key = |p: &[f32; 3]| [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i64);
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> =
        std::collections::HashMap::new();
    for (i, p) in points.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    use rayon::prelude::*;
    (0..n)
        .into_par_iter()
        .map(|i| {
            let c = key(&points[i]);
            let mut best = [f32::MAX; 3];
            let mut ring = 1i64;
            loop {
                for dx in -ring..=ring {
                    for dy in -ring..=ring {
                        for dz in -ring..=ring {
                            if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                                for &j in list {
                                    if j == i {
                                        continue;
                                    }
                                    let d2: f32 =
                                        (0..3).map(|k| (points[i][k] - points[j][k]).powi(2)).sum();
                                    if d2 < best[2] {
                                        best[2] = d2;
                                        best.sort_by(f32::total_cmp);
                                    }
                                }
                            }
                        }
                    }
                }
                // Neighbours within ring·cell are exact; stop when the third is that close.
                if best[2] <= (ring as f32 * cell).powi(2) || ring > 4 {
                    break;
                }
                ring += 1;
            }
            let found: Vec<f32> = best
                .iter()
                .filter(|d| **d < f32::MAX)
                .map(|d| d.sqrt())
                .collect();
            if found.is_empty() {
                cell
            } else {
                (found.iter().sum::<f32>() / found.len() as f32).max(1e-7)
            }
        })
        .collect()
}

/// Surfels at `points` (xyz, rgb in [0, 1]): 2DGS's initialisation.
pub fn init_from_points(points: &[[f32; 6]], rng: &mut Pcg32) -> Result<Surfels, InitError> {
    if points.is_empty() {
        return Err(InitError::Invalid("no points to initialise from".into()));
    }
    if let Some(i) = points.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(InitError::Invalid(format!(
            "point {i} is not finite: {:?}",
            points[i]
        )));
    }
    let xyz: Vec<[f32; 3]> = points.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let dist = knn3_distance(&xyz);
    let mut s = Surfels::empty(ColorModel::Sh);
    let logit = (INIT_OPACITY / (1.0 - INIT_OPACITY)).ln();
    for (p, d) in points.iter().zip(dist) {
        let mut sh = [0.0f32; SH_FLOATS];
        for c in 0..3 {
            sh[c] = ((p[3 + c] as f64 - 0.5) / SH_C0) as f32;
        }
        let quat = [0; 4].map(|_| rng.next_f32());
        let ls = d.ln();
        s.push([p[0], p[1], p[2]], quat, [ls, ls], logit, &sh);
    }
    Ok(s)
}

/// `n` surfels uniform in the box, grey-ish random colours.
pub fn random_init(
    n: usize,
    lo: [f32; 3],
    hi: [f32; 3],
    rng: &mut Pcg32,
) -> Result<Surfels, InitError> {
    let points: Vec<[f32; 6]> = (0..n)
        .map(|_| {
            let u = |k: usize, r: &mut Pcg32| lo[k] + (hi[k] - lo[k]) * r.next_f32();
            let p = [u(0, rng), u(1, rng), u(2, rng)];
            [
                p[0],
                p[1],
                p[2],
                rng.next_f32(),
                rng.next_f32(),
                rng.next_f32(),
            ]
        })
        .collect();
    init_from_points(&points, rng)
}

/// The point nearest to every camera's optical axis (least squares).
fn axes_focus(cameras: &[Camera]) -> DVec3 {
    let mut a = glam::DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for c in cameras {
        let (o, d) = c.ray(c.cx, c.cy);
        let m = glam::DMat3::IDENTITY - glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * o;
    }
    if a.determinant().abs() < 1e-9 {
        return DVec3::ZERO;
    }
    a.inverse() * b
}

fn check_hull_inputs(
    cameras: &[Camera],
    images: &[TargetImage],
    min_foreground: f64,
) -> Result<(), InitError> {
    if cameras.len() != images.len() || cameras.is_empty() {
        return Err(InitError::Invalid(
            "visual hull needs cameras with masks".into(),
        ));
    }
    if images.iter().any(|i| !i.has_mask) {
        return Err(InitError::Invalid(
            "visual hull needs a foreground mask for every view".into(),
        ));
    }
    if !(0.0..=1.0).contains(&min_foreground) {
        return Err(InitError::Invalid(format!(
            "visual hull: min_foreground {min_foreground} is not in [0, 1]"
        )));
    }
    Ok(())
}

/// Which of the r³ voxels (centres `at`) at least `min_views` views see and
/// at least `min_foreground` of them call foreground.
fn carve(
    cameras: &[Camera],
    images: &[TargetImage],
    r: usize,
    at: &(dyn Fn(usize, usize, usize) -> DVec3 + Sync),
    min_views: usize,
    min_foreground: f64,
) -> Vec<bool> {
    use rayon::prelude::*;
    (0..r * r * r)
        .into_par_iter()
        .map(|idx| {
            let (i, j, k) = (idx % r, (idx / r) % r, idx / (r * r));
            let p = at(i, j, k);
            let (mut seen, mut background) = (0, 0);
            for (c, img) in cameras.iter().zip(images) {
                let Some(o) = pixel_offset(c, img, p) else {
                    continue;
                };
                seen += 1;
                if img.rgba[o + 3] < 128 {
                    background += 1;
                    if background as f64 > (1.0 - min_foreground) * cameras.len() as f64 {
                        return false;
                    }
                }
            }
            seen >= min_views && (seen - background) as f64 >= min_foreground * seen as f64
        })
        .collect()
}

/// The mean colour of the views with foreground at `p`.
fn foreground_colour(cameras: &[Camera], images: &[TargetImage], p: DVec3) -> [f32; 3] {
    let (mut col, mut count) = ([0.0f32; 3], 0);
    for (c, img) in cameras.iter().zip(images) {
        match pixel_offset(c, img, p) {
            Some(o) if img.rgba[o + 3] >= 128 => {
                for (q, cv) in col.iter_mut().enumerate() {
                    *cv += img.rgba[o + q] as f32 / 255.0;
                }
                count += 1;
            }
            _ => {}
        }
    }
    col.map(|c| c / count.max(1) as f32)
}

/// Surfels on the surface of the visual hull of the masks: voxels of a
/// `resolution`³ grid around the cameras' common focus are kept when at
/// least the fraction `min_foreground` of the views that see them has
/// foreground there (1: every view, the classic hull of a still scene; less
/// for monocular video, whose views see the subject in different poses) and
/// at least `min_views` views see them; the hull's surface voxels become
/// points coloured by the views with foreground there.
pub fn visual_hull(
    cameras: &[Camera],
    images: &[TargetImage],
    resolution: usize,
    min_views: usize,
    min_foreground: f64,
    rng: &mut Pcg32,
) -> Result<(Surfels, [f32; 3], [f32; 3]), InitError> {
    check_hull_inputs(cameras, images, min_foreground)?;
    let focus = axes_focus(cameras);
    // Half the distance to the nearest camera bounds the region all views look at.
    let radius = cameras
        .iter()
        .map(|c| (c.centre() - focus).length())
        .fold(f64::MAX, f64::min)
        * 0.5;
    let r = resolution.max(8);
    let voxel = 2.0 * radius / r as f64;
    let at = |i: usize, j: usize, k: usize| {
        focus - DVec3::splat(radius)
            + voxel * DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5)
    };
    let inside = carve(cameras, images, r, &at, min_views, min_foreground);
    let filled = |i: isize, j: isize, k: isize| {
        let ri = r as isize;
        i >= 0
            && j >= 0
            && k >= 0
            && i < ri
            && j < ri
            && k < ri
            && inside[(k * ri * ri + j * ri + i) as usize]
    };
    let mut points = Vec::new();
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for (idx, _) in inside.iter().enumerate().filter(|(_, &kept)| kept) {
        let (i, j, k) = (
            (idx % r) as isize,
            ((idx / r) % r) as isize,
            (idx / (r * r)) as isize,
        );
        let surface = [
            (1, 0, 0),
            (-1, 0, 0),
            (0, 1, 0),
            (0, -1, 0),
            (0, 0, 1),
            (0, 0, -1),
        ]
        .iter()
        .any(|(a, b, c)| !filled(i + a, j + b, k + c));
        let p = at(i as usize, j as usize, k as usize);
        for (q, v) in [p.x, p.y, p.z].iter().enumerate() {
            lo[q] = lo[q].min(*v as f32 - voxel as f32);
            hi[q] = hi[q].max(*v as f32 + voxel as f32);
        }
        if !surface {
            continue;
        }
        let col = foreground_colour(cameras, images, p);
        let jitter = |rng: &mut Pcg32| (rng.next_f32() - 0.5) * voxel as f32;
        points.push([
            p.x as f32 + jitter(rng),
            p.y as f32 + jitter(rng),
            p.z as f32 + jitter(rng),
            col[0],
            col[1],
            col[2],
        ]);
    }
    if points.is_empty() {
        return Err(InitError::Invalid(format!(
            "the visual hull is empty ({r}³ voxels around {focus:?}, radius {radius:.3}): do the masks and cameras agree?"
        )));
    }
    Ok((init_from_points(&points, rng)?, lo, hi))
}

/// Where `p` lands in `img` (the offset of its RGBA texel), if in view.
fn pixel_offset(c: &Camera, img: &TargetImage, p: DVec3) -> Option<usize> {
    let (u, v, _) = c.project(p)?;
    if u < 0.0 || v < 0.0 || u >= c.width as f64 || v >= c.height as f64 {
        return None;
    }
    Some(4 * (v as usize * img.width as usize + u as usize))
}

/// The initial surfels: `config.init` resolved against what the data offers.
pub fn initial_surfels(
    method: Init,
    random_points: usize,
    capture: Capture,
    dir: Option<&Path>,
    cameras: &[Camera],
    images: &[TargetImage],
    rng: &mut Pcg32,
) -> Result<(Surfels, &'static str), InitError> {
    let cloud = match dir {
        Some(d) => point_cloud(d, capture.format)?,
        None => None,
    };
    let masks = images.iter().all(|i| i.has_mask) && cameras.len() >= 3;
    let method = match method {
        Init::Auto if cloud.is_some() => Init::Points,
        Init::Auto if masks && !capture.monocular => Init::Hull,
        Init::Auto => Init::Random,
        chosen => chosen,
    };
    let surfels = match method {
        Init::Points => {
            let pts = cloud.ok_or_else(|| {
                InitError::Invalid("init points: the dataset has no point cloud".into())
            })?;
            init_from_points(&pts, rng)?
        }
        Init::Hull => {
            // Monocular video sees each pose once: keep what at least half the views call foreground.
            let min_foreground = if capture.monocular { 0.5 } else { 1.0 };
            visual_hull(cameras, images, 96, 3, min_foreground, rng)?.0
        }
        Init::Random | Init::Auto => {
            // The format's box, else the region every camera looks at.
            let (lo, hi) = capture.scene_box().unwrap_or_else(|| {
                let e = camera_extent(cameras) as f32 * 0.3;
                ([-e; 3], [e; 3])
            });
            random_init(random_points, lo, hi, rng)?
        }
    };
    Ok((surfels, method.name()))
}

/// The field's box: the canonical surfel centres' 1st..99th percentiles per
/// axis, padded by 20% of their span (points outside clamp to the border).
pub fn field_box(surfels: &Surfels) -> ([f32; 3], [f32; 3]) {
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
