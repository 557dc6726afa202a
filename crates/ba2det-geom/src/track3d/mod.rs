//! ImmortalTracker-style 3D multi-object tracking of boxes in the world frame.
//!
//! Each track is a constant-velocity Kalman filter ([`BoxKalman`]) on `[x, y, z, yaw, l, w, h, vx, vy, vz]`: the
//! box's geometric centre, its yaw about the world's vertical (y, down), its size and its centre velocity, all in
//! the world frame. Per frame ([`Tracker3d::update`]):
//!
//! ```text
//!  detections (camera frame) ── score ≥ 0.5 ── to world (ego pose) ── 3D NMS 0.25
//!                                                                        │
//!  tracks ── predict Δt ──▶ Hungarian on 1 − IoU₃D (reject > 0.9) ──▶ [fallback: BEV-GIoU / centre distance]
//!                                      │                                   │
//!                      matched: Kalman update (yaw flipped by π when it disagrees with the prediction by > 90°)
//!                      unmatched detections: new tracks;   unmatched tracks: predicted on, never deleted
//! ```
//!
//! Tracks never die (ImmortalTracker): a track that loses its detections keeps being predicted, so an object
//! that reappears after an occlusion is matched to its old id instead of getting a new one. What is *reported* is
//! set by [`OutputPolicy`]: by default a track only in the frames where it was matched.
//!
//! The world frame must be camera-style (y down), as KITTI's camera-0-of-the-first-image world is. Without ego
//! poses, pass identity poses and track in the camera frame: the ego motion then appears as object motion
//! (a parked car approaches the camera at the ego speed), which the constant-velocity model absorbs as long as
//! the ego motion is smooth.
//!
//! ```
//! use ba2det_geom::{Box3d, CameraFromWorld, Dimensions, Detection3d, Tracker3d, Tracker3dConfig};
//! use nalgebra::Point3;
//!
//! let mut tracker = Tracker3d::new(Tracker3dConfig::default())?;
//! let pose = CameraFromWorld::identity(); // no ego poses: track in the camera frame
//! for frame in 0..5u32 {
//!     let z = 20.0 + 0.8 * f64::from(frame);
//!     let car = Box3d::new(Point3::new(2.0, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), 1.57);
//!     let out = tracker.update(frame, &pose, &[Detection3d { box_in_camera: car, score: 0.9 }])?;
//!     assert_eq!(out[0].track_id, 0);
//! }
//! # Ok::<(), ba2det_geom::GeometryError>(())
//! ```
//!
//! Split: [`config`] (serde settings), [`kalman`] (one track's filter), [`association`] (NMS, Hungarian
//! assignment, BEV GIoU), [`tracker`] (the per-frame loop).

pub mod association;
pub mod config;
pub mod kalman;
pub mod tracker;

pub use config::{FallbackAssociation, KalmanNoise, OutputPolicy, Tracker3dConfig};
pub use kalman::BoxKalman;
pub use tracker::{Detection3d, Track3d, TrackedBox, Tracker3d};

#[cfg(test)]
mod tests;
