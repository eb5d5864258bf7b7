//! Instance, device choice, capability check, the compute queue and the
//! memory allocator: everything a `Context` owns.
use super::error::{GpuError, Result, VkContext};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_char, c_void, CStr};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How to open a device. `from_env` reads `ST2DGS_DEVICE` (index or name
/// substring) and `ST2DGS_VALIDATION=1`.
#[derive(Clone, Debug)]
pub struct ContextOptions {
    pub device: Option<String>,
    pub validation: bool,
    /// Longest wait for one submission before it is reported as hung.
    pub timeout: Duration,
}

impl Default for ContextOptions {
    fn default() -> Self {
        Self {
            device: None,
            validation: false,
            timeout: Duration::from_secs(300),
        }
    }
}

impl ContextOptions {
    pub fn from_env() -> Self {
        Self {
            device: std::env::var("ST2DGS_DEVICE")
                .ok()
                .filter(|s| !s.is_empty()),
            validation: std::env::var("ST2DGS_VALIDATION").is_ok_and(|v| v == "1"),
            ..Self::default()
        }
    }
}

/// What `st2dgs-vk info` prints and what kernels size themselves by.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub index: usize,
    pub name: String,
    pub kind: vk::PhysicalDeviceType,
    pub driver: String,
    pub api_version: u32,
    pub subgroup_size: u32,
    pub max_shared_memory: u32,
    pub max_storage_buffer_range: u64,
    pub max_uniform_buffer_range: u64,
    pub max_allocation_size: u64,
    pub max_workgroup_count: [u32; 3],
    pub max_workgroup_invocations: u32,
    pub timestamp_period_ns: f64,
    pub timestamp_valid_bits: u32,
    /// Every required feature and whether the device has it.
    pub features: Vec<(&'static str, bool)>,
}

impl DeviceInfo {
    pub fn missing(&self) -> Vec<String> {
        self.features
            .iter()
            .filter(|(_, ok)| !ok)
            .map(|(name, _)| name.to_string())
            .collect()
    }

    /// A discrete, integrated or virtual GPU (not a CPU driver like lavapipe).
    pub fn is_gpu(&self) -> bool {
        self.kind != vk::PhysicalDeviceType::CPU && self.kind != vk::PhysicalDeviceType::OTHER
    }

    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
            vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
            vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
            vk::PhysicalDeviceType::CPU => "CPU",
            _ => "other",
        }
    }

    /// Loop iterations one shader invocation may run in total, if the driver
    /// caps them: Mesa's llvmpipe (lavapipe) silently leaves any loop after
    /// 65535 iterations summed over the invocation (gallivm's loop limiter).
    pub fn loop_budget(&self) -> Option<u32> {
        self.name.contains("llvmpipe").then_some(65_535)
    }

    /// Mesa's (major, minor) release from the driver string ("... Mesa
    /// 25.0.7 (LLVM 15.0.6)"), for Mesa drivers.
    pub fn mesa_version(&self) -> Option<(u32, u32)> {
        let rest = &self.driver[self.driver.find("Mesa ")? + 5..];
        let mut parts = rest.split(|c: char| !c.is_ascii_digit());
        let major = parts.next()?.parse().ok()?;
        let minor = parts.next()?.parse().ok()?;
        Some((major, minor))
    }

    /// A warning for drivers slower than current ones: Mesa older than 24
    /// (Debian 12's own 22.3 ran a fresh training step 1.1-1.3x slower than
    /// 25 on one 2-core machine and ~3x slower on another).
    pub fn driver_warning(&self) -> Option<String> {
        let (major, minor) = self.mesa_version()?;
        (major < 24).then(|| {
            format!(
                "Mesa {major}.{minor} is older than 24: lavapipe trains up to ~3x slower than on current Mesa \
                 (on Debian 12, `bash .ci/install-deps` installs Mesa 25 from the backports suite)"
            )
        })
    }

    pub fn api_version_string(&self) -> String {
        let v = self.api_version;
        format!(
            "{}.{}.{}",
            vk::api_version_major(v),
            vk::api_version_minor(v),
            vk::api_version_patch(v)
        )
    }

    fn preference(&self) -> u32 {
        match self.kind {
            vk::PhysicalDeviceType::DISCRETE_GPU => 0,
            vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
            vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
            vk::PhysicalDeviceType::CPU => 3,
            _ => 4,
        }
    }
}

const PUSH_DESCRIPTOR: &CStr = c"VK_KHR_push_descriptor";
const ATOMIC_FLOAT: &CStr = c"VK_EXT_shader_atomic_float";
const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// The validation messenger and its loader.
type Messenger = (ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT);

/// What `open_device` makes on an instance.
struct OpenedDevice {
    info: DeviceInfo,
    queue_family: u32,
    device: ash::Device,
    push_descriptor: ash::khr::push_descriptor::Device,
    queue: vk::Queue,
    allocator: Allocator,
    pipeline_cache: vk::PipelineCache,
}

/// The chosen device (`requested`: an index or a name substring), its
/// queue, memory allocator and pipeline cache; on failure the device is
/// destroyed again.
fn open_device(instance: &ash::Instance, requested: Option<&str>) -> Result<OpenedDevice> {
    let (physical, info, queue_family) = choose_device(instance, requested)?;
    let device = create_device(instance, physical, queue_family, &info.name)?;
    let rest = (|| {
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .map_err(|source| GpuError::Allocation {
            what: "the memory allocator".into(),
            source,
        })?;
        let pipeline_cache =
            unsafe { device.create_pipeline_cache(&vk::PipelineCacheCreateInfo::default(), None) }
                .doing(|| "creating the pipeline cache".into())?;
        Ok((allocator, pipeline_cache))
    })();
    let (allocator, pipeline_cache) = match rest {
        Ok(made) => made,
        Err(e) => {
            unsafe { device.destroy_device(None) };
            return Err(e);
        }
    };
    Ok(OpenedDevice {
        info,
        queue_family,
        queue: unsafe { device.get_device_queue(queue_family, 0) },
        push_descriptor: ash::khr::push_descriptor::Device::new(instance, &device),
        device,
        allocator,
        pipeline_cache,
    })
}

/// The logical device with the one compute queue and the features the
/// kernels need.
fn create_device(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    queue_family: u32,
    name: &str,
) -> Result<ash::Device> {
    let priorities = [1.0f32];
    let queue_info = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(queue_family)
        .queue_priorities(&priorities)];
    let device_extensions = [PUSH_DESCRIPTOR.as_ptr(), ATOMIC_FLOAT.as_ptr()];
    let mut atomic_float = vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default()
        .shader_buffer_float32_atomic_add(true);
    let mut vk13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
    let mut vk12 = vk::PhysicalDeviceVulkan12Features::default();
    let core_features =
        vk::PhysicalDeviceFeatures::default().shader_uniform_buffer_array_dynamic_indexing(true);
    let device_create = vk::DeviceCreateInfo::default()
        .queue_create_infos(&queue_info)
        .enabled_features(&core_features)
        .enabled_extension_names(&device_extensions)
        .push_next(&mut atomic_float)
        .push_next(&mut vk13)
        .push_next(&mut vk12);
    unsafe { instance.create_device(physical, &device_create, None) }
        .doing(|| format!("creating the logical device on {name}"))
}

/// The messenger that appends validation errors and warnings to `log`.
fn debug_messenger(
    entry: &ash::Entry,
    instance: &ash::Instance,
    log: *mut Mutex<Vec<String>>,
) -> Result<Messenger> {
    let loader = ash::ext::debug_utils::Instance::new(entry, instance);
    let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
        )
        .pfn_user_callback(Some(on_validation_message))
        .user_data(log as *mut c_void);
    let messenger = unsafe { loader.create_debug_utils_messenger(&info, None) }
        .doing(|| "creating the debug messenger".into())?;
    Ok((loader, messenger))
}

/// The Vulkan 1.3 instance, with the validation layer (and its
/// synchronization checks) when asked.
fn create_instance(entry: &ash::Entry, validation: bool) -> Result<ash::Instance> {
    let app_name = c"st2dgs-vk";
    let app = vk::ApplicationInfo::default()
        .application_name(app_name)
        .engine_name(app_name)
        .api_version(vk::API_VERSION_1_3);
    let (layers, extensions) = if validation {
        validation_layer(entry)?
    } else {
        (Vec::new(), Vec::new())
    };
    // Synchronization validation checks the recorder's barriers against
    // every command's buffer accesses.
    let sync = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&sync);
    let mut create = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&extensions);
    let sync_offered = extensions.contains(&ash::ext::validation_features::NAME.as_ptr());
    if sync_offered {
        create = create.push_next(&mut features);
    }
    unsafe { entry.create_instance(&create, None) }.doing(|| "creating the Vulkan instance".into())
}

/// The validation layer and the instance extensions it needs, if installed.
#[allow(clippy::type_complexity)]
fn validation_layer(entry: &ash::Entry) -> Result<(Vec<*const c_char>, Vec<*const c_char>)> {
    let available = unsafe { entry.enumerate_instance_layer_properties() }
        .doing(|| "listing instance layers".into())?;
    let has_layer = available
        .iter()
        .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
    if !has_layer {
        return Err(GpuError::NoValidationLayer);
    }
    let mut extensions = vec![ash::ext::debug_utils::NAME.as_ptr()];
    // Synchronization validation needs the layer's VK_EXT_validation_features.
    let offered = unsafe { entry.enumerate_instance_extension_properties(Some(VALIDATION_LAYER)) }
        .unwrap_or_default();
    if offered.iter().any(|e| {
        e.extension_name_as_c_str()
            .is_ok_and(|n| n == ash::ext::validation_features::NAME)
    }) {
        extensions.push(ash::ext::validation_features::NAME.as_ptr());
    }
    Ok((vec![VALIDATION_LAYER.as_ptr()], extensions))
}
/// The largest uniform block a kernel declares (the field's MLP chunks,
/// glsl/include/field.glsl); Vulkan guarantees only 16 KiB, most devices 64.
pub const UNIFORM_BLOCK_BYTES: u32 = 64 * 1024;

/// A device with its compute queue; cheap to clone (shared).
#[derive(Clone)]
pub struct Context {
    pub(crate) shared: Arc<Shared>,
}

pub(crate) struct Shared {
    _entry: ash::Entry,
    pub instance: ash::Instance,
    debug: Option<Messenger>,
    pub device: ash::Device,
    pub push_descriptor: ash::khr::push_descriptor::Device,
    pub queue: Mutex<vk::Queue>,
    pub queue_family: u32,
    pub allocator: Mutex<Option<Allocator>>,
    pub pipeline_cache: vk::PipelineCache,
    pub info: DeviceInfo,
    pub timeout: Duration,
    /// Whether recorders give counting kernels work counters (`count_work`).
    pub count_work: std::sync::atomic::AtomicBool,
    /// Validation errors not yet reported; the debug messenger appends here.
    validation_log: *mut Mutex<Vec<String>>,
}

// The raw pointer is the messenger's user data: a leaked Box freed in Drop.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

unsafe extern "system" fn on_validation_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    let message = unsafe { (*data).message_as_c_str() }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        let log = unsafe { &*(user as *const Mutex<Vec<String>>) };
        log.lock().unwrap().push(message);
    } else {
        eprintln!("vulkan validation warning: {message}");
    }
    vk::FALSE
}

impl Context {
    pub fn new(options: &ContextOptions) -> Result<Self> {
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::Loader(e.to_string()))?;
        let instance = create_instance(&entry, options.validation)?;
        let validation_log = Box::into_raw(Box::new(Mutex::new(Vec::new())));
        // From here on a failure releases what was made (Shared's Drop does
        // once it exists).
        let release = |debug: &Option<Messenger>| unsafe {
            if let Some((loader, messenger)) = debug {
                loader.destroy_debug_utils_messenger(*messenger, None);
            }
            instance.destroy_instance(None);
            drop(Box::from_raw(validation_log));
        };
        let debug = if options.validation {
            match debug_messenger(&entry, &instance, validation_log) {
                Ok(d) => Some(d),
                Err(e) => {
                    release(&None);
                    return Err(e);
                }
            }
        } else {
            None
        };
        let opened = match open_device(&instance, options.device.as_deref()) {
            Ok(opened) => opened,
            Err(e) => {
                release(&debug);
                return Err(e);
            }
        };
        Ok(Self {
            shared: Arc::new(Shared {
                _entry: entry,
                instance,
                debug,
                device: opened.device,
                push_descriptor: opened.push_descriptor,
                queue: Mutex::new(opened.queue),
                queue_family: opened.queue_family,
                allocator: Mutex::new(Some(opened.allocator)),
                pipeline_cache: opened.pipeline_cache,
                info: opened.info,
                timeout: options.timeout,
                count_work: Default::default(),
                validation_log,
            }),
        })
    }

    /// From the next frame on, kernels that count their work (glsl/include/work.glsl)
    /// tally FLOPs and bytes per dispatch into `ScopeTime::work` (for `profile`).
    pub fn count_work(&self, on: bool) {
        self.shared
            .count_work
            .store(on, std::sync::atomic::Ordering::Relaxed);
    }

    pub fn info(&self) -> &DeviceInfo {
        &self.shared.info
    }

    /// Fails with every validation error reported since the last call.
    pub fn check_validation(&self) -> Result<()> {
        self.shared.check_validation()
    }

    /// Every device on this machine with its capabilities (for `info`).
    pub fn list_devices() -> Result<Vec<DeviceInfo>> {
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::Loader(e.to_string()))?;
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let instance = unsafe {
            entry.create_instance(
                &vk::InstanceCreateInfo::default().application_info(&app),
                None,
            )
        }
        .doing(|| "creating the Vulkan instance".into())?;
        let result =
            enumerate(&instance).map(|all| all.into_iter().map(|(_, info, _)| info).collect());
        unsafe { instance.destroy_instance(None) };
        result
    }
}

impl Shared {
    pub fn check_validation(&self) -> Result<()> {
        let log = unsafe { &*self.validation_log };
        let errors = std::mem::take(&mut *log.lock().unwrap());
        if errors.is_empty() {
            Ok(())
        } else {
            Err(GpuError::Validation(errors))
        }
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            self.allocator.lock().unwrap().take();
            self.device
                .destroy_pipeline_cache(self.pipeline_cache, None);
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = &self.debug {
                loader.destroy_debug_utils_messenger(*messenger, None);
            }
            self.instance.destroy_instance(None);
            drop(Box::from_raw(self.validation_log));
        }
    }
}

fn enumerate(
    instance: &ash::Instance,
) -> Result<Vec<(vk::PhysicalDevice, DeviceInfo, Option<u32>)>> {
    let devices = unsafe { instance.enumerate_physical_devices() }
        .doing(|| "listing physical devices".into())?;
    Ok(devices
        .into_iter()
        .enumerate()
        .map(|(index, pd)| {
            let (info, family) = describe(instance, pd, index);
            (pd, info, family)
        })
        .collect())
}

fn choose_device(
    instance: &ash::Instance,
    requested: Option<&str>,
) -> Result<(vk::PhysicalDevice, DeviceInfo, u32)> {
    let all = enumerate(instance)?;
    if all.is_empty() {
        return Err(GpuError::NoDevice);
    }
    let listing = || {
        all.iter()
            .map(|(_, i, _)| format!("  {}: {} ({})", i.index, i.name, i.kind_name()))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let usable = |(pd, info, family): &(vk::PhysicalDevice, DeviceInfo, Option<u32>)| {
        let missing = info.missing();
        match family {
            Some(f) if missing.is_empty() => Ok((*pd, info.clone(), *f)),
            _ => Err(GpuError::MissingFeatures {
                device: info.name.clone(),
                missing,
            }),
        }
    };
    if let Some(req) = requested {
        let found = match req.parse::<usize>() {
            Ok(index) => all.iter().find(|(_, i, _)| i.index == index),
            Err(_) => {
                let needle = req.to_lowercase();
                all.iter()
                    .find(|(_, i, _)| i.name.to_lowercase().contains(&needle))
            }
        };
        return match found {
            Some(d) => usable(d),
            None => Err(GpuError::NoSuchDevice {
                requested: req.to_string(),
                available: listing(),
            }),
        };
    }
    let mut ranked: Vec<_> = all.iter().collect();
    ranked.sort_by_key(|(_, i, _)| (i.preference(), i.index));
    let mut reasons = Vec::new();
    for d in ranked {
        match usable(d) {
            Ok(ok) => return Ok(ok),
            Err(e) => reasons.push(format!("  {e}")),
        }
    }
    Err(GpuError::NoCapableDevice(reasons.join("\n")))
}

/// Every required feature and whether device `pd` has it.
fn feature_checks(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
    props: &vk::PhysicalDeviceProperties,
    subgroup: &vk::PhysicalDeviceSubgroupProperties,
    family: Option<u32>,
    timestamp_bits: u32,
) -> Vec<(&'static str, bool)> {
    let extensions =
        unsafe { instance.enumerate_device_extension_properties(pd) }.unwrap_or_default();
    let has_ext = |want: &CStr| {
        extensions
            .iter()
            .any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == want))
    };
    let mut atomic_float = vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default();
    let mut vk13 = vk::PhysicalDeviceVulkan13Features::default();
    let mut features2 = vk::PhysicalDeviceFeatures2::default()
        .push_next(&mut atomic_float)
        .push_next(&mut vk13);
    unsafe { instance.get_physical_device_features2(pd, &mut features2) };
    let uniform_arrays = features2
        .features
        .shader_uniform_buffer_array_dynamic_indexing
        == vk::TRUE;

    let ops = subgroup.supported_operations;
    let in_compute = subgroup
        .supported_stages
        .contains(vk::ShaderStageFlags::COMPUTE);
    vec![
        ("Vulkan 1.3", props.api_version >= vk::API_VERSION_1_3),
        ("compute queue", family.is_some()),
        ("synchronization2", vk13.synchronization2 == vk::TRUE),
        ("VK_KHR_push_descriptor", has_ext(PUSH_DESCRIPTOR)),
        (
            "buffer float32 atomic add (VK_EXT_shader_atomic_float)",
            has_ext(ATOMIC_FLOAT) && atomic_float.shader_buffer_float32_atomic_add == vk::TRUE,
        ),
        ("subgroups in compute shaders", in_compute),
        (
            "subgroup basic",
            ops.contains(vk::SubgroupFeatureFlags::BASIC),
        ),
        (
            "subgroup arithmetic",
            ops.contains(vk::SubgroupFeatureFlags::ARITHMETIC),
        ),
        (
            "subgroup ballot",
            ops.contains(vk::SubgroupFeatureFlags::BALLOT),
        ),
        (
            "subgroup size 4..64",
            (4..=64).contains(&subgroup.subgroup_size),
        ),
        ("timestamp queries on the compute queue", timestamp_bits > 0),
        (
            "uniform block arrays, dynamically indexed, 64 KiB per block",
            uniform_arrays && props.limits.max_uniform_buffer_range >= UNIFORM_BLOCK_BYTES,
        ),
    ]
}

fn describe(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
    index: usize,
) -> (DeviceInfo, Option<u32>) {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut vk11 = vk::PhysicalDeviceVulkan11Properties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut subgroup)
        .push_next(&mut driver)
        .push_next(&mut vk11);
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let props = props2.properties;
    let name = props
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let driver_name = format!(
        "{} {}",
        driver
            .driver_name_as_c_str()
            .map(|s| s.to_string_lossy())
            .unwrap_or_default(),
        driver
            .driver_info_as_c_str()
            .map(|s| s.to_string_lossy())
            .unwrap_or_default()
    );

    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let family = families
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
        .map(|i| i as u32);
    let timestamp_bits = family
        .map(|f| families[f as usize].timestamp_valid_bits)
        .unwrap_or(0);

    let features = feature_checks(instance, pd, &props, &subgroup, family, timestamp_bits);
    let limits = props.limits;
    let info = DeviceInfo {
        index,
        name,
        kind: props.device_type,
        driver: driver_name.trim().to_string(),
        api_version: props.api_version,
        subgroup_size: subgroup.subgroup_size,
        max_shared_memory: limits.max_compute_shared_memory_size,
        max_storage_buffer_range: limits.max_storage_buffer_range as u64,
        max_uniform_buffer_range: limits.max_uniform_buffer_range as u64,
        max_allocation_size: vk11.max_memory_allocation_size,
        max_workgroup_count: limits.max_compute_work_group_count,
        max_workgroup_invocations: limits.max_compute_work_group_invocations,
        timestamp_period_ns: limits.timestamp_period as f64,
        timestamp_valid_bits: timestamp_bits,
        features,
    };
    (info, family)
}
