//! Measurements the benchmarks and `profile` share: the device's arithmetic
//! peak and streaming bandwidth.
use crate::gpu::{self, Buffer, Context, Grid, Pipeline, Recorder, Specialization};

crate::shader_struct! {
    /// glsl/bench/fma_peak.comp
    pub struct FmaPush { pub iterations: u32, pub seed: f32 }
}

/// Measured FP32 throughput of independent FMA chains, in GFLOP/s (best of 3).
pub fn fma_peak_gflops(ctx: &Context) -> gpu::Result<f64> {
    let invocations = 1usize << 16;
    let iterations = 1024u32;
    let kernel = Pipeline::<FmaPush>::new(ctx, "bench/fma_peak", &Specialization::workgroup(256))?;
    let out = Buffer::<f32>::new(ctx, "fma peak out", invocations)?;
    let mut rec = Recorder::new(ctx)?;
    let mut best = 0.0f64;
    for _ in 0..3 {
        rec.pass(
            "fma",
            &kernel,
            &[out.bind("Out")],
            &FmaPush {
                iterations,
                seed: 1e-3,
            },
            Grid::Groups((invocations / 256) as u64),
        )?;
        let t = rec.submit()?;
        let flops = invocations as f64 * iterations as f64 * 128.0;
        best = best.max(flops / t[0].ns);
    }
    Ok(best)
}

/// Measured bandwidth of a streaming vec4 copy of 32 MiB, bytes read plus
/// written, in GB/s (best of 3).
pub fn copy_bandwidth_gbs(ctx: &Context) -> gpu::Result<f64> {
    let vec4s = (32usize << 20) / 16;
    let kernel = Pipeline::<()>::new(ctx, "bench/copy_bandwidth", &Specialization::workgroup(256))?;
    let src = Buffer::<[f32; 4]>::new(ctx, "bandwidth source", vec4s)?;
    let dst = Buffer::<[f32; 4]>::new(ctx, "bandwidth destination", vec4s)?;
    let mut rec = Recorder::new(ctx)?;
    rec.fill(&src, 0);
    rec.fill(&dst, 0);
    rec.submit()?;
    let mut best = 0.0f64;
    for _ in 0..3 {
        rec.pass(
            "copy",
            &kernel,
            &[src.bind("Src"), dst.bind("Dst")],
            &(),
            Grid::Groups(vec4s.div_ceil(256) as u64),
        )?;
        let t = rec.submit()?;
        best = best.max(2.0 * (vec4s * 16) as f64 / t[0].ns);
    }
    Ok(best)
}
