//! The deformation field at 100K and 300K surfels with the D-NeRF and
//! multi-view defaults: forward and forward+backward GPU times, deformed
//! surfels per second, and the fraction of the device's measured FMA peak.
//! `cargo bench --bench deform` (ST2DGS_BENCH_SURFELS=a,b for other counts).
use st2dgs_vk::bench::fma_peak_gflops;
use st2dgs_vk::deform::{init_params, Field, FieldBuffers, FieldConfig};
use st2dgs_vk::gpu::{Buffer, Context, ContextOptions, Profile, Recorder, Result};
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{ColorModel, RandomSurfels, SurfelBuffers, Surfels};

const REPEATS: usize = 3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Forward FLOPs per surfel: plane samples and products, trunk, heads.
fn forward_flops(c: &FieldConfig) -> f64 {
    let (w, f) = (c.width as f64, c.feature_width() as f64);
    let planes = c.levels() as f64 * 6.0 * c.channels as f64 * (2.0 * 4.0 + 1.0);
    planes + 2.0 * w * f + 4.0 * 2.0 * w * w + 2.0 * w * 10.0
}

fn main() -> Result<()> {
    let ctx = Context::new(&ContextOptions::from_env())?;
    let info = ctx.info();
    println!(
        "device: {} ({}), subgroup size {}",
        info.name, info.driver, info.subgroup_size
    );
    let peak = fma_peak_gflops(&ctx)?;
    println!("measured FMA peak: {peak:.1} GFLOP/s (independent vec4 FMA chains)");
    let sizes: Vec<usize> = std::env::var("ST2DGS_BENCH_SURFELS")
        .ok()
        .and_then(|v| v.split(',').map(|x| x.trim().parse().ok()).collect())
        .unwrap_or(vec![100_000, 300_000]);
    let aabb = ([-1.3f32; 3], [1.3f32; 3]);
    let configs = [
        ("D-NeRF (C32 W64)", FieldConfig::dnerf(50, aabb)),
        ("multi-view (C16 W128)", FieldConfig::multiview(aabb)),
    ];
    let mut rng = Pcg32::new(3);
    let mut rec = Recorder::new(&ctx)?;
    println!(
        "\n{:<22} {:>8} {:>11} {:>12} {:>13} {:>13} {:>10} {:>10} {:>10}",
        "config",
        "surfels",
        "forward ms",
        "fwd+bwd ms",
        "K surfels/s",
        "K surfels/s",
        "fwd % of",
        "f+b % of",
        "bwd/fwd"
    );
    println!(
        "{:<22} {:>8} {:>11} {:>12} {:>13} {:>13} {:>10} {:>10}",
        "", "", "", "", "(forward)", "(fwd+bwd)", "peak", "peak"
    );
    let mut profiles = Vec::new();
    for (name, config) in &configs {
        let field = Field::new(&ctx, config)?;
        let params = FieldBuffers::new(&ctx, "field", config)?;
        let (planes, mlp) = init_params(config, &mut rng);
        params.planes.upload(&planes)?;
        params.mlp.upload(&mlp)?;
        let grads = FieldBuffers::new(&ctx, "v_field", config)?;
        for &n in &sizes {
            let spec = RandomSurfels {
                color_model: ColorModel::Rgb,
                ..Default::default()
            };
            let s = Surfels::random(&mut rng, n, &spec);
            let canon = SurfelBuffers::from_surfels(&ctx, "canonical", &s)?;
            let deformed = SurfelBuffers::new(&ctx, "deformed", n, ColorModel::Rgb)?;
            let v = SurfelBuffers::from_surfels(&ctx, "v_deformed", &s)?; // any cotangent
            let v_canon = SurfelBuffers::new(&ctx, "v_canonical", n, ColorModel::Rgb)?;
            let acts = Buffer::new(&ctx, "activations", field.activation_floats(n))?;
            let (mut fwd, mut both) = (Vec::new(), Vec::new());
            let mut profile = Profile::default();
            for _ in 0..REPEATS {
                rec.begin_scope("frame");
                field.record_forward(
                    &mut rec,
                    &params,
                    &canon.set(),
                    &deformed.set(),
                    0.4,
                    None,
                )?;
                rec.end_scope();
                fwd.push(rec.submit()?[0].ns / 1e6);
                grads.record_zero(&mut rec);
                v_canon.record_zero(&mut rec);
                rec.begin_scope("frame");
                field.record_forward(
                    &mut rec,
                    &params,
                    &canon.set(),
                    &deformed.set(),
                    0.4,
                    Some(&acts),
                )?;
                field.record_backward(
                    &mut rec,
                    &params,
                    &canon.set(),
                    &v.set(),
                    &v_canon.set(),
                    &grads,
                    &acts,
                    0.4,
                )?;
                rec.end_scope();
                let t = rec.submit()?;
                both.push(t[0].ns / 1e6);
                profile.add_frame(&t);
            }
            let (f_ms, b_ms) = (median(fwd), median(both));
            let gflops = forward_flops(config) * n as f64 / (f_ms * 1e6);
            // The backward does twice the forward's work (input and weight
            // gradients of every layer, values and weights of every sample).
            let both_gflops = 3.0 * forward_flops(config) * n as f64 / (b_ms * 1e6);
            println!(
                "{:<22} {:>8} {:>11.1} {:>12.1} {:>13.1} {:>13.1} {:>9.1}% {:>9.1}% {:>10.2}",
                name,
                n,
                f_ms,
                b_ms,
                n as f64 / f_ms,
                n as f64 / b_ms,
                100.0 * gflops / peak,
                100.0 * both_gflops / peak,
                (b_ms - f_ms) / f_ms
            );
            profiles.push((format!("{name}, {n} surfels"), profile));
        }
    }
    println!(
        "\nFLOPs per surfel, forward: planes L·6·C·9 + trunk 2·W·F + heads 4·2·W² + outputs 2·W·10 \
         (D-NeRF {:.0}, multi-view {:.0}); fwd+bwd counts 3x the forward's FLOPs (the backward forms input and \
         weight gradients of every layer); the backward reads the activations the forward kept.",
        forward_flops(&configs[0].1),
        forward_flops(&configs[1].1)
    );
    for (name, p) in &profiles {
        println!("\nforward+backward passes, {name} (median of {REPEATS})");
        print!("{}", p.table(None));
    }
    Ok(())
}
