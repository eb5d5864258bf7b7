//! A trained space-time model on the GPU: canonical surfels plus (when the
//! run got past its warm-up) the deformation field. Renders any camera at
//! any time and gives the deformed surfels of a timestamp.
use crate::camera::Camera;
use crate::deform::{Field, FieldBuffers, FieldConfig, FieldParams};
use crate::gpu::{self, Context, Recorder};
use crate::splat::{Rasterizer, RenderSettings, SurfelBuffers, SurfelSet, Surfels};

/// What a model is built from, on the host: the canonical surfels and the
/// field's config, planes and MLP (a trainer's, without optimiser state).
pub struct ModelSnapshot {
    pub surfels: Surfels,
    pub field: Option<(FieldConfig, Vec<f32>, Vec<f32>)>,
}

impl ModelSnapshot {
    pub fn model(&self, ctx: &Context, background: [f32; 3]) -> gpu::Result<Model> {
        Model::new(ctx, &self.surfels, self.field_params(), background)
    }

    fn field_params(&self) -> Option<FieldParams<'_>> {
        self.field
            .as_ref()
            .map(|(config, planes, mlp)| FieldParams {
                config,
                planes,
                mlp,
            })
    }
}

pub struct Model {
    surfels: Deformed,
    raster: Rasterizer,
    rec: Recorder,
    pub settings: RenderSettings,
}

/// The canonical surfels, the field and the surfels it last deformed.
struct Deformed {
    canonical: SurfelBuffers,
    field: Option<(Field, FieldBuffers)>,
    deformed: SurfelBuffers,
    /// The time `deformed` holds (the field runs once per time, not per view).
    time: Option<f32>,
}

impl Deformed {
    /// Records the field at `time` into `deformed` unless it holds that
    /// time already; the set to draw (canonical colours, deformed geometry),
    /// or the canonical set without a field. The caller sets `time` once
    /// the recording has run.
    fn record(&self, rec: &mut Recorder, time: f32) -> gpu::Result<SurfelSet<'_>> {
        let c = self.canonical.set();
        let Some((field, params)) = &self.field else {
            return Ok(c);
        };
        if self.time != Some(time) {
            field.record_forward(rec, params, &c, &self.deformed.set(), time, None)?;
        }
        Ok(SurfelSet {
            colors: c.colors,
            ..self.deformed.set()
        })
    }
}

impl Deformed {
    /// `s` and `field` on the GPU; the field's kernels are `kept`'s when
    /// its config is the same (building pipelines costs far more than the
    /// uploads).
    fn new(
        ctx: &Context,
        s: &Surfels,
        field: Option<FieldParams>,
        kept: Option<Field>,
    ) -> gpu::Result<Self> {
        let field = match field {
            Some(f) => {
                let field = match kept {
                    Some(k) if k.config() == f.config => k,
                    _ => Field::new(ctx, f.config)?,
                };
                let params = FieldBuffers::new(ctx, "model field", f.config)?;
                params.planes.upload(f.planes)?;
                params.mlp.upload(f.mlp)?;
                Some((field, params))
            }
            None => None,
        };
        Ok(Self {
            canonical: SurfelBuffers::from_surfels(ctx, "model canonical", s)?,
            field,
            deformed: SurfelBuffers::new(ctx, "model deformed", s.len(), s.color_model)?,
            time: None,
        })
    }
}

impl Model {
    /// Canonical surfels `s` deformed by `field` (none: a static model).
    pub fn new(
        ctx: &Context,
        s: &Surfels,
        field: Option<FieldParams>,
        background: [f32; 3],
    ) -> gpu::Result<Self> {
        Ok(Self {
            surfels: Deformed::new(ctx, s, field, None)?,
            raster: Rasterizer::new(ctx)?,
            rec: Recorder::new(ctx)?,
            settings: RenderSettings {
                background,
                sh_degree: 3,
            },
        })
    }

    /// Another model's surfels and field in this one, which keeps its
    /// rasterizer and (for the same field config) its field kernels.
    pub fn replace(&mut self, ctx: &Context, snapshot: &ModelSnapshot) -> gpu::Result<()> {
        let kept = self.surfels.field.take().map(|(f, _)| f);
        self.surfels = Deformed::new(ctx, &snapshot.surfels, snapshot.field_params(), kept)?;
        Ok(())
    }

    pub fn surfel_count(&self) -> usize {
        self.surfels.canonical.count
    }

    pub fn is_dynamic(&self) -> bool {
        self.surfels.field.is_some()
    }

    /// All output planes (`splat::channel`) of `camera` at `time` in [0, 1].
    pub fn render(&mut self, camera: &Camera, time: f32) -> gpu::Result<Vec<f32>> {
        self.render_planes(camera, time, crate::splat::channel::ALL)
    }

    /// The first `planes` output planes only (reading back costs time).
    pub fn render_planes(
        &mut self,
        camera: &Camera,
        time: f32,
        planes: usize,
    ) -> gpu::Result<Vec<f32>> {
        let pixels = (camera.width * camera.height) as usize;
        self.render_on_gpu(camera, time)?
            .download_prefix(planes * pixels)
    }

    /// Renders and waits; the planes stay on the GPU for further passes.
    pub fn render_on_gpu(&mut self, camera: &Camera, time: f32) -> gpu::Result<&gpu::Buffer<f32>> {
        loop {
            let set = self.surfels.record(&mut self.rec, time)?;
            let _ = self
                .raster
                .record_forward(&mut self.rec, &set, camera, &self.settings)?;
            self.rec.submit()?;
            self.surfels.time = Some(time);
            if !self.raster.finish_frame()?.overflowed {
                return Ok(self.raster.maps().unwrap());
            }
        }
    }

    /// The deformed surfels at `time` (canonical colours), e.g. for a PLY.
    pub fn surfels_at(&mut self, time: f32) -> gpu::Result<Surfels> {
        let s = &mut self.surfels;
        if s.field.is_none() {
            return s.canonical.download();
        }
        let _ = s.record(&mut self.rec, time)?;
        self.rec.submit()?;
        s.time = Some(time);
        s.deformed.download_with_colors(&s.canonical.colors)
    }
}
