//! st2dgs-vk: Space-time 2D Gaussian Splatting on raw Vulkan.
//!
//! The modules and how they depend on each other are drawn in README.md
//! (*Layout*); `gpu` is the only code that touches ash, and the method they
//! implement is `docs/method.md`.
pub mod bench;
pub mod camera;
pub mod capi;
pub mod data;
pub mod deform;
pub mod fsutil;
pub mod gpu;
pub mod interrupt;
pub mod jobs;
pub mod layouts;
pub mod loss;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod optim;
pub mod prims;
pub mod progress;
/// The f64 oracles the GPU kernels are tested against: built for the tests
/// and benchmarks (the `oracles` feature), not shipped.
#[cfg(feature = "oracles")]
pub mod reference;
pub mod render;
pub mod rng;
pub mod run;
pub mod selftest;
pub mod splat;
pub mod synth;
pub mod train;
pub mod video;
pub mod view;
