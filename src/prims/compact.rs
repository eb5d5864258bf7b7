//! Stream compaction: the indices of the nonzero flags, in order, and their
//! number, on the GPU (the scan's output gives each kept index its slot).
use super::{check_capacity, Count, GridFromCount, Scan, ScanConfig};
use crate::gpu::{Buffer, Context, Grid, Pipeline, Recorder, Result, Specialization};

const WORKGROUP: u32 = 256;

pub struct Compact {
    grid: GridFromCount,
    scatter: Pipeline<()>,
    scan: Scan,
    positions: Buffer<u32>,
    capacity: usize,
}

impl Compact {
    pub fn new(ctx: &Context, capacity: usize) -> Result<Self> {
        Ok(Self {
            grid: GridFromCount::new(ctx, "compact", capacity)?,
            scatter: Pipeline::new(
                ctx,
                "prims/compact_scatter",
                &Specialization::workgroup(WORKGROUP),
            )?,
            scan: Scan::new(ctx, capacity, ScanConfig::default())?,
            positions: Buffer::new(ctx, "compact positions", capacity)?,
            capacity,
        })
    }

    /// Records: `index_from_packed[j]` = index of the j-th set flag (flags are
    /// 0 or 1: the scan of the flags gives the slots) among
    /// the first `count`, and `kept[0]` = how many there are.
    pub fn record(
        &self,
        rec: &mut Recorder,
        flags: &Buffer<u32>,
        index_from_packed: &Buffer<u32>,
        kept: &Buffer<u32>,
        count: Count,
    ) -> Result<()> {
        check_capacity("compaction", self.capacity, &[flags, index_from_packed])?;
        self.grid.record(rec, count, WORKGROUP, 0, "compaction")?;
        rec.fill_one(kept, 0, 0); // stays 0 when there are no elements
        self.scan
            .record(rec, flags, &self.positions, Count::Gpu(self.grid.meta(), 4))?;
        let bindings = [
            flags.bind("Flags"),
            self.positions.bind("Positions"),
            index_from_packed.bind("Packed"),
            kept.bind("OutCount"),
            self.grid.meta().bind("Meta"),
        ];
        rec.run(
            &self.scatter,
            &bindings,
            &(),
            Grid::Indirect(self.grid.meta(), 0),
        )?;
        Ok(())
    }
}
