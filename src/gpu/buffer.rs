//! Typed storage buffers on gpu-allocator memory. Upload and download map the
//! memory directly when it is host-visible (lavapipe, unified memory) and go
//! through a staging buffer otherwise.
use super::context::{Context, Shared};
use super::error::{GpuError, Result, VkContext};
use super::recorder::Recorder;
use ash::vk;
use bytemuck::Pod;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::marker::PhantomData;
use std::sync::Arc;

/// A buffer (whole, or a range of it) bound to the kernel block named `prefix` + `block`
/// (what `Recorder::run` binds; it checks the name against the kernel's SPIR-V).
#[derive(Clone, Copy, Debug)]
pub struct Binding {
    pub(crate) buffer: vk::Buffer,
    pub(crate) offset: u64,
    pub(crate) bytes: u64,
    pub(crate) prefix: &'static str,
    pub(crate) block: &'static str,
}

impl Binding {
    /// The same buffer for the block `prefix` + its block name (shared block
    /// lists such as `SURFEL_GEOMETRY_OF` in glsl/include).
    pub fn prefixed(self, prefix: &'static str) -> Self {
        Self { prefix, ..self }
    }

    pub(crate) fn is(&self, block: &str) -> bool {
        block.strip_prefix(self.prefix) == Some(self.block)
    }
}

pub struct Buffer<T: Pod> {
    shared: Arc<Shared>,
    raw: vk::Buffer,
    allocation: Option<Allocation>,
    len: usize,
    bytes: u64,
    name: String,
    _elements: PhantomData<T>,
}

impl<T: Pod> Buffer<T> {
    /// A device buffer of `len` elements; contents undefined until written.
    pub fn new(ctx: &Context, name: &str, len: usize) -> Result<Self> {
        Self::with_location(ctx, name, len, MemoryLocation::GpuOnly)
    }

    /// A buffer the host maps (uploads and downloads need no recorder).
    pub(crate) fn mapped_new(ctx: &Context, name: &str, len: usize) -> Result<Self> {
        Self::with_location(ctx, name, len, MemoryLocation::GpuToCpu)
    }

    pub fn from_slice(ctx: &Context, name: &str, data: &[T]) -> Result<Self> {
        let buffer = Self::new(ctx, name, data.len())?;
        buffer.upload(data)?;
        Ok(buffer)
    }

    fn with_location(
        ctx: &Context,
        name: &str,
        len: usize,
        location: MemoryLocation,
    ) -> Result<Self> {
        let shared = ctx.shared.clone();
        let info = &shared.info;
        // Vulkan forbids empty buffers; an empty one still gets one element.
        // Padded to 16 bytes, so that kernels may read any buffer as vec4s
        // (the radix sort reads its keys and values four at a time).
        let bytes = (len.max(1) as u64)
            .checked_mul(std::mem::size_of::<T>() as u64)
            .and_then(|b| b.checked_next_multiple_of(16))
            .ok_or_else(|| GpuError::BufferSize {
                name: name.into(),
                problem: format!("{len} elements overflow a 64-bit size"),
            })?;
        if bytes > info.max_storage_buffer_range {
            return Err(GpuError::BufferTooLarge {
                name: name.into(),
                requested: bytes,
                limit: info.max_storage_buffer_range,
                which: "maxStorageBufferRange",
            });
        }
        if bytes > info.max_allocation_size {
            return Err(GpuError::BufferTooLarge {
                name: name.into(),
                requested: bytes,
                limit: info.max_allocation_size,
                which: "maxMemoryAllocationSize",
            });
        }
        let device = &shared.device;
        let create = vk::BufferCreateInfo::default().size(bytes).usage(
            vk::BufferUsageFlags::STORAGE_BUFFER
                | vk::BufferUsageFlags::UNIFORM_BUFFER
                | vk::BufferUsageFlags::TRANSFER_SRC
                | vk::BufferUsageFlags::TRANSFER_DST
                | vk::BufferUsageFlags::INDIRECT_BUFFER,
        );
        let raw = unsafe { device.create_buffer(&create, None) }
            .doing(|| format!("creating buffer {name}"))?;
        let requirements = unsafe { device.get_buffer_memory_requirements(raw) };
        let allocated = shared
            .allocator
            .lock()
            .unwrap()
            .as_mut()
            .expect("allocator lives as long as the context")
            .allocate(&AllocationCreateDesc {
                name,
                requirements,
                location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            });
        let allocation = match allocated {
            Ok(a) => a,
            Err(source) => {
                unsafe { device.destroy_buffer(raw, None) };
                return Err(GpuError::Allocation {
                    what: format!("buffer {name} ({bytes} bytes)"),
                    source,
                });
            }
        };
        unsafe { device.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) }
            .doing(|| format!("binding memory of buffer {name}"))?;
        Ok(Self {
            shared,
            raw,
            allocation: Some(allocation),
            len,
            bytes,
            name: name.into(),
            _elements: PhantomData,
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Fails, naming the buffer, unless it holds at least `len` elements
    /// (`what` says who needs them).
    pub fn require_len(&self, what: &str, len: usize) -> Result<()> {
        if self.len < len {
            return Err(GpuError::BufferSize {
                name: self.name.clone(),
                problem: format!("{what} needs {len} elements, the buffer has {}", self.len),
            });
        }
        Ok(())
    }

    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// `bytes` of it from byte `offset` (the recorder's per-dispatch work slots).
    pub(crate) fn bind_range(&self, block: &'static str, offset: u64, bytes: u64) -> Binding {
        assert!(offset + bytes <= self.bytes, "range past {}", self.name);
        Binding {
            offset,
            bytes,
            ..self.bind(block)
        }
    }

    /// This buffer as the kernel's storage or uniform block `block` (its
    /// GLSL block name).
    pub fn bind(&self, block: &'static str) -> Binding {
        Binding {
            buffer: self.raw,
            offset: 0,
            bytes: self.bytes,
            prefix: "",
            block,
        }
    }

    pub(crate) fn raw(&self) -> vk::Buffer {
        self.raw
    }

    fn mapped(&self) -> Option<*mut T> {
        self.allocation
            .as_ref()
            .and_then(|a| a.mapped_ptr())
            .map(|p| p.as_ptr() as *mut T)
    }

    /// Writes `data` at the start of the buffer (the GPU must not be using it).
    pub fn upload(&self, data: &[T]) -> Result<()> {
        if data.len() > self.len {
            return Err(GpuError::BufferSize {
                name: self.name.clone(),
                problem: format!(
                    "upload of {} elements into {} elements",
                    data.len(),
                    self.len
                ),
            });
        }
        if data.is_empty() {
            return Ok(());
        }
        if let Some(ptr) = self.mapped() {
            unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), ptr, data.len()) };
            return Ok(());
        }
        let ctx = Context {
            shared: self.shared.clone(),
        };
        let staging =
            Self::with_location(&ctx, "staging upload", data.len(), MemoryLocation::CpuToGpu)?;
        staging.upload(data)?;
        let mut rec = Recorder::new(&ctx)?;
        rec.copy(&staging, self, data.len());
        rec.submit()?;
        Ok(())
    }

    /// Reads the whole buffer back (waits for nothing: submit first).
    pub fn download(&self) -> Result<Vec<T>> {
        self.download_prefix(self.len)
    }

    pub fn download_prefix(&self, count: usize) -> Result<Vec<T>> {
        let count = count.min(self.len);
        let mut out = vec![T::zeroed(); count];
        if count == 0 {
            return Ok(out);
        }
        if let Some(ptr) = self.mapped() {
            unsafe { std::ptr::copy_nonoverlapping(ptr as *const T, out.as_mut_ptr(), count) };
            return Ok(out);
        }
        let ctx = Context {
            shared: self.shared.clone(),
        };
        let staging =
            Self::with_location(&ctx, "staging download", count, MemoryLocation::GpuToCpu)?;
        let mut rec = Recorder::new(&ctx)?;
        rec.copy(self, &staging, count);
        rec.submit()?;
        staging.download_prefix(count)
    }
}

impl<T: Pod> Drop for Buffer<T> {
    fn drop(&mut self) {
        if let Some(allocation) = self.allocation.take() {
            if let Some(allocator) = self.shared.allocator.lock().unwrap().as_mut() {
                let _ = allocator.free(allocation);
            }
        }
        unsafe { self.shared.device.destroy_buffer(self.raw, None) };
    }
}
