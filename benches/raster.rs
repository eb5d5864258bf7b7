//! The surfel rasterizer at 800x800 with 100K and 300K random surfels:
//! forward and forward+backward GPU times from timestamp queries, surfel-tile
//! pairs per second, and the per-pass breakdown. `cargo bench --bench raster`
//! (ST2DGS_BENCH_SURFELS=a,b,... picks other surfel counts;
//! ST2DGS_BENCH_PIXELS=2,16 times forward and backward at each of those
//! pixels per invocation in the same run, default the device's choice).
use glam::DVec3;
use st2dgs_vk::camera::Camera;
use st2dgs_vk::gpu::{Buffer, Context, ContextOptions, Profile, Recorder, Result};
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::{
    channel, RandomSurfels, Rasterizer, RenderSettings, SurfelBuffers, Surfels, STATS_FLOATS,
};

const REPEATS: usize = 3;
const SIZE: u32 = 800;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Row {
    surfels: usize,
    /// Pixels per backward invocation (0: the device's choice).
    pixels: u32,
    pairs: u32,
    forward_ms: f64,
    both_ms: f64,
}

fn main() -> Result<()> {
    let ctx = Context::new(&ContextOptions::from_env())?;
    let info = ctx.info();
    println!(
        "device: {} ({}), subgroup size {}",
        info.name, info.driver, info.subgroup_size
    );
    // D-NeRF-like framing: a 2-unit cube of surfels seen from 4 units away.
    let camera = Camera::look_at(
        DVec3::new(2.4, -3.0, 1.2),
        DVec3::ZERO,
        DVec3::Z,
        SIZE,
        SIZE,
        0.6911,
    );
    let settings = RenderSettings::default();
    let spec = RandomSurfels {
        scale: (0.004, 0.02),
        ..Default::default()
    };
    let mut rng = Pcg32::new(5);
    let mut rows = Vec::new();
    let mut profiles = Vec::new();
    let pixels = (SIZE * SIZE) as usize;
    let cotangent: Vec<f32> = (0..channel::OUTPUTS * pixels)
        .map(|_| rng.next_f32() - 0.5)
        .collect();
    let v_maps = Buffer::from_slice(&ctx, "v_maps", &cotangent)?;
    let mut rec = Recorder::new(&ctx)?;
    // ST2DGS_BENCH_SURFELS=50000,200000 overrides the sizes.
    let sizes: Vec<usize> = std::env::var("ST2DGS_BENCH_SURFELS")
        .ok()
        .and_then(|v| v.split(',').map(|x| x.trim().parse().ok()).collect())
        .unwrap_or(vec![100_000, 300_000]);
    let pixel_counts: Vec<u32> = std::env::var("ST2DGS_BENCH_PIXELS")
        .ok()
        .and_then(|v| v.split(',').map(|x| x.trim().parse().ok()).collect())
        .unwrap_or(vec![0]);
    for n in sizes {
        // One scene for every pixel count, so their times compare.
        let scene = Surfels::random(&mut rng, n, &spec);
        let surfels = SurfelBuffers::from_surfels(&ctx, "surfels", &scene)?;
        let grads = SurfelBuffers::new(&ctx, "grads", n, scene.color_model)?;
        let stats = Buffer::<f32>::new(&ctx, "stats", STATS_FLOATS * n)?;
        for &px in &pixel_counts {
            let mut raster = match px {
                0 => Rasterizer::new(&ctx)?,
                px => Rasterizer::with_pixels(&ctx, px)?,
            };
            raster.render(&mut rec, &surfels.set(), &camera, &settings)?; // sizes the pair buffers
            let mut forward = Vec::new();
            let mut both = Vec::new();
            let mut profile = Profile::default();
            let mut pairs = 0;
            for _ in 0..REPEATS {
                rec.begin_scope("frame");
                raster.record_forward(&mut rec, &surfels.set(), &camera, &settings)?;
                rec.end_scope();
                let t = rec.submit()?;
                pairs = raster.finish_frame()?.pairs;
                forward.push(t[0].ns / 1e6);

                grads.record_zero(&mut rec);
                rec.fill(&stats, 0);
                rec.begin_scope("frame");
                let record = raster.record_forward(&mut rec, &surfels.set(), &camera, &settings)?;
                raster.record_backward(
                    &mut rec,
                    &record,
                    &surfels.set(),
                    &v_maps,
                    &grads.set(),
                    &stats,
                )?;
                rec.end_scope();
                let t = rec.submit()?;
                raster.finish_frame()?;
                both.push(t[0].ns / 1e6);
                profile.add_frame(&t);
            }
            rows.push(Row {
                surfels: n,
                pixels: px,
                pairs,
                forward_ms: median(forward),
                both_ms: median(both),
            });
            profiles.push((n, px, profile));
        }
    }
    println!(
        "\n{:>9} {:>10} {:>9} {:>11} {:>12} {:>16} {:>10}",
        "surfels", "bwd pixels", "pairs", "forward ms", "fwd+bwd ms", "M pairs/s (fwd)", "bwd/fwd"
    );
    for r in &rows {
        let pixels = match r.pixels {
            0 => "device".to_string(),
            px => px.to_string(),
        };
        println!(
            "{:>9} {:>10} {:>9} {:>11.1} {:>12.1} {:>16.2} {:>10.2}",
            r.surfels,
            pixels,
            r.pairs,
            r.forward_ms,
            r.both_ms,
            r.pairs as f64 / r.forward_ms / 1e3,
            (r.both_ms - r.forward_ms) / r.forward_ms
        );
    }
    for (n, px, p) in &profiles {
        println!(
            "\nforward+backward passes, {n} surfels at {SIZE}x{SIZE}, backward pixels {px} (0: the device's), median of {REPEATS}"
        );
        print!("{}", p.table(None));
    }
    Ok(())
}
