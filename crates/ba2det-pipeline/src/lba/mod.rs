//! Moving-object labels from a detector's boxes: world-frame 3D tracking, KLT keypoints in the tracks' 2D boxes,
//! object-centric local bundle adjustment per track, and 2D gating onto the given 2D labels (the geometry half of
//! BA²-Det's LBA-Learner stage).
//!
//! ```text
//!  detections (camera frame, score, bbox) ── score ≥ min_score, 0 ≤ depth ≤ max_depth − drop_last_m
//!      │
//!      ▼ Tracker3d per class (world frame, ego poses)
//!  tracks ── KLT features in their shrunk 2D boxes, stable relative to the box ──▶ refine_object_track
//!      │                       (per-frame rigid poses + object points, size shared; heading from motion)
//!      ▼
//!  each 2D label line ── best 2D IoU ≥ gate_iou with a track's detected/projected box (one-to-one per frame)
//!      ──▶ that track's 3D box (else 2D-only); modulo-π heading unless the track moved
//! ```
//!
//! [`merge_labels`] combines the result with a base label set ([`MergePolicy::FillMissing`]: the lba stage on
//! the GBA labels, and self-retraining by default; [`MergePolicy::Replace`]: self-retraining with
//! `retrain.merge = "replace"`).
//!
//! Split: [`config`] (settings), [`refine`] (tracking, keypoints, local BA), [`gate`] (gating and merging).

pub mod config;
pub mod gate;
pub mod refine;

pub use config::{KeypointConfig, LbaConfig};
pub use gate::{GateCandidate, MergePolicy, gate_labels, merge_labels};
pub use refine::{
    RefinedSequence, RefinedTrack, TrackFrame, gate_detections, kept_detections, refine_sequence,
    refine_with_features, track_observations,
};

#[cfg(test)]
mod tests;
