//! Shared by the integration tests: a validated context on the default device.
pub mod run;
use st2dgs_vk::gpu::{Context, ContextOptions};

/// Validation is always on in tests; any validation error fails the submit.
#[allow(dead_code)] // not every test binary opens a context
pub fn context() -> Context {
    let options = ContextOptions {
        validation: true,
        ..ContextOptions::from_env()
    };
    Context::new(&options).unwrap_or_else(|e| panic!("opening a Vulkan device: {e}"))
}
