//! Errors of the training crate.

use std::path::PathBuf;

/// What can stop a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The config file cannot be read, parsed or validated.
    #[error("config {path}: {reason}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A dataset file (labels, calibration, listing) is missing or malformed.
    #[error(transparent)]
    Dataset(#[from] ba2det_data::DatasetError),
    /// An image cannot be read or decoded.
    #[error("image {path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's message.
        reason: String,
    },
    /// The sequences selected for training or validation do not exist or are empty.
    #[error("data selection: {0}")]
    Selection(String),
    /// The model failed (checkpoint I/O, shapes, readback).
    #[error(transparent)]
    Model(#[from] ba2det_model::ModelError),
    /// The loss became NaN or infinite.
    #[error(
        "non-finite loss {value} at step {step} (epoch {epoch}); last good checkpoint: {}",
        last_checkpoint.as_ref().map_or("none yet".to_string(), |p| p.display().to_string())
    )]
    NonFiniteLoss {
        /// Optimiser step (0-based) whose loss was not finite.
        step: usize,
        /// Epoch (0-based).
        epoch: usize,
        /// The loss value.
        value: f64,
        /// The newest checkpoint written before it.
        last_checkpoint: Option<PathBuf>,
    },
    /// A run-folder file cannot be written or read.
    #[error("run folder: {0}")]
    Output(String),
}
