//! The GPU layer: the only code that touches ash. Everything above speaks in
//! `Context`, `Buffer`, `Pipeline`, `Recorder` passes and barriers.
mod buffer;
mod context;
mod error;
mod pipeline;
mod profiler;
mod recorder;
mod reflect;

pub use buffer::{Binding, Buffer};
pub use context::{Context, ContextOptions, DeviceInfo, UNIFORM_BLOCK_BYTES};
pub use error::{GpuError, Result};
pub use pipeline::{
    check_layout, kernel, reflect, Kernel, Pipeline, ShaderStruct, Specialization, KERNELS,
};
pub use profiler::{chrome_trace, json_string, Limits, Profile, ScopeStats};
pub use recorder::{split_groups, Grid, Recorder, ScopeTime, Work};
pub use reflect::{reflect_spirv, Access, BindingKind, BufferBinding, Reflected};
