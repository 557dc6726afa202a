//! Errors of the evaluation crate.

use std::path::PathBuf;

/// What can go wrong loading labels for evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A label or meta file could not be read or parsed (the message names the file and line).
    #[error(transparent)]
    Dataset(#[from] ba2det_data::DatasetError),
    /// A folder could not be listed.
    #[error("{path}: cannot list the folder: {source}")]
    ListFolder {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A folder holds no label file of the expected layout.
    #[error("{path}: no label files found (expected {expected})")]
    NoLabels {
        /// The folder.
        path: PathBuf,
        /// What was looked for.
        expected: String,
    },
    /// Predictions and ground truth do not describe the same frames.
    #[error("{path}: {reason}")]
    Mismatch {
        /// The prediction file at fault.
        path: PathBuf,
        /// What does not match, with the values.
        reason: String,
    },
}
