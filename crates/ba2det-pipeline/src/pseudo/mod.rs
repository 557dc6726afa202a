//! The pseudo-label stage: DoubleClustering and 3D pseudo boxes for each sequence, from its reconstruction and
//! its 2D labels, with no 3D ground truth read anywhere.
//!
//! For each sequence it writes, under the stage's output folder:
//! - `label_02/SSSS.txt`: KITTI tracking-format pseudo labels, every input line once, in order; objects with a
//!   fitted box carry it in each frame's camera frame, the others KITTI's unknown 3D fields (−1000 / −10);
//! - `provenance/SSSS.json`: [`SequenceProvenance`]: per object complete / incomplete / 2D-only / moving /
//!   rejected, point count, view span, the yaw-modulo-π flag and the world box;
//! - `bev/SSSS.png`: points, clusters, fitted boxes and (for the picture only) the dataset's 3D boxes.
//!
//! Split into settings ([`config`]), the stage itself ([`run`]), size priors estimated from complete objects
//! ([`estimate`]) and the picture ([`picture`]).

pub mod config;
pub mod estimate;
pub mod picture;
pub mod run;

pub use config::{IncompletePolicy, PseudoConfig};
pub use estimate::{PriorEstimate, PriorEstimator};
pub use picture::draw_bev;
pub use run::{
    ContactVerdict, FrameLabels, ObjectProvenance, Provenance, PseudoLabels, PseudoOutputs,
    SequenceProvenance, frame_labels, pseudo_label, pseudo_label_sequence, write_pseudo_labels,
};

#[cfg(test)]
mod tests;
