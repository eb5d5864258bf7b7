//! Densification on the GPU (2DGS, docs/method.md §2): classify every surfel (keep,
//! clone, split, prune), scan the output counts, expand into (source, kind)
//! per new slot, gather every parameter and optimiser array into new
//! buffers (moments of new surfels zeroed), move split children. No
//! per-surfel host loop; the host reads the new count once.
use super::SurfelState;
use crate::gpu::{self, Buffer, Context, Grid, Pipeline, Recorder, Specialization};
use crate::prims::{Count, Scan, ScanConfig};
use crate::splat::SurfelBuffers;

const WORKGROUP: u32 = 256;

/// Workgroups for one invocation per element.
fn groups(elements: usize) -> Grid<'static> {
    Grid::Groups((elements as u64).div_ceil(WORKGROUP as u64))
}

crate::shader_struct! {
    pub struct ClassifyPush {
        pub count: u32,
        pub grad_threshold: f32,
        pub clone_max_scale: f32,
        pub max_world_scale: f32,
        pub max_screen: f32,
        pub min_opacity: f32,
        pub split_shrink: f32,
    }
}
crate::shader_struct! { pub struct ExpandPush { pub count: u32 } }
crate::shader_struct! { pub struct GatherPush { pub per: u32, pub zero_new: u32 } }
crate::shader_struct! { pub struct SplitPush { pub seed: u32, pub split_shrink: f32 } }
crate::shader_struct! { pub struct ResetPush { pub count: u32, pub max_logit: f32 } }

/// docs/method.md §2 defaults; sizes are fractions of the scene extent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensifySettings {
    /// Mean NDC centre-gradient norm from which a surfel densifies.
    pub grad_threshold: f32,
    /// Clone when the larger scale is at most this fraction of the extent, else split.
    pub clone_fraction: f32,
    /// Prune surfels larger than this fraction of the extent.
    pub world_fraction: f32,
    /// Prune kept surfels whose screen radius exceeds this many pixels (when screen pruning is on).
    pub max_screen_radius: f32,
    pub min_opacity: f32,
    pub split_shrink: f32,
    /// Growth stops at this many surfels per pixel of the largest training
    /// image (0: no limit): the gradient threshold rises until it fits.
    pub max_per_pixel: f32,
}

impl DensifySettings {
    /// The configurable threshold and limit, with 2DGS's constants for the rest.
    pub fn new(grad_threshold: f32, max_per_pixel: f32) -> Self {
        Self {
            grad_threshold,
            clone_fraction: 0.01,
            world_fraction: 0.1,
            max_screen_radius: 20.0,
            min_opacity: 0.05,
            split_shrink: 1.6,
            max_per_pixel,
        }
    }
}

pub struct Densifier {
    ctx: Context,
    classify: Pipeline<ClassifyPush>,
    expand: Pipeline<ExpandPush>,
    gather: Pipeline<GatherPush>,
    split: Pipeline<SplitPush>,
    reset: Pipeline<ResetPush>,
    capacity: usize,
    scan: Scan,
    out_counts: Buffer<u32>,
    actions: Buffer<u32>,
    offsets: Buffer<u32>,
    new_count: Buffer<u32>,
    /// GPU scope times of the last densification's submits.
    last_times: Vec<crate::gpu::ScopeTime>,
}

impl ClassifyPush {
    fn new(n: usize, extent: f32, settings: &DensifySettings, screen_pruning: bool) -> Self {
        Self {
            count: n as u32,
            grad_threshold: settings.grad_threshold,
            clone_max_scale: settings.clone_fraction * extent,
            max_world_scale: settings.world_fraction * extent,
            max_screen: if screen_pruning {
                settings.max_screen_radius
            } else {
                0.0
            },
            min_opacity: settings.min_opacity,
            split_shrink: settings.split_shrink,
        }
    }
}

impl Densifier {
    /// The GPU scope times of the last densification, taken.
    pub fn take_times(&mut self) -> Vec<crate::gpu::ScopeTime> {
        std::mem::take(&mut self.last_times)
    }

    pub fn new(ctx: &Context) -> gpu::Result<Self> {
        let spec = Specialization::workgroup(WORKGROUP);
        let capacity = 1024;
        Ok(Self {
            ctx: ctx.clone(),
            classify: Pipeline::new(ctx, "densify/classify", &spec)?,
            expand: Pipeline::new(ctx, "densify/expand", &spec)?,
            gather: Pipeline::new(ctx, "densify/gather", &spec)?,
            split: Pipeline::new(ctx, "densify/split", &spec)?,
            reset: Pipeline::new(ctx, "densify/reset_opacity", &spec)?,
            capacity,
            scan: Scan::new(ctx, capacity, ScanConfig::default())?,
            out_counts: Buffer::new(ctx, "densify out counts", capacity)?,
            actions: Buffer::new(ctx, "densify actions", capacity)?,
            offsets: Buffer::new(ctx, "densify offsets", capacity)?,
            new_count: Buffer::new(ctx, "densify new count", 1)?,
            last_times: Vec::new(),
        })
    }

    fn reserve(&mut self, n: usize) -> gpu::Result<()> {
        if n > self.capacity {
            let c = n.next_power_of_two();
            self.scan = Scan::new(&self.ctx, c, ScanConfig::default())?;
            self.out_counts = Buffer::new(&self.ctx, "densify out counts", c)?;
            self.actions = Buffer::new(&self.ctx, "densify actions", c)?;
            self.offsets = Buffer::new(&self.ctx, "densify offsets", c)?;
            self.capacity = c;
        }
        Ok(())
    }

    /// Classifies with `classify` and returns the new surfel count; over
    /// `max_count` (0: no limit) the gradient threshold rises until the count
    /// fits. `sources` and `kinds` hold the last plan, the one returned.
    fn plan_within(
        &mut self,
        rec: &mut Recorder,
        state: &SurfelState,
        classify: &ClassifyPush,
        max_count: usize,
        sources: &Buffer<u32>,
        kinds: &Buffer<u32>,
    ) -> gpu::Result<usize> {
        // The new count falls as the threshold rises. Over the limit, unless
        // pruning alone leaves too many, double the threshold until the growth
        // fits, then bisect between the last two; the gather uses the last plan.
        let planned = std::cell::Cell::new(f32::NAN);
        let mut plan = |t: f32| {
            planned.set(t);
            let push = ClassifyPush {
                grad_threshold: t,
                ..*classify
            };
            self.plan(rec, state, &push, sources, kinds)
        };
        let mut m = plan(classify.grad_threshold)?;
        if max_count > 0 && m > max_count {
            let (mut low, mut high) = (classify.grad_threshold, f32::INFINITY);
            let mut at_high = plan(high)?;
            if at_high <= max_count {
                for _ in 0..24 {
                    let t = 2.0 * low;
                    let count = plan(t)?;
                    if count <= max_count {
                        (high, at_high) = (t, count);
                        break;
                    }
                    low = t;
                }
                for _ in 0..6 {
                    let mid = (low * high).sqrt();
                    if !mid.is_finite() {
                        break;
                    }
                    let count = plan(mid)?;
                    if count <= max_count {
                        (high, at_high) = (mid, count);
                    } else {
                        low = mid;
                    }
                }
            }
            m = if planned.get() == high {
                at_high
            } else {
                plan(high)?
            };
        }
        Ok(m)
    }

    /// Clones, splits and prunes, to at most `max_count` surfels (0: no
    /// limit) unless pruning alone leaves more; returns the new state
    /// (statistics reset, gradients zero, moments carried for kept surfels
    /// and zero for new ones).
    #[allow(clippy::too_many_arguments)]
    pub fn densify(
        &mut self,
        rec: &mut Recorder,
        state: &SurfelState,
        extent: f32,
        settings: &DensifySettings,
        screen_pruning: bool,
        seed: u32,
        max_count: usize,
    ) -> gpu::Result<SurfelState> {
        let n = state.count();
        self.reserve(n)?;
        let p = state.params();
        let sources = Buffer::<u32>::new(&self.ctx, "densify sources", 2 * n)?;
        let kinds = Buffer::<u32>::new(&self.ctx, "densify kinds", 2 * n)?;
        self.last_times.clear();
        let classify = ClassifyPush::new(n, extent, settings, screen_pruning);
        let m = self.plan_within(rec, state, &classify, max_count, &sources, &kinds)?;

        let params = SurfelBuffers::new(&self.ctx, "surfels", m, p.color_model)?;
        let next = SurfelState::with_params(&self.ctx, params, &state.steps())?;
        rec.begin_scope("densify gather");
        let gather = |rec: &mut Recorder,
                      old: &Buffer<f32>,
                      new: &Buffer<f32>,
                      per: usize,
                      zero_new: bool| {
            rec.run(
                &self.gather,
                &[
                    old.bind("Old"),
                    new.bind("New"),
                    sources.bind("Sources"),
                    kinds.bind("Kinds"),
                    self.new_count.bind("NewCount"),
                ],
                &GatherPush {
                    per: per as u32,
                    zero_new: zero_new as u32,
                },
                groups(m * per),
            )
        };
        let pers = [3, 4, 2, 1, p.color_model.stride()];
        let (old_m, new_m) = (state.adam().as_array(), next.adam().as_array());
        for (k, (old, new)) in p.all().into_iter().zip(next.params().all()).enumerate() {
            gather(rec, old, new, pers[k], false)?;
            gather(rec, &old_m[k].m1, &new_m[k].m1, pers[k], true)?;
            gather(rec, &old_m[k].m2, &new_m[k].m2, pers[k], true)?;
        }
        rec.run(
            &self.split,
            &[
                p.means.bind("OldMeans"),
                p.quats.bind("OldQuats"),
                p.log_scales.bind("OldLogScales"),
                next.params().means.bind("NewMeans"),
                next.params().log_scales.bind("NewLogScales"),
                sources.bind("Sources"),
                kinds.bind("Kinds"),
                self.new_count.bind("NewCount"),
            ],
            &SplitPush {
                seed,
                split_shrink: settings.split_shrink,
            },
            groups(m),
        )?;
        rec.end_scope();
        self.last_times.extend(rec.submit()?);
        Ok(next)
    }

    /// Records and runs the classification `push`: fills the (source,
    /// kind) per new slot and returns the new surfel count.
    fn plan(
        &mut self,
        rec: &mut Recorder,
        state: &SurfelState,
        push: &ClassifyPush,
        sources: &Buffer<u32>,
        kinds: &Buffer<u32>,
    ) -> gpu::Result<usize> {
        let n = state.count();
        let p = state.params();
        rec.begin_scope("densify");
        rec.fill(&self.new_count, 0);
        rec.run(
            &self.classify,
            &[
                p.log_scales.bind("LogScales"),
                p.opacity_logits.bind("OpacityLogits"),
                state.stats().bind("Stats"),
                self.out_counts.bind("OutCounts"),
                self.actions.bind("Actions"),
            ],
            push,
            groups(n),
        )?;
        self.scan
            .record(rec, &self.out_counts, &self.offsets, Count::Host(n as u32))?;
        rec.run(
            &self.expand,
            &[
                self.actions.bind("Actions"),
                self.out_counts.bind("OutCounts"),
                self.offsets.bind("Offsets"),
                sources.bind("Sources"),
                kinds.bind("Kinds"),
                self.new_count.bind("NewCount"),
            ],
            &ExpandPush { count: n as u32 },
            groups(n),
        )?;
        rec.end_scope();
        self.last_times.extend(rec.submit()?);
        Ok(self.new_count.download()?[0] as usize)
    }

    /// Records 2DGS's opacity reset: opacities to at most `max_opacity`,
    /// their Adam moments zeroed.
    pub fn record_opacity_reset(
        &self,
        rec: &mut Recorder,
        state: &SurfelState,
        max_opacity: f32,
    ) -> gpu::Result<()> {
        let n = state.count();
        let o = &state.adam().opacity_logits;
        rec.run(
            &self.reset,
            &[
                state.params().opacity_logits.bind("OpacityLogits"),
                o.m1.bind("Moment1"),
                o.m2.bind("Moment2"),
            ],
            &ResetPush {
                count: n as u32,
                max_logit: (max_opacity / (1.0 - max_opacity)).ln(),
            },
            groups(n),
        )?;
        Ok(())
    }
}
