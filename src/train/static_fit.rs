//! The static fit: 2DGS on the images of one timestamp (or on all images as
//! one static scene). It is the paper's canonical warm-up and the core the
//! dynamic trainer reuses every step: render, losses, backward, fused Adam,
//! densification, all on the GPU with one host wait per step.
use super::{Densifier, DensifySettings, SurfelState};
use crate::camera::Camera;
use crate::data::TargetImage;
use crate::gpu::{self, Buffer, Context, Recorder};
use crate::loss::{slot, DepthSource, LossWeights, Losses};
use crate::optim::{log_linear, Adam, AdamSettings, ParamGroup};
use crate::rng::Pcg32;
use crate::splat::{channel, Rasterizer, RenderSettings, Surfels};

/// Schedule and weights; defaults are 2DGS's (NOTES §2).
#[derive(Clone, Debug, PartialEq)]
pub struct StaticConfig {
    pub iterations: u64,
    pub background: [f32; 3],
    pub weights: LossWeights,
    /// Distortion and normal consistency switch on at these iterations.
    pub distortion_from: u64,
    pub normal_from: u64,
    /// The mask weight decays linearly to 0 by the end.
    pub mask_decay: bool,
    pub depth: DepthSource,
    pub densify_from: u64,
    pub densify_until: u64,
    pub densify_every: u64,
    pub opacity_reset_every: u64,
    pub sh_degree_every: u64,
    pub densify: DensifySettings,
    /// Learning rates (position ones are multiplied by the scene extent).
    pub lr_position: (f64, f64),
    pub lr_sh_dc: f64,
    pub lr_opacity: f64,
    pub lr_scaling: f64,
    pub lr_rotation: f64,
    pub seed: u64,
}

impl Default for StaticConfig {
    fn default() -> Self {
        Self {
            iterations: 30_000,
            background: [0.0; 3],
            weights: LossWeights::default(),
            distortion_from: 3_000,
            normal_from: 7_000,
            mask_decay: true,
            depth: DepthSource::Median,
            densify_from: 500,
            densify_until: 15_000,
            densify_every: 100,
            opacity_reset_every: 3_000,
            sh_degree_every: 1_000,
            densify: DensifySettings::default(),
            lr_position: (1.6e-4, 1.6e-6),
            lr_sh_dc: 2.5e-3,
            lr_opacity: 0.05,
            lr_scaling: 5e-3,
            lr_rotation: 1e-3,
            seed: 0,
        }
    }
}

/// One line of the training log.
#[derive(Clone, Debug)]
pub struct StepLog {
    pub iteration: u64,
    pub loss: f64,
    pub photometric: f64,
    pub psnr: f64,
    pub surfels: usize,
    pub step_ms: f64,
}

/// 2DGS's scene extent: 1.1 x the largest camera distance from their mean.
pub fn camera_extent(cameras: &[Camera]) -> f64 {
    let centres: Vec<_> = cameras.iter().map(|c| c.centre()).collect();
    let mean = centres.iter().fold(glam::DVec3::ZERO, |a, c| a + *c) / centres.len().max(1) as f64;
    1.1 * centres
        .iter()
        .map(|c| (*c - mean).length())
        .fold(0.0, f64::max)
        .max(1e-6)
}

pub fn psnr(mse: f64) -> f64 {
    -10.0 * mse.max(1e-20).log10()
}

pub struct StaticFit {
    pub state: SurfelState,
    pub log: Vec<StepLog>,
    pub extent: f64,
}

/// Mean squared error of the RGB planes of `maps` against `target` planes.
pub fn rgb_mse(maps: &[f32], target: &[f32], pixels: usize) -> f64 {
    let mut s = 0.0;
    for i in 0..3 * pixels {
        let d = (maps[i] - target[i]) as f64;
        s += d * d;
    }
    s / (3 * pixels) as f64
}

/// Fits `initial` surfels to the views; `progress` sees every log line.
pub fn fit_static(
    ctx: &Context,
    cameras: &[Camera],
    images: &[TargetImage],
    initial: &Surfels,
    config: &StaticConfig,
    progress: &mut dyn FnMut(&StepLog),
) -> gpu::Result<StaticFit> {
    let extent = camera_extent(cameras);
    let mut state = SurfelState::new(ctx, initial)?;
    let mut raster = Rasterizer::new(ctx)?;
    let mut losses = Losses::new(ctx)?;
    let adam = Adam::new(ctx, AdamSettings::default())?;
    let mut densifier = Densifier::new(ctx)?;
    let mut rec = Recorder::new(ctx)?;
    let mut rng = Pcg32::new(config.seed);
    let max_pixels = cameras
        .iter()
        .map(|c| (c.width * c.height) as usize)
        .max()
        .unwrap_or(1);
    let target = Buffer::<f32>::new(ctx, "target", 4 * max_pixels)?;
    let v_maps = Buffer::<f32>::new(ctx, "v_maps", channel::OUTPUTS * max_pixels)?;
    let loss_buf = Buffer::<f32>::new(ctx, "losses", slot::COUNT)?;
    let mut log = Vec::new();
    let mut planes_cache: Vec<Option<Vec<f32>>> = vec![None; images.len()];
    for it in 1..=config.iterations {
        let start = std::time::Instant::now();
        let v = rng.below(cameras.len() as u32) as usize;
        let cam = &cameras[v];
        let pixels = (cam.width * cam.height) as usize;
        let planes = planes_cache[v].get_or_insert_with(|| images[v].planes(config.background));
        target.upload(planes)?;
        let settings = RenderSettings {
            background: config.background,
            sh_degree: ((it - 1) / config.sh_degree_every.max(1)).min(3) as u32,
        };
        let mut weights = config.weights;
        if it < config.distortion_from {
            weights.distortion = 0.0;
        }
        if it < config.normal_from {
            weights.normal = 0.0;
        }
        if config.mask_decay {
            weights.mask *= 1.0 - (it as f32 / config.iterations as f32);
        }
        if !images[v].has_mask {
            weights.mask = 0.0;
        }
        let lr_pos = log_linear(
            config.lr_position.0,
            config.lr_position.1,
            it,
            config.iterations,
        ) * extent;
        rec.fill(&loss_buf, 0);
        rec.barrier();
        let set = state.params.set();
        raster.record_forward(&mut rec, &set, cam, &settings)?;
        losses.record(
            &mut rec,
            cam,
            raster.maps().unwrap(),
            &target,
            weights,
            config.depth,
            &v_maps,
            &loss_buf,
        )?;
        raster.record_backward(&mut rec, &set, &v_maps, &state.grads.set(), &state.stats)?;
        let g = &state.grads;
        let p = &state.params;
        let [a0, a1, a2, a3, a4] = &mut state.adam;
        let group =
            |params, grads, state, per: u32, first: u32, lr_first: f64, lr_rest: f64| ParamGroup {
                params,
                grads,
                state,
                per_item: per,
                first_count: first,
                lr_first,
                lr_rest,
                mask: None,
            };
        let stride = p.color_model.stride() as u32;
        adam.record(
            &mut rec,
            &mut [
                group(&p.means, &g.means, a0, 3, 3, lr_pos, lr_pos),
                group(
                    &p.quats,
                    &g.quats,
                    a1,
                    4,
                    4,
                    config.lr_rotation,
                    config.lr_rotation,
                ),
                group(
                    &p.log_scales,
                    &g.log_scales,
                    a2,
                    2,
                    2,
                    config.lr_scaling,
                    config.lr_scaling,
                ),
                group(
                    &p.opacity_logits,
                    &g.opacity_logits,
                    a3,
                    1,
                    1,
                    config.lr_opacity,
                    config.lr_opacity,
                ),
                group(
                    &p.colors,
                    &g.colors,
                    a4,
                    stride,
                    3.min(stride),
                    config.lr_sh_dc,
                    config.lr_sh_dc / 20.0,
                ),
            ],
        )?;
        rec.submit()?;
        raster.finish_frame()?;
        let l = loss_buf.download()?;
        let maps_rgb = raster.maps().unwrap().download_prefix(3 * pixels)?;
        let mse = rgb_mse(&maps_rgb, planes, pixels);
        let photometric = l[slot::PHOTOMETRIC] as f64;
        let loss = photometric
            + weights.normal as f64 * l[slot::NORMAL] as f64
            + weights.mask as f64 * l[slot::MASK] as f64
            + weights.distortion as f64 * l[slot::DISTORTION] as f64;
        if !loss.is_finite() {
            return Err(gpu::GpuError::DeviceLimit(format!(
                "the loss became {loss} at iteration {it} (photometric {photometric}): training diverged"
            )));
        }
        if it >= config.densify_from && it <= config.densify_until && it % config.densify_every == 0
        {
            let screen = it > config.opacity_reset_every;
            state = densifier.densify(
                &mut rec,
                state,
                extent as f32,
                &config.densify,
                screen,
                it as u32,
            )?;
        }
        if config.opacity_reset_every > 0
            && it % config.opacity_reset_every == 0
            && it <= config.densify_until
        {
            densifier.record_opacity_reset(&mut rec, &state, 0.01)?;
            rec.submit()?;
        }
        let entry = StepLog {
            iteration: it,
            loss,
            photometric,
            psnr: psnr(mse),
            surfels: state.count(),
            step_ms: start.elapsed().as_secs_f64() * 1e3,
        };
        progress(&entry);
        log.push(entry);
    }
    Ok(StaticFit { state, log, extent })
}
