//! A trained space-time model on the GPU: canonical surfels plus (when the
//! run got past its warm-up) the deformation field. Renders any camera at
//! any time and gives the deformed surfels of a timestamp.
use crate::camera::Camera;
use crate::deform::{Field, FieldBuffers};
use crate::gpu::{self, Context, Recorder};
use crate::splat::{Rasterizer, RenderSettings, SurfelBuffers, SurfelSet, Surfels};
use crate::train::FieldSnapshot;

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
        field: Option<&FieldSnapshot>,
        background: [f32; 3],
    ) -> gpu::Result<Self> {
        let canonical = SurfelBuffers::from_surfels(ctx, "model canonical", s)?;
        let field = match field {
            Some(f) => {
                let field = Field::new(ctx, &f.config)?;
                let params = FieldBuffers::new(ctx, "model field", &f.config)?;
                params.planes.upload(&f.planes)?;
                params.mlp.upload(&f.mlp)?;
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

    /// The model a training run folder's checkpoint holds, and the run's
    /// metadata (background, data, orbit centre ...).
    pub fn load_run(
        ctx: &Context,
        dir: &std::path::Path,
    ) -> Result<(Self, serde_json::Value), String> {
        let path = dir.join(crate::train::run::CHECKPOINT);
        let c = crate::train::checkpoint::read(&path)?;
        let bg = background_of(&c.meta);
        let model = Self::new(ctx, &c.trainer.surfels, c.trainer.field.as_ref(), bg)
            .map_err(|e| e.to_string())?;
        Ok((model, c.meta))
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
            self.raster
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

/// The background a checkpoint's metadata records (black when absent).
pub fn background_of(meta: &serde_json::Value) -> [f32; 3] {
    meta["background"]
        .as_array()
        .and_then(|a| {
            a.iter()
                .map(|v| v.as_f64().map(|x| x as f32))
                .collect::<Option<Vec<_>>>()
        })
        .filter(|v| v.len() == 3)
        .map(|v| [v[0], v[1], v[2]])
        .unwrap_or([0.0; 3])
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
