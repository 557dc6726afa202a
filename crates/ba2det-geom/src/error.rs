//! Errors of the geometry crate.

/// What can go wrong in the geometry core.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GeometryError {
    /// The input does not determine a unique answer (a singular matrix, collinear points, …).
    #[error("degenerate geometry: {reason}")]
    Degenerate {
        /// What made it degenerate, with the values involved.
        reason: String,
    },
    /// A value is outside the range the function accepts.
    #[error("invalid {what}: {value}")]
    Invalid {
        /// Which quantity was invalid.
        what: &'static str,
        /// The offending value, formatted.
        value: String,
    },
}
