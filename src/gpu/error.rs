use ash::vk;

/// Everything that can go wrong below the kernels: each variant says what was
/// being done, so a message reads "creating pipeline prims/scan_block: ...".
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("loading the Vulkan loader (libvulkan.so.1; Debian package libvulkan1): {0}")]
    Loader(String),
    #[error("{what}: {result}")]
    Vulkan { what: String, result: vk::Result },
    #[error("no Vulkan device found (for a CPU device install mesa-vulkan-drivers)")]
    NoDevice,
    #[error("device {requested:?} does not exist; available devices:\n{available}")]
    NoSuchDevice {
        requested: String,
        available: String,
    },
    #[error("device {device} lacks required features: {}", missing.join(", "))]
    MissingFeatures {
        device: String,
        missing: Vec<String>,
    },
    #[error("no device has every required feature:\n{0}")]
    NoCapableDevice(String),
    #[error(
        "validation requested (ST2DGS_VALIDATION=1) but VK_LAYER_KHRONOS_validation is not \
         installed (Debian package vulkan-validationlayers)"
    )]
    NoValidationLayer,
    #[error("Vulkan validation reported errors:\n{}", .0.join("\n"))]
    Validation(Vec<String>),
    #[error("allocating {what}: {source}")]
    Allocation {
        what: String,
        source: gpu_allocator::AllocationError,
    },
    #[error(
        "buffer {name}: {requested} bytes exceed the device's limit of {limit} bytes ({which})"
    )]
    BufferTooLarge {
        name: String,
        requested: u64,
        limit: u64,
        which: &'static str,
    },
    #[error("buffer {name}: {problem}")]
    BufferSize { name: String, problem: String },
    #[error("dispatch of {groups} workgroups exceeds the device grid of {max} x {max}")]
    DispatchTooLarge { groups: u64, max: u32 },
    #[error("kernel {0} is not in the shader table (was it added under glsl/?)")]
    UnknownKernel(String),
    #[error("kernel {kernel}: {problem}")]
    Reflection { kernel: String, problem: String },
    #[error("kernel {kernel}: {problem}")]
    Bindings { kernel: String, problem: String },
    /// A kernel configuration (sizes, items per invocation) it does not support.
    #[error("kernel {kernel}: {problem}")]
    Unsupported { kernel: String, problem: String },
    #[error("waiting for the GPU timed out after {0:?} (a hung kernel or a far too large job)")]
    Timeout(std::time::Duration),
    #[error("{0}")]
    DeviceLimit(String),
    #[error("{what}: its forward's buffers were overwritten by a later forward")]
    StaleRecord { what: &'static str },
}

pub type Result<T, E = GpuError> = std::result::Result<T, E>;

/// Attaches "what was being done" to a raw Vulkan result.
pub(crate) trait VkContext<T> {
    fn doing(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, vk::Result> {
    fn doing(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|result| GpuError::Vulkan {
            what: what(),
            result,
        })
    }
}
