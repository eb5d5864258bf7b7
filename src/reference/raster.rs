//! f64 oracle of the surfel rasterizer, forward and backward (docs/method.md §1).
//!
//! Written for clarity, not speed: every pixel walks its surfels front to
//! back, and the backward differentiates the closed forms (w_i = α_i T_i,
//! distortion as a sum over pairs) with explicit sums instead of the GPU's
//! back-to-front recurrences. `Cutoff::Smooth` drops every discontinuity that
//! is not part of the maths (alpha threshold and clamp, early stop, tile
//! culling) so finite differences can check the backward.
use crate::camera::Camera;
use crate::splat::{
    channel, tile_grid, ColorModel, RenderSettings, Surfels, ALPHA_MAX, ALPHA_MIN, CUTOFF, FAR,
    FILTER_SIZE, LOWPASS, NEAR, PIXEL_CENTRE, SH_COEFFS, TILE, T_MIN,
};
use glam::{DMat3, DVec2, DVec3};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cutoff {
    /// Exactly the GPU's rules.
    Hard,
    /// Differentiable everywhere a finite-difference check needs.
    Smooth,
}

/// Surfel parameters in f64, the layout of `Surfels`. Gradients use it too.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    pub means: Vec<f64>,
    pub quats: Vec<f64>,
    pub log_scales: Vec<f64>,
    pub opacity_logits: Vec<f64>,
    pub colors: Vec<f64>,
    pub color_model: ColorModel,
}

impl Params {
    pub fn from_surfels(s: &Surfels) -> Self {
        let wide = |v: &[f32]| v.iter().map(|&x| x as f64).collect();
        Self {
            means: wide(&s.means),
            quats: wide(&s.quats),
            log_scales: wide(&s.log_scales),
            opacity_logits: wide(&s.opacity_logits),
            colors: wide(&s.colors),
            color_model: s.color_model,
        }
    }

    pub fn zeros_like(&self) -> Self {
        let zero = |v: &[f64]| vec![0.0; v.len()];
        Self {
            means: zero(&self.means),
            quats: zero(&self.quats),
            log_scales: zero(&self.log_scales),
            opacity_logits: zero(&self.opacity_logits),
            colors: zero(&self.colors),
            color_model: self.color_model,
        }
    }

    pub fn len(&self) -> usize {
        self.opacity_logits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every array, named, mutable (finite differences walk them).
    pub fn arrays_mut(&mut self) -> [(&'static str, &mut Vec<f64>); 5] {
        [
            ("means", &mut self.means),
            ("quats", &mut self.quats),
            ("log_scales", &mut self.log_scales),
            ("opacity_logits", &mut self.opacity_logits),
            ("colors", &mut self.colors),
        ]
    }

    pub fn arrays(&self) -> [(&'static str, &Vec<f64>); 5] {
        [
            ("means", &self.means),
            ("quats", &self.quats),
            ("log_scales", &self.log_scales),
            ("opacity_logits", &self.opacity_logits),
            ("colors", &self.colors),
        ]
    }
}

/// The forward's planes (`channel::ALL` x H x W) and per-pixel contributor counts.
#[derive(Clone, Debug)]
pub struct Maps {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f64>,
    /// Entries of the pixel's tile list up to and including the last contributor.
    pub last_contributor: Vec<u32>,
    /// Position + 1 of the median-depth contributor in the tile list (0: none).
    pub median_contributor: Vec<u32>,
    /// Pixels where some quantity sits within a hair of a cutoff, so f32 and
    /// f64 may take different branches there, or where a ray grazes a splat's
    /// plane (an ill-conditioned intersection).
    pub band: Vec<bool>,
}

impl Maps {
    pub fn plane(&self, c: usize) -> &[f64] {
        let n = (self.width * self.height) as usize;
        &self.data[c * n..(c + 1) * n]
    }
}

/// Gradients of the per-surfel preprocess inputs, plus what densification reads.
#[derive(Clone, Debug)]
pub struct Gradients {
    pub params: Params,
    /// |dL/d(2D centre)| in NDC units, 2DGS's densification signal (0 when culled).
    pub centre_ndc_norm: Vec<f64>,
    /// Screen radius in pixels (0 when culled).
    pub radius: Vec<f64>,
}

/// One surfel seen from the camera.
#[derive(Clone, Debug)]
pub struct Projected {
    /// Rows Tu, Tv, Tw of the ray-splat transform.
    pub t: [DVec3; 3],
    pub centre: DVec2,
    /// The larger half-side of the 3-sigma box (densification's screen size).
    pub radius: f64,
    /// The upper corner of the pixel box the tile rectangle covers.
    pub box_hi: DVec2,
    /// Tile rectangle [x0, y0, x1, y1) of the box, x1/y1 exclusive.
    pub rect: [u32; 4],
    /// The tiles the surfel is listed in: per row of `rect`, those its
    /// footprint reaches.
    pub tiles: TileRows,
    /// The most and the fewest tiles f32 rounding could list instead: tiles
    /// in one but not the other are uncertain.
    pub tiles_outer: TileRows,
    pub tiles_inner: TileRows,
    pub opacity: f64,
    pub color: DVec3,
    /// View-space normal, facing the camera.
    pub normal: DVec3,
    /// Camera z of the centre: the sort key.
    pub depth: f64,
}

struct View {
    rotation: DMat3,
    translation: DVec3,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    position: DVec3,
    tiles: (u32, u32),
}

impl View {
    fn new(camera: &Camera) -> Self {
        let m = camera.world_to_camera;
        Self {
            rotation: DMat3::from_mat4(m),
            translation: m.w_axis.truncate(),
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx - PIXEL_CENTRE,
            cy: camera.cy - PIXEL_CENTRE,
            position: camera.centre(),
            tiles: tile_grid(camera.width, camera.height),
        }
    }
}

fn quat(p: &Params, i: usize) -> [f64; 4] {
    let q = &p.quats[4 * i..4 * i + 4];
    [q[0], q[1], q[2], q[3]]
}

fn vec3(v: &[f64], i: usize) -> DVec3 {
    DVec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2])
}

/// Rotation of a unit quaternion (w, x, y, z), columns = tangent u, tangent v, normal.
pub fn rotation(q: [f64; 4]) -> DMat3 {
    let [r, x, y, z] = q;
    DMat3::from_cols(
        DVec3::new(
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + r * z),
            2.0 * (x * z - r * y),
        ),
        DVec3::new(
            2.0 * (x * y - r * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + r * x),
        ),
        DVec3::new(
            2.0 * (x * z + r * y),
            2.0 * (y * z - r * x),
            1.0 - 2.0 * (x * x + y * y),
        ),
    )
}

/// dL/dq (unit quaternion) from dL/dR.
fn rotation_backward(q: [f64; 4], g: DMat3) -> [f64; 4] {
    let [r, x, y, z] = q;
    // g.col(j)[i] is dL/dR_ij.
    let gij = |i: usize, j: usize| g.col(j)[i];
    let dot = |m: [[f64; 3]; 3]| -> f64 {
        let mut s = 0.0;
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                s += v * gij(i, j);
            }
        }
        2.0 * s
    };
    [
        dot([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]),
        dot([[0.0, y, z], [y, -2.0 * x, -r], [z, r, -2.0 * x]]),
        dot([[-2.0 * y, x, r], [x, 0.0, z], [-r, z, -2.0 * y]]),
        dot([[-2.0 * z, -r, x], [r, -2.0 * z, y], [x, y, 0.0]]),
    ]
}

const SH_C1: f64 = 0.488_602_511_902_919_9;
const SH_C2: [f64; 5] = [
    1.092_548_430_592_079_2,
    -1.092_548_430_592_079_2,
    0.315_391_565_252_520_05,
    -1.092_548_430_592_079_2,
    0.546_274_215_296_039_6,
];
const SH_C3: [f64; 7] = [
    -0.590_043_589_926_643_5,
    2.890_611_442_640_554,
    -0.457_045_799_464_465_8,
    0.373_176_332_590_115_4,
    -0.457_045_799_464_465_8,
    1.445_305_721_320_277,
    -0.590_043_589_926_643_5,
];

/// Real SH basis values (3DGS order and signs) and their gradients for a unit direction.
pub fn sh_basis(degree: u32, d: DVec3) -> ([f64; SH_COEFFS], [DVec3; SH_COEFFS]) {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let mut b = [0.0; SH_COEFFS];
    let mut g = [DVec3::ZERO; SH_COEFFS];
    b[0] = crate::splat::SH_C0;
    if degree >= 1 {
        b[1] = -SH_C1 * y;
        b[2] = SH_C1 * z;
        b[3] = -SH_C1 * x;
        g[1] = DVec3::new(0.0, -SH_C1, 0.0);
        g[2] = DVec3::new(0.0, 0.0, SH_C1);
        g[3] = DVec3::new(-SH_C1, 0.0, 0.0);
    }
    if degree >= 2 {
        b[4] = SH_C2[0] * x * y;
        b[5] = SH_C2[1] * y * z;
        b[6] = SH_C2[2] * (2.0 * zz - xx - yy);
        b[7] = SH_C2[3] * x * z;
        b[8] = SH_C2[4] * (xx - yy);
        g[4] = SH_C2[0] * DVec3::new(y, x, 0.0);
        g[5] = SH_C2[1] * DVec3::new(0.0, z, y);
        g[6] = SH_C2[2] * DVec3::new(-2.0 * x, -2.0 * y, 4.0 * z);
        g[7] = SH_C2[3] * DVec3::new(z, 0.0, x);
        g[8] = SH_C2[4] * DVec3::new(2.0 * x, -2.0 * y, 0.0);
    }
    if degree >= 3 {
        b[9] = SH_C3[0] * y * (3.0 * xx - yy);
        b[10] = SH_C3[1] * x * y * z;
        b[11] = SH_C3[2] * y * (4.0 * zz - xx - yy);
        b[12] = SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
        b[13] = SH_C3[4] * x * (4.0 * zz - xx - yy);
        b[14] = SH_C3[5] * z * (xx - yy);
        b[15] = SH_C3[6] * x * (xx - 3.0 * yy);
        g[9] = SH_C3[0] * DVec3::new(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0);
        g[10] = SH_C3[1] * DVec3::new(y * z, x * z, x * y);
        g[11] = SH_C3[2] * DVec3::new(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z);
        g[12] = SH_C3[3] * DVec3::new(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy);
        g[13] = SH_C3[4] * DVec3::new(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z);
        g[14] = SH_C3[5] * DVec3::new(2.0 * x * z, -2.0 * y * z, xx - yy);
        g[15] = SH_C3[6] * DVec3::new(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0);
    }
    (b, g)
}

/// Colour of surfel i and which channels the clamp at 0 cut (SH only).
fn color(p: &Params, i: usize, view: &View, degree: u32) -> (DVec3, [bool; 3]) {
    match p.color_model {
        ColorModel::Rgb => (vec3(&p.colors, i), [false; 3]),
        ColorModel::Sh => {
            let dir = (vec3(&p.means, i) - view.position).normalize();
            let (b, _) = sh_basis(degree, dir);
            let sh = &p.colors[48 * i..48 * i + 48];
            let mut c = [0.5; 3];
            for (k, bk) in b.iter().enumerate() {
                for (ch, cv) in c.iter_mut().enumerate() {
                    *cv += bk * sh[3 * k + ch];
                }
            }
            let clamped = c.map(|v| v < 0.0);
            (DVec3::from(c.map(|v| v.max(0.0))), clamped)
        }
    }
}

/// The tiles [x0, y0, x1, y1) of the screen box [lo, hi], as 2DGS's getRect
/// per axis (C truncation: tiles up to pixel hi - 1).
pub fn tile_box(lo: DVec2, hi: DVec2, tiles: (u32, u32)) -> [u32; 4] {
    let t = TILE as f64;
    let edge = |v: f64, n: u32| v.trunc().clamp(0.0, n as f64) as u32;
    [
        edge(lo.x / t, tiles.0),
        edge(lo.y / t, tiles.1),
        edge((hi.x + t - 1.0) / t, tiles.0),
        edge((hi.y + t - 1.0) / t, tiles.1),
    ]
}

/// The screen box (centre, half-sides) of a splat's ellipse |uv|² <= r2,
/// from its transform alone (docs/method.md §1, the bounding-box formula).
fn screen_box(t: &[DVec3; 3], r2: f64) -> Option<(DVec2, DVec2)> {
    let tvec = DVec3::new(r2, r2, -1.0);
    let d = tvec.dot(t[2] * t[2]);
    if d == 0.0 {
        return None;
    }
    let f = tvec / d;
    let centre = DVec2::new(f.dot(t[0] * t[2]), f.dot(t[1] * t[2]));
    let sq = DVec2::new(f.dot(t[0] * t[0]), f.dot(t[1] * t[1]));
    let extent = (centre * centre - sq).max(DVec2::splat(1e-4)).powf(0.5);
    Some((centre, extent))
}

/// The pixel box [lo, hi] a surfel's tiles cover: its 3-sigma box per axis
/// (`centre`, `reach`), or for a faint surfel (alpha < ALPHA_MIN past
/// rho = `faint` < 9) the box of that ellipse and of the low-pass disk.
/// `grow` scales the sizes before rounding, to bound what f32 may give.
fn pixel_box(
    t: &[DVec3; 3],
    centre: DVec2,
    reach: DVec2,
    faint: f64,
    grow: f64,
) -> Option<(DVec2, DVec2)> {
    if faint * grow >= CUTOFF * CUTOFF {
        let r = (reach * grow).ceil();
        return Some((centre - r, centre + r));
    }
    let (faint_centre, faint_extent) = screen_box(t, faint * grow)?;
    let e = (faint_extent * grow).ceil();
    let disk = DVec2::splat(((faint * grow).sqrt() * FILTER_SIZE * grow).ceil());
    let (lo, hi) = (
        (faint_centre - e).min(centre - disk),
        (faint_centre + e).max(centre + disk),
    );
    (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
}

/// Tiles per row: row `y0 + j` holds the tiles x in `rows[j]` (a range).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TileRows {
    pub y0: u32,
    pub rows: Vec<(u32, u32)>,
}

impl TileRows {
    pub fn contains(&self, (x, y): (u32, u32)) -> bool {
        let j = y.wrapping_sub(self.y0) as usize;
        self.rows.get(j).is_some_and(|&(a, b)| a <= x && x < b)
    }

    pub fn count(&self) -> u32 {
        self.rows.iter().map(|&(a, b)| b - a).sum()
    }
}

/// The screen ellipse of |uv|² <= r2 (surfel.glsl `TileCover`): x on its
/// edge at height y (relative to `centre`) is centre.x - alpha y ± sqrt(beta
/// - gamma y²); `y_right` / `y_left` are the heights of its extreme points.
struct Ellipse {
    centre: DVec2,
    half: DVec2,
    alpha: f64,
    beta: f64,
    gamma: f64,
    y_right: f64,
    y_left: f64,
}

/// The footprint min(|uv|², 2 |p - centre|²) <= r2: the ellipse (None: not
/// one, whole rows) and the low-pass disk (centre, radius²). The flag is
/// false where f32 may decide the ellipse case the other way.
fn footprint(t: &[DVec3; 3], centre: DVec2, r2: f64) -> (Option<Ellipse>, (DVec2, f64), bool) {
    let disk = (centre, 0.5 * r2);
    let [tu, tv, tw] = *t;
    let p0 = DVec2::new(tu.z, tv.z) / tw.z;
    let (u, v) = (tu - p0.x * tw, tv - p0.y * tw);
    let (a, b, m) = (v.cross(tw), tw.cross(u), u.cross(v));
    let w = DVec3::new(1.0, 1.0, -r2);
    let q = |x: DVec3, y: DVec3| (x * y).dot(w);
    let (q11, q12, q22) = (q(a, a), q(a, b), q(b, b));
    let (q13, q23, q33) = (q(a, m), q(b, m), q(m, m));
    let det = q11 * q22 - q12 * q12;
    let scale = (a.length_squared() * b.length_squared()).max(f64::MIN_POSITIVE);
    let certain = (det - 1e-4 * q11 * q22).abs() > 1e-3 * scale
        && q11.abs() > 1e-4 * a.length_squared()
        && q22.abs() > 1e-4 * b.length_squared();
    if !(q11 > 0.0 && q22 > 0.0 && det > 1e-4 * q11 * q22) {
        return (None, disk, certain);
    }
    let e0 = DVec2::new(q12 * q23 - q22 * q13, q12 * q13 - q11 * q23) / det;
    let k = -(q33 + q13 * e0.x + q23 * e0.y);
    if k.is_nan() || k <= 0.0 {
        return (None, disk, false);
    }
    let half = DVec2::new((k / det * q22).sqrt(), (k / det * q11).sqrt());
    let ellipse = Ellipse {
        centre: p0 + e0,
        half,
        alpha: q12 / q11,
        beta: k / q11,
        gamma: det / q11 / q11,
        y_right: -q12 / q22 * half.x,
        y_left: q12 / q22 * half.x,
    };
    (Some(ellipse), disk, certain)
}

/// Tiles [x0, x1) of row `ty` the footprint reaches, within `rect`, with
/// the pixel-centre band and the spans grown by `margin` pixels.
fn footprint_row(
    ellipse: &Option<Ellipse>,
    (disk_centre, disk_r2): (DVec2, f64),
    ty: u32,
    rect: [u32; 4],
    margin: f64,
) -> (u32, u32) {
    let t = TILE as f64;
    let (ya, yb) = (ty as f64 * t - margin, ty as f64 * t + t - 1.0 + margin);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    match ellipse {
        None => (lo, hi) = (f64::NEG_INFINITY, f64::INFINITY),
        Some(e) => {
            let (y0, y1) = (
                (ya - e.centre.y).max(-e.half.y),
                (yb - e.centre.y).min(e.half.y),
            );
            if y0 <= y1 {
                let edge = |y: f64| (e.beta - e.gamma * y * y).max(0.0).sqrt();
                let (yr, yl) = (e.y_right.clamp(y0, y1), e.y_left.clamp(y0, y1));
                lo = e.centre.x - e.alpha * yl - edge(yl);
                hi = e.centre.x - e.alpha * yr + edge(yr);
            }
        }
    }
    let dy = disk_centre.y.clamp(ya, yb) - disk_centre.y;
    let h2 = disk_r2 - dy * dy;
    if h2 >= 0.0 {
        lo = lo.min(disk_centre.x - h2.sqrt());
        hi = hi.max(disk_centre.x + h2.sqrt());
    }
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return (rect[0], rect[0]);
    }
    let x0 = ((lo - margin - (t - 1.0)) / t).ceil();
    let x1 = ((hi + margin) / t).floor() + 1.0;
    let clamp = |x: f64| x.clamp(rect[0] as f64, rect[2] as f64) as u32;
    let from = clamp(x0);
    (from, clamp(x1).max(from))
}

fn tile_rows(rect: [u32; 4], row: impl Fn(u32) -> (u32, u32)) -> TileRows {
    TileRows {
        y0: rect[1],
        rows: (rect[1]..rect[3]).map(row).collect(),
    }
}

/// Preprocess of one surfel; None when culled.
fn project(p: &Params, i: usize, view: &View, degree: u32) -> Option<Projected> {
    let q = quat(p, i);
    let qn = {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        q.map(|v| v / n)
    };
    let r = rotation(qn);
    let su = p.log_scales[2 * i].exp();
    let sv = p.log_scales[2 * i + 1].exp();
    let mean = vec3(&p.means, i);
    let c = view.rotation * mean + view.translation;
    if c.z <= NEAR {
        return None;
    }
    let a = view.rotation * (r.x_axis * su);
    let b = view.rotation * (r.y_axis * sv);
    let tw = DVec3::new(a.z, b.z, c.z);
    let tu = view.fx * DVec3::new(a.x, b.x, c.x) + view.cx * tw;
    let tv = view.fy * DVec3::new(a.y, b.y, c.y) + view.cy * tw;
    let t = [tu, tv, tw];
    let n = view.rotation * r.z_axis;
    let cos = -c.dot(n);
    if cos == 0.0 {
        return None;
    }
    let normal = if cos > 0.0 { n } else { -n };
    let (centre, extent) = screen_box(&t, CUTOFF * CUTOFF)?;
    // The radius (the 3-sigma box's larger half-side) is the screen size
    // densification reads.
    let reach = extent.max(DVec2::splat(CUTOFF * FILTER_SIZE));
    let radius = reach.ceil().max_element();
    if !(centre.is_finite() && radius.is_finite()) {
        return None;
    }
    // Past rho = 2 ln(opacity / ALPHA_MIN) alpha < ALPHA_MIN: a faint surfel
    // reaches no pixel beyond that ellipse (and the low-pass disk of it).
    let opacity = 1.0 / (1.0 + (-p.opacity_logits[i]).exp());
    let faint = 2.0 * (opacity / ALPHA_MIN).ln();
    if faint.is_nan() || faint <= 0.0 {
        return None;
    }
    let (lo, hi) = pixel_box(&t, centre, reach, faint, 1.0)?;
    let rect = tile_box(lo, hi, view.tiles);
    if (rect[2] - rect[0]) * (rect[3] - rect[1]) == 0 {
        return None;
    }
    let (ellipse, disk, certain) = footprint(&t, centre, faint.min(CUTOFF * CUTOFF));
    let tiles = tile_rows(rect, |ty| footprint_row(&ellipse, disk, ty, rect, 0.0));
    if tiles.count() == 0 {
        return None;
    }
    // What f32 may give instead: the box grown or shrunk (its rounding),
    // and the spans by the f32 error of the footprint's edge.
    let slack = DVec2::splat(1e-5 * (centre.abs().max_element() + (hi - lo).max_element()));
    let rect_outer = match pixel_box(&t, centre, reach, faint, 1.0 + 1e-4) {
        Some((lo, hi)) => tile_box(lo - slack, hi + slack, view.tiles),
        None => [0, 0, view.tiles.0, view.tiles.1],
    };
    let rect_inner = match pixel_box(&t, centre, reach, faint, 1.0 - 1e-4) {
        Some((lo, hi)) => tile_box(lo + slack, hi - slack, view.tiles),
        None => [0; 4],
    };
    let size = ellipse.as_ref().map_or(0.0, |e| e.half.x + e.half.y);
    let margin = 1e-2 + 1e-5 * centre.abs().max_element() + 1e-3 * size;
    let tiles_outer = tile_rows(rect_outer, |ty| {
        if certain {
            footprint_row(&ellipse, disk, ty, rect_outer, margin)
        } else {
            (rect_outer[0], rect_outer[2])
        }
    });
    // Exactly edge-on in f32 is culled, and so may be a surfel at the
    // faintness limit: membership of every tile is uncertain.
    let edge_on = cos.abs() <= 1e-6 * c.length();
    let tiles_inner = if edge_on || faint <= 2e-3 || !certain {
        TileRows::default()
    } else {
        tile_rows(rect_inner, |ty| {
            footprint_row(&ellipse, disk, ty, rect_inner, -margin)
        })
    };
    let (color, _) = color(p, i, view, degree);
    Some(Projected {
        t,
        centre,
        radius,
        box_hi: hi,
        rect,
        tiles,
        tiles_outer,
        tiles_inner,
        opacity,
        color,
        normal,
        depth: c.z,
    })
}

/// Every surfel's preprocess, and the visible ones in front-to-back order
/// (f32 depth, ties by index: the GPU's stable sort of f32 bits).
pub fn project_all(
    params: &Params,
    camera: &Camera,
    settings: &RenderSettings,
) -> (Vec<Option<Projected>>, Vec<usize>) {
    let view = View::new(camera);
    let projected: Vec<_> = (0..params.len())
        .map(|i| project(params, i, &view, settings.sh_degree))
        .collect();
    let mut order: Vec<usize> = (0..params.len())
        .filter(|&i| projected[i].is_some())
        .collect();
    order.sort_by(|&a, &b| {
        let da = projected[a].as_ref().unwrap().depth as f32;
        let db = projected[b].as_ref().unwrap().depth as f32;
        da.total_cmp(&db).then(a.cmp(&b))
    });
    (projected, order)
}

/// One surfel's contribution at one pixel, with what the backward needs.
struct Hit {
    surfel: usize,
    /// Position + 1 in the pixel's tile list.
    entry: u32,
    alpha: f64,
    gauss: f64,
    clamped: bool,
    k: DVec3,
    l: DVec3,
    p: DVec3,
    s: DVec2,
    /// centre - pixel.
    d: DVec2,
    surfel_branch: bool,
    z: f64,
    m: f64,
    t_before: f64,
}

struct PixelResult {
    hits: Vec<Hit>,
    final_t: f64,
    band: bool,
}

fn near_cut(v: f64, cut: f64) -> bool {
    (v - cut).abs() <= 1e-4 * cut.abs().max(1e-6)
}

/// opacity · G at a pixel, before any cutoff.
fn raw_alpha(s: &Projected, pix: DVec2) -> f64 {
    let [tu, tv, tw] = s.t;
    let p = (pix.x * tw - tu).cross(pix.y * tw - tv);
    let uv = DVec2::new(p.x / p.z, p.y / p.z);
    let rho = uv
        .length_squared()
        .min(LOWPASS * (s.centre - pix).length_squared());
    s.opacity * (-0.5 * rho).exp()
}

fn pixel_hits(
    projected: &[Option<Projected>],
    order: &[usize],
    (px, py): (u32, u32),
    cutoff: Cutoff,
) -> PixelResult {
    let tile = (px / TILE, py / TILE);
    let pix = DVec2::new(px as f64, py as f64);
    let mut t = 1.0;
    let mut hits = Vec::new();
    let mut band = false;
    let mut entry = 0u32;
    for &i in order {
        let s = projected[i].as_ref().unwrap();
        if cutoff == Cutoff::Hard {
            // Membership f32 rounding could flip matters where the surfel shows.
            if s.tiles_outer.contains(tile) != s.tiles_inner.contains(tile) {
                band |= raw_alpha(s, pix) >= 0.5 * ALPHA_MIN;
            }
            if !s.tiles.contains(tile) {
                continue;
            }
        }
        entry += 1;
        let [tu, tv, tw] = s.t;
        let k = pix.x * tw - tu;
        let l = pix.y * tw - tv;
        let p = k.cross(l);
        if p.z == 0.0 {
            continue;
        }
        let uv = DVec2::new(p.x / p.z, p.y / p.z);
        let rho3d = uv.length_squared();
        let d = s.centre - pix;
        let rho2d = LOWPASS * d.length_squared();
        let surfel_branch = rho3d <= rho2d;
        // The plane's intersection where the surfel term wins, else the
        // centre's depth (hit_depth in glsl/include/surfel.glsl).
        let z = if surfel_branch {
            uv.x * tw.x + uv.y * tw.y + tw.z
        } else {
            tw.z
        };
        // Where the intersection is ill-conditioned (a ray grazing the plane,
        // or z cancelling far from the centre) f32 cannot reproduce it: an
        // estimate of the f32 error of z and of the distortion's m.
        let cond = k.length() * l.length() / p.z.abs();
        let z_error = 1e-7 * cond * ((uv.x * tw.x).abs() + (uv.y * tw.y).abs() + tw.z.abs());
        let m_error = FAR * NEAR / ((FAR - NEAR) * z * z) * z_error;
        let grazing = surfel_branch && (z_error > 1e-5 * z.abs() || m_error > 1e-6);
        band |= near_cut(rho3d, rho2d) || near_cut(z, NEAR);
        if z < NEAR {
            continue;
        }
        let gauss = (-0.5 * rho3d.min(rho2d)).exp();
        let raw = s.opacity * gauss;
        let (alpha, clamped) = match cutoff {
            Cutoff::Hard => (raw.min(ALPHA_MAX), raw > ALPHA_MAX),
            Cutoff::Smooth => (raw, false),
        };
        if cutoff == Cutoff::Hard {
            band |= near_cut(raw, ALPHA_MIN) || near_cut(raw, ALPHA_MAX);
            band |= grazing && raw >= 0.5 * ALPHA_MIN;
            if alpha < ALPHA_MIN {
                continue;
            }
            let test_t = t * (1.0 - alpha);
            band |= near_cut(test_t, T_MIN) || near_cut(t, 0.5);
            if test_t < T_MIN {
                break;
            }
        }
        let m = FAR / (FAR - NEAR) * (1.0 - NEAR / z);
        hits.push(Hit {
            surfel: i,
            entry,
            alpha,
            gauss,
            clamped,
            k,
            l,
            p,
            s: uv,
            d,
            surfel_branch,
            z,
            m,
            t_before: t,
        });
        t *= 1.0 - alpha;
    }
    PixelResult {
        hits,
        final_t: t,
        band,
    }
}

pub fn forward(
    params: &Params,
    camera: &Camera,
    settings: &RenderSettings,
    cutoff: Cutoff,
) -> Maps {
    let (w, h) = (camera.width, camera.height);
    let n = (w * h) as usize;
    let (projected, order) = project_all(params, camera, settings);
    let mut maps = Maps {
        width: w,
        height: h,
        data: vec![0.0; channel::ALL * n],
        last_contributor: vec![0; n],
        median_contributor: vec![0; n],
        band: vec![false; n],
    };
    for py in 0..h {
        for px in 0..w {
            let pixel = (py * w + px) as usize;
            let r = pixel_hits(&projected, &order, (px, py), cutoff);
            let mut out = [0.0; channel::ALL];
            let (mut m1, mut m2) = (0.0, 0.0);
            // The GPU's M1/M2 planes are of m shifted by the first contributor's.
            let shift = r.hits.first().map_or(0.0, |h| h.m);
            let (mut m1s, mut m2s) = (0.0, 0.0);
            for hit in &r.hits {
                let s = projected[hit.surfel].as_ref().unwrap();
                let w = hit.alpha * hit.t_before;
                let a = 1.0 - hit.t_before;
                out[channel::DISTORTION] += (hit.m * hit.m * a + m2 - 2.0 * hit.m * m1) * w;
                m1 += w * hit.m;
                m2 += w * hit.m * hit.m;
                m1s += w * (hit.m - shift);
                m2s += w * (hit.m - shift) * (hit.m - shift);
                for c in 0..3 {
                    out[channel::RED + c] += w * s.color[c];
                    out[channel::NORMAL + c] += w * s.normal[c];
                }
                out[channel::DEPTH] += w * hit.z;
                if hit.t_before > 0.5 {
                    out[channel::MEDIAN_DEPTH] = hit.z;
                    maps.median_contributor[pixel] = hit.entry;
                }
                maps.last_contributor[pixel] = hit.entry;
            }
            for c in 0..3 {
                out[channel::RED + c] += r.final_t * settings.background[c] as f64;
            }
            out[channel::ALPHA] = 1.0 - r.final_t;
            out[channel::FINAL_T] = r.final_t;
            out[channel::M1] = m1s;
            out[channel::M2] = m2s;
            out[channel::M_SHIFT] = shift;
            for (c, v) in out.iter().enumerate() {
                maps.data[c * n + pixel] = *v;
            }
            maps.band[pixel] = r.band;
        }
    }
    maps
}

/// Per-surfel gradients of the projected quantities.
#[derive(Clone, Default)]
struct ProjectedGrad {
    t: [DVec3; 3],
    centre: DVec2,
    opacity: f64,
    color: DVec3,
    normal: DVec3,
}

/// Gradients of L = Σ cotangent · maps over the first `channel::OUTPUTS`
/// planes; `cotangent` holds `channel::OUTPUTS` x H x W values.
pub fn backward(
    params: &Params,
    camera: &Camera,
    settings: &RenderSettings,
    cutoff: Cutoff,
    cotangent: &[f64],
) -> Gradients {
    let (w, h) = (camera.width, camera.height);
    let n = (w * h) as usize;
    assert_eq!(cotangent.len(), channel::OUTPUTS * n);
    let (projected, order) = project_all(params, camera, settings);
    let mut grads = vec![ProjectedGrad::default(); params.len()];
    let bg = DVec3::new(
        settings.background[0] as f64,
        settings.background[1] as f64,
        settings.background[2] as f64,
    );
    for py in 0..h {
        for px in 0..w {
            let pixel = (py * w + px) as usize;
            let v = |c: usize| cotangent[c * n + pixel];
            let v_color = DVec3::new(v(channel::RED), v(channel::GREEN), v(channel::BLUE));
            let v_normal = DVec3::new(
                v(channel::NORMAL),
                v(channel::NORMAL + 1),
                v(channel::NORMAL + 2),
            );
            let r = pixel_hits(&projected, &order, (px, py), cutoff);
            let hits = &r.hits;
            let weights: Vec<f64> = hits.iter().map(|h| h.alpha * h.t_before).collect();
            let a_total: f64 = weights.iter().sum();
            let m1: f64 = hits.iter().zip(&weights).map(|(h, w)| w * h.m).sum();
            let m2: f64 = hits.iter().zip(&weights).map(|(h, w)| w * h.m * h.m).sum();
            let median = hits.iter().rposition(|h| h.t_before > 0.5);
            // dL/dw_i, every output being linear in the weights given the values.
            let v_weight: Vec<f64> = hits
                .iter()
                .map(|hit| {
                    let s = projected[hit.surfel].as_ref().unwrap();
                    v_color.dot(s.color)
                        + v(channel::DEPTH) * hit.z
                        + v(channel::ALPHA)
                        + v_normal.dot(s.normal)
                        + v(channel::DISTORTION) * (hit.m * hit.m * a_total + m2 - 2.0 * hit.m * m1)
                })
                .collect();
            for (k, hit) in hits.iter().enumerate() {
                let s = projected[hit.surfel].as_ref().unwrap();
                let g = &mut grads[hit.surfel];
                let wk = weights[k];
                // w_i = α_i T_i: dw_k/dα_k = T_k, dw_i/dα_k = -w_i/(1-α_k) for i > k;
                // the background term carries T_final.
                let later: f64 = (k + 1..hits.len()).map(|i| v_weight[i] * weights[i]).sum();
                let v_alpha = v_weight[k] * hit.t_before
                    - (later + r.final_t * v_color.dot(bg)) / (1.0 - hit.alpha);
                let dm_dz = FAR * NEAR / ((FAR - NEAR) * hit.z * hit.z);
                let mut v_z = v(channel::DEPTH) * wk
                    + v(channel::DISTORTION) * 2.0 * wk * (hit.m * a_total - m1) * dm_dz;
                if median == Some(k) {
                    v_z += v(channel::MEDIAN_DEPTH);
                }
                g.color += wk * v_color;
                g.normal += wk * v_normal;
                let (v_opacity, v_gauss) = if hit.clamped {
                    (0.0, 0.0)
                } else {
                    (v_alpha * hit.gauss, v_alpha * s.opacity)
                };
                g.opacity += v_opacity;
                let v_rho = -0.5 * hit.gauss * v_gauss;
                // z = s·Tw.xy + Tw.z on the surfel branch, else Tw.z
                let [_, _, tw] = s.t;
                let mut v_s = DVec2::ZERO;
                if hit.surfel_branch {
                    v_s = v_z * DVec2::new(tw.x, tw.y) + v_rho * 2.0 * hit.s;
                    g.t[2] += v_z * DVec3::new(hit.s.x, hit.s.y, 1.0);
                } else {
                    g.t[2].z += v_z;
                    g.centre += v_rho * 2.0 * LOWPASS * hit.d;
                }
                // s = p.xy / p.z, p = k × l, k = x·Tw - Tu, l = y·Tw - Tv
                let pz = hit.p.z;
                let v_p = DVec3::new(
                    v_s.x / pz,
                    v_s.y / pz,
                    -(v_s.x * hit.p.x + v_s.y * hit.p.y) / (pz * pz),
                );
                let v_k = hit.l.cross(v_p);
                let v_l = v_p.cross(hit.k);
                g.t[0] -= v_k;
                g.t[1] -= v_l;
                g.t[2] += px as f64 * v_k + py as f64 * v_l;
            }
        }
    }
    let view = View::new(camera);
    let mut out = Gradients {
        params: params.zeros_like(),
        centre_ndc_norm: vec![0.0; params.len()],
        radius: vec![0.0; params.len()],
    };
    for (i, g) in grads.iter().enumerate() {
        if let Some(s) = &projected[i] {
            preprocess_backward(params, i, &view, settings.sh_degree, s, g, camera, &mut out);
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn preprocess_backward(
    p: &Params,
    i: usize,
    view: &View,
    degree: u32,
    s: &Projected,
    g: &ProjectedGrad,
    camera: &Camera,
    out: &mut Gradients,
) {
    let [tu, tv, tw] = s.t;
    let mut v_t = g.t;
    // centre = (f·(Tu∘Tw), f·(Tv∘Tw)), f = tvec / (tvec·(Tw∘Tw))
    let tvec = DVec3::new(CUTOFF * CUTOFF, CUTOFF * CUTOFF, -1.0);
    let d = tvec.dot(tw * tw);
    let f = tvec / d;
    let vc = g.centre;
    v_t[0] += vc.x * f * tw;
    v_t[1] += vc.y * f * tw;
    let v_d = -(vc.x * s.centre.x + vc.y * s.centre.y) / d;
    v_t[2] += vc.x * f * tu + vc.y * f * tv + v_d * 2.0 * tvec * tw;
    // Densification signal: the centre's gradient in NDC units (2DGS).
    let ndc = DVec2::new(
        v_t[0].z * tw.z * 0.5 * camera.width as f64,
        v_t[1].z * tw.z * 0.5 * camera.height as f64,
    );
    out.centre_ndc_norm[i] = ndc.length();
    out.radius[i] = s.radius;
    // Tu = fx (a.x, b.x, c.x) + cx Tw, Tv = fy (a.y, b.y, c.y) + cy Tw, Tw = (a.z, b.z, c.z)
    let column = |j: usize| {
        DVec3::new(
            view.fx * v_t[0][j],
            view.fy * v_t[1][j],
            view.cx * v_t[0][j] + view.cy * v_t[1][j] + v_t[2][j],
        )
    };
    let (v_a, v_b, v_c) = (column(0), column(1), column(2));
    let rt = view.rotation.transpose();
    let q = quat(p, i);
    let qnorm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let qn = q.map(|v| v / qnorm);
    let r = rotation(qn);
    let su = p.log_scales[2 * i].exp();
    let sv = p.log_scales[2 * i + 1].exp();
    let (wa, wb) = (rt * v_a, rt * v_b);
    out.params.log_scales[2 * i] += wa.dot(r.x_axis) * su;
    out.params.log_scales[2 * i + 1] += wb.dot(r.y_axis) * sv;
    let n = view.rotation * r.z_axis;
    let sign = if s.normal.dot(n) > 0.0 { 1.0 } else { -1.0 };
    let v_r = DMat3::from_cols(su * wa, sv * wb, sign * (rt * g.normal));
    let v_qn = rotation_backward(qn, v_r);
    let dot: f64 = (0..4).map(|j| v_qn[j] * qn[j]).sum();
    for j in 0..4 {
        out.params.quats[4 * i + j] += (v_qn[j] - qn[j] * dot) / qnorm;
    }
    let mut v_mean = rt * v_c;
    let sig = s.opacity;
    out.params.opacity_logits[i] += g.opacity * sig * (1.0 - sig);
    match p.color_model {
        ColorModel::Rgb => {
            for c in 0..3 {
                out.params.colors[3 * i + c] += g.color[c];
            }
        }
        ColorModel::Sh => {
            let offset = vec3(&p.means, i) - view.position;
            let dir = offset.normalize();
            let (b, gb) = sh_basis(degree, dir);
            let (_, clamped) = color(p, i, view, degree);
            let v_col = DVec3::new(
                if clamped[0] { 0.0 } else { g.color.x },
                if clamped[1] { 0.0 } else { g.color.y },
                if clamped[2] { 0.0 } else { g.color.z },
            );
            let sh = &p.colors[48 * i..48 * i + 48];
            let mut v_dir = DVec3::ZERO;
            for k in 0..SH_COEFFS {
                let coef = DVec3::new(sh[3 * k], sh[3 * k + 1], sh[3 * k + 2]);
                for c in 0..3 {
                    out.params.colors[48 * i + 3 * k + c] += b[k] * v_col[c];
                }
                v_dir += coef.dot(v_col) * gb[k];
            }
            v_mean += (v_dir - dir * dir.dot(v_dir)) / offset.length();
        }
    }
    for c in 0..3 {
        out.params.means[3 * i + c] += v_mean[c];
    }
}
