//! What can stop a training session: a bad config, data or initialisation,
//! a device that cannot hold the run, or a failed step.
use super::{ConfigError, InitError};
use crate::data::DataError;
use crate::deform::UnsupportedField;
use crate::gpu::GpuError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Init(#[from] InitError),
    #[error(transparent)]
    Field(#[from] UnsupportedField),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("a training session needs views with one image each")]
    NoImages,
    #[error("warmup_frame {index}: the dataset has {timestamps} timestamps")]
    NoSuchWarmupFrame { index: usize, timestamps: usize },
    #[error(
        "{what} need {bytes} bytes in one buffer; the device's largest ({device}, \
         maxStorageBufferRange) holds {range}"
    )]
    TooLargeForDevice {
        what: String,
        bytes: u64,
        device: String,
        range: u64,
    },
    #[error("the session has finished its iterations")]
    Finished,
    #[error("the loss became {loss} at iteration {iteration} (photometric {photometric}): training diverged")]
    Diverged {
        loss: f64,
        iteration: u64,
        photometric: f64,
    },
    #[error("{stage} stage, overall iteration {iteration}: {source}")]
    Step {
        stage: &'static str,
        iteration: u64,
        source: Box<TrainError>,
    },
}
