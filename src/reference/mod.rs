//! Plain CPU versions of the GPU kernels: short, obviously right, the oracles
//! the GPU is tested against.
pub mod prims;
pub mod raster;
