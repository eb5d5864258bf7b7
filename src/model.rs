//! A trained space-time model on the GPU: canonical surfels plus (when the
//! run got past its warm-up) the deformation field. Renders any camera at
//! any time and gives the deformed surfels of a timestamp.
use crate::camera::Camera;
use crate::deform::{Field, FieldBuffers, FieldParams};
use crate::gpu::{self, Context, Recorder};
use crate::splat::{Rasterizer, RenderSettings, SurfelBuffers, SurfelSet, Surfels};

pub struct Model {
    canonical: SurfelBuffers,
    field: Option<(Field, FieldBuffers)>,
    deformed: SurfelBuffers,
    /// The time `deformed` holds (the field runs once per time, not per view).
    deformed_time: Option<f32>,
    raster: Rasterizer,
    rec: Recorder,
    pub settings: RenderSettings,
}

impl Model {
    /// Canonical surfels `s` deformed by `field` (none: a static model).
    pub fn new(
        ctx: &Context,
        s: &Surfels,
        field: Option<FieldParams>,
        background: [f32; 3],
    ) -> gpu::Result<Self> {
        let canonical = SurfelBuffers::from_surfels(ctx, "model canonical", s)?;
        let field = match field {
            Some(f) => {
                let field = Field::new(ctx, f.config)?;
                let params = FieldBuffers::new(ctx, "model field", f.config)?;
                params.planes.upload(f.planes)?;
                params.mlp.upload(f.mlp)?;
                Some((field, params))
            }
            None => None,
        };
        Ok(Self {
            deformed: SurfelBuffers::new(ctx, "model deformed", s.len(), s.color_model)?,
            deformed_time: None,
            canonical,
            field,
            raster: Rasterizer::new(ctx)?,
            rec: Recorder::new(ctx)?,
            settings: RenderSettings {
                background,
                sh_degree: 3,
            },
        })
    }

    pub fn surfel_count(&self) -> usize {
        self.canonical.count
    }

    pub fn is_dynamic(&self) -> bool {
        self.field.is_some()
    }

    /// All output planes (`splat::channel`) of `camera` at `time` in [0, 1].
    pub fn render(&mut self, camera: &Camera, time: f32) -> gpu::Result<Vec<f32>> {
        self.render_on_gpu(camera, time)?.download()
    }

    /// Renders and waits; the planes stay on the GPU for further passes.
    pub fn render_on_gpu(&mut self, camera: &Camera, time: f32) -> gpu::Result<&gpu::Buffer<f32>> {
        loop {
            let set = record_deform(
                &mut self.rec,
                &self.canonical,
                &self.field,
                &self.deformed,
                time,
                self.deformed_time == Some(time),
            )?;
            let _ = self
                .raster
                .record_forward(&mut self.rec, &set, camera, &self.settings)?;
            self.rec.submit()?;
            self.deformed_time = Some(time);
            if !self.raster.finish_frame()?.overflowed {
                return Ok(self.raster.maps().unwrap());
            }
        }
    }

    /// The deformed surfels at `time` (canonical colours), e.g. for a PLY.
    pub fn surfels_at(&mut self, time: f32) -> gpu::Result<Surfels> {
        if self.field.is_none() {
            return self.canonical.download();
        }
        record_deform(
            &mut self.rec,
            &self.canonical,
            &self.field,
            &self.deformed,
            time,
            self.deformed_time == Some(time),
        )?;
        self.rec.submit()?;
        self.deformed_time = Some(time);
        let mut s = self.deformed.download()?;
        s.colors = self.canonical.colors.download()?;
        Ok(s)
    }
}

/// Records the field at `time` into `deformed` (unless `current`: it holds
/// that time already); the set to draw (canonical colours, deformed
/// geometry), or the canonical set without a field.
fn record_deform<'a>(
    rec: &mut Recorder,
    canonical: &'a SurfelBuffers,
    field: &Option<(Field, FieldBuffers)>,
    deformed: &'a SurfelBuffers,
    time: f32,
    current: bool,
) -> gpu::Result<SurfelSet<'a>> {
    let c = canonical.set();
    match field {
        Some((field, params)) => {
            if !current {
                field.record_forward(rec, params, &c, &deformed.set(), time, None)?;
                rec.barrier();
            }
            Ok(SurfelSet {
                colors: c.colors,
                ..deformed.set()
            })
        }
        None => Ok(c),
    }
}
