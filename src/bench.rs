//! Measurements the benchmarks share: the device's arithmetic peak.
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
