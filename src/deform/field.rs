//! Host side of the field kernels (glsl/deform/).
use super::{FieldConfig, MAX_LEVELS};
use crate::gpu::{self, Buffer, Context, GpuError, Grid, Pipeline, Recorder, Specialization};
use crate::splat::SurfelSet;

const WORKGROUP: u32 = 64;
/// Shared floats the backward stages per layer (STAGE in glsl/deform/backward.comp).
const STAGE: usize = 8192;

crate::shader_struct! {
    /// glsl/include/field.glsl
    pub struct DeformPush {
        pub aabb_min: [f32; 4],
        pub aabb_max: [f32; 4],
        pub spatial_res: [u32; 4],
        pub time_res: u32,
        pub channels: u32,
        pub levels: u32,
        pub width: u32,
        pub count: u32,
        pub opacity_mode: u32,
        // Forward only: 1 = write the activations the backward reads.
        pub store_activations: u32,
    }
}

crate::shader_struct! {
    /// glsl/deform/regularise.comp
    pub struct RegularisePush {
        pub spatial_res: [u32; 4],
        pub time_res: u32,
        pub channels: u32,
        pub levels: u32,
        pub total: u32,
        pub spatial_weight: f32,
        pub time_weight: f32,
        pub l1_weight: f32,
    }
}

/// The field's parameters (or their gradients) on the GPU.
pub struct FieldBuffers {
    pub planes: Buffer<f32>,
    pub mlp: Buffer<f32>,
}

impl FieldBuffers {
    pub fn new(ctx: &Context, name: &str, config: &FieldConfig) -> gpu::Result<Self> {
        Ok(Self {
            planes: Buffer::new(ctx, &format!("{name} planes"), config.plane_floats())?,
            mlp: Buffer::new(ctx, &format!("{name} mlp"), config.mlp_layout().len)?,
        })
    }

    pub fn record_zero(&self, rec: &mut Recorder) {
        rec.fill(&self.planes, 0);
        rec.fill(&self.mlp, 0);
    }
}

/// Weights of the plane regularisers (defaults in `TrainConfig::paper`, docs/method.md §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegulariserWeights {
    pub spatial_smoothness: f32,
    pub time_smoothness: f32,
    pub time_l1: f32,
}

pub struct Field {
    config: FieldConfig,
    forward: Pipeline<DeformPush>,
    backward: Pipeline<DeformPush>,
    regularise: Pipeline<RegularisePush>,
    backward_group: u32,
    /// Surfels each forward / backward invocation carries (SPI in the kernels).
    forward_spi: u32,
    backward_spi: u32,
    /// Bound in place of activations when the forward keeps none.
    no_activations: Buffer<f32>,
}

/// Loop iterations one invocation of the backward runs (an upper
/// estimate following glsl/deform/backward.comp's loops), for `group`
/// invocations per workgroup carrying `spi` surfels each. The loops over an
/// invocation's surfels count as loops too (the driver may not unroll them).
pub fn backward_loop_iterations(config: &FieldConfig, group: u32, spi: u32) -> u64 {
    let (w, f, c, l) = (
        config.width as u64,
        config.feature_width() as u64,
        config.channels as u64,
        config.levels() as u64,
    );
    let (s, m) = (group as u64, spi as u64);
    // Per invocation: ceil(blocks / s) 4x4 blocks of s surfels (four per
    // iteration) and 16 atomics, then the biases.
    let accumulate = |outs: u64, ins: u64| {
        let out_blocks = outs.div_ceil(4);
        (out_blocks * (ins / 4)).div_ceil(s) * (1 + s / 4 + 20)
            + out_blocks.div_ceil(s) * (1 + s / 4 + 4)
            + 2
    };
    let activations = m * (1 + (f + w) / 4);
    let heads: u64 = crate::deform::HEADS
        .iter()
        .map(|&o| {
            let o = o as u64;
            let output_layer = m * (1 + w / 4 + o + w / 4 + accumulate(o, w));
            let delta = (w / 4) * (1 + m);
            let hidden_layer = m * (1 + w / 4 + accumulate(w, w));
            let v_h0 = w.div_ceil(8) * (3 + 2 * m + (w / 4) * (1 + m));
            output_layer + delta + hidden_layer + v_h0 + 4
        })
        .sum();
    let trunk = m * (1 + w / 2 + (w + f) / 4 + accumulate(w, f));
    let trunk_backward = f.div_ceil(8) * (3 + 2 * m + (w / 4) * (1 + m));
    let planes = m * (1 + l * (6 + c * (12 + 6 * 7)) + 8);
    m + activations + heads + trunk + trunk_backward + planes
}

/// Surfels per invocation the field kernels carry on this device. On a CPU
/// driver a weight is a broadcast load each invocation pays per use, so four
/// surfels share each (forward 2.0-2.5x faster on lavapipe 25 than one); a
/// GPU reads weights from its constant cache and wants the parallelism.
pub fn preferred_surfels_per_invocation(ctx: &Context) -> u32 {
    if ctx.info().is_gpu() {
        1
    } else {
        4
    }
}

impl Field {
    /// The field's kernels for `config`, carrying the device's preferred
    /// number of surfels per invocation (`preferred_surfels_per_invocation`).
    pub fn new(ctx: &Context, config: &FieldConfig) -> gpu::Result<Self> {
        Self::with_surfels_per_invocation(ctx, config, preferred_surfels_per_invocation(ctx))
    }

    /// The kernels with each invocation carrying up to `surfels_per_invocation`
    /// surfels (fewer where lavapipe's loop budget needs it).
    pub fn with_surfels_per_invocation(
        ctx: &Context,
        config: &FieldConfig,
        surfels_per_invocation: u32,
    ) -> gpu::Result<Self> {
        config.validate().map_err(|e| GpuError::Unsupported {
            kernel: "deform/forward".into(),
            problem: e.to_string(),
        })?;
        let (w, f) = (config.width as usize, config.feature_width());
        let stride = (2 * w).max(w + f);
        let mut group = 64u32;
        while group as usize * stride > STAGE {
            group /= 2;
        }
        // Half the loop budget (lavapipe) as margin; every width validate()
        // accepts stays under it at one surfel per invocation (the widest
        // needs ~18K of 65,535), and wider fields' backward carries fewer.
        let forward_spi = surfels_per_invocation.max(1);
        let mut spi = forward_spi;
        if let Some(budget) = ctx.info().loop_budget() {
            while spi > 1 && backward_loop_iterations(config, group, spi) >= budget as u64 / 2 {
                spi /= 2;
            }
            let need = backward_loop_iterations(config, group, spi);
            if need >= budget as u64 / 2 {
                return Err(GpuError::Unsupported {
                    kernel: "deform/backward".into(),
                    problem: format!(
                        "a field of width {} and {} features needs ~{need} loop iterations per invocation, over half the device's budget of {budget}",
                        config.width,
                        config.feature_width()
                    ),
                });
            }
        }
        Ok(Self {
            config: config.clone(),
            forward: Pipeline::new(
                ctx,
                "deform/forward",
                &Specialization::workgroup(WORKGROUP).with(1, forward_spi),
            )?,
            backward: Pipeline::new(
                ctx,
                "deform/backward",
                &Specialization::workgroup(group).with(1, spi),
            )?,
            regularise: Pipeline::new(ctx, "deform/regularise", &Specialization::workgroup(256))?,
            backward_group: group,
            forward_spi,
            backward_spi: spi,
            no_activations: Buffer::new(ctx, "no field activations", 4)?,
        })
    }

    /// Surfels each (forward, backward) invocation carries.
    pub fn surfels_per_invocation(&self) -> (u32, u32) {
        (self.forward_spi, self.backward_spi)
    }

    /// Floats of the activations the forward keeps for `count` surfels
    /// (`FieldConfig::activation_floats` each).
    pub fn activation_floats(&self, count: usize) -> usize {
        count * self.config.activation_floats()
    }

    fn check_activations(&self, activations: &Buffer<f32>, count: usize) -> gpu::Result<()> {
        let what = format!("field activations of {count} surfels");
        activations.require_len(&what, self.activation_floats(count))
    }

    pub fn config(&self) -> &FieldConfig {
        &self.config
    }

    fn push(&self, count: usize, time: f32) -> DeformPush {
        let c = &self.config;
        let mut spatial_res = [0u32; MAX_LEVELS];
        for (l, m) in c.multires.iter().enumerate() {
            spatial_res[l] = c.spatial_resolution * m;
        }
        let (lo, hi) = c.aabb;
        DeformPush {
            aabb_min: [lo[0], lo[1], lo[2], time],
            aabb_max: [hi[0], hi[1], hi[2], 0.0],
            spatial_res,
            time_res: c.time_resolution,
            channels: c.channels,
            levels: c.levels() as u32,
            width: c.width,
            count: count as u32,
            opacity_mode: c.opacity_mode.code(),
            store_activations: 0,
        }
    }

    fn check(&self, params: &FieldBuffers, sets: &[(&str, &SurfelSet)]) -> gpu::Result<()> {
        let need = [
            (
                params.planes.name(),
                params.planes.len(),
                self.config.plane_floats(),
            ),
            (
                params.mlp.name(),
                params.mlp.len(),
                self.config.mlp_layout().len,
            ),
        ];
        for (name, len, want) in need {
            if len < want {
                return Err(GpuError::BufferSize {
                    name: name.into(),
                    problem: format!("{len} floats, the field needs {want}"),
                });
            }
        }
        let count = sets[0].1.count;
        for (what, s) in sets {
            if s.count != count || s.opacity_logits.len() < count || s.means.len() < 3 * count {
                return Err(GpuError::BufferSize {
                    name: (*what).into(),
                    problem: format!("{} surfels, {count} expected", s.count),
                });
            }
        }
        Ok(())
    }

    /// Records deforming `canonical` to time `t` into `deformed` (geometry
    /// only). With `activations` (at least `activation_floats(count)`), also
    /// keeps what `record_backward` reads at the same parameters and time.
    pub fn record_forward(
        &self,
        rec: &mut Recorder,
        params: &FieldBuffers,
        canonical: &SurfelSet,
        deformed: &SurfelSet,
        time: f32,
        activations: Option<&Buffer<f32>>,
    ) -> gpu::Result<()> {
        self.check(params, &[("canonical", canonical), ("deformed", deformed)])?;
        let n = canonical.count;
        if let Some(a) = activations {
            self.check_activations(a, n)?;
        }
        let push = DeformPush {
            store_activations: activations.is_some() as u32,
            ..self.push(n, time)
        };
        rec.pass(
            "field forward",
            &self.forward,
            &[
                &[params.planes.bind("Planes"), params.mlp.bind("MlpChunk")][..],
                &canonical.geometry_bindings(""),
                &deformed.geometry_bindings("Out"),
                &[activations
                    .unwrap_or(&self.no_activations)
                    .bind("Activations")],
            ]
            .concat(),
            &push,
            Grid::Groups((n as u64).div_ceil(WORKGROUP as u64 * self.forward_spi as u64)),
        )?;
        Ok(())
    }

    /// Records the backward: from dL/d(deformed geometry) `v_deformed`,
    /// ADDS gradients to the canonical geometry (`v_canonical`) and to the
    /// planes and MLP (`v_params`). `activations` are those a forward at the
    /// same parameters, surfels and time kept.
    #[allow(clippy::too_many_arguments)]
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        params: &FieldBuffers,
        canonical: &SurfelSet,
        v_deformed: &SurfelSet,
        v_canonical: &SurfelSet,
        v_params: &FieldBuffers,
        activations: &Buffer<f32>,
        time: f32,
    ) -> gpu::Result<()> {
        self.check(
            params,
            &[
                ("canonical", canonical),
                ("v_deformed", v_deformed),
                ("v_canonical", v_canonical),
            ],
        )?;
        self.check(v_params, &[("canonical", canonical)])?;
        let n = canonical.count;
        self.check_activations(activations, n)?;
        let bindings = [
            &[
                params.planes.bind("Planes"),
                params.mlp.bind("MlpChunk"),
                canonical.means.bind("Means"),
                canonical.opacity_logits.bind("OpacityLogits"),
            ][..],
            &v_deformed.geometry_bindings("VOut"),
            &v_canonical.geometry_bindings("V"),
            &[
                v_params.planes.bind("VPlanes"),
                v_params.mlp.bind("VMlp"),
                activations.bind("Activations"),
            ],
        ]
        .concat();
        let per_group = self.backward_group as u64 * self.backward_spi as u64;
        let groups = (n as u64).div_ceil(per_group);
        rec.pass(
            "field backward",
            &self.backward,
            &bindings,
            &self.push(n, time),
            Grid::Groups(groups),
        )
    }

    /// Records the plane regularisers: gradients ADDED to `v_params.planes`,
    /// the loss ADDED to `loss[0]`.
    pub fn record_regularise(
        &self,
        rec: &mut Recorder,
        params: &FieldBuffers,
        v_params: &FieldBuffers,
        loss: &Buffer<f32>,
        weights: RegulariserWeights,
    ) -> gpu::Result<()> {
        let p = self.push(0, 0.0);
        let total = self.config.plane_floats();
        rec.pass(
            "field regularisers",
            &self.regularise,
            &[
                params.planes.bind("Planes"),
                v_params.planes.bind("VPlanes"),
                loss.bind("Loss"),
            ],
            &RegularisePush {
                spatial_res: p.spatial_res,
                time_res: p.time_res,
                channels: p.channels,
                levels: p.levels,
                total: total as u32,
                spatial_weight: weights.spatial_smoothness,
                time_weight: weights.time_smoothness,
                l1_weight: weights.time_l1,
            },
            Grid::Groups((total as u64).div_ceil(256)),
        )
    }
}
