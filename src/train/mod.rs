//! Training: surfel optimisation state, densification, initialisation and
//! the static (one timestamp) fit.
mod densify;
mod init;
mod state;
mod static_fit;

pub use densify::{
    ClassifyPush, Densifier, DensifySettings, ExpandPush, GatherPush as DensifyGatherPush,
    ResetPush, SplitPush,
};
pub use init::{init_from_points, random_init, visual_hull, InitError};
pub use state::SurfelState;
pub use static_fit::{camera_extent, fit_static, psnr, rgb_mse, StaticConfig, StaticFit, StepLog};
