//! Compute pipelines built from the build-time SPIR-V table. Descriptor-set
//! layouts and push-constant ranges come from the SPIR-V itself (`reflect.rs`), and the push
//! constant block is checked member by member against the host struct, so a
//! layout drift between Rust and GLSL fails at creation, never at dispatch.
use super::context::{Context, DeviceInfo, Shared};
use super::error::{GpuError, Result, VkContext};
use super::reflect::{reflect_spirv, BindingKind, BufferBinding, Reflected};
use ash::vk;
use std::marker::PhantomData;
use std::sync::Arc;

/// A `#[repr(C)]` struct shared with GLSL: its fields as (name, offset, size).
pub trait ShaderStruct: bytemuck::Pod {
    const FIELDS: &'static [(&'static str, usize, usize)];
}

/// For kernels without push constants.
impl ShaderStruct for () {
    const FIELDS: &'static [(&'static str, usize, usize)] = &[];
}

/// Declares a struct mirrored by a GLSL block; field names must match GLSL's.
#[macro_export]
macro_rules! shader_struct {
    ($(#[$meta:meta])* pub struct $name:ident { $(pub $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name { $(pub $field: $ty),* }
        impl $crate::gpu::ShaderStruct for $name {
            const FIELDS: &'static [(&'static str, usize, usize)] = &[
                $((stringify!($field), core::mem::offset_of!($name, $field), core::mem::size_of::<$ty>())),*
            ];
        }
    };
}

/// One kernel of the build-time table.
pub struct Kernel {
    pub name: &'static str,
    pub spirv: &'static [u8],
}

mod table {
    use super::Kernel;
    include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
}
pub use table::KERNELS;

pub fn kernel(name: &str) -> Result<&'static Kernel> {
    KERNELS
        .iter()
        .find(|k| k.name == name)
        .ok_or_else(|| GpuError::UnknownKernel(name.into()))
}

/// Specialization constants, always passed explicitly: id 0 is the workgroup
/// size (`local_size_x_id = 0`), the others are per kernel (`constant_id = n`).
#[derive(Clone, Debug)]
pub struct Specialization {
    pub workgroup_size: u32,
    pub constants: Vec<(u32, u32)>,
}

impl Specialization {
    pub fn workgroup(size: u32) -> Self {
        Self {
            workgroup_size: size,
            constants: Vec::new(),
        }
    }

    pub fn with(mut self, id: u32, value: u32) -> Self {
        assert_ne!(id, 0, "constant id 0 is the workgroup size");
        self.constants.push((id, value));
        self
    }
}

/// Reflects a kernel and checks the conventions every kernel follows:
/// buffers in set 0 at bindings 0..n.
pub fn reflect(kernel: &Kernel) -> Result<Reflected> {
    let fail = |problem: String| GpuError::Reflection {
        kernel: kernel.name.into(),
        problem,
    };
    let words = spirv_words(kernel)?;
    let reflected = reflect_spirv(&words).map_err(fail)?;
    for (i, b) in reflected.buffers.iter().enumerate() {
        if b.set != 0 || b.binding != i as u32 {
            return Err(fail(format!(
                "buffer {} at set {} binding {}: kernels use set 0 with bindings 0..n",
                b.block, b.set, b.binding
            )));
        }
    }
    Ok(reflected)
}

fn spirv_words(kernel: &Kernel) -> Result<Vec<u32>> {
    ash::util::read_spv(&mut std::io::Cursor::new(kernel.spirv)).map_err(|e| GpuError::Reflection {
        kernel: kernel.name.into(),
        problem: format!("bad SPIR-V: {e}"),
    })
}

/// Compares a host struct with a reflected GLSL block; names the first mismatch.
pub fn check_layout<P: ShaderStruct>(kernel: &str, reflected: &Reflected) -> Result<()> {
    let host: Vec<(String, u32, u32)> = P::FIELDS
        .iter()
        .map(|(n, o, s)| (n.to_string(), *o as u32, *s as u32))
        .collect();
    let host_size = std::mem::size_of::<P>() as u32;
    if host != reflected.push_fields || host_size != reflected.push_size {
        return Err(GpuError::Reflection {
            kernel: kernel.into(),
            problem: format!(
                "push constants differ between Rust ({} bytes: {:?}) and GLSL ({} bytes: {:?})",
                host_size, host, reflected.push_size, reflected.push_fields
            ),
        });
    }
    Ok(())
}

/// The specialization and the kernel's uniform blocks fit the kernel and the device.
fn check_specialization(
    name: &str,
    reflected: &Reflected,
    spec: &Specialization,
    limits: &DeviceInfo,
) -> Result<()> {
    if let Some((id, _)) = spec
        .constants
        .iter()
        .find(|(id, _)| !reflected.spec_ids.contains(id))
    {
        return Err(GpuError::Reflection {
            kernel: name.into(),
            problem: format!(
                "specialization constant {id} is not declared (declared: {:?})",
                reflected.spec_ids
            ),
        });
    }
    if spec.workgroup_size == 0 || spec.workgroup_size > limits.max_workgroup_invocations {
        return Err(GpuError::Reflection {
            kernel: name.into(),
            problem: format!(
                "workgroup size {} outside 1..={}",
                spec.workgroup_size, limits.max_workgroup_invocations
            ),
        });
    }
    for b in &reflected.buffers {
        if let BindingKind::Uniform { block_bytes, .. } = b.kind {
            if block_bytes as u64 > limits.max_uniform_buffer_range {
                return Err(GpuError::Reflection {
                    kernel: name.into(),
                    problem: format!(
                        "uniform block {} of {block_bytes} bytes exceeds the device's {}",
                        b.block, limits.max_uniform_buffer_range
                    ),
                });
            }
        }
    }
    Ok(())
}

/// The push-descriptor set layout of the kernel's buffers and the pipeline
/// layout with its push-constant range.
fn create_layouts(
    device: &ash::Device,
    reflected: &Reflected,
    what: &dyn Fn(&str) -> String,
) -> Result<(vk::DescriptorSetLayout, vk::PipelineLayout)> {
    let binding_infos: Vec<_> = reflected
        .buffers
        .iter()
        .map(|b| {
            let (ty, count) = match b.kind {
                BindingKind::Storage => (vk::DescriptorType::STORAGE_BUFFER, 1),
                BindingKind::Uniform { count, .. } => (vk::DescriptorType::UNIFORM_BUFFER, count),
            };
            vk::DescriptorSetLayoutBinding::default()
                .binding(b.binding)
                .descriptor_type(ty)
                .descriptor_count(count)
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
        })
        .collect();
    let set_info = vk::DescriptorSetLayoutCreateInfo::default()
        .flags(vk::DescriptorSetLayoutCreateFlags::PUSH_DESCRIPTOR_KHR)
        .bindings(&binding_infos);
    let set_layout = unsafe { device.create_descriptor_set_layout(&set_info, None) }
        .doing(|| what("descriptor set layout"))?;
    let ranges = [vk::PushConstantRange::default()
        .stage_flags(vk::ShaderStageFlags::COMPUTE)
        .size(reflected.push_size)];
    let set_layouts = [set_layout];
    let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
    if reflected.push_size > 0 {
        layout_info = layout_info.push_constant_ranges(&ranges);
    }
    let layout = unsafe { device.create_pipeline_layout(&layout_info, None) }
        .doing(|| what("pipeline layout"));
    match layout {
        Ok(layout) => Ok((set_layout, layout)),
        Err(e) => {
            unsafe { device.destroy_descriptor_set_layout(set_layout, None) };
            Err(e)
        }
    }
}

pub struct Pipeline<P: ShaderStruct = ()> {
    shared: Arc<Shared>,
    pub(crate) name: &'static str,
    pub(crate) raw: vk::Pipeline,
    pub(crate) layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    pub(crate) bindings: Vec<BufferBinding>,
    pub(crate) workgroup_size: u32,
    _push: PhantomData<P>,
}

impl<P: ShaderStruct> Pipeline<P> {
    pub fn new(ctx: &Context, kernel_name: &str, spec: &Specialization) -> Result<Self> {
        let kernel = kernel(kernel_name)?;
        let reflected = reflect(kernel)?;
        check_layout::<P>(kernel.name, &reflected)?;
        check_specialization(kernel.name, &reflected, spec, &ctx.shared.info)?;
        let shared = ctx.shared.clone();
        let device = &shared.device;
        let what = |step: &str| format!("creating pipeline {}: {step}", kernel.name);

        let words = spirv_words(kernel)?;
        let (set_layout, layout) = create_layouts(device, &reflected, &what)?;
        let destroy_layouts = || unsafe {
            device.destroy_pipeline_layout(layout, None);
            device.destroy_descriptor_set_layout(set_layout, None);
        };
        let module = unsafe {
            device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .doing(|| what("shader module"));
        let module = match module {
            Ok(module) => module,
            Err(e) => {
                destroy_layouts();
                return Err(e);
            }
        };
        let mut values = vec![(0u32, spec.workgroup_size)];
        values.extend(spec.constants.iter().copied());
        let entries: Vec<_> = values
            .iter()
            .enumerate()
            .map(|(i, (id, _))| {
                vk::SpecializationMapEntry::default()
                    .constant_id(*id)
                    .offset(4 * i as u32)
                    .size(4)
            })
            .collect();
        let data: Vec<u32> = values.iter().map(|(_, v)| *v).collect();
        let spec_info = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(bytemuck::cast_slice(&data));
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main")
            .specialization_info(&spec_info);
        let create = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout)];
        let pipeline =
            unsafe { device.create_compute_pipelines(shared.pipeline_cache, &create, None) };
        unsafe { device.destroy_shader_module(module, None) };
        let raw = match pipeline {
            Ok(p) => p[0],
            Err((_, result)) => {
                destroy_layouts();
                return Err(GpuError::Vulkan {
                    what: what("compute pipeline"),
                    result,
                });
            }
        };
        Ok(Self {
            shared: shared.clone(),
            name: kernel.name,
            raw,
            layout,
            set_layout,
            bindings: reflected.buffers,
            workgroup_size: spec.workgroup_size,
            _push: PhantomData,
        })
    }

    pub fn workgroup_size(&self) -> u32 {
        self.workgroup_size
    }
}

impl<P: ShaderStruct> Drop for Pipeline<P> {
    fn drop(&mut self) {
        unsafe {
            let device = &self.shared.device;
            device.destroy_pipeline(self.raw, None);
            device.destroy_pipeline_layout(self.layout, None);
            device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
