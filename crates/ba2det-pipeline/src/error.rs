//! Errors of the pipeline stages.

use std::path::PathBuf;

/// What can go wrong while running a stage.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Loading or writing data failed.
    #[error(transparent)]
    Dataset(#[from] ba2det_data::DatasetError),
    /// A geometry routine refused its input.
    #[error(transparent)]
    Geometry(#[from] ba2det_geom::GeometryError),
    /// An image could not be decoded.
    #[error("reading image {path:?}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },
    /// A picture could not be drawn.
    #[error("drawing {path:?}: {reason}")]
    Picture {
        /// The file it was for.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// The input is not what the stage needs.
    #[error("invalid input {path:?}: {reason}")]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}
