//! GPU primitives every later pass builds on: exclusive prefix sum over u32,
//! stable LSD radix sort of u32 keys with u32 values, and stream compaction.
//! Each takes its element count either from the host or from a GPU buffer
//! written by an earlier pass, so they chain without a host round trip.
mod compact;
pub mod cpu;
mod scan;
mod sort;

pub use compact::Compact;
pub use scan::{Scan, ScanBlockPush, ScanConfig, ScanReducePush, ScanSetupPush};
pub use sort::{RadixPush, RadixSort, SortConfig};

use crate::gpu::{self, Buffer, Context, GpuError, Grid, Pipeline, Recorder, Specialization};

/// Where a primitive finds its element count.
#[derive(Clone, Copy)]
pub enum Count<'a> {
    Host(u32),
    /// Element `index` of a u32 buffer, written by an earlier pass. Values
    /// past the primitive's capacity are clamped to it on the GPU.
    Gpu(&'a Buffer<u32>, usize),
}

crate::shader_struct! {
    /// Push constants of glsl/prims/dispatch_args.comp.
    pub struct DispatchArgsPush {
        pub count_index: u32,
        pub max_count: u32,
        pub per_group: u32,
        pub multiplier: u32,
        pub at: u32,
    }
}

/// Makes `count` readable by a kernel: host counts are written into `slot`.
/// Returns the buffer and index to read; checks host counts against `capacity`.
fn count_source<'a>(
    rec: &mut Recorder,
    count: Count<'a>,
    slot: &'a Buffer<u32>,
    capacity: usize,
    what: &str,
) -> gpu::Result<(&'a Buffer<u32>, u32)> {
    match count {
        Count::Host(n) => {
            if n as usize > capacity {
                return Err(GpuError::BufferSize {
                    name: what.into(),
                    problem: format!("{n} elements exceed the capacity of {capacity}"),
                });
            }
            rec.fill_one(slot, 0, n);
            Ok((slot, 0))
        }
        Count::Gpu(buffer, index) => {
            if index >= buffer.len() {
                return Err(GpuError::BufferSize {
                    name: buffer.name().into(),
                    problem: format!("count index {index} past its {} elements", buffer.len()),
                });
            }
            Ok((buffer, index as u32))
        }
    }
}

/// Fails unless every buffer holds at least `capacity` elements.
fn check_capacity<T: bytemuck::Pod>(
    what: &str,
    capacity: usize,
    buffers: &[&Buffer<T>],
) -> gpu::Result<()> {
    buffers
        .iter()
        .try_for_each(|b| b.require_len(what, capacity))
}

/// Turns a host or GPU element count into indirect dispatch arguments, on the
/// GPU: `meta()[0..3)` is the grid for `per_group` elements per workgroup,
/// `[3]` = groups * multiplier, `[4]` = the count clamped to the capacity
/// (layout of glsl/prims/dispatch_args.comp).
pub struct GridFromCount {
    args: Pipeline<DispatchArgsPush>,
    host_count: Buffer<u32>,
    meta: Buffer<u32>,
    capacity: usize,
}

impl GridFromCount {
    pub fn new(ctx: &Context, what: &str, capacity: usize) -> gpu::Result<Self> {
        Ok(Self {
            args: Pipeline::new(ctx, "prims/dispatch_args", &Specialization::workgroup(1))?,
            host_count: Buffer::new(ctx, &format!("{what} count"), 1)?,
            meta: Buffer::new(ctx, &format!("{what} meta"), 5)?,
            capacity,
        })
    }

    pub fn meta(&self) -> &Buffer<u32> {
        &self.meta
    }

    /// Records the pass.
    pub fn record(
        &self,
        rec: &mut Recorder,
        count: Count,
        per_group: u32,
        multiplier: u32,
        what: &str,
    ) -> gpu::Result<()> {
        let (count_buffer, count_index) =
            count_source(rec, count, &self.host_count, self.capacity, what)?;
        rec.run(
            &self.args,
            &[count_buffer.bind("Count"), self.meta.bind("Out")],
            &DispatchArgsPush {
                count_index,
                max_count: self.capacity as u32,
                per_group,
                multiplier,
                at: 0,
            },
            Grid::Groups(1),
        )
    }
}
