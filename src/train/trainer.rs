//! The training step shared by the static fit (2DGS, the paper's canonical
//! warm-up) and the space-time fit: (field forward →) render → losses →
//! backward (→ field backward, plane regularisers) → fused Adam, then
//! densification and opacity resets on schedule. All on the GPU with one
//! host wait per step.
use super::{Densifier, Schedule, SurfelArrays, SurfelState, TrainError};
use crate::camera::Camera;
use crate::data::TargetImage;
use crate::deform::{init_params, Field, FieldBuffers, FieldConfig, FieldParams};
use crate::gpu::{self, Buffer, Context, Recorder};
use crate::loss::{slot, LossWeights, Losses};
use crate::metrics;
use crate::model::Model;
use crate::optim::{log_linear, Adam, AdamGroup, AdamSettings, ParamGroup};
use crate::rng::Pcg32;
use crate::splat::{channel, Rasterizer, RenderSettings, SurfelBuffers, SurfelSet, Surfels};

/// One line of the training log.
#[derive(Clone, Debug)]
pub struct StepLog {
    pub iteration: u64,
    pub loss: f64,
    pub photometric: f64,
    pub psnr: f64,
    pub surfels: usize,
    pub step_ms: f64,
    /// Mean time of the step's views.
    pub time: f64,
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

/// The field, its optimiser state and the per-surfel deformed buffers.
struct FieldStage {
    field: Field,
    params: FieldBuffers,
    grads: FieldBuffers,
    adam_planes: AdamGroup,
    adam_mlp: AdamGroup,
    deformed: SurfelBuffers,
    v_deformed: SurfelBuffers,
    /// What the field's forward keeps for its backward.
    activations: Buffer<f32>,
}

/// The optimiser over one stage's schedule; `Session` drives it.
pub(super) struct Trainer {
    ctx: Context,
    schedule: Schedule,
    state: SurfelState,
    field: Option<FieldStage>,
    extent: f64,
    raster: Rasterizer,
    losses: Losses,
    adam: Adam,
    densifier: Densifier,
    rec: Recorder,
    target: Buffer<f32>,
    v_maps: Buffer<f32>,
    loss_buf: Buffer<f32>,
    /// The plane regularisers' loss (glsl/deform/regularise.comp adds to [0]).
    reg_loss: Buffer<f32>,
    planes_cache: Vec<Option<Vec<f32>>>,
    /// Iterations done (of the current stage).
    iteration: u64,
    /// GPU scope times of the last step's submit.
    last_times: Vec<crate::gpu::ScopeTime>,
    /// Surfel-tile pairs of the last frame.
    last_pairs: u32,
    /// Pixels of the largest image it trains on, which the per-pixel
    /// surfel limit counts: its cameras' largest until a session trains a
    /// stage at a smaller side.
    image_pixels: usize,
    /// Whether densification may add surfels (a time budget stops it).
    surfel_growth: bool,
    /// The most surfels the device's buffers hold (0: no limit): see
    /// `fit_to_device`.
    device_surfels: usize,
}

/// Floats of the largest per-surfel buffer: `field`'s activations or the SH
/// colours, whichever is larger.
pub(crate) fn surfel_floats(field: &FieldConfig) -> usize {
    field.activation_floats().max(crate::splat::SH_FLOATS)
}

/// The most surfels a device's largest buffer (`range` bytes) holds.
pub(crate) fn surfel_capacity(range: u64, field: &FieldConfig) -> usize {
    (range / (4 * surfel_floats(field) as u64)) as usize
}

impl Trainer {
    pub fn new(
        ctx: &Context,
        cameras: &[Camera],
        initial: &Surfels,
        schedule: Schedule,
    ) -> gpu::Result<Self> {
        Self::with_state(ctx, cameras, SurfelState::new(ctx, initial)?, schedule)
    }

    fn with_state(
        ctx: &Context,
        cameras: &[Camera],
        state: SurfelState,
        schedule: Schedule,
    ) -> gpu::Result<Self> {
        let max_pixels = cameras
            .iter()
            .map(|c| (c.width * c.height) as usize)
            .max()
            .unwrap_or(1);
        Ok(Self {
            ctx: ctx.clone(),
            schedule,
            state,
            field: None,
            extent: camera_extent(cameras),
            raster: Rasterizer::new(ctx)?,
            losses: Losses::new(ctx)?,
            adam: Adam::new(ctx, AdamSettings::default())?,
            densifier: Densifier::new(ctx)?,
            rec: Recorder::new(ctx)?,
            target: Buffer::new(ctx, "target", 4 * max_pixels)?,
            v_maps: Buffer::new(ctx, "v_maps", channel::OUTPUTS * max_pixels)?,
            loss_buf: Buffer::new(ctx, "losses", slot::COUNT)?,
            reg_loss: Buffer::new(ctx, "regulariser loss", 1)?,
            planes_cache: Vec::new(),
            iteration: 0,
            last_times: Vec::new(),
            last_pairs: 0,
            image_pixels: max_pixels,
            surfel_growth: true,
            device_surfels: 0,
        })
    }

    /// Barriers the trainer's recorder has placed so far.
    pub fn barriers(&self) -> u64 {
        self.rec.barriers()
    }

    /// Iterations done of the current stage.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    pub fn surfel_count(&self) -> usize {
        self.state.count()
    }

    /// Whether the field is on (the joint stage).
    pub fn has_field(&self) -> bool {
        self.field.is_some()
    }

    /// GPU scope times of the last step.
    pub fn last_times(&self) -> &[crate::gpu::ScopeTime] {
        &self.last_times
    }

    /// Surfel-tile pairs of the last frame.
    pub fn last_pairs(&self) -> u32 {
        self.last_pairs
    }

    /// The canonical surfels as they are now.
    pub fn download_surfels(&self) -> gpu::Result<Surfels> {
        self.state.params().download()
    }

    /// Follows `schedule` from the next step on.
    pub fn set_schedule(&mut self, schedule: Schedule) {
        self.schedule = schedule;
    }

    /// Densification's per-pixel limit counts images of `pixels`.
    pub fn set_image_pixels(&mut self, pixels: usize) {
        self.image_pixels = pixels;
    }

    /// Whether densification may add surfels.
    pub fn set_surfel_growth(&mut self, growth: bool) {
        self.surfel_growth = growth;
    }

    /// Iterations count from 0 again (profiling a checkpoint's stage).
    pub fn restart_count(&mut self) {
        self.iteration = 0;
    }

    /// Densification grows no further than the device's buffers hold with
    /// `field`'s activations (`surfel_capacity`).
    pub fn fit_to_device(&mut self, field: &FieldConfig) {
        self.device_surfels = surfel_capacity(self.ctx.info().max_storage_buffer_range, field);
    }

    /// Densification's surfel limit (0: none).
    fn max_surfels(&self) -> usize {
        let per_pixel = self.schedule.densify.max_per_pixel as f64;
        let limits = [
            if per_pixel > 0.0 {
                ((per_pixel * self.image_pixels as f64) as usize).max(1)
            } else {
                0
            },
            self.device_surfels,
            if self.surfel_growth {
                0
            } else {
                self.state.count().max(1)
            },
        ];
        limits.into_iter().filter(|&l| l > 0).min().unwrap_or(0)
    }

    /// Switches the deformation field on (the joint stage) and restarts the schedule.
    pub fn enable_field(&mut self, config: &FieldConfig, seed: u64) -> gpu::Result<()> {
        let field = Field::new(&self.ctx, config)?;
        let params = FieldBuffers::new(&self.ctx, "field", config)?;
        let (planes, mlp) = init_params(config, &mut Pcg32::new(seed));
        params.planes.upload(&planes)?;
        params.mlp.upload(&mlp)?;
        let grads = FieldBuffers::new(&self.ctx, "field grads", config)?;
        grads.record_zero(&mut self.rec);
        self.rec.submit()?;
        let n = self.state.count();
        let model = self.state.params().color_model;
        let activations = Buffer::new(&self.ctx, "field activations", field.activation_floats(n))?;
        self.field = Some(FieldStage {
            field,
            activations,
            adam_planes: AdamGroup::new(&self.ctx, "planes", params.planes.len())?,
            adam_mlp: AdamGroup::new(&self.ctx, "mlp", params.mlp.len())?,
            params,
            grads,
            deformed: SurfelBuffers::new(&self.ctx, "deformed", n, model)?,
            v_deformed: SurfelBuffers::new(&self.ctx, "v_deformed", n, model)?,
        });
        self.iteration = 0;
        Ok(())
    }

    fn resize_field_buffers(&mut self) -> gpu::Result<()> {
        let n = self.state.count();
        let model = self.state.params().color_model;
        if let Some(f) = &mut self.field {
            if f.deformed.count != n {
                f.deformed = SurfelBuffers::new(&self.ctx, "deformed", n, model)?;
                f.v_deformed = SurfelBuffers::new(&self.ctx, "v_deformed", n, model)?;
                let floats = f.field.activation_floats(n);
                f.activations = Buffer::new(&self.ctx, "field activations", floats)?;
            }
        }
        Ok(())
    }

    /// Densification and the opacity reset at iteration `it`, when their
    /// schedules fall on it.
    fn densify_when_due(&mut self, it: u64, c: &Schedule) -> Result<(), TrainError> {
        let extent = self.extent;
        if it >= c.densify_from && it <= c.densify_until && it.is_multiple_of(c.densify_every) {
            let screen = it > c.opacity_reset_every;
            let max_surfels = self.max_surfels();
            self.state = self.densifier.densify(
                &mut self.rec,
                &self.state,
                extent as f32,
                &c.densify,
                screen,
                it as u32,
                max_surfels,
            )?;
            self.last_times.extend(self.densifier.take_times());
            self.resize_field_buffers()?;
        }
        if c.opacity_reset_every > 0
            && it.is_multiple_of(c.opacity_reset_every)
            && it <= c.densify_until
            && it < c.iterations
        {
            self.densifier
                .record_opacity_reset(&mut self.rec, &self.state, 0.01)?;
            self.rec.submit()?;
        }
        Ok(())
    }

    /// One optimiser step on the summed gradients of `views`: each view is
    /// rendered and differentiated in its own submit, the last one also runs
    /// Adam (one host wait per view).
    pub fn step_batch(&mut self, views: &[StepView]) -> Result<StepLog, TrainError> {
        assert!(!views.is_empty(), "a step needs at least one view");
        let start = std::time::Instant::now();
        self.iteration += 1;
        let it = self.iteration;
        let c = self.schedule.clone();
        let weights = c.weights_at(it);
        let settings = RenderSettings {
            background: c.background,
            sh_degree: c.sh_degree_at(it),
        };
        let mut loss = 0.0;
        let mut photometric = 0.0;
        let mut mse = 0.0;
        let mut reg = 0.0;
        self.last_times.clear();
        for (i, view) in views.iter().enumerate() {
            let last = i + 1 == views.len();
            let mut w = weights;
            if !view.image.has_mask {
                w.mask = 0.0;
            }
            self.record_view(view, &settings, w)?;
            if last {
                self.record_adam(it)?;
            }
            self.rec.end_scope();
            let times = self.rec.submit()?;
            self.last_times.extend(times);
            self.last_pairs = self.raster.finish_frame()?.pairs;
            let l = self.loss_buf.download()?;
            if last && self.field.is_some() {
                reg = self.reg_loss.download()?[0] as f64;
            }
            let pixels = (view.camera.width * view.camera.height) as usize;
            let rgb = self.raster.maps().unwrap().download_prefix(3 * pixels)?;
            let target = self.planes_cache[view.cache_key].as_deref().unwrap();
            mse += metrics::mse(&rgb, target, pixels);
            let p = l[slot::PHOTOMETRIC] as f64;
            photometric += p;
            loss += p
                + w.normal as f64 * l[slot::NORMAL] as f64
                + w.mask as f64 * l[slot::MASK] as f64
                + w.distortion as f64 * l[slot::DISTORTION] as f64;
        }
        let n = views.len() as f64;
        let (loss, photometric, mse) = (loss / n + reg, photometric / n, mse / n);
        if !loss.is_finite() {
            return Err(TrainError::Diverged {
                loss,
                iteration: it,
                photometric,
            });
        }
        self.densify_when_due(it, &c)?;
        Ok(StepLog {
            iteration: it,
            loss,
            photometric,
            psnr: metrics::psnr_of_mse(mse),
            surfels: self.state.count(),
            step_ms: start.elapsed().as_secs_f64() * 1e3,
            time: views.iter().map(|v| v.time as f64).sum::<f64>() / views.len().max(1) as f64,
        })
    }

    /// The view's image on the background as the loss's target planes
    /// (cached per view on the host).
    fn upload_target(&mut self, view: &StepView) -> gpu::Result<()> {
        if self.planes_cache.len() <= view.cache_key {
            self.planes_cache.resize(view.cache_key + 1, None);
        }
        let background = self.schedule.background;
        let planes =
            self.planes_cache[view.cache_key].get_or_insert_with(|| view.image.planes(background));
        self.target.upload(planes)
    }

    /// Records (field forward →) render → losses → backward (→ field
    /// backward) of one view, gradients added to the accumulated ones.
    fn record_view(
        &mut self,
        view: &StepView,
        settings: &RenderSettings,
        weights: LossWeights,
    ) -> gpu::Result<()> {
        self.upload_target(view)?;
        let depth = self.schedule.depth;
        let rec = &mut self.rec;
        rec.begin_scope("step");
        rec.fill(&self.loss_buf, 0);
        rec.fill(&self.reg_loss, 0);
        let canonical = self.state.params().set();
        // What the rasterizer sees and where its gradients go: the deformed
        // geometry when the field runs, with the canonical colours either way.
        let (render_set, grad_set) = match &self.field {
            Some(f) => {
                f.v_deformed.record_zero(rec);
                f.field.record_forward(
                    rec,
                    &f.params,
                    &canonical,
                    &f.deformed.set(),
                    view.time,
                    Some(&f.activations),
                )?;
                (
                    SurfelSet {
                        colors: canonical.colors,
                        ..f.deformed.set()
                    },
                    SurfelSet {
                        colors: &self.state.grads().colors,
                        ..f.v_deformed.set()
                    },
                )
            }
            None => (canonical, self.state.grads().set()),
        };
        let forward = self
            .raster
            .record_forward(rec, &render_set, view.camera, settings)?;
        self.losses.record(
            rec,
            view.camera,
            self.raster.maps().unwrap(),
            &self.target,
            weights,
            depth,
            &self.v_maps,
            &self.loss_buf,
        )?;
        self.raster.record_backward(
            rec,
            &forward,
            &render_set,
            &self.v_maps,
            &grad_set,
            self.state.stats(),
        )?;
        if let Some(f) = &self.field {
            f.field.record_backward(
                rec,
                &f.params,
                &canonical,
                &f.v_deformed.set(),
                &self.state.grads().set(),
                &f.grads,
                &f.activations,
                view.time,
            )?;
        }
        Ok(())
    }

    /// Records the plane regularisers and Adam over every parameter group.
    fn record_adam(&mut self, it: u64) -> gpu::Result<()> {
        let c = &self.schedule;
        let extent = self.extent;
        let lr_pos = log_linear(c.lr_position.0, c.lr_position.1, it, c.iterations) * extent;
        let rec = &mut self.rec;
        let (p, g, adam) = self.state.for_adam();
        let [a0, a1, a2, a3, a4] = adam.as_mut_array();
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
        let mut groups = vec![
            group(&p.means, &g.means, a0, 3, 3, lr_pos, lr_pos),
            group(&p.quats, &g.quats, a1, 4, 4, c.lr_rotation, c.lr_rotation),
            group(
                &p.log_scales,
                &g.log_scales,
                a2,
                2,
                2,
                c.lr_scaling,
                c.lr_scaling,
            ),
            group(
                &p.opacity_logits,
                &g.opacity_logits,
                a3,
                1,
                1,
                c.lr_opacity,
                c.lr_opacity,
            ),
            group(
                &p.colors,
                &g.colors,
                a4,
                stride,
                3.min(stride),
                c.lr_sh_dc,
                c.lr_sh_dc / 20.0,
            ),
        ];
        if let Some(f) = &mut self.field {
            f.field
                .record_regularise(rec, &f.params, &f.grads, &self.reg_loss, c.regularisers)?;
            let lr_planes = log_linear(c.lr_planes.0, c.lr_planes.1, it, c.iterations) * extent;
            let lr_mlp = log_linear(c.lr_mlp.0, c.lr_mlp.1, it, c.iterations) * extent;
            groups.push(group(
                &f.params.planes,
                &f.grads.planes,
                &mut f.adam_planes,
                1,
                1,
                lr_planes,
                lr_planes,
            ));
            groups.push(group(
                &f.params.mlp,
                &f.grads.mlp,
                &mut f.adam_mlp,
                1,
                1,
                lr_mlp,
                lr_mlp,
            ));
        }
        self.adam.record(rec, &mut groups)
    }
}

/// One (camera, image, time) sample of a step; `cache_key` identifies the
/// image for the trainer's cache of its f32 planes.
#[derive(Clone, Copy)]
pub struct StepView<'a> {
    pub camera: &'a Camera,
    pub image: &'a TargetImage,
    pub time: f32,
    pub cache_key: usize,
}

/// Adam moments and step count of one parameter array, on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamSnapshot {
    pub m1: Vec<f32>,
    pub m2: Vec<f32>,
    pub step: u64,
}

impl AdamSnapshot {
    fn of(group: &AdamGroup) -> gpu::Result<Self> {
        Ok(Self {
            m1: group.m1.download()?,
            m2: group.m2.download()?,
            step: group.step,
        })
    }

    /// The moments and step count into `group`.
    fn restore(&self, group: &mut AdamGroup) -> gpu::Result<()> {
        group.step = self.step;
        self.upload_moments(group)
    }

    /// The moments into `group`, built with this step count.
    fn upload_moments(&self, group: &AdamGroup) -> gpu::Result<()> {
        group.m1.upload(&self.m1)?;
        group.m2.upload(&self.m2)
    }
}

/// The field's parameters and optimiser state, on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldSnapshot {
    pub config: FieldConfig,
    pub planes: Vec<f32>,
    pub mlp: Vec<f32>,
    pub adam_planes: AdamSnapshot,
    pub adam_mlp: AdamSnapshot,
}

impl FieldSnapshot {
    pub fn params(&self) -> FieldParams<'_> {
        FieldParams {
            config: &self.config,
            planes: &self.planes,
            mlp: &self.mlp,
        }
    }
}

/// Everything that decides a trainer's next steps, on the host: what a
/// checkpoint holds. Gradients are not included: they are zero between steps.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainerSnapshot {
    pub surfels: Surfels,
    pub adam: SurfelArrays<AdamSnapshot>,
    pub stats: Vec<f32>,
    pub field: Option<FieldSnapshot>,
    pub iteration: u64,
    pub pair_capacity: usize,
}

impl TrainerSnapshot {
    /// The snapshot's model (canonical surfels and field) on the GPU.
    pub fn model(&self, ctx: &Context, background: [f32; 3]) -> gpu::Result<Model> {
        let field = self.field.as_ref().map(FieldSnapshot::params);
        Model::new(ctx, &self.surfels, field, background)
    }
}

impl Trainer {
    /// The model as it is now (what a viewer shows while training runs).
    pub fn model_snapshot(&self) -> gpu::Result<crate::model::ModelSnapshot> {
        let field = match &self.field {
            Some(f) => Some((
                f.field.config().clone(),
                f.params.planes.download()?,
                f.params.mlp.download()?,
            )),
            None => None,
        };
        Ok(crate::model::ModelSnapshot {
            surfels: self.state.params().download()?,
            field,
        })
    }

    pub fn snapshot(&self) -> gpu::Result<TrainerSnapshot> {
        let field = match &self.field {
            Some(f) => Some(FieldSnapshot {
                config: f.field.config().clone(),
                planes: f.params.planes.download()?,
                mlp: f.params.mlp.download()?,
                adam_planes: AdamSnapshot::of(&f.adam_planes)?,
                adam_mlp: AdamSnapshot::of(&f.adam_mlp)?,
            }),
            None => None,
        };
        Ok(TrainerSnapshot {
            surfels: self.state.params().download()?,
            adam: self.state.adam().try_map(AdamSnapshot::of)?,
            stats: self.state.stats().download()?,
            field,
            iteration: self.iteration,
            pair_capacity: self.raster.pair_capacity(),
        })
    }

    /// A trainer that continues exactly where `snapshot` was taken.
    pub fn restore(
        ctx: &Context,
        cameras: &[Camera],
        schedule: Schedule,
        snapshot: &TrainerSnapshot,
    ) -> gpu::Result<Self> {
        let params = SurfelBuffers::from_surfels(ctx, "surfels", &snapshot.surfels)?;
        let steps = snapshot.adam.map(|a| a.step);
        let state = SurfelState::with_params(ctx, params, &steps)?;
        let mut trainer = Self::with_state(ctx, cameras, state, schedule)?;
        for (s, g) in snapshot.adam.iter().zip(trainer.state.adam().iter()) {
            s.upload_moments(g)?;
        }
        trainer.state.stats().upload(&snapshot.stats)?;
        if let Some(f) = &snapshot.field {
            trainer.enable_field(&f.config, 0)?;
            let stage = trainer.field.as_mut().unwrap();
            stage.params.planes.upload(&f.planes)?;
            stage.params.mlp.upload(&f.mlp)?;
            f.adam_planes.restore(&mut stage.adam_planes)?;
            f.adam_mlp.restore(&mut stage.adam_mlp)?;
        }
        trainer.iteration = snapshot.iteration;
        trainer.raster.set_pair_capacity(snapshot.pair_capacity)?;
        Ok(trainer)
    }
}
