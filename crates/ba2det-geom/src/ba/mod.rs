//! Bundle adjustment: the reprojection residual with analytic Jacobians ([`residual`]), motion-only pose
//! refinement ([`pose`]) and the sparse Schur-complement Levenberg–Marquardt solver ([`bundle`]).
//!
//! All in `f64`; the pose perturbation is the left one of [`crate::Pose::retract`].

pub mod bundle;
mod envelope;
pub mod pose;
pub mod residual;

pub use bundle::{BaConfig, BaObservation, BaReport, bundle_adjust};
pub use pose::{Correspondence, PoseRefinement, refine_pose};
pub use residual::{ReprojectionTerms, project, reprojection_terms};
