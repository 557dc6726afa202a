//! # ba2det-pipeline
//!
//! The stages of ba2det that need no deep learning, as drivers over whole sequences: they load data through
//! `ba2det-data`, call the geometry of `ba2det-geom`, and write their outputs atomically.
//!
//! - [`layout`]: the run folder ([`RunLayout`]) and a sequence's reconstruction outputs, the one source of
//!   their paths.
//! - [`progress`]: the one look of every long stage's progress bar.
//! - [`reconstruct`]: structure-from-motion with global bundle adjustment per sequence; writes a COLMAP text
//!   model, a PLY cloud, the [`ba2det_geom::Reconstruction`] as JSON, a report and a bird's-eye picture.
//! - [`pseudo`]: DoubleClustering and 3D pseudo boxes from a reconstruction and 2D labels; writes KITTI
//!   tracking-format pseudo labels, a provenance file and a bird's-eye picture.
//! - [`shard`]: shard `I/N` of the per-sequence work (`--shard` of `reconstruct` and `--stage gba`).
//! - [`labels`]: label sets (per-sequence label files plus which headings are known only modulo π), the
//!   format every stage writes and the detector trains on.
//! - [`lba`]: moving-object labels from a detector's boxes: 3D tracking, KLT keypoints, object-centric local BA
//!   per track, 2D gating onto the given labels, and merging with a base label set.

#![deny(missing_docs)]

mod error;
pub mod labels;
pub mod layout;
pub mod lba;
pub mod progress;
pub mod pseudo;
pub mod reconstruct;
pub mod shard;

pub use error::PipelineError;
pub use layout::{RunLayout, SequenceOutputs};
pub use shard::Shard;
