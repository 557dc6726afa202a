//! KITTI file formats: tracking (`label_02`, `calib`, `oxts`, `poses`), object labels, and odometry.
//!
//! Readers report malformed input as [`crate::DatasetError::Parse`] with the file, the 1-based line and the
//! field; they never panic. Writers go through [`crate::io::write_atomic`].
//!
//! - [`tracking`], [`object`]: label files (one object per line), built on [`label`].
//! - [`calib`], [`poses`], [`oxts`]: per-sequence calibration and ego motion.
//! - [`dataset`]: the KITTI tracking folder layout as a whole (and a KITTI raw drive read as one, [`raw`]);
//!   [`odometry`]: one KITTI odometry sequence.

pub mod calib;
pub mod dataset;
pub mod label;
pub mod meta;
pub mod object;
pub mod odometry;
pub mod oxts;
pub mod poses;
pub mod raw;
pub mod tracking;

pub use calib::{TrackingCalib, read_calib, write_calib};
pub use dataset::{DatasetLayout, Frame, Sequence, TrackingDataset};
pub use label::{KittiObject, OBJECT_COLUMNS, ObjectClass, TrackedObject, UNKNOWN_3D, UNKNOWN_ANGLE};
pub use meta::{SequenceMeta, TrackMeta};
pub use object::{read_object_labels, write_object_labels};
pub use odometry::OdometrySequence;
pub use oxts::{OxtsPacket, poses_from_oxts, read_oxts};
pub use poses::{read_poses, write_poses};
pub use tracking::{read_tracking_labels, write_tracking_labels};

use std::path::Path;

use crate::DatasetError;

/// Reads a whole text file.
fn read_text(path: &Path) -> Result<String, DatasetError> {
    std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))
}

/// The non-blank lines of `text` with their 1-based line numbers (a `\r` before `\n` is dropped).
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty())
}

/// Parses whitespace-separated finite numbers; errors name `field` and the index of the bad number.
pub(crate) fn parse_numbers(
    text: &str,
    path: &Path,
    line: usize,
    field: &str,
) -> Result<Vec<f64>, DatasetError> {
    text.split_whitespace()
        .enumerate()
        .map(|(i, t)| label::parse_finite(t, path, line, &format!("{field}[{i}]")))
        .collect()
}

/// `value` in C's `%.{decimals}e` style (`7.215377000000e+02`), the notation of KITTI's calibration and pose
/// files.
fn format_scientific(value: f64, decimals: usize) -> String {
    let rust = format!("{value:.decimals$e}");
    match rust.split_once('e') {
        Some((mantissa, exponent)) => {
            let exponent: i32 = exponent.parse().unwrap_or(0);
            let sign = if exponent < 0 { '-' } else { '+' };
            format!("{mantissa}e{sign}{:02}", exponent.abs())
        }
        None => rust,
    }
}
