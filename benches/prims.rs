//! Throughput of the GPU primitives from timestamp queries:
//! `cargo bench --bench prims`. Each figure is the median of several runs,
//! all measured in this process on the current device.
use st2dgs_vk::gpu::{Buffer, Context, ContextOptions, Profile, Recorder, Result};
use st2dgs_vk::prims::{Count, RadixSort, Scan, ScanConfig, SortConfig};
use st2dgs_vk::rng::Pcg32;

const REPEATS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median GPU milliseconds of the whole recording, and the per-pass profile.
fn time_ms(
    rec: &mut Recorder,
    mut record: impl FnMut(&mut Recorder) -> Result<()>,
) -> Result<(f64, Profile)> {
    let mut samples = Vec::new();
    let mut profile = Profile::default();
    for _ in 0..REPEATS {
        rec.begin_scope("total");
        record(rec)?;
        rec.end_scope();
        let times = rec.submit()?;
        samples.push(times[0].ns / 1e6);
        profile.add_frame(&times);
    }
    Ok((median(samples), profile))
}

fn main() -> Result<()> {
    let ctx = Context::new(&ContextOptions::from_env())?;
    let info = ctx.info();
    println!(
        "device: {} ({}), subgroup size {}",
        info.name, info.driver, info.subgroup_size
    );
    println!(
        "{:<40} {:>10} {:>10} {:>14}",
        "primitive", "elements", "GPU ms", "M elements/s"
    );
    let mut rng = Pcg32::new(11);
    let mut rec = Recorder::new(&ctx)?;
    let mut rows = Vec::new();
    let mut breakdown = Vec::new();
    for n in [1usize << 20, 1 << 22] {
        let input: Vec<u32> = (0..n).map(|_| rng.below(16)).collect();
        let scan = Scan::new(&ctx, n, ScanConfig::default())?;
        let data = Buffer::from_slice(&ctx, "scan input", &input)?;
        let out = Buffer::<u32>::new(&ctx, "scan output", n)?;
        let (ms, _) = time_ms(&mut rec, |r| {
            scan.record(r, &data, &out, Count::Host(n as u32))
        })?;
        rows.push(("exclusive scan u32".to_string(), n, ms));

        let keys_host = rng.fill_u32(n);
        let values_host: Vec<u32> = (0..n as u32).collect();
        let sort = RadixSort::new(&ctx, n, SortConfig::for_device(ctx.info()))?;
        let keys = Buffer::from_slice(&ctx, "keys", &keys_host)?;
        let values = Buffer::from_slice(&ctx, "values", &values_host)?;
        for bits in [32u32, 16] {
            let (ms, profile) = time_ms(&mut rec, |r| {
                keys.upload(&keys_host)?;
                sort.record(r, &keys, &values, Count::Host(n as u32), bits)
            })?;
            rows.push((format!("radix sort key+value, {bits}-bit keys"), n, ms));
            if bits == 32 {
                breakdown.push((n, profile));
            }
        }
    }
    for (name, n, ms) in &rows {
        println!(
            "{:<40} {:>10} {:>10.3} {:>14.2}",
            name,
            n,
            ms,
            *n as f64 / ms / 1e3
        );
    }
    for (n, profile) in &breakdown {
        println!("\nradix sort passes, {n} pairs, 32-bit keys (per frame: 8 of each pass)");
        print!("{}", profile.table(None));
    }
    Ok(())
}
