//! The fused Adam step and TSDF integration from timestamp queries:
//! `cargo bench --bench train`. Sizes: Adam over the parameter arrays of
//! 100K and 500K SH surfels (59 floats each) in five groups; TSDF integration
//! of one 800x800 view into 128³ and 256³ volumes. Medians of 5 runs.
use st2dgs_vk::camera::Camera;
use st2dgs_vk::gpu::{Buffer, Context, ContextOptions, Recorder, Result};
use st2dgs_vk::mesh::BlockMarks;
use st2dgs_vk::optim::{Adam, AdamGroup, AdamSettings, ParamGroup};
use st2dgs_vk::render::DepthKind;
use st2dgs_vk::rng::Pcg32;
use st2dgs_vk::splat::channel;

const REPEATS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_ms(rec: &mut Recorder, mut record: impl FnMut(&mut Recorder) -> Result<()>) -> Result<f64> {
    let mut samples = Vec::new();
    for _ in 0..REPEATS {
        rec.begin_scope("total");
        record(rec)?;
        rec.end_scope();
        samples.push(rec.submit()?[0].ns / 1e6);
    }
    Ok(median(samples))
}

fn main() -> Result<()> {
    let ctx = Context::new(&ContextOptions::from_env())?;
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    let mut rng = Pcg32::new(3);
    let mut rec = Recorder::new(&ctx)?;
    println!(
        "{:<34} {:>12} {:>10} {:>14}",
        "kernel", "size", "GPU ms", "M floats/s"
    );
    let adam = Adam::new(&ctx, AdamSettings::default())?;
    for surfels in [100_000usize, 500_000] {
        let per = [3usize, 4, 2, 1, 48];
        let mut params = Vec::new();
        let mut grads = Vec::new();
        let mut states = Vec::new();
        for &k in &per {
            let n = k * surfels;
            let v: Vec<f32> = (0..n).map(|_| rng.next_f32()).collect();
            params.push(Buffer::from_slice(&ctx, "params", &v)?);
            grads.push(Buffer::from_slice(&ctx, "grads", &v)?);
            states.push(AdamGroup::new(&ctx, "state", n)?);
        }
        let floats = surfels * per.iter().sum::<usize>();
        let ms = time_ms(&mut rec, |r| {
            let mut groups: Vec<ParamGroup> = params
                .iter()
                .zip(&grads)
                .zip(states.iter_mut())
                .zip(per)
                .map(|(((p, g), s), k)| ParamGroup {
                    params: p,
                    grads: g,
                    state: s,
                    per_item: k as u32,
                    first_count: k.min(3) as u32,
                    lr_first: 1e-3,
                    lr_rest: 1e-4,
                    mask: None,
                })
                .collect();
            adam.record(r, &mut groups)
        })?;
        println!(
            "{:<34} {:>12} {:>10.2} {:>14.1}",
            "adam (5 groups)",
            format!("{}K surfels", surfels / 1000),
            ms,
            floats as f64 / ms / 1e3
        );
    }
    // One view of a plane at depth 3 through the box: the kernels' cost is
    // per pixel (marking the band) and per allocated voxel (integrating).
    let cam = Camera::look_at(
        glam::DVec3::new(0.0, -3.0, 0.5),
        glam::DVec3::ZERO,
        glam::DVec3::Z,
        800,
        800,
        0.8,
    );
    let n = 800 * 800;
    let mut maps = vec![0.0f32; channel::ALL * n];
    for p in 0..n {
        maps[channel::ALPHA * n + p] = 1.0;
        maps[channel::MEDIAN_DEPTH * n + p] = 3.0;
    }
    let maps = Buffer::from_slice(&ctx, "maps", &maps)?;
    for res in [256u32, 1024] {
        let voxel = 2.0 / res as f32;
        let marks = BlockMarks::new(&ctx, [-1.0; 3], [1.0; 3], voxel, 5.0 * voxel)?;
        let ms = time_ms(&mut rec, |r| {
            marks.record_mark(r, &maps, &cam, DepthKind::Median)
        })?;
        println!(
            "{:<34} {:>12} {:>10.2} {:>14.1}",
            "tsdf mark band (one 800x800 view)",
            format!("{res}^3"),
            ms,
            n as f64 / ms / 1e3
        );
        let Ok(volume) = marks.allocate(&ctx)? else {
            println!("tsdf {res}^3: the band does not fit the device");
            continue;
        };
        let ms = time_ms(&mut rec, |r| {
            volume.record_integrate(r, &maps, &cam, DepthKind::Median)
        })?;
        println!(
            "{:<34} {:>12} {:>10.2} {:>14.1}",
            "tsdf integrate (one 800x800 view)",
            format!("{res}^3, {}M vox", volume.voxels() / 1_000_000),
            ms,
            volume.voxels() as f64 / ms / 1e3
        );
    }
    println!("(last column for the TSDF: M pixels/s marking, M voxels/s integrating)");
    Ok(())
}
