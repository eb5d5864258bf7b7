//! Everything the optimiser keeps per surfel, on the GPU.
use crate::gpu::{self, Buffer, Context, Recorder};
use crate::optim::AdamGroup;
use crate::splat::{SurfelBuffers, Surfels, STATS_FLOATS};

pub struct SurfelState {
    pub params: SurfelBuffers,
    pub grads: SurfelBuffers,
    /// Moments per array, in `SurfelBuffers::all` order.
    pub adam: [AdamGroup; 5],
    /// Densification statistics (`STATS_FLOATS` per surfel).
    pub stats: Buffer<f32>,
}

impl SurfelState {
    /// Fresh state for `surfels`: zero gradients, moments and statistics.
    pub fn new(ctx: &Context, surfels: &Surfels) -> gpu::Result<Self> {
        let params = SurfelBuffers::from_surfels(ctx, "surfels", surfels)?;
        Self::with_params(ctx, params, [0; 5])
    }

    /// State around existing parameters; `steps` are the Adam step counts to keep.
    pub fn with_params(ctx: &Context, params: SurfelBuffers, steps: [u64; 5]) -> gpu::Result<Self> {
        let n = params.count;
        let grads = SurfelBuffers::new(ctx, "surfel grads", n, params.color_model)?;
        let names = ["means", "quats", "log_scales", "opacity_logits", "colors"];
        let lens = params.all().map(|b| b.len());
        let mut i = 0;
        let adam = lens.map(|len| {
            let g = AdamGroup::new(ctx, names[i], len);
            i += 1;
            g
        });
        let [a, b, c, d, e] = adam;
        let mut adam = [a?, b?, c?, d?, e?];
        for (g, s) in adam.iter_mut().zip(steps) {
            g.step = s;
        }
        let stats = Buffer::new(ctx, "densify stats", STATS_FLOATS * n)?;
        let mut rec = Recorder::new(ctx)?;
        grads.record_zero(&mut rec);
        rec.fill(&stats, 0);
        rec.submit()?;
        Ok(Self {
            params,
            grads,
            adam,
            stats,
        })
    }

    pub fn count(&self) -> usize {
        self.params.count
    }

    pub fn steps(&self) -> [u64; 5] {
        [0, 1, 2, 3, 4].map(|i| self.adam[i].step)
    }
}
