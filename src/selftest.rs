//! `st2dgs-vk selftest`: runs each GPU primitive on random data, compares it
//! with the CPU reference and reports GPU time from timestamps. Each runs
//! once untimed first, so that no time counts the driver's shader compile
//! or first-touch page faults.
use crate::gpu::{Buffer, Context, Recorder, Result};
use crate::prims::cpu;
use crate::prims::{Compact, Count, RadixSort, Scan, ScanConfig, SortConfig};
use crate::rng::Pcg32;

pub struct CheckResult {
    pub name: String,
    pub elements: usize,
    pub ok: bool,
    pub gpu_ms: f64,
}

/// Runs `reset` then `record` twice, timing the second: GPU milliseconds.
fn warm_gpu_ms(
    rec: &mut Recorder,
    reset: impl Fn() -> Result<()>,
    record: impl Fn(&mut Recorder) -> Result<()>,
) -> Result<f64> {
    reset()?;
    record(rec)?;
    rec.submit()?;
    reset()?;
    rec.begin_scope("timed");
    record(rec)?;
    rec.end_scope();
    let times = rec.submit()?;
    Ok(times
        .iter()
        .filter(|t| t.name == "timed")
        .map(|t| t.ns)
        .sum::<f64>()
        / 1e6)
}

pub fn run(ctx: &Context, n: usize) -> Result<Vec<CheckResult>> {
    // The sort's key-value pairs (8 bytes an element) are the largest buffer.
    let range = ctx.info().max_storage_buffer_range;
    if n == 0 || n as u64 * 8 > range {
        return Err(crate::gpu::GpuError::DeviceLimit(format!(
            "--elements {n}: 1 to {} on {} (maxStorageBufferRange {range} bytes, 8 per element)",
            range / 8,
            ctx.info().name
        )));
    }
    let mut rng = Pcg32::new(7);
    let mut results = Vec::new();
    let mut rec = Recorder::new(ctx)?;

    let input: Vec<u32> = (0..n).map(|_| rng.below(1000)).collect();
    let scan = Scan::new(ctx, n, ScanConfig::default())?;
    let data = Buffer::from_slice(ctx, "selftest scan input", &input)?;
    let out = Buffer::<u32>::new(ctx, "selftest scan output", n)?;
    let gpu_ms = warm_gpu_ms(
        &mut rec,
        || Ok(()),
        |rec| scan.record(rec, &data, &out, Count::Host(n as u32)),
    )?;
    results.push(CheckResult {
        name: "exclusive scan".into(),
        elements: n,
        ok: out.download()? == cpu::exclusive_scan(&input),
        gpu_ms,
    });

    let keys_host = rng.fill_u32(n);
    let values_host: Vec<u32> = (0..n as u32).collect();
    let sort = RadixSort::new(ctx, n, SortConfig::for_device(ctx.info()))?;
    let keys = Buffer::from_slice(ctx, "selftest keys", &keys_host)?;
    let values = Buffer::from_slice(ctx, "selftest values", &values_host)?;
    // Sorted in place: each run starts from the same unsorted pairs.
    let gpu_ms = warm_gpu_ms(
        &mut rec,
        || {
            keys.upload(&keys_host)?;
            values.upload(&values_host)
        },
        |rec| sort.record(rec, &keys, &values, Count::Host(n as u32), 32),
    )?;
    let expected = cpu::sort_pairs(&keys_host, &values_host, 32);
    results.push(CheckResult {
        name: "radix sort (32-bit keys + values)".into(),
        elements: n,
        ok: (keys.download()?, values.download()?) == expected,
        gpu_ms,
    });

    let flags_host: Vec<u32> = (0..n).map(|_| (rng.below(3) == 0) as u32).collect();
    let compact = Compact::new(ctx, n)?;
    let flags = Buffer::from_slice(ctx, "selftest flags", &flags_host)?;
    let packed = Buffer::<u32>::new(ctx, "selftest packed", n)?;
    let kept = Buffer::<u32>::new(ctx, "selftest kept", 1)?;
    let gpu_ms = warm_gpu_ms(
        &mut rec,
        || Ok(()),
        |rec| compact.record(rec, &flags, &packed, &kept, Count::Host(n as u32)),
    )?;
    let expected = cpu::compact(&flags_host);
    let kept_n = kept.download()?[0] as usize;
    results.push(CheckResult {
        name: "stream compaction".into(),
        elements: n,
        ok: kept_n == expected.len() && packed.download_prefix(kept_n)? == expected,
        gpu_ms,
    });
    Ok(results)
}
