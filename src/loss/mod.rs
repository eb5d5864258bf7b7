//! Training losses on the GPU (docs/method.md §2), each with its gradient image:
//! photometric (1 - λ)·L1 + λ·(1 - SSIM) with the 11x11 Gaussian window,
//! normal consistency against normals of the rendered depth, the alpha-mask
//! L1, and the depth distortion. One `record` writes dL/d(plane) for every
//! rasterizer output plane, ready for `Rasterizer::record_backward`.
use crate::camera::Camera;
use crate::gpu::{self, Buffer, Context, GpuError, Grid, Pipeline, Recorder, Specialization};
use crate::splat::channel;

const WORKGROUP: u32 = 256;
/// Pixels one blur invocation filters along its pass (glsl/loss/blur.comp).
const BLUR_STRIP: u32 = 16;

crate::shader_struct! {
    /// glsl/include/loss_push.glsl
    pub struct LossPush {
        pub intrinsics: [f32; 4],
        pub width: u32,
        pub height: u32,
        pub planes: u32,
        pub direction: u32,
        pub ssim_weight: f32,
        pub normal_weight: f32,
        pub mask_weight: f32,
        pub distortion_weight: f32,
        pub median_depth: u32,
        pub use_mask: u32,
    }
}

/// Where the loss values land (means, unweighted except the photometric term).
pub mod slot {
    pub const PHOTOMETRIC: usize = 0;
    pub const NORMAL: usize = 1;
    pub const MASK: usize = 2;
    pub const DISTORTION: usize = 3;
    pub const COUNT: usize = 4;
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    /// λ of (1 - λ)·L1 + λ·(1 - SSIM).
    pub ssim: f32,
    pub normal: f32,
    /// 0 turns the mask loss off.
    pub mask: f32,
    pub distortion: f32,
}

/// Which depth the normal-consistency term differentiates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthSource {
    Median,
    Expected,
}

/// Workgroups for one invocation per item.
fn groups(n: usize) -> Grid<'static> {
    Grid::Groups((n as u64).div_ceil(WORKGROUP as u64))
}

impl LossPush {
    fn new(camera: &Camera, weights: LossWeights, depth: DepthSource) -> Self {
        Self {
            intrinsics: [
                camera.fx as f32,
                camera.fy as f32,
                camera.cx as f32,
                camera.cy as f32,
            ],
            width: camera.width,
            height: camera.height,
            planes: 0,
            direction: 0,
            ssim_weight: weights.ssim,
            normal_weight: weights.normal,
            mask_weight: weights.mask,
            distortion_weight: weights.distortion,
            median_depth: (depth == DepthSource::Median) as u32,
            use_mask: (weights.mask != 0.0) as u32,
        }
    }
}

/// Each buffer holds at least its count of floats for a view of `camera`'s size.
fn check_sizes(camera: &Camera, need: &[(&Buffer<f32>, usize)]) -> gpu::Result<()> {
    match need.iter().find(|(b, n)| b.len() < *n) {
        Some((b, n)) => Err(GpuError::BufferSize {
            name: b.name().into(),
            problem: format!(
                "{} floats, {n} needed for a {}x{} view",
                b.len(),
                camera.width,
                camera.height
            ),
        }),
        None => Ok(()),
    }
}

struct Scratch {
    pixels: usize,
    stats: Buffer<f32>,
    blur_tmp: Buffer<f32>,
    partials: Buffer<f32>,
    dpoints: Buffer<f32>,
}

pub struct Losses {
    ctx: Context,
    prepare: Pipeline<LossPush>,
    blur: Pipeline<LossPush>,
    partials: Pipeline<LossPush>,
    photometric: Pipeline<LossPush>,
    geometry: Pipeline<LossPush>,
    depth_grad: Pipeline<LossPush>,
    scratch: Option<Scratch>,
}

impl Losses {
    pub fn new(ctx: &Context) -> gpu::Result<Self> {
        let spec = Specialization::workgroup(WORKGROUP);
        let p = |name: &str| Pipeline::new(ctx, name, &spec);
        Ok(Self {
            ctx: ctx.clone(),
            prepare: p("loss/ssim_prepare")?,
            blur: p("loss/blur")?,
            partials: p("loss/ssim_partials")?,
            photometric: p("loss/photometric_grad")?,
            geometry: p("loss/geometry")?,
            depth_grad: p("loss/depth_grad")?,
            scratch: None,
        })
    }

    fn scratch(&mut self, pixels: usize) -> gpu::Result<()> {
        if self.scratch.as_ref().is_none_or(|s| s.pixels != pixels) {
            let b = |name: &str, planes: usize| Buffer::new(&self.ctx, name, planes * pixels);
            self.scratch = Some(Scratch {
                pixels,
                stats: b("ssim statistics", 15)?,
                blur_tmp: b("ssim blur (x pass)", 15)?,
                partials: b("ssim partials", 9)?,
                dpoints: b("normal point gradients", 6)?,
            });
        }
        Ok(())
    }

    /// The SSIM statistics of `maps` against `target`, blurred (15 planes),
    /// their partials (ADDING the SSIM loss to `loss`), blurred (9 planes).
    fn record_ssim(
        &self,
        rec: &mut Recorder,
        base: &LossPush,
        maps: &Buffer<f32>,
        target: &Buffer<f32>,
        loss: &Buffer<f32>,
        s: &Scratch,
    ) -> gpu::Result<()> {
        let per_pixel = groups((base.width * base.height) as usize);
        rec.run(
            &self.prepare,
            &[
                maps.bind("Maps"),
                target.bind("Target"),
                s.stats.bind("Stats"),
            ],
            base,
            per_pixel,
        )?;
        self.record_blur(rec, base, &s.stats, &s.blur_tmp, 15, 0)?;
        self.record_blur(rec, base, &s.blur_tmp, &s.stats, 15, 1)?;
        rec.run(
            &self.partials,
            &[
                s.stats.bind("Stats"),
                s.partials.bind("Partials"),
                loss.bind("Loss"),
            ],
            base,
            per_pixel,
        )?;
        self.record_blur(rec, base, &s.partials, &s.blur_tmp, 9, 0)?;
        self.record_blur(rec, base, &s.blur_tmp, &s.partials, 9, 1)
    }

    /// The separable Gaussian blur of `planes` planes along x (`direction`
    /// 0) or y (1), in strips of `BLUR_STRIP` pixels.
    fn record_blur(
        &self,
        rec: &mut Recorder,
        base: &LossPush,
        src: &Buffer<f32>,
        dst: &Buffer<f32>,
        planes: usize,
        direction: u32,
    ) -> gpu::Result<()> {
        let push = LossPush {
            planes: planes as u32,
            direction,
            ..*base
        };
        let (along, lines) = match direction {
            0 => (base.width, base.height),
            _ => (base.height, base.width),
        };
        let strips = along.div_ceil(BLUR_STRIP) as usize * lines as usize;
        rec.run(
            &self.blur,
            &[src.bind("Src"), dst.bind("Dst")],
            &push,
            groups(planes * strips),
        )
    }

    /// Records every loss of one rendered view. `maps` are the rasterizer's
    /// planes, `target` holds RGB and the mask (4 planes), `v_maps` receives
    /// dL/d(plane) for the first `channel::OUTPUTS` planes and `loss` (at
    /// least `slot::COUNT` floats, zeroed by the caller) the loss values.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        rec: &mut Recorder,
        camera: &Camera,
        maps: &Buffer<f32>,
        target: &Buffer<f32>,
        weights: LossWeights,
        depth: DepthSource,
        v_maps: &Buffer<f32>,
        loss: &Buffer<f32>,
    ) -> gpu::Result<()> {
        let pixels = (camera.width * camera.height) as usize;
        let need = [
            (maps, channel::ALL * pixels),
            (target, 4 * pixels),
            (v_maps, channel::OUTPUTS * pixels),
            (loss, slot::COUNT),
        ];
        check_sizes(camera, &need)?;
        let base = LossPush::new(camera, weights, depth);
        self.scratch(pixels)?;
        let s = self.scratch.as_ref().unwrap();
        rec.begin_scope("losses");
        self.record_ssim(rec, &base, maps, target, loss, s)?;
        let per_pixel = groups(pixels);
        rec.run(
            &self.photometric,
            &[
                maps.bind("Maps"),
                target.bind("Target"),
                s.partials.bind("Blurred"),
                v_maps.bind("VMaps"),
                loss.bind("Loss"),
            ],
            &base,
            per_pixel,
        )?;
        rec.run(
            &self.geometry,
            &[
                maps.bind("Maps"),
                target.bind("Target"),
                v_maps.bind("VMaps"),
                s.dpoints.bind("DPoints"),
                loss.bind("Loss"),
            ],
            &base,
            per_pixel,
        )?;
        rec.run(
            &self.depth_grad,
            &[
                maps.bind("Maps"),
                s.dpoints.bind("DPoints"),
                v_maps.bind("VMaps"),
            ],
            &base,
            per_pixel,
        )?;
        rec.end_scope();
        Ok(())
    }
}
