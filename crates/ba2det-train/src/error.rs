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
    /// A worker of a data-parallel step failed on its device (burn's message, naming the device).
    #[error("data-parallel training: {0}")]
    Device(String),
    /// A step of the pipeline crate failed (opening or reconstructing a sequence, clustering and box fitting);
    /// its message names the file or sequence.
    #[error(transparent)]
    Pipeline(#[from] ba2det_pipeline::PipelineError),
    /// A label folder or ground truth cannot be read for scoring; the message names the folder or file.
    #[error(transparent)]
    Eval(#[from] ba2det_eval::EvalError),
    /// A run-folder file or folder cannot be created, listed, copied or removed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done: `creating`, `removing`, `copying`, `listing`, `reading`.
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// One sequence of a label set cannot be read or written.
    #[error("{action} the labels of sequence {sequence} in {dir}: {source}")]
    LabelSet {
        /// `reading` or `writing`.
        action: &'static str,
        /// The label set folder.
        dir: PathBuf,
        /// The sequence.
        sequence: String,
        /// The label set's error, naming the file (boxed: it is large and rare).
        #[source]
        source: Box<ba2det_pipeline::PipelineError>,
    },
    /// Tracking and object-centric local BA of one sequence failed.
    #[error("tracking and refining sequence {sequence}: {source}")]
    Refine {
        /// The sequence.
        sequence: String,
        /// The refinement's error (an image that does not decode is named; boxed: it is large and rare).
        #[source]
        source: Box<ba2det_pipeline::PipelineError>,
    },
    /// A sequence has neither a reconstruction in the run folder nor poses in the dataset.
    #[error("sequence {sequence}: no reconstruction at {reconstruction} and no poses in the dataset")]
    MissingPoses {
        /// The sequence.
        sequence: String,
        /// Where its reconstruction was looked for.
        reconstruction: PathBuf,
    },
    /// The synthetic dataset cannot be generated.
    #[error("generating the dataset in {root}: {source}")]
    Synth {
        /// The dataset folder.
        root: PathBuf,
        /// The generator's error.
        #[source]
        source: ba2det_data::synth::SynthError,
    },
    /// A picture cannot be drawn.
    #[error("drawing the overlay of {path}: {reason}")]
    Picture {
        /// The frame the picture is drawn on.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// A training checkpoint's optimiser state cannot be written, read or applied.
    #[error("{path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A value cannot be serialised for a fingerprint of a stage's inputs.
    #[error("fingerprinting {what}: {source}")]
    Fingerprint {
        /// The value's type.
        what: &'static str,
        /// The serialiser's error.
        #[source]
        source: serde_json::Error,
    },
}

impl TrainError {
    /// A [`TrainError::Io`] for `path`.
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }
}
