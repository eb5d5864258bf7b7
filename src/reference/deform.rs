//! f64 oracle of the deformation field: hexplane query, MLP decoder, opacity
//! modes and their backward; the plane regularisers. Plain loops.
use crate::deform::{is_time_plane, FieldConfig, OpacityMode, PLANES};

/// Canonical (or deformed) surfel parameters the field reads and writes.
#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    pub means: Vec<f64>,
    pub quats: Vec<f64>,
    pub log_scales: Vec<f64>,
    pub opacity_logits: Vec<f64>,
}

impl Geometry {
    pub fn len(&self) -> usize {
        self.opacity_logits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn zeros(n: usize) -> Self {
        Self {
            means: vec![0.0; 3 * n],
            quats: vec![0.0; 4 * n],
            log_scales: vec![0.0; 2 * n],
            opacity_logits: vec![0.0; n],
        }
    }
}

#[derive(Clone, Debug)]
pub struct FieldGradients {
    pub geometry: Geometry,
    pub planes: Vec<f64>,
    pub mlp: Vec<f64>,
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Normalised coordinates in [-1, 1] (not clamped: sampling clamps).
fn coords(config: &FieldConfig, mean: [f64; 3], t: f64) -> [f64; 4] {
    let (lo, hi) = config.aabb;
    let n = |i: usize| 2.0 * (mean[i] - lo[i] as f64) / (hi[i] - lo[i]) as f64 - 1.0;
    [n(0), n(1), n(2), 2.0 * t - 1.0]
}

/// Texel-space position along an axis of `res` texels: (i0, fraction,
/// d(position)/d(coordinate), 0 when clamped).
fn texel(g: f64, res: usize) -> (usize, f64, f64) {
    let scale = 0.5 * (res - 1) as f64;
    let u = (g + 1.0) * scale;
    let (u, du) = if u <= 0.0 {
        (0.0, 0.0)
    } else if u >= (res - 1) as f64 {
        ((res - 1) as f64, 0.0)
    } else {
        (u, scale)
    };
    let i0 = (u.floor() as usize).min(res - 2);
    (i0, u - i0 as f64, du)
}

struct Sample {
    /// Texel offsets of the four corners (floats, channel 0) and their weights.
    corners: [(usize, f64); 4],
    /// d(weights)/d(coordinate a) and d/d(coordinate b).
    dweights: [[f64; 4]; 2],
}

fn sample(config: &FieldConfig, level: usize, p: usize, g: [f64; 4]) -> Sample {
    let (offset, w, h) = config.plane_layout(level, p);
    let c = config.channels as usize;
    let (a, b) = PLANES[p];
    let (ia, fa, da) = texel(g[a], w);
    let (ib, fb, db) = texel(g[b], h);
    let at = |i: usize, j: usize| offset + (j * w + i) * c;
    Sample {
        corners: [
            (at(ia, ib), (1.0 - fa) * (1.0 - fb)),
            (at(ia + 1, ib), fa * (1.0 - fb)),
            (at(ia, ib + 1), (1.0 - fa) * fb),
            (at(ia + 1, ib + 1), fa * fb),
        ],
        dweights: [
            [-(1.0 - fb) * da, (1.0 - fb) * da, -fb * da, fb * da],
            [-(1.0 - fa) * db, -fa * db, (1.0 - fa) * db, fa * db],
        ],
    }
}

fn plane_values(planes: &[f64], s: &Sample, c: usize) -> Vec<f64> {
    (0..c)
        .map(|k| s.corners.iter().map(|(o, wt)| wt * planes[o + k]).sum())
        .collect()
}

/// Features of one point: per level the product of its six plane samples.
fn features(config: &FieldConfig, planes: &[f64], g: [f64; 4]) -> Vec<f64> {
    let c = config.channels as usize;
    let mut out = Vec::with_capacity(config.feature_width());
    for level in 0..config.levels() {
        let mut f = vec![1.0; c];
        for p in 0..6 {
            let v = plane_values(planes, &sample(config, level, p, g), c);
            for k in 0..c {
                f[k] *= v[k];
            }
        }
        out.extend(f);
    }
    out
}

fn linear(m: &[f64], w: usize, b: usize, outs: usize, ins: usize, x: &[f64]) -> Vec<f64> {
    (0..outs)
        .map(|o| m[b + o] + (0..ins).map(|i| m[w + o * ins + i] * x[i]).sum::<f64>())
        .collect()
}

fn relu(x: &[f64]) -> Vec<f64> {
    x.iter().map(|v| v.max(0.0)).collect()
}

/// Deltas of one point: position (3), rotation (4), log-scale (2), Θ (1).
fn decode(config: &FieldConfig, mlp: &[f64], feat: &[f64]) -> [Vec<f64>; 4] {
    let l = config.mlp_layout();
    let (w, f) = (config.width as usize, config.feature_width());
    let h0 = linear(mlp, l.trunk_w, l.trunk_b, w, f, feat);
    l.heads.map(|h| {
        let z1 = linear(mlp, h.w1, h.b1, w, w, &relu(&h0));
        linear(mlp, h.w2, h.b2, h.out, w, &relu(&z1))
    })
}

/// Deformed opacity logit and its derivatives with respect to o and Θ.
pub fn apply_opacity(mode: OpacityMode, o: f64, theta: f64) -> (f64, f64, f64) {
    match mode {
        OpacityMode::None => (o, 1.0, 0.0),
        OpacityMode::Addition => (o + theta, 1.0, 1.0),
        OpacityMode::Composition => {
            let s = sigmoid(theta);
            (o * s, s, o * s * (1.0 - s))
        }
        OpacityMode::Multiplication => {
            let (so, st) = (sigmoid(o), sigmoid(theta));
            let p = so * st;
            (
                (p / (1.0 - p)).ln(),
                (1.0 - so) / (1.0 - p),
                (1.0 - st) / (1.0 - p),
            )
        }
    }
}

/// The surfels deformed to time `t`.
pub fn forward(
    config: &FieldConfig,
    planes: &[f64],
    mlp: &[f64],
    g: &Geometry,
    t: f64,
) -> Geometry {
    let mut out = g.clone();
    for i in 0..g.len() {
        let mean = [g.means[3 * i], g.means[3 * i + 1], g.means[3 * i + 2]];
        let feat = features(config, planes, coords(config, mean, t));
        let [dp, dq, ds, theta] = decode(config, mlp, &feat);
        for k in 0..3 {
            out.means[3 * i + k] += dp[k];
        }
        for k in 0..4 {
            out.quats[4 * i + k] += dq[k];
        }
        for k in 0..2 {
            out.log_scales[2 * i + k] += ds[k];
        }
        out.opacity_logits[i] = apply_opacity(config.opacity_mode, g.opacity_logits[i], theta[0]).0;
    }
    out
}

/// Gradients of L given dL/d(deformed geometry) `v`.
pub fn backward(
    config: &FieldConfig,
    planes: &[f64],
    mlp: &[f64],
    g: &Geometry,
    t: f64,
    v: &Geometry,
) -> FieldGradients {
    let lay = config.mlp_layout();
    let (w, f, c) = (
        config.width as usize,
        config.feature_width(),
        config.channels as usize,
    );
    let mut out = FieldGradients {
        geometry: v.clone(),
        planes: vec![0.0; planes.len()],
        mlp: vec![0.0; mlp.len()],
    };
    for i in 0..g.len() {
        let mean = [g.means[3 * i], g.means[3 * i + 1], g.means[3 * i + 2]];
        let gc = coords(config, mean, t);
        let feat = features(config, planes, gc);
        let h0 = linear(mlp, lay.trunk_w, lay.trunk_b, w, f, &feat);
        let a1 = relu(&h0);
        let theta = decode(config, mlp, &feat)[3][0];
        let (_, d_o, d_theta) = apply_opacity(config.opacity_mode, g.opacity_logits[i], theta);
        let v_logit = v.opacity_logits[i];
        out.geometry.opacity_logits[i] = v_logit * d_o;
        let d_outs: [Vec<f64>; 4] = [
            v.means[3 * i..3 * i + 3].to_vec(),
            v.quats[4 * i..4 * i + 4].to_vec(),
            v.log_scales[2 * i..2 * i + 2].to_vec(),
            vec![v_logit * d_theta],
        ];
        let mut v_h0 = vec![0.0; w];
        for (h, d_out) in lay.heads.iter().zip(&d_outs) {
            let z1 = linear(mlp, h.w1, h.b1, w, w, &a1);
            let a2 = relu(&z1);
            let mut v_a2 = vec![0.0; w];
            for o in 0..h.out {
                out.mlp[h.b2 + o] += d_out[o];
                for k in 0..w {
                    out.mlp[h.w2 + o * w + k] += d_out[o] * a2[k];
                    v_a2[k] += mlp[h.w2 + o * w + k] * d_out[o];
                }
            }
            let v_z1: Vec<f64> = (0..w)
                .map(|k| if z1[k] > 0.0 { v_a2[k] } else { 0.0 })
                .collect();
            for o in 0..w {
                out.mlp[h.b1 + o] += v_z1[o];
                for k in 0..w {
                    out.mlp[h.w1 + o * w + k] += v_z1[o] * a1[k];
                    if h0[k] > 0.0 {
                        v_h0[k] += mlp[h.w1 + o * w + k] * v_z1[o];
                    }
                }
            }
        }
        let mut v_feat = vec![0.0; f];
        for o in 0..w {
            out.mlp[lay.trunk_b + o] += v_h0[o];
            for k in 0..f {
                out.mlp[lay.trunk_w + o * f + k] += v_h0[o] * feat[k];
                v_feat[k] += mlp[lay.trunk_w + o * f + k] * v_h0[o];
            }
        }
        // Planes and the coordinates: product rule over the six samples.
        let mut v_coord = [0.0; 4];
        for level in 0..config.levels() {
            let samples: Vec<Sample> = (0..6).map(|p| sample(config, level, p, gc)).collect();
            let values: Vec<Vec<f64>> =
                samples.iter().map(|s| plane_values(planes, s, c)).collect();
            for p in 0..6 {
                let (a, b) = PLANES[p];
                for k in 0..c {
                    let others: f64 = (0..6).filter(|&q| q != p).map(|q| values[q][k]).product();
                    let v_val = v_feat[level * c + k] * others;
                    for (n, (o, wt)) in samples[p].corners.iter().enumerate() {
                        out.planes[o + k] += v_val * wt;
                        let corner = planes[o + k];
                        v_coord[a] += v_val * samples[p].dweights[0][n] * corner;
                        v_coord[b] += v_val * samples[p].dweights[1][n] * corner;
                    }
                }
            }
        }
        let (lo, hi) = config.aabb;
        for k in 0..3 {
            out.geometry.means[3 * i + k] += v_coord[k] * 2.0 / (hi[k] - lo[k]) as f64;
        }
    }
    out
}

/// Plane regularisers (4DGaussians): spatial and time smoothness (mean
/// squared second difference along each plane's height axis) and the mean
/// |1 - time plane|, with their weights; returns the loss and its gradient.
pub fn regularise(config: &FieldConfig, planes: &[f64], weights: [f64; 3]) -> (f64, Vec<f64>) {
    let c = config.channels as usize;
    let mut grad = vec![0.0; planes.len()];
    let mut loss = 0.0;
    for level in 0..config.levels() {
        for p in 0..6 {
            let (o, w, h) = config.plane_layout(level, p);
            let at = |i: usize, j: usize, k: usize| o + (j * w + i) * c + k;
            let smooth = if is_time_plane(p) {
                weights[1]
            } else {
                weights[0]
            };
            if h >= 3 {
                let count = (c * w * (h - 2)) as f64;
                for k in 0..c {
                    for i in 0..w {
                        for j in 1..h - 1 {
                            let d = planes[at(i, j + 1, k)] - 2.0 * planes[at(i, j, k)]
                                + planes[at(i, j - 1, k)];
                            loss += smooth * d * d / count;
                            let g = smooth * 2.0 * d / count;
                            grad[at(i, j + 1, k)] += g;
                            grad[at(i, j, k)] -= 2.0 * g;
                            grad[at(i, j - 1, k)] += g;
                        }
                    }
                }
            }
            if is_time_plane(p) {
                let count = (c * w * h) as f64;
                for j in 0..h {
                    for i in 0..w {
                        for k in 0..c {
                            let d = planes[at(i, j, k)] - 1.0;
                            loss += weights[2] * d.abs() / count;
                            grad[at(i, j, k)] +=
                                weights[2] * d.signum() * (d != 0.0) as u8 as f64 / count;
                        }
                    }
                }
            }
        }
    }
    (loss, grad)
}
