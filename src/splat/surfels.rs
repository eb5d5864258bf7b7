//! Surfel parameters on the host, structure of arrays, as the optimiser sees
//! them: raw quaternions, log-scales, opacity logits, SH coefficients.
use thiserror::Error;

pub const SH_COEFFS: usize = 16;
/// Floats per surfel of SH colour: 16 coefficients x 3 channels, coefficient-major.
pub const SH_FLOATS: usize = 3 * SH_COEFFS;
/// Zeroth SH basis constant: colour = SH_C0 · dc + 0.5 at degree 0.
pub const SH_C0: f64 = 0.282_094_791_773_878_14;

/// How `Surfels::colors` is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorModel {
    /// 48 floats per surfel: `colors[48 n + 3 k + c]` = coefficient k, channel c.
    Sh,
    /// 3 floats per surfel, used as the colour (no view dependence, no clamp).
    Rgb,
}

impl ColorModel {
    pub fn stride(self) -> usize {
        match self {
            ColorModel::Sh => SH_FLOATS,
            ColorModel::Rgb => 3,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Surfels {
    /// 3 per surfel.
    pub means: Vec<f32>,
    /// 4 per surfel, (w, x, y, z), normalised when used.
    pub quats: Vec<f32>,
    /// 2 per surfel: log of the tangent-plane scales.
    pub log_scales: Vec<f32>,
    pub opacity_logits: Vec<f32>,
    /// `color_model.stride()` per surfel.
    pub colors: Vec<f32>,
    pub color_model: ColorModel,
}

#[derive(Debug, Error, PartialEq)]
pub enum SurfelError {
    #[error("surfel array {array} has {len} floats, {expected} expected for {count} surfels")]
    Length {
        array: &'static str,
        len: usize,
        expected: usize,
        count: usize,
    },
    #[error("surfel {index}: {array} is not finite ({value})")]
    NotFinite {
        array: &'static str,
        index: usize,
        value: f32,
    },
}

impl Surfels {
    pub fn empty(color_model: ColorModel) -> Self {
        Self {
            means: Vec::new(),
            quats: Vec::new(),
            log_scales: Vec::new(),
            opacity_logits: Vec::new(),
            colors: Vec::new(),
            color_model,
        }
    }

    pub fn len(&self) -> usize {
        self.opacity_logits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The arrays with their floats per surfel.
    pub fn arrays(&self) -> [(&'static str, &[f32], usize); 5] {
        [
            ("means", &self.means, 3),
            ("quats", &self.quats, 4),
            ("log_scales", &self.log_scales, 2),
            ("opacity_logits", &self.opacity_logits, 1),
            ("colors", &self.colors, self.color_model.stride()),
        ]
    }

    /// Checks that every array matches the surfel count and holds finite values.
    pub fn validate(&self) -> Result<(), SurfelError> {
        let count = self.len();
        for (array, data, per) in self.arrays() {
            if data.len() != count * per {
                return Err(SurfelError::Length {
                    array,
                    len: data.len(),
                    expected: count * per,
                    count,
                });
            }
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(SurfelError::NotFinite {
                    array,
                    index: i / per,
                    value: data[i],
                });
            }
        }
        Ok(())
    }

    /// Appends one surfel; `colors` must have the model's stride.
    pub fn push(
        &mut self,
        mean: [f32; 3],
        quat: [f32; 4],
        log_scale: [f32; 2],
        opacity_logit: f32,
        colors: &[f32],
    ) {
        assert_eq!(colors.len(), self.color_model.stride());
        self.means.extend_from_slice(&mean);
        self.quats.extend_from_slice(&quat);
        self.log_scales.extend_from_slice(&log_scale);
        self.opacity_logits.push(opacity_logit);
        self.colors.extend_from_slice(colors);
    }

    /// The surfels in the order `order` (indices into self).
    pub fn permuted(&self, order: &[usize]) -> Self {
        let pick = |data: &[f32], per: usize| -> Vec<f32> {
            order
                .iter()
                .flat_map(|&i| data[i * per..(i + 1) * per].iter().copied())
                .collect()
        };
        Self {
            means: pick(&self.means, 3),
            quats: pick(&self.quats, 4),
            log_scales: pick(&self.log_scales, 2),
            opacity_logits: pick(&self.opacity_logits, 1),
            colors: pick(&self.colors, self.color_model.stride()),
            color_model: self.color_model,
        }
    }
}

/// Ranges for `Surfels::random`.
#[derive(Clone, Debug)]
pub struct RandomSurfels {
    pub centre: [f32; 3],
    /// Means uniform in centre ± half_extent.
    pub half_extent: f32,
    /// Scales log-uniform in this range.
    pub scale: (f32, f32),
    /// Opacities uniform in this range.
    pub opacity: (f32, f32),
    /// SH coefficients past the DC term uniform in ± this.
    pub sh_rest: f32,
    pub color_model: ColorModel,
}

impl Default for RandomSurfels {
    fn default() -> Self {
        Self {
            centre: [0.0; 3],
            half_extent: 1.0,
            scale: (0.02, 0.2),
            opacity: (0.1, 0.9),
            sh_rest: 0.2,
            color_model: ColorModel::Sh,
        }
    }
}

impl Surfels {
    /// Random surfels: uniform means and orientations, log-uniform scales,
    /// random colours (tests, benchmarks, random initialisation).
    pub fn random(rng: &mut crate::rng::Pcg32, n: usize, spec: &RandomSurfels) -> Self {
        let mut s = Self::empty(spec.color_model);
        let mut uniform = |lo: f32, hi: f32| lo + (hi - lo) * rng.next_f32();
        for _ in 0..n {
            let h = spec.half_extent;
            let mean = [0, 1, 2].map(|c| spec.centre[c] + uniform(-h, h));
            let quat = [0; 4].map(|_| uniform(-1.0, 1.0));
            let (lo, hi) = (spec.scale.0.ln(), spec.scale.1.ln());
            let log_scale = [uniform(lo, hi), uniform(lo, hi)];
            let o = uniform(spec.opacity.0, spec.opacity.1);
            let logit = (o / (1.0 - o)).ln();
            let colors: Vec<f32> = match spec.color_model {
                ColorModel::Rgb => (0..3).map(|_| uniform(0.0, 1.0)).collect(),
                ColorModel::Sh => (0..SH_FLOATS)
                    .map(|i| {
                        if i < 3 {
                            uniform(-1.5, 1.5)
                        } else {
                            uniform(-spec.sh_rest, spec.sh_rest)
                        }
                    })
                    .collect(),
            };
            let quat = if quat.iter().all(|v| v.abs() < 1e-3) {
                [1.0, 0.0, 0.0, 0.0]
            } else {
                quat
            };
            s.push(mean, quat, log_scale, logit, &colors);
        }
        s
    }
}
