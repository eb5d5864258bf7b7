//! 2D Gaussian surfels and their rasterizer (docs/method.md §1, 2DGS).
//!
//! Conventions, fixed here and tested:
//! - Cameras are OpenCV pinholes (`crate::camera`); pixel (i, j) covers
//!   [i, i+1) x [j, j+1) in the intrinsics' frame, so its centre is (i+0.5, j+0.5).
//!   The rasterizer shifts the principal point by -0.5 ([`PIXEL_CENTRE`]) so that
//!   pixel centres are integers, which is exactly 2DGS's ndc2pix.
//! - Depth is camera z (not ray length), taken at the ray-splat intersection
//!   where the surfel's own Gaussian wins the min, and at the surfel centre
//!   where the screen-space low-pass wins (docs/method.md §1.4).
//! - Median depth is the depth of the last surfel met while transmittance > 0.5
//!   (0 where there is none).
//! - Normals are view-space (camera axes), each flipped to face the camera,
//!   accumulated as sum w·n (not normalised).
//! - The alpha clamp at 0.99 is differentiated exactly (no gradient through a clamped alpha).
pub mod ply;
mod raster;
mod surfels;

pub use raster::{
    EmitPush, ForwardRecord, FrameSize, GatherPush, PreprocessPush, RasterPush, Rasterizer,
    RenderSettings, RenderedFrame, SurfelBuffers, SurfelSet, STATS_FLOATS,
};
pub use surfels::{ColorModel, RandomSurfels, SurfelError, Surfels, SH_C0, SH_COEFFS, SH_FLOATS};

/// Rasterization constants of 2DGS, mirrored by glsl/include/surfel.glsl.
pub const TILE: u32 = 16;
pub const NEAR: f64 = 0.2;
pub const FAR: f64 = 100.0;
pub const ALPHA_MIN: f64 = 1.0 / 255.0;
pub const ALPHA_MAX: f64 = 0.99;
pub const T_MIN: f64 = 1e-4;
/// Bounding boxes cover `CUTOFF` standard deviations of the splat.
pub const CUTOFF: f64 = 3.0;
/// rho2d = LOWPASS · |pixel - centre|².
pub const LOWPASS: f64 = 2.0;
/// Smallest bounding-box radius, in pixels, before the ceil: CUTOFF · FILTER_SIZE.
/// 2DGS's truncated literal, kept so box sizes match it exactly.
#[allow(clippy::approx_constant)]
pub const FILTER_SIZE: f64 = 0.707106;
pub const PIXEL_CENTRE: f64 = 0.5;

/// Planes of the per-pixel output map (`RenderedFrame::maps`), each H x W, row-major.
pub mod channel {
    pub const RED: usize = 0;
    pub const GREEN: usize = 1;
    pub const BLUE: usize = 2;
    /// 1 - final transmittance.
    pub const ALPHA: usize = 3;
    /// Sum of w·z; divide by alpha for the expected depth.
    pub const DEPTH: usize = 4;
    pub const MEDIAN_DEPTH: usize = 5;
    /// Sum of w·n (view space), three planes.
    pub const NORMAL: usize = 6;
    pub const DISTORTION: usize = 9;
    /// Planes a loss can depend on (and the backward takes cotangents for).
    pub const OUTPUTS: usize = 10;
    /// What the backward replays from: final transmittance and the distortion
    /// sums M1 = Σ w·m', M2 = Σ w·m'², where m' = m - M_SHIFT and M_SHIFT is the
    /// first contributor's m. Distortion only depends on differences of m, and
    /// the shift keeps the f32 sums from cancelling.
    pub const FINAL_T: usize = 10;
    pub const M1: usize = 11;
    pub const M2: usize = 12;
    pub const M_SHIFT: usize = 13;
    pub const ALL: usize = 14;
}

/// Tiles in x and y for an image.
pub fn tile_grid(width: u32, height: u32) -> (u32, u32) {
    (width.div_ceil(TILE), height.div_ceil(TILE))
}
