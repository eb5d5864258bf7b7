//! The commands, one module each: what `main.rs` parses turns into one of
//! these jobs, and the C ABI drives the same code.
pub mod eval;
pub mod mesh;
pub mod profile;
pub mod render;
pub mod train;
