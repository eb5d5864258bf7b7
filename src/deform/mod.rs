//! The space-time deformation field (docs/method.md §3, as 4DGaussians): six feature
//! planes over (x, y, z, t) at several resolutions, multiplied within a level
//! and concatenated across levels, decoded by a small MLP into deltas of
//! position, rotation, log-scales and an opacity term, applied to the
//! canonical surfels.
//!
//! Conventions: xyz are normalised into [-1, 1] by the field's box and t in
//! [0, 1] maps to [-1, 1] (the whole time axis is used; 4DGaussians feeds t
//! unscaled and uses only half of it). Sampling is bilinear with
//! corner-aligned texels and border clamping (no gradient to a clamped
//! coordinate).
mod field;

pub use field::{
    preferred_surfels_per_invocation, DeformPush, Field, FieldBuffers, RegularisePush,
    RegulariserWeights,
};

/// A field shape the kernels do not support: what is wrong, naming the sizes.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UnsupportedField(pub String);

/// How the opacity term Θ changes a canonical opacity logit o (docs/method.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpacityMode {
    /// σ(o): no opacity deformation.
    None,
    /// σ(o + Θ).
    Addition,
    /// σ(o)·σ(Θ).
    Multiplication,
    /// σ(o·σ(Θ)), the paper's composition.
    Composition,
}

/// Named in configs and checkpoints by `train::config`'s `Named` table.
impl OpacityMode {
    /// The code glsl/include/field.glsl uses.
    pub fn code(self) -> u32 {
        self as u32
    }
}

/// Planes in order; each is (axis along the plane's width, axis along its
/// height), axes 0..2 = x, y, z and 3 = t.
pub const PLANES: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
/// Whether a plane has a time axis.
pub fn is_time_plane(p: usize) -> bool {
    PLANES[p].1 == 3
}

/// Outputs of the decoder heads, in order: position, rotation, log-scale, opacity.
pub const HEADS: [usize; 4] = [3, 4, 2, 1];
pub const MAX_LEVELS: usize = 4;
/// The kernels read the MLP from this many uniform blocks of this many floats
/// (MLP_CHUNKS, MLP_CHUNK_VEC4S in glsl/include/field.glsl).
pub const MLP_CHUNKS: usize = 6;
pub const MLP_CHUNK_FLOATS: usize = crate::gpu::UNIFORM_BLOCK_BYTES as usize / 4;
/// Largest feature width (channels x levels) and MLP width the kernels hold.
pub const MAX_WIDTH: u32 = 128;

/// A trained field's parameters on the host: what deforming needs.
#[derive(Clone, Copy, Debug)]
pub struct FieldParams<'a> {
    pub config: &'a FieldConfig,
    pub planes: &'a [f32],
    pub mlp: &'a [f32],
}

#[derive(Clone, Debug, PartialEq)]
pub struct FieldConfig {
    /// Features per plane texel and level (C).
    pub channels: u32,
    /// Spatial resolution of level 0; level l has `spatial_resolution * multires[l]`.
    pub spatial_resolution: u32,
    pub multires: Vec<u32>,
    pub time_resolution: u32,
    /// MLP width W.
    pub width: u32,
    pub opacity_mode: OpacityMode,
    /// Box the xyz coordinates are normalised by: (min, max).
    pub aabb: ([f32; 3], [f32; 3]),
}

impl FieldConfig {
    /// docs/method.md §3 defaults for D-NeRF scenes (C 32, W 64); `time_resolution`
    /// per scene (25..100; 50 is a middle default).
    pub fn dnerf(time_resolution: u32, aabb: ([f32; 3], [f32; 3])) -> Self {
        Self {
            channels: 32,
            spatial_resolution: 64,
            multires: vec![1, 2],
            time_resolution,
            width: 64,
            opacity_mode: OpacityMode::Composition,
            aabb,
        }
    }

    /// docs/method.md §3 defaults for multi-view data (C 16, W 128, time 150).
    pub fn multiview(aabb: ([f32; 3], [f32; 3])) -> Self {
        Self {
            channels: 16,
            time_resolution: 150,
            width: 128,
            ..Self::dnerf(150, aabb)
        }
    }

    pub fn levels(&self) -> usize {
        self.multires.len()
    }

    pub fn feature_width(&self) -> usize {
        self.channels as usize * self.levels()
    }

    /// Floats per surfel of the activations the forward keeps for the
    /// backward: the features, relu(trunk), each head's pre-activations and
    /// the opacity head's output (glsl/include/field.glsl, act_at).
    pub fn activation_floats(&self) -> usize {
        self.feature_width() + 5 * self.width as usize + 4
    }

    /// Texels along `axis` at `level`.
    pub fn resolution(&self, level: usize, axis: usize) -> usize {
        if axis == 3 {
            self.time_resolution as usize
        } else {
            (self.spatial_resolution * self.multires[level]) as usize
        }
    }

    /// (offset in floats, width, height) of plane `p` of `level` in the plane
    /// array; texel (i, j) channel c is at offset + (j * width + i) * C + c.
    pub fn plane_layout(&self, level: usize, p: usize) -> (usize, usize, usize) {
        let mut offset = 0;
        for l in 0..self.levels() {
            for (q, &(a, b)) in PLANES.iter().enumerate() {
                let (w, h) = (self.resolution(l, a), self.resolution(l, b));
                if (l, q) == (level, p) {
                    return (offset, w, h);
                }
                offset += w * h * self.channels as usize;
            }
        }
        unreachable!("plane {p} of level {level}")
    }

    pub fn plane_floats(&self) -> usize {
        let (o, w, h) = self.plane_layout(self.levels() - 1, 5);
        o + w * h * self.channels as usize
    }

    /// Offsets of the MLP parameters in one flat array: trunk weight (W x F,
    /// row-major out x in) and bias, then per head W1 (W x W), b1, W2 (out x W),
    /// b2 padded to 4 floats, so every row and block starts on a vec4 (the
    /// kernels load weights four at a time). Padding stays 0: nothing reads it.
    pub fn mlp_layout(&self) -> MlpLayout {
        let (w, f) = (self.width as usize, self.feature_width());
        let mut at = w * f + w;
        let heads = HEADS.map(|out| {
            let h = HeadLayout {
                w1: at,
                b1: at + w * w,
                w2: at + w * w + w,
                b2: at + w * w + w + out * w,
                out,
            };
            at = h.b2 + 4;
            h
        });
        MlpLayout {
            trunk_w: 0,
            trunk_b: w * f,
            heads,
            len: at,
        }
    }

    /// Checks the sizes the kernels support; names the bad field.
    pub fn validate(&self) -> Result<(), UnsupportedField> {
        if self.channels == 0 || self.multires.is_empty() || self.multires.len() > MAX_LEVELS {
            return Err(UnsupportedField(format!(
                "field needs channels > 0 and 1..={MAX_LEVELS} multires levels (got {} channels, {:?})",
                self.channels, self.multires
            )));
        }
        if self.feature_width() > MAX_WIDTH as usize || self.width == 0 || self.width > MAX_WIDTH {
            return Err(UnsupportedField(format!(
                "field feature width (channels x levels = {}) and MLP width ({}) must be 1..={MAX_WIDTH}",
                self.feature_width(),
                self.width
            )));
        }
        if !self.width.is_multiple_of(4) || !self.channels.is_multiple_of(4) {
            return Err(UnsupportedField(format!(
                "field MLP width ({}) and channels ({}) must be multiples of 4",
                self.width, self.channels
            )));
        }
        let mlp_floats = self.mlp_layout().len;
        if mlp_floats > MLP_CHUNKS * MLP_CHUNK_FLOATS {
            return Err(UnsupportedField(format!(
                "field MLP of {mlp_floats} floats exceeds the kernels' {MLP_CHUNKS} uniform blocks of {MLP_CHUNK_FLOATS}"
            )));
        }
        if self.spatial_resolution < 2 || self.time_resolution < 2 || self.multires.contains(&0) {
            return Err(UnsupportedField(format!(
                "plane resolutions must be at least 2 (spatial {} x {:?}, time {})",
                self.spatial_resolution, self.multires, self.time_resolution
            )));
        }
        let (lo, hi) = self.aabb;
        if (0..3).any(|i| hi[i] <= lo[i] || !lo[i].is_finite() || !hi[i].is_finite()) {
            return Err(UnsupportedField(format!(
                "field box min {lo:?} must be below max {hi:?}"
            )));
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadLayout {
    pub w1: usize,
    pub b1: usize,
    pub w2: usize,
    pub b2: usize,
    pub out: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MlpLayout {
    pub trunk_w: usize,
    pub trunk_b: usize,
    pub heads: [HeadLayout; 4],
    pub len: usize,
}

/// Initial parameters (docs/method.md §3): time planes one, spatial planes uniform in
/// [0.1, 0.5], MLP weights Xavier-uniform, biases zero.
pub fn init_params(config: &FieldConfig, rng: &mut crate::rng::Pcg32) -> (Vec<f32>, Vec<f32>) {
    let mut planes = vec![0.0f32; config.plane_floats()];
    for l in 0..config.levels() {
        for p in 0..6 {
            let (o, w, h) = config.plane_layout(l, p);
            for v in &mut planes[o..o + w * h * config.channels as usize] {
                *v = if is_time_plane(p) {
                    1.0
                } else {
                    0.1 + 0.4 * rng.next_f32()
                };
            }
        }
    }
    let layout = config.mlp_layout();
    let mut mlp = vec![0.0f32; layout.len];
    let (w, f) = (config.width as usize, config.feature_width());
    let mut xavier = |at: usize, outs: usize, ins: usize| {
        let a = (6.0 / (ins + outs) as f32).sqrt();
        for v in &mut mlp[at..at + outs * ins] {
            *v = a * (2.0 * rng.next_f32() - 1.0);
        }
    };
    xavier(layout.trunk_w, w, f);
    for h in layout.heads {
        xavier(h.w1, w, w);
        xavier(h.w2, h.out, w);
    }
    (planes, mlp)
}
