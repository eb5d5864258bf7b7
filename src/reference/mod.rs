//! Plain CPU versions of the GPU kernels: short, obviously right, the oracles
//! the GPU is tested against. Index loops mirror the maths (and the kernels).
#![allow(clippy::needless_range_loop)]
pub mod deform;
pub mod loss;
pub mod optim;
pub mod raster;
