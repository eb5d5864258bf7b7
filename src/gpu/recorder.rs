//! Command recording: one `Recorder` is one frame in flight, with its own
//! command buffer, fence and timestamp query pool. Passes are recorded with
//! `run` (or `pass`: `run` in a timing scope), and the host waits once, in
//! `submit`.
//!
//! Barriers follow from what the commands declare: a dispatch reads and
//! writes its bound buffers as the kernel's SPIR-V says (`readonly`,
//! `writeonly`), an indirect dispatch reads its arguments, fills and copies
//! write and read theirs. A command that reads what an earlier one wrote, or
//! writes what an earlier one read or wrote, since the last barrier gets one
//! (a global memory barrier) before it.
//!
//! Work counters: a kernel whose last binding is the block `Work`
//! (glsl/include/work.glsl) is bound to it by the recorder, not the caller.
//! With the context's `count_work` on, each such dispatch gets its own
//! zeroed slot, where the kernel adds the FLOPs and global-memory bytes it
//! did; `ScopeTime::work` sums a scope's dispatches. Otherwise every dispatch
//! shares one slot marked off, which the kernels read and leave alone.
use super::buffer::{Binding, Buffer};
use super::context::{Context, Shared};
use super::error::{GpuError, Result, VkContext};
use super::pipeline::{Pipeline, ShaderStruct};
use super::reflect::{Access, BindingKind};
use ash::vk;
use bytemuck::Pod;
use std::collections::HashSet;
use std::sync::Arc;

/// Timestamp queries per frame: two per scope.
const MAX_QUERIES: u32 = 1024;
/// Counting dispatches per frame (the rest go uncounted).
const MAX_COUNTED: u32 = 1024;
/// Bytes per work slot: 5 u32 (glsl/include/work.glsl), padded to the
/// largest storage-buffer offset alignment Vulkan allows.
const WORK_SLOT_BYTES: u64 = 256;
/// The block name of a counting kernel's last binding.
const WORK_BLOCK: &str = "Work";
/// work.glsl's mark of a slot that is not counting.
const WORK_OFF: u32 = u32::MAX;

/// How many workgroups a pass gets.
#[derive(Clone, Copy)]
pub enum Grid<'a> {
    /// A 1D count, split over x and y when it exceeds the per-dimension limit.
    Groups(u64),
    /// Arguments written by an earlier pass: three u32 at element `index`.
    Indirect(&'a Buffer<u32>, u32),
}

/// GPU time of one named scope of a submitted frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ScopeTime {
    pub name: String,
    pub depth: u32,
    pub ns: f64,
    /// Start, relative to the frame's first timestamp.
    pub start_ns: f64,
    /// What its counting kernels tallied (none: counting off, or no such kernel).
    pub work: Option<Work>,
}

/// Floating-point operations and bytes of global memory (buffer loads and
/// stores) that kernels count of their own work.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Work {
    pub flops: f64,
    pub bytes: f64,
}

impl std::ops::AddAssign for Work {
    fn add_assign(&mut self, other: Work) {
        self.flops += other.flops;
        self.bytes += other.bytes;
    }
}

/// One counting dispatch per slot of `slots`, and where it fell among the
/// frame's timestamps.
/// Both buffers are host-mapped and made on first use (a recorder that
/// never meets a counting kernel, such as a staging copy's, has none).
#[derive(Default)]
struct WorkCounters {
    slots: Option<Buffer<u32>>,
    /// Timestamps written before each counted dispatch of this frame.
    dispatched_after: Vec<u32>,
    /// The slot marked off, bound when counting is off or the slots ran out.
    off: Option<Buffer<u32>>,
    on: bool,
}

/// Splits a group count over x and y (mirrors `split_groups` in common.glsl).
pub fn split_groups(groups: u64, max: u32) -> Result<(u32, u32)> {
    if groups == 0 {
        return Ok((0, 1));
    }
    let max64 = max as u64;
    let y = groups.div_ceil(max64);
    if y > max64 {
        return Err(GpuError::DispatchTooLarge { groups, max });
    }
    Ok((groups.div_ceil(y) as u32, y as u32))
}

/// Each buffer must be bound under the block name the kernel declares there.
fn check_bindings<P: ShaderStruct>(pipeline: &Pipeline<P>, buffers: &[Binding]) -> Result<()> {
    let blocks = || {
        let names: Vec<_> = pipeline.bindings.iter().map(|b| b.block.as_str()).collect();
        names.join(", ")
    };
    let wrong = |problem: String| GpuError::Bindings {
        kernel: pipeline.name.into(),
        problem,
    };
    if buffers.len() != pipeline.bindings.len() {
        return Err(wrong(format!(
            "{} buffers bound, the kernel declares {} ({})",
            buffers.len(),
            pipeline.bindings.len(),
            blocks()
        )));
    }
    if let Some((i, (given, declared))) = buffers
        .iter()
        .zip(&pipeline.bindings)
        .enumerate()
        .find(|(_, (given, declared))| !given.is(&declared.block))
    {
        return Err(wrong(format!(
            "binding {i} is block {}, the pass bound {}{} there (the kernel's blocks: {})",
            declared.block,
            given.prefix,
            given.block,
            blocks()
        )));
    }
    Ok(())
}

/// Each buffer's descriptor: a whole storage buffer, or for an array of
/// uniform blocks consecutive block-sized chunks (elements past its end view
/// its start).
fn descriptor_infos<P: ShaderStruct>(
    pipeline: &Pipeline<P>,
    buffers: &[Binding],
) -> Vec<(vk::DescriptorType, Vec<vk::DescriptorBufferInfo>)> {
    buffers
        .iter()
        .zip(&pipeline.bindings)
        .map(|(b, declared)| match declared.kind {
            BindingKind::Storage => (
                vk::DescriptorType::STORAGE_BUFFER,
                vec![vk::DescriptorBufferInfo::default()
                    .buffer(b.buffer)
                    .offset(b.offset)
                    .range(b.bytes)],
            ),
            BindingKind::Uniform { count, block_bytes } => {
                let block = block_bytes as u64;
                let chunks = (0..count as u64)
                    .map(|j| {
                        let offset = if j * block < b.bytes { j * block } else { 0 };
                        vk::DescriptorBufferInfo::default()
                            .buffer(b.buffer)
                            .offset(offset)
                            .range(block.min(b.bytes - offset))
                    })
                    .collect();
                (vk::DescriptorType::UNIFORM_BUFFER, chunks)
            }
        })
        .collect()
}

pub struct Recorder {
    shared: Arc<Shared>,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    queries: vk::QueryPool,
    next_query: u32,
    open: Vec<(String, u32)>,
    closed: Vec<(String, u32, u32)>,
    dropped_scopes: u32,
    in_flight: bool,
    hazards: Hazards,
    work: WorkCounters,
}

/// The buffers read and written since the last barrier.
#[derive(Default)]
struct Hazards {
    read: HashSet<vk::Buffer>,
    written: HashSet<vk::Buffer>,
    /// Written since the last barrier to the host.
    host_dirty: bool,
    /// Barriers recorded over the recorder's life.
    barriers: u64,
}

impl Hazards {
    fn conflicts(&self, accesses: &[(vk::Buffer, Access)]) -> bool {
        accesses.iter().any(|&(b, a)| {
            (a.reads() && self.written.contains(&b))
                || (a.writes() && (self.written.contains(&b) || self.read.contains(&b)))
        })
    }

    fn record(&mut self, accesses: &[(vk::Buffer, Access)]) {
        for &(b, a) in accesses {
            if a.reads() {
                self.read.insert(b);
            }
            if a.writes() {
                self.written.insert(b);
                self.host_dirty = true;
            }
        }
    }

    /// Forgets the accesses a barrier (or the frame's end) has ordered.
    fn clear(&mut self) {
        self.read.clear();
        self.written.clear();
    }
}

impl Recorder {
    pub fn new(ctx: &Context) -> Result<Self> {
        let shared = ctx.shared.clone();
        let device = &shared.device;
        let pool = unsafe {
            device.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(shared.queue_family)
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )
        }
        .doing(|| "creating a command pool".into())?;
        let mut rec = Self {
            shared: shared.clone(),
            pool,
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            queries: vk::QueryPool::null(),
            next_query: 0,
            open: Vec::new(),
            closed: Vec::new(),
            dropped_scopes: 0,
            in_flight: false,
            hazards: Hazards::default(),
            work: WorkCounters::default(),
        };
        rec.cmd = unsafe {
            device.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        }
        .doing(|| "allocating a command buffer".into())?[0];
        rec.fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }
            .doing(|| "creating a fence".into())?;
        rec.queries = unsafe {
            device.create_query_pool(
                &vk::QueryPoolCreateInfo::default()
                    .query_type(vk::QueryType::TIMESTAMP)
                    .query_count(MAX_QUERIES),
                None,
            )
        }
        .doing(|| "creating a timestamp query pool".into())?;
        rec.begin()?;
        Ok(rec)
    }

    fn device(&self) -> &ash::Device {
        &self.shared.device
    }

    fn begin(&mut self) -> Result<()> {
        unsafe {
            self.device()
                .begin_command_buffer(
                    self.cmd,
                    &vk::CommandBufferBeginInfo::default()
                        .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
                )
                .doing(|| "beginning a command buffer".into())?;
            self.device()
                .cmd_reset_query_pool(self.cmd, self.queries, 0, MAX_QUERIES);
        }
        self.next_query = 0;
        self.open.clear();
        self.closed.clear();
        self.dropped_scopes = 0;
        self.hazards.clear();
        self.hazards.host_dirty = false;
        self.work.dispatched_after.clear();
        self.work.on = self
            .shared
            .count_work
            .load(std::sync::atomic::Ordering::Relaxed);
        if self.work.on {
            if self.work.slots.is_none() {
                let len = (MAX_COUNTED as u64 * WORK_SLOT_BYTES / 4) as usize;
                self.work.slots = Some(Buffer::mapped_new(&self.context(), "work counters", len)?);
            }
            let slots = self.work.slots.as_ref().unwrap().raw();
            unsafe {
                self.device()
                    .cmd_fill_buffer(self.cmd, slots, 0, vk::WHOLE_SIZE, 0)
            };
            self.barrier(false);
            self.hazards.host_dirty = true;
        }
        Ok(())
    }

    fn context(&self) -> Context {
        Context {
            shared: self.shared.clone(),
        }
    }

    /// The caller's buffers, plus the `Work` binding when the kernel counts
    /// its work, and how many of them the hazard tracking sees.
    fn with_work_binding<P: ShaderStruct>(
        &mut self,
        pipeline: &Pipeline<P>,
        buffers: &[Binding],
    ) -> Result<(Vec<Binding>, usize)> {
        let counts_work = pipeline
            .bindings
            .last()
            .is_some_and(|b| b.block == WORK_BLOCK);
        let mut all = buffers.to_vec();
        if counts_work && buffers.len() + 1 == pipeline.bindings.len() {
            all.push(self.work_binding()?);
        }
        Ok((all, buffers.len()))
    }

    /// The `Work` binding of a counting kernel's dispatch: its own slot when
    /// counting, else the slot marked off. The slots stay out of the hazard
    /// tracking: dispatches only add to their own.
    fn work_binding(&mut self) -> Result<Binding> {
        let counted = self.work.dispatched_after.len() as u32;
        if let (true, Some(slots)) = (self.work.on && counted < MAX_COUNTED, &self.work.slots) {
            self.work.dispatched_after.push(self.next_query);
            let offset = counted as u64 * WORK_SLOT_BYTES;
            return Ok(slots.bind_range(WORK_BLOCK, offset, WORK_SLOT_BYTES));
        }
        if self.work.off.is_none() {
            let off = Buffer::mapped_new(&self.context(), "work counters (off)", 4)?;
            off.upload(&[WORK_OFF; 4])?;
            self.work.off = Some(off);
        }
        Ok(self.work.off.as_ref().unwrap().bind(WORK_BLOCK))
    }

    /// Records a barrier first when `accesses` conflict with earlier commands.
    fn access(&mut self, accesses: &[(vk::Buffer, Access)]) {
        if self.hazards.conflicts(accesses) {
            self.barrier(false);
        }
        self.hazards.record(accesses);
    }

    /// Barriers recorded so far (a measure of how much the passes serialise).
    pub fn barriers(&self) -> u64 {
        self.hazards.barriers
    }

    /// `run` inside a timing scope named `scope`.
    pub fn pass<P: ShaderStruct>(
        &mut self,
        scope: &str,
        pipeline: &Pipeline<P>,
        buffers: &[Binding],
        push: &P,
        grid: Grid,
    ) -> Result<()> {
        self.begin_scope(scope);
        let result = self.run(pipeline, buffers, push, grid);
        self.end_scope();
        result
    }

    /// Binds `pipeline` with `buffers` at bindings 0..n, pushes `push`, dispatches.
    /// Each buffer must name the block the kernel declares at its binding.
    /// A buffer at an array of uniform blocks is viewed in consecutive
    /// block-sized chunks, one per element; elements past its end view its start.
    pub fn run<P: ShaderStruct>(
        &mut self,
        pipeline: &Pipeline<P>,
        buffers: &[Binding],
        push: &P,
        grid: Grid,
    ) -> Result<()> {
        let (buffers, tracked) = self.with_work_binding(pipeline, buffers)?;
        let buffers = &buffers[..];
        check_bindings(pipeline, buffers)?;
        let mut accesses: Vec<_> = buffers[..tracked]
            .iter()
            .zip(&pipeline.bindings)
            .map(|(b, declared)| (b.buffer, declared.access))
            .collect();
        if let Grid::Indirect(args, index) = grid {
            if (index as usize + 3) > args.len() {
                return Err(GpuError::BufferSize {
                    name: args.name().into(),
                    problem: format!(
                        "indirect arguments at {index} past its {} elements",
                        args.len()
                    ),
                });
            }
            accesses.push((args.raw(), Access::Read));
        }
        self.access(&accesses);
        let infos = descriptor_infos(pipeline, buffers);
        let writes: Vec<_> = infos
            .iter()
            .enumerate()
            .map(|(i, (ty, info))| {
                vk::WriteDescriptorSet::default()
                    .dst_binding(i as u32)
                    .descriptor_type(*ty)
                    .buffer_info(info)
            })
            .collect();
        let max =
            self.shared.info.max_workgroup_count[0].min(self.shared.info.max_workgroup_count[1]);
        unsafe {
            let d = self.device();
            d.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, pipeline.raw);
            if !writes.is_empty() {
                self.shared.push_descriptor.cmd_push_descriptor_set(
                    self.cmd,
                    vk::PipelineBindPoint::COMPUTE,
                    pipeline.layout,
                    0,
                    &writes,
                );
            }
            if std::mem::size_of::<P>() > 0 {
                d.cmd_push_constants(
                    self.cmd,
                    pipeline.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    bytemuck::bytes_of(push),
                );
            }
            match grid {
                Grid::Groups(groups) => {
                    let (x, y) = split_groups(groups, max)?;
                    if x > 0 {
                        d.cmd_dispatch(self.cmd, x, y, 1);
                    }
                }
                Grid::Indirect(args, index) => {
                    d.cmd_dispatch_indirect(self.cmd, args.raw(), 4 * index as u64);
                }
            }
        }
        Ok(())
    }

    /// Makes every earlier compute or transfer write visible to every later
    /// compute read/write, indirect-argument read and transfer (and with
    /// `host`, to the host once the frame's fence has signalled).
    fn barrier(&mut self, host: bool) {
        self.hazards.clear();
        self.hazards.barriers += 1;
        self.hazards.host_dirty &= !host;
        let (host_stage, host_access) = if host {
            (vk::PipelineStageFlags2::HOST, vk::AccessFlags2::HOST_READ)
        } else {
            (vk::PipelineStageFlags2::NONE, vk::AccessFlags2::NONE)
        };
        let barrier = [vk::MemoryBarrier2::default()
            .src_stage_mask(
                vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::ALL_TRANSFER,
            )
            .src_access_mask(
                vk::AccessFlags2::SHADER_STORAGE_WRITE | vk::AccessFlags2::TRANSFER_WRITE,
            )
            .dst_stage_mask(
                vk::PipelineStageFlags2::COMPUTE_SHADER
                    | vk::PipelineStageFlags2::DRAW_INDIRECT
                    | vk::PipelineStageFlags2::ALL_TRANSFER
                    | host_stage,
            )
            .dst_access_mask(
                vk::AccessFlags2::SHADER_STORAGE_READ
                    | vk::AccessFlags2::SHADER_STORAGE_WRITE
                    | vk::AccessFlags2::UNIFORM_READ
                    | vk::AccessFlags2::INDIRECT_COMMAND_READ
                    | vk::AccessFlags2::TRANSFER_READ
                    | vk::AccessFlags2::TRANSFER_WRITE
                    | host_access,
            )];
        let info = vk::DependencyInfo::default().memory_barriers(&barrier);
        unsafe { self.device().cmd_pipeline_barrier2(self.cmd, &info) };
    }

    /// Sets every u32 of `buffer` to `value`.
    pub fn fill<T: Pod>(&mut self, buffer: &Buffer<T>, value: u32) {
        self.access(&[(buffer.raw(), Access::Write)]);
        unsafe {
            self.device()
                .cmd_fill_buffer(self.cmd, buffer.raw(), 0, vk::WHOLE_SIZE, value)
        };
    }

    /// Sets element `index` of a u32 buffer to `value` (e.g. a count for a GPU-count pass).
    pub fn fill_one(&mut self, buffer: &Buffer<u32>, index: usize, value: u32) {
        assert!(
            index < buffer.len(),
            "fill_one: index {index} past {}",
            buffer.name()
        );
        self.access(&[(buffer.raw(), Access::Write)]);
        unsafe {
            self.device()
                .cmd_fill_buffer(self.cmd, buffer.raw(), 4 * index as u64, 4, value)
        };
    }

    /// Copies the first `count` elements of `src` into `dst`.
    pub fn copy<T: Pod>(&mut self, src: &Buffer<T>, dst: &Buffer<T>, count: usize) {
        assert!(
            count <= src.len() && count <= dst.len(),
            "copy of {count} elements between {} ({}) and {} ({})",
            src.name(),
            src.len(),
            dst.name(),
            dst.len()
        );
        if count == 0 {
            return;
        }
        self.access(&[(src.raw(), Access::Read), (dst.raw(), Access::Write)]);
        let region = [vk::BufferCopy::default().size((count * std::mem::size_of::<T>()) as u64)];
        unsafe {
            self.device()
                .cmd_copy_buffer(self.cmd, src.raw(), dst.raw(), &region)
        };
    }

    fn timestamp(&mut self) -> Option<u32> {
        if self.next_query >= MAX_QUERIES {
            return None;
        }
        let q = self.next_query;
        self.next_query += 1;
        // Written once every earlier command has finished its compute and
        // transfer work: scope times then add up to the frame time.
        unsafe {
            self.device().cmd_write_timestamp2(
                self.cmd,
                vk::PipelineStageFlags2::ALL_COMMANDS,
                self.queries,
                q,
            )
        };
        Some(q)
    }

    /// Opens a named GPU-time scope; scopes nest.
    pub fn begin_scope(&mut self, name: &str) {
        match self.timestamp() {
            Some(q) => self.open.push((name.to_string(), q)),
            None => {
                self.dropped_scopes += 1;
                self.open.push((name.to_string(), u32::MAX));
            }
        }
    }

    pub fn end_scope(&mut self) {
        let (name, start) = self.open.pop().expect("end_scope without begin_scope");
        if start == u32::MAX {
            return;
        }
        match self.timestamp() {
            Some(end) => self.closed.push((name, start, end)),
            None => self.dropped_scopes += 1,
        }
    }

    /// Submits, waits on the fence (with the context's timeout), returns the
    /// scope timings and leaves the recorder ready for the next frame.
    pub fn submit(&mut self) -> Result<Vec<ScopeTime>> {
        assert!(
            self.open.is_empty(),
            "submit with open scope {:?}",
            self.open.last()
        );
        if self.hazards.host_dirty {
            self.barrier(true);
        }
        let device = self.shared.device.clone();
        unsafe { device.end_command_buffer(self.cmd) }
            .doing(|| "ending a command buffer".into())?;
        let cmds = [vk::CommandBufferSubmitInfo::default().command_buffer(self.cmd)];
        let submit = [vk::SubmitInfo2::default().command_buffer_infos(&cmds)];
        {
            let queue = self.shared.queue.lock().unwrap();
            unsafe { device.queue_submit2(*queue, &submit, self.fence) }
                .doing(|| "submitting work".into())?;
        }
        self.in_flight = true;
        let timeout = self.shared.timeout;
        match unsafe { device.wait_for_fences(&[self.fence], true, timeout.as_nanos() as u64) } {
            Ok(()) => {}
            Err(vk::Result::TIMEOUT) => return Err(GpuError::Timeout(timeout)),
            Err(result) => {
                return Err(GpuError::Vulkan {
                    what: "waiting for submitted work".into(),
                    result,
                })
            }
        }
        self.in_flight = false;
        self.shared.check_validation()?;
        let times = self.read_scopes()?;
        unsafe {
            device
                .reset_fences(&[self.fence])
                .doing(|| "resetting a fence".into())?;
            device
                .reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty())
                .doing(|| "resetting a command buffer".into())?;
        }
        self.begin()?;
        Ok(times)
    }

    fn read_scopes(&self) -> Result<Vec<ScopeTime>> {
        if self.next_query == 0 {
            return Ok(Vec::new());
        }
        let slots = self.read_work_slots()?;
        let mut ticks = vec![0u64; self.next_query as usize];
        unsafe {
            self.device().get_query_pool_results(
                self.queries,
                0,
                &mut ticks,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .doing(|| "reading timestamps".into())?;
        let bits = self.shared.info.timestamp_valid_bits;
        let mask = if bits >= 64 {
            u64::MAX
        } else {
            (1u64 << bits) - 1
        };
        let period = self.shared.info.timestamp_period_ns;
        // Depth = how many scopes enclose this one, from the query intervals.
        let mut out: Vec<ScopeTime> = Vec::with_capacity(self.closed.len());
        let mut sorted: Vec<_> = self.closed.iter().collect();
        sorted.sort_by_key(|(_, start, _)| *start);
        let first = sorted
            .first()
            .map_or(0, |(_, s, _)| ticks[*s as usize] & mask);
        for (name, start, end) in sorted {
            let depth = self
                .closed
                .iter()
                .filter(|(_, s, e)| s < start && e > end)
                .count() as u32;
            let t0 = ticks[*start as usize] & mask;
            let t1 = ticks[*end as usize] & mask;
            // A dispatch after `after` timestamps lies inside the scope
            // whose start is one of them and whose end is not.
            let inside = slots
                .iter()
                .filter(|(after, _)| *start < *after && *end >= *after);
            let work = inside.fold(None, |sum: Option<Work>, &(_, w)| {
                let mut sum = sum.unwrap_or_default();
                sum += w;
                Some(sum)
            });
            out.push(ScopeTime {
                name: name.clone(),
                depth,
                ns: t1.wrapping_sub(t0) as f64 * period,
                start_ns: t0.wrapping_sub(first) as f64 * period,
                work,
            });
        }
        Ok(out)
    }

    /// Each counted dispatch's work, with the timestamps written before it.
    fn read_work_slots(&self) -> Result<Vec<(u32, Work)>> {
        let counted = self.work.dispatched_after.len();
        if counted == 0 {
            return Ok(Vec::new());
        }
        let per_slot = (WORK_SLOT_BYTES / 4) as usize;
        let slots = self
            .work
            .slots
            .as_ref()
            .expect("counted dispatches have slots");
        let words = slots.download_prefix(counted * per_slot)?;
        let wide = |lo: u32, hi: u32| ((hi as u64) << 32 | lo as u64) as f64;
        Ok(self
            .work
            .dispatched_after
            .iter()
            .zip(words.chunks(per_slot))
            .map(|(&after, w)| {
                let work = Work {
                    flops: wide(w[1], w[2]),
                    bytes: wide(w[3], w[4]),
                };
                (after, work)
            })
            .collect())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        unsafe {
            let d = &self.shared.device;
            // A recorder dropped mid-flight (an error path) must not free live resources.
            if self.in_flight {
                let _ =
                    d.wait_for_fences(&[self.fence], true, self.shared.timeout.as_nanos() as u64);
            }
            d.destroy_query_pool(self.queries, None);
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.pool, None);
        }
    }
}
