//! The reconstruction stage: for each sequence, structure-from-motion with global bundle adjustment
//! ([`ba2det_geom::sfm`]), then its outputs under `RUN/reconstruction/SEQ/` ([`crate::RunLayout`]; many
//! sequences at once: [`reconstruct_sequences`]):
//!
//! - `cameras.txt`, `images.txt`, `points3D.txt`: a COLMAP text model (opens in COLMAP's viewer);
//! - `points.ply`: the points coloured by status, and the camera centres;
//! - `reconstruction.json`: the [`ba2det_geom::Reconstruction`] (input of the clustering stage);
//! - `report.json`: [`SequenceReport`] (frames registered, points, RMSE, BA iterations, time per stage, and the
//!   trajectory error when the dataset has poses);
//! - `bev.png`: a bird's-eye view of trajectory and points.

pub mod batch;
pub mod colmap;
pub mod input;
pub mod run;

pub use batch::reconstruct_sequences;
pub use input::{SequenceInput, is_odometry_dir, open_odometry, open_sequences};
pub use run::{
    SequenceReport, TrajectoryEvaluation, evaluate_trajectory, reconstruct_sequence, run_sfm, write_bev,
};
