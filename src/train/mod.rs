//! Training: surfel optimisation state, densification, initialisation, the
//! optimiser step (`Trainer`, private), each stage's schedule, the config
//! and presets, and the session that runs the stages (`Session`: warm-up,
//! then joint training with the field), the one way in.
mod config;
mod densify;
mod error;
mod init;
mod schedule;
mod session;
mod setting;
mod state;
mod trainer;

pub use config::{
    Background, ConfigError, Init, Preset, TrainConfig, WarmupFrame, KEYS as CONFIG_KEYS,
};
pub use densify::{
    ClassifyPush, Densifier, DensifySettings, ExpandPush, GatherPush as DensifyGatherPush,
    ResetPush, SplitPush,
};
pub use error::TrainError;
pub use init::{field_box, init_from_points, initial_surfels, random_init, visual_hull, InitError};
pub use schedule::{Schedule, Stage};
pub use session::{
    BudgetPlan, FinerSide, Initialisation, Replan, Session, SessionData, SessionState, SessionStep,
    Start,
};
pub use setting::{BadValue, Named, Setting};
pub use state::{SurfelArrays, SurfelState};
pub use trainer::{camera_extent, AdamSnapshot, FieldSnapshot, StepLog, TrainerSnapshot};
