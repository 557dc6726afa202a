//! # ba2det-data
//!
//! Dataset formats for ba2det and the synthetic driving-video generator that is its embedded default dataset.
//!
//! - [`kitti`]: KITTI tracking, object and odometry layouts (read and write), and KITTI raw drives (read).
//! - [`import`]: a folder of frames plus MOT or COCO 2D boxes → a dataset in the KITTI tracking layout.
//! - [`manifest`]: the JSON manifest any video converts to (frames, camera, 2D boxes, optional poses and 3D GT).
//! - [`io`]: atomic file output (temp file + rename), used by every writer in the workspace.
//! - [`synth`]: the synthetic driving-video generator (own rasteriser, exact ground truth from an id buffer).
//! - [`viz`]: pictures — 2D boxes, projected 3D boxes, bird's-eye views, text labels.

#![deny(missing_docs)]

mod error;
pub mod import;
pub mod io;
pub mod kitti;
pub mod manifest;
pub mod synth;
pub mod viz;

pub use error::DatasetError;
