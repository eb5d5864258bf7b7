//! Stable LSD radix sort of u32 keys with u32 values, 8 bits per pass, only
//! the requested key bits. Each pass: digit histogram per block (digit-major),
//! one exclusive scan of all histograms, stable scatter. Reduce-then-scan
//! throughout: no decoupled look-back, which needs forward progress between
//! workgroups that lavapipe does not give. Each invocation owns a consecutive
//! run of its block and counts it in its own shared-memory column, so neither
//! kernel needs an atomic (glsl/include/radix.glsl).
use super::{check_capacity, Count, GridFromCount, Scan, ScanConfig};
use crate::gpu::{
    Buffer, Context, DeviceInfo, GpuError, Grid, Pipeline, Recorder, Result, Specialization,
};

const RADIX_BITS: u32 = 8;
const RADIX: usize = 256;
/// Mirrors RADIX_MAX_WORKGROUP in glsl/include/radix.glsl.
const MAX_WORKGROUP: u32 = 16;
/// Meta layout, mirrored by glsl/include/radix.glsl.
const META_HIST_LEN: usize = 3;

#[derive(Clone, Copy, Debug)]
pub struct SortConfig {
    pub workgroup_size: u32,
    /// Chunks of `workgroup_size` elements per workgroup and pass.
    pub items_per_invocation: u32,
    pub scan: ScanConfig,
}

impl SortConfig {
    /// A CPU driver runs each workgroup as one thread's loop, so per-block
    /// work is pure overhead there and blocks are long (32K elements); a GPU
    /// needs enough workgroups to fill it (1K-element blocks).
    pub fn for_device(info: &DeviceInfo) -> Self {
        Self {
            workgroup_size: MAX_WORKGROUP,
            items_per_invocation: if info.is_gpu() { 64 } else { 2048 },
            scan: ScanConfig::default(),
        }
    }
}

crate::shader_struct! {
    pub struct RadixPush { pub shift: u32, pub digit_mask: u32 }
}

pub struct RadixSort {
    grid: GridFromCount,
    histogram: Pipeline<RadixPush>,
    scatter: Pipeline<RadixPush>,
    scan: Scan,
    hist: Buffer<u32>,
    invocation_counts: Buffer<u32>,
    alt_keys: Buffer<u32>,
    alt_values: Buffer<u32>,
    capacity: usize,
    block: usize,
}

impl RadixSort {
    pub fn new(ctx: &Context, capacity: usize, config: SortConfig) -> Result<Self> {
        // Runs start 16-byte aligned (read as uvec4s); lavapipe runs a loop at
        // most 65535 times.
        let items_ok = (4..=65_532).contains(&config.items_per_invocation)
            && config.items_per_invocation.is_multiple_of(4);
        if !(1..=MAX_WORKGROUP).contains(&config.workgroup_size) || !items_ok {
            return Err(GpuError::Unsupported {
                kernel: "prims/radix_scatter".into(),
                problem: format!(
                    "workgroups of 1..={MAX_WORKGROUP} invocations with a multiple of 4 up to 65532 items each, not {config:?}"
                ),
            });
        }
        let spec =
            Specialization::workgroup(config.workgroup_size).with(1, config.items_per_invocation);
        let block = (config.workgroup_size * config.items_per_invocation) as usize;
        let blocks = capacity.div_ceil(block).max(1);
        let hist_len = RADIX * blocks;
        Ok(Self {
            grid: GridFromCount::new(ctx, "sort", capacity)?,
            histogram: Pipeline::new(ctx, "prims/radix_histogram", &spec)?,
            scatter: Pipeline::new(ctx, "prims/radix_scatter", &spec)?,
            scan: Scan::new(ctx, hist_len, config.scan)?,
            hist: Buffer::new(ctx, "sort histograms", hist_len)?,
            invocation_counts: Buffer::new(
                ctx,
                "sort per-invocation digit counts",
                hist_len * config.workgroup_size as usize,
            )?,
            alt_keys: Buffer::new(ctx, "sort keys (ping-pong)", capacity)?,
            alt_values: Buffer::new(ctx, "sort values (ping-pong)", capacity)?,
            capacity,
            block,
        })
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Records an in-place stable sort of the first `count` (key, value) pairs
    /// by the low `key_bits` bits of the key.
    pub fn record(
        &self,
        rec: &mut Recorder,
        keys: &Buffer<u32>,
        values: &Buffer<u32>,
        count: Count,
        key_bits: u32,
    ) -> Result<()> {
        if key_bits > 32 {
            return Err(GpuError::BufferSize {
                name: keys.name().into(),
                problem: format!("sorting by {key_bits} key bits (at most 32)"),
            });
        }
        check_capacity("radix sort", self.capacity, &[keys, values])?;
        if key_bits == 0 {
            return Ok(());
        }
        self.grid
            .record(rec, count, self.block as u32, RADIX as u32, "radix sort")?;
        let passes = key_bits.div_ceil(RADIX_BITS);
        let mut src = (keys, values);
        let mut dst = (&self.alt_keys, &self.alt_values);
        for pass in 0..passes {
            let shift = pass * RADIX_BITS;
            let push = RadixPush {
                shift,
                digit_mask: (1u32 << (key_bits - shift).min(RADIX_BITS)) - 1,
            };
            let grid = || Grid::Indirect(self.grid.meta(), 0);
            rec.pass(
                "radix histogram",
                &self.histogram,
                &[
                    src.0.bind("Keys"),
                    self.hist.bind("Hist"),
                    self.invocation_counts.bind("InvocationCounts"),
                    self.grid.meta().bind("Meta"),
                ],
                &push,
                grid(),
            )?;
            rec.begin_scope("radix scan");
            self.scan.record(
                rec,
                &self.hist,
                &self.hist,
                Count::Gpu(self.grid.meta(), META_HIST_LEN),
            )?;
            rec.end_scope();
            let bindings = [
                src.0.bind("KeysIn"),
                src.1.bind("ValuesIn"),
                dst.0.bind("KeysOut"),
                dst.1.bind("ValuesOut"),
                self.hist.bind("Offsets"),
                self.invocation_counts.bind("InvocationCounts"),
                self.grid.meta().bind("Meta"),
            ];
            rec.pass("radix scatter", &self.scatter, &bindings, &push, grid())?;
            std::mem::swap(&mut src, &mut dst);
        }
        if passes % 2 == 1 {
            // The result sits in the ping-pong buffers; the count is only on
            // the GPU, so the whole capacity is copied back.
            rec.copy(&self.alt_keys, keys, self.capacity);
            rec.copy(&self.alt_values, values, self.capacity);
        }
        Ok(())
    }
}
