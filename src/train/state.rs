//! Everything the optimiser keeps per surfel, on the GPU.
use crate::gpu::{self, Buffer, Context, Recorder};
use crate::optim::AdamGroup;
use crate::splat::{SurfelBuffers, Surfels, STATS_FLOATS};

/// One value for each of the surfels' parameter arrays (`SurfelBuffers::all`'s
/// order): their Adam moments, on the GPU or the host, or their step counts.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfelArrays<T> {
    pub means: T,
    pub quats: T,
    pub log_scales: T,
    pub opacity_logits: T,
    pub colors: T,
}

impl<T> SurfelArrays<T> {
    /// From values in `SurfelBuffers::all`'s order.
    pub fn from_array([means, quats, log_scales, opacity_logits, colors]: [T; 5]) -> Self {
        Self {
            means,
            quats,
            log_scales,
            opacity_logits,
            colors,
        }
    }

    /// The values in `SurfelBuffers::all`'s order.
    pub fn as_array(&self) -> [&T; 5] {
        [
            &self.means,
            &self.quats,
            &self.log_scales,
            &self.opacity_logits,
            &self.colors,
        ]
    }

    pub fn as_mut_array(&mut self) -> [&mut T; 5] {
        [
            &mut self.means,
            &mut self.quats,
            &mut self.log_scales,
            &mut self.opacity_logits,
            &mut self.colors,
        ]
    }

    pub fn iter(&self) -> impl Iterator<Item = &T> {
        self.as_array().into_iter()
    }

    pub fn map<U>(&self, f: impl FnMut(&T) -> U) -> SurfelArrays<U> {
        SurfelArrays::from_array(self.as_array().map(f))
    }

    /// `f` of each value, the first error returned.
    pub fn try_map<U, E>(
        &self,
        mut f: impl FnMut(&T) -> Result<U, E>,
    ) -> Result<SurfelArrays<U>, E> {
        Ok(SurfelArrays {
            means: f(&self.means)?,
            quats: f(&self.quats)?,
            log_scales: f(&self.log_scales)?,
            opacity_logits: f(&self.opacity_logits)?,
            colors: f(&self.colors)?,
        })
    }
}

/// The surfels' parameters, their gradients, Adam moments and densification
/// statistics. Built only whole (`new`, `with_params`), so the buffers
/// always agree on the surfel count.
pub struct SurfelState {
    params: SurfelBuffers,
    grads: SurfelBuffers,
    adam: SurfelArrays<AdamGroup>,
    /// Densification statistics (`STATS_FLOATS` per surfel).
    stats: Buffer<f32>,
}

impl SurfelState {
    /// Fresh state for `surfels`: zero gradients, moments and statistics.
    pub fn new(ctx: &Context, surfels: &Surfels) -> gpu::Result<Self> {
        let params = SurfelBuffers::from_surfels(ctx, "surfels", surfels)?;
        Self::with_params(ctx, params, &SurfelArrays::from_array([0; 5]))
    }

    /// State around existing parameters, with zero moments and statistics;
    /// `steps` are the Adam step counts to keep.
    pub fn with_params(
        ctx: &Context,
        params: SurfelBuffers,
        steps: &SurfelArrays<u64>,
    ) -> gpu::Result<Self> {
        let n = params.count;
        let grads = SurfelBuffers::new(ctx, "surfel grads", n, params.color_model)?;
        let names = ["means", "quats", "log_scales", "opacity_logits", "colors"];
        let arrays = SurfelArrays::from_array(params.all().map(|b| b.len()));
        let mut i = 0;
        let adam = arrays.try_map(|&len| {
            let group = AdamGroup::new(ctx, names[i], len).map(|mut g| {
                g.step = *steps.as_array()[i];
                g
            });
            i += 1;
            group
        })?;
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

    pub fn params(&self) -> &SurfelBuffers {
        &self.params
    }

    pub fn grads(&self) -> &SurfelBuffers {
        &self.grads
    }

    /// Each array's Adam moments (uploads go through the shared reference).
    pub fn adam(&self) -> &SurfelArrays<AdamGroup> {
        &self.adam
    }

    /// Parameters and gradients to read beside the moments to update.
    pub(super) fn for_adam(
        &mut self,
    ) -> (&SurfelBuffers, &SurfelBuffers, &mut SurfelArrays<AdamGroup>) {
        (&self.params, &self.grads, &mut self.adam)
    }

    pub fn stats(&self) -> &Buffer<f32> {
        &self.stats
    }

    pub fn steps(&self) -> SurfelArrays<u64> {
        self.adam.map(|g| g.step)
    }
}
