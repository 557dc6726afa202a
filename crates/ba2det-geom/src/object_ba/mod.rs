//! Object-centric local bundle adjustment of one 3D track.
//!
//! A moving object is rigid, so the keypoints matched inside its 2D boxes across the frames of its track pin down
//! its motion relative to the camera, up to scale. [`refine_object_track`] adjusts, jointly:
//! - the object's per-frame rigid pose (upright: bottom centre `p_k` and yaw `θ_k` in the world, i.e.
//!   `camera_from_object_k = camera_from_world_k · [R_y(θ_k) | p_k]`),
//! - its points in the object frame,
//!
//! minimising
//!
//! ```text
//!   ½ Σ_obs ρ_reproj(|π(camera_from_object_k · X_j) − u|² / σ_px²)             keypoints (robust, Cauchy)
//! + ½ Σ_k  ρ_box(|p_k − p_k^det|² / σ_p²) + ρ_box(wrap_π(θ_k − θ_k^det)² / σ_θ²)  detector+tracker boxes (Huber)
//! + ½ Σ_k  |Δv_k / (σ_a Δt_k)|² + |Δω_k / (σ_α Δt_k)|²                        constant velocity in the world
//! + ½ Σ_k  (n(θ_k) · v_k / σ_lat)²                                  no sideslip: cars move along their heading
//! ```
//!
//! by Levenberg–Marquardt with analytic Jacobians ([`residual`]), the points eliminated by a Schur complement,
//! the reprojection loss's scale widened 16× and 4× in two first stages (graduated non-convexity: the initial
//! points, at the depth of the box centre, are rough).
//! The box priors fix what keypoints cannot (the scale and the absolute placement, averaged over the track);
//! the motion prior keeps the trajectory smooth where keypoints are few. The size is shared across the track
//! (the median of the boxes' sizes). Afterwards the heading is taken from the direction of motion when the object
//! moved far and fast enough: the object frame is turned so that its heading follows the velocity on average,
//! which resolves the detector's π ambiguity for moving objects and fixes the common yaw offset the box priors
//! leave (the keypoints fix only the yaws relative to each other).
//!
//! Split: [`config`] (settings, robust losses), [`problem`] (input and output types), [`residual`] (residuals and
//! Jacobians), [`solver`] (initialisation, LM, heading).

pub mod config;
pub mod problem;
pub mod residual;
pub mod solver;

pub use config::{ObjectBaConfig, RobustLoss};
pub use problem::{
    HeadingSource, ObjectBaReport, ObjectBaResult, ObjectFrame, ObjectObservation, ObjectTrack,
    RefinedObjectFrame,
};
pub use solver::refine_object_track;

#[cfg(test)]
mod tests;
