//! Stream compaction: the indices of the nonzero flags, in order, and their
//! number, on the GPU (the scan's output gives each kept index its slot).
use super::{check_capacity, count_source, Count, DispatchArgsPush, Scan, ScanConfig};
use crate::gpu::{Buffer, Context, Grid, Pipeline, Recorder, Result, Specialization};

const WORKGROUP: u32 = 256;

pub struct Compact {
    args: Pipeline<DispatchArgsPush>,
    scatter: Pipeline<()>,
    scan: Scan,
    positions: Buffer<u32>,
    meta: Buffer<u32>,
    host_count: Buffer<u32>,
    capacity: usize,
}

impl Compact {
    pub fn new(ctx: &Context, capacity: usize) -> Result<Self> {
        Ok(Self {
            args: Pipeline::new(ctx, "prims/dispatch_args", &Specialization::workgroup(1))?,
            scatter: Pipeline::new(
                ctx,
                "prims/compact_scatter",
                &Specialization::workgroup(WORKGROUP),
            )?,
            scan: Scan::new(ctx, capacity, ScanConfig::default())?,
            positions: Buffer::new(ctx, "compact positions", capacity)?,
            meta: Buffer::new(ctx, "compact meta", 5)?,
            host_count: Buffer::new(ctx, "compact count", 1)?,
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
        let (count_buffer, count_index) =
            count_source(rec, count, &self.host_count, self.capacity, "compaction")?;
        rec.run(
            &self.args,
            &[count_buffer.binding(), self.meta.binding()],
            &DispatchArgsPush {
                count_index,
                max_count: self.capacity as u32,
                per_group: WORKGROUP,
                multiplier: 0,
                at: 0,
            },
            Grid::Groups(1),
        )?;
        rec.fill_one(kept, 0, 0); // stays 0 when there are no elements
        rec.barrier();
        self.scan
            .record(rec, flags, &self.positions, Count::Gpu(&self.meta, 4))?;
        let bindings = [
            flags.binding(),
            self.positions.binding(),
            index_from_packed.binding(),
            kept.binding(),
            self.meta.binding(),
        ];
        rec.run(&self.scatter, &bindings, &(), Grid::Indirect(&self.meta, 0))?;
        rec.barrier();
        Ok(())
    }
}
