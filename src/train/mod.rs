//! Training: surfel optimisation state, densification, initialisation and
//! the static (one timestamp) fit.
pub mod checkpoint;
mod config;
mod densify;
mod init;
pub mod profile;
pub mod run;
pub mod session;
mod state;
mod trainer;

pub use config::{TrainConfig, KEYS as CONFIG_KEYS};
pub use densify::{
    ClassifyPush, Densifier, DensifySettings, ExpandPush, GatherPush as DensifyGatherPush,
    ResetPush, SplitPush,
};
pub use init::{init_from_points, random_init, visual_hull, InitError};
pub use state::SurfelState;
pub use trainer::{
    camera_extent, fit_dynamic, fit_static, psnr, rgb_mse, AdamSnapshot, FieldSnapshot, FieldStage,
    Fit, StaticConfig, StepLog, StepView, Trainer, TrainerSnapshot,
};
