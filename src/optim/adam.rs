//! Host side of glsl/optim/adam.comp: one kernel for every parameter group.
use crate::gpu::{self, Buffer, Context, GpuError, Grid, Pipeline, Recorder, Specialization};

const WORKGROUP: u32 = 256;

crate::shader_struct! {
    pub struct AdamPush {
        pub count: u32,
        pub per_item: u32,
        pub first_count: u32,
        pub use_mask: u32,
        pub lr_first: f32,
        pub lr_rest: f32,
        pub beta1: f32,
        pub beta2: f32,
        pub epsilon: f32,
        pub bias1: f32,
        pub bias2: f32,
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamSettings {
    pub beta1: f64,
    pub beta2: f64,
    /// 1e-15 in 2DGS (docs/method.md §2).
    pub epsilon: f64,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-15,
        }
    }
}

/// One group's moments; the parameters and gradients stay with their owner.
pub struct AdamGroup {
    pub m1: Buffer<f32>,
    pub m2: Buffer<f32>,
    /// Steps taken (bias correction).
    pub step: u64,
}

impl AdamGroup {
    pub fn new(ctx: &Context, name: &str, len: usize) -> gpu::Result<Self> {
        let m1 = Buffer::new(ctx, &format!("{name} adam m1"), len)?;
        let m2 = Buffer::new(ctx, &format!("{name} adam m2"), len)?;
        m1.upload(&vec![0.0; len])?;
        m2.upload(&vec![0.0; len])?;
        Ok(Self { m1, m2, step: 0 })
    }
}

/// One parameter array to update: `per_item` floats per item, the first
/// `first_count` of each at `lr_first`, the rest at `lr_rest`.
pub struct ParamGroup<'a> {
    pub params: &'a Buffer<f32>,
    pub grads: &'a Buffer<f32>,
    pub state: &'a mut AdamGroup,
    pub per_item: u32,
    pub first_count: u32,
    pub lr_first: f64,
    pub lr_rest: f64,
    /// Items with mask 0 are skipped (e.g. surfels no view saw this step).
    pub mask: Option<&'a Buffer<u32>>,
}

pub struct Adam {
    kernel: Pipeline<AdamPush>,
    settings: AdamSettings,
    no_mask: Buffer<u32>,
}

impl Adam {
    pub fn new(ctx: &Context, settings: AdamSettings) -> gpu::Result<Self> {
        Ok(Self {
            kernel: Pipeline::new(ctx, "optim/adam", &Specialization::workgroup(WORKGROUP))?,
            settings,
            no_mask: Buffer::new(ctx, "adam no mask", 1)?,
        })
    }

    /// Records one step of every group (the groups' buffers are disjoint, so
    /// their dispatches need no barriers between them).
    pub fn record(&self, rec: &mut Recorder, groups: &mut [ParamGroup]) -> gpu::Result<()> {
        rec.begin_scope("adam");
        for g in groups.iter_mut() {
            let n = g.params.len();
            for (b, what) in [
                (g.grads, "gradients"),
                (&g.state.m1, "moments"),
                (&g.state.m2, "moments"),
            ] {
                if b.len() < n {
                    return Err(GpuError::BufferSize {
                        name: b.name().into(),
                        problem: format!("{what}: {} floats for {n} parameters", b.len()),
                    });
                }
            }
            g.state.step += 1;
            let t = g.state.step as i32;
            let s = &self.settings;
            let push = AdamPush {
                count: n as u32,
                per_item: g.per_item.max(1),
                first_count: g.first_count,
                use_mask: g.mask.is_some() as u32,
                lr_first: g.lr_first as f32,
                lr_rest: g.lr_rest as f32,
                beta1: s.beta1 as f32,
                beta2: s.beta2 as f32,
                epsilon: s.epsilon as f32,
                bias1: (1.0 / (1.0 - s.beta1.powi(t))) as f32,
                bias2: (1.0 / (1.0 - s.beta2.powi(t))) as f32,
            };
            let mask = g.mask.unwrap_or(&self.no_mask);
            rec.run(
                &self.kernel,
                &[
                    g.params.bind("Params"),
                    g.grads.bind("Grads"),
                    g.state.m1.bind("Moment1"),
                    g.state.m2.bind("Moment2"),
                    mask.bind("Mask"),
                ],
                &push,
                Grid::Groups((n as u64).div_ceil(WORKGROUP as u64)),
            )?;
        }
        rec.end_scope();
        Ok(())
    }
}
