//! Errors of the model crate.

use std::path::PathBuf;

/// What can go wrong building, running or storing the detector.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A configuration value breaks a contract.
    #[error("invalid detector config {field}: {value}")]
    Config {
        /// The field (or fields).
        field: &'static str,
        /// The offending value(s).
        value: String,
    },
    /// An input does not have the expected size.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// What was checked.
        what: &'static str,
        /// Expected size.
        expected: String,
        /// Actual size.
        got: String,
    },
    /// Reading a tensor back to the host failed.
    #[error("reading tensor {what} back from the device: {reason}")]
    Readback {
        /// Which tensor.
        what: &'static str,
        /// The backend's message.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The checkpoint's config file is not valid JSON for a [`crate::DetectorConfig`].
    #[error("{path}: {source}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// The weights could not be stored or applied.
    #[error("{path}: {reason}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}
