//! Exclusive prefix sum over u32, reduce-then-scan over as many levels as the
//! capacity needs (no inter-workgroup waiting, so it is safe on lavapipe).
use super::{check_capacity, count_source, Count};
use crate::gpu::{Buffer, Context, Grid, Pipeline, Recorder, Result, Specialization};

/// Meta layout, mirrored by glsl/prims/scan_setup.comp.
const META_ARGS: usize = 8;
const MAX_LEVELS: usize = 7;

#[derive(Clone, Copy, Debug)]
pub struct ScanConfig {
    pub workgroup_size: u32,
    /// Consecutive elements per invocation; a workgroup scans
    /// `workgroup_size * items_per_invocation` elements.
    pub items_per_invocation: u32,
}

impl Default for ScanConfig {
    fn default() -> Self {
        Self {
            workgroup_size: 256,
            items_per_invocation: 8,
        }
    }
}

crate::shader_struct! {
    pub struct ScanSetupPush { pub count_index: u32, pub max_count: u32, pub levels: u32, pub block: u32 }
}
crate::shader_struct! {
    pub struct ScanReducePush { pub level: u32 }
}
crate::shader_struct! {
    pub struct ScanBlockPush { pub level: u32, pub use_offsets: u32 }
}

pub struct Scan {
    setup: Pipeline<ScanSetupPush>,
    reduce: Pipeline<ScanReducePush>,
    block_scan: Pipeline<ScanBlockPush>,
    meta: Buffer<u32>,
    host_count: Buffer<u32>,
    /// Block sums of levels 1.. (level 0 is the caller's input).
    level_sums: Vec<Buffer<u32>>,
    capacity: usize,
    block: usize,
}

impl Scan {
    pub fn new(ctx: &Context, capacity: usize, config: ScanConfig) -> Result<Self> {
        let spec =
            Specialization::workgroup(config.workgroup_size).with(1, config.items_per_invocation);
        let block = (config.workgroup_size * config.items_per_invocation) as usize;
        let mut level_sums = Vec::new();
        let mut n = capacity;
        while n > block {
            n = n.div_ceil(block);
            level_sums.push(Buffer::new(
                ctx,
                &format!("scan level {} sums", level_sums.len() + 1),
                n,
            )?);
        }
        assert!(
            level_sums.len() < MAX_LEVELS,
            "scan of {capacity} needs too many levels"
        );
        Ok(Self {
            setup: Pipeline::new(ctx, "prims/scan_setup", &Specialization::workgroup(1))?,
            reduce: Pipeline::new(ctx, "prims/scan_reduce", &spec)?,
            block_scan: Pipeline::new(ctx, "prims/scan_block", &spec)?,
            meta: Buffer::new(ctx, "scan meta", META_ARGS + 4 * MAX_LEVELS)?,
            host_count: Buffer::new(ctx, "scan count", 1)?,
            level_sums,
            capacity,
            block,
        })
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Records output[i] = sum of input[..i] for i < count. `output` may be
    /// `input` (in place).
    pub fn record(
        &self,
        rec: &mut Recorder,
        input: &Buffer<u32>,
        output: &Buffer<u32>,
        count: Count,
    ) -> Result<()> {
        check_capacity("scan", self.capacity, &[input, output])?;
        let (count_buffer, count_index) =
            count_source(rec, count, &self.host_count, self.capacity, "scan")?;
        let levels = self.level_sums.len() + 1;
        rec.run(
            &self.setup,
            &[count_buffer.bind("Count"), self.meta.bind("Meta")],
            &ScanSetupPush {
                count_index,
                max_count: self.capacity as u32,
                levels: levels as u32,
                block: self.block as u32,
            },
            Grid::Groups(1),
        )?;
        self.record_level(rec, 0, input, output)
    }

    fn record_level(
        &self,
        rec: &mut Recorder,
        level: usize,
        input: &Buffer<u32>,
        output: &Buffer<u32>,
    ) -> Result<()> {
        let grid = Grid::Indirect(&self.meta, (META_ARGS + 4 * level) as u32);
        let push = ScanBlockPush {
            level: level as u32,
            use_offsets: 0,
        };
        let Some(sums) = self.level_sums.get(level) else {
            // Top level: a single block, no offsets (meta stands in for them).
            let bindings = [
                input.bind("Input"),
                output.bind("Output"),
                self.meta.bind("Offsets"),
                self.meta.bind("Meta"),
            ];
            rec.run(&self.block_scan, &bindings, &push, grid)?;
            return Ok(());
        };
        rec.run(
            &self.reduce,
            &[
                input.bind("Input"),
                sums.bind("Sums"),
                self.meta.bind("Meta"),
            ],
            &ScanReducePush {
                level: level as u32,
            },
            Grid::Indirect(&self.meta, (META_ARGS + 4 * level) as u32),
        )?;
        self.record_level(rec, level + 1, sums, sums)?;
        let bindings = [
            input.bind("Input"),
            output.bind("Output"),
            sums.bind("Offsets"),
            self.meta.bind("Meta"),
        ];
        rec.run(
            &self.block_scan,
            &bindings,
            &ScanBlockPush {
                use_offsets: 1,
                ..push
            },
            grid,
        )?;
        Ok(())
    }
}
