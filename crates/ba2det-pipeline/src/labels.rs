//! Label sets: a folder of per-sequence label files with what the trainer must know about each label's
//! heading.
//!
//! ```text
//! DIR/label_02/SSSS.txt   KITTI tracking label lines (2D-only objects carry KITTI's unknown 3D fields)
//! DIR/heading/SSSS.json   HeadingFile: the track ids whose 3D heading is known only modulo π
//! ```
//! Every stage that writes labels (`gba`, `lba`, `retrain`) writes a label set, and the detector trains on one
//! through [`read_label_set`]. A missing heading file means every heading is known (ground truth).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use ba2det_data::io::{read_json, write_json_atomic};
use ba2det_data::kitti::TrackedObject;
use ba2det_data::kitti::tracking::{read_tracking_labels, write_tracking_labels};
use serde::{Deserialize, Serialize};

use crate::PipelineError;

/// Which labels of a sequence have a heading known only modulo π (static objects fitted from a point cloud).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct HeadingFile {
    /// Sequence name.
    pub sequence: String,
    /// Track ids whose 3D labels have their yaw known only modulo π.
    pub modulo_pi_tracks: BTreeSet<i64>,
}

impl HeadingFile {
    /// Whether the label of `track_id` has its heading known only modulo π.
    pub fn is_modulo_pi(&self, track_id: i64) -> bool {
        self.modulo_pi_tracks.contains(&track_id)
    }
}

/// `DIR/label_02/SSSS.txt`.
pub fn label_file(dir: &Path, sequence: &str) -> PathBuf {
    dir.join("label_02").join(format!("{sequence}.txt"))
}

/// `DIR/provenance/SSSS.json`: where each label line came from (written beside the labels by the stages).
pub fn provenance_file(dir: &Path, sequence: &str) -> PathBuf {
    dir.join("provenance").join(format!("{sequence}.json"))
}

/// `DIR/heading/SSSS.json`.
pub fn heading_file(dir: &Path, sequence: &str) -> PathBuf {
    dir.join("heading").join(format!("{sequence}.json"))
}

/// Writes one sequence of a label set (each file atomically).
///
/// # Errors
/// [`PipelineError::Dataset`] naming the file that could not be written.
pub fn write_label_set(
    dir: &Path,
    sequence: &str,
    labels: &[TrackedObject],
    modulo_pi_tracks: &BTreeSet<i64>,
) -> Result<(), PipelineError> {
    write_tracking_labels(&label_file(dir, sequence), labels)?;
    write_json_atomic(
        &heading_file(dir, sequence),
        &HeadingFile {
            sequence: sequence.to_string(),
            modulo_pi_tracks: modulo_pi_tracks.clone(),
        },
    )?;
    Ok(())
}

/// Whether `dir` holds labels for `sequence`.
pub fn has_label_set(dir: &Path, sequence: &str) -> bool {
    label_file(dir, sequence).is_file()
}

/// Reads one sequence of a label set; without a heading file every heading counts as known.
///
/// # Errors
/// [`PipelineError::Dataset`] naming the file and line of a malformed label or a malformed heading file.
pub fn read_label_set(
    dir: &Path,
    sequence: &str,
) -> Result<(Vec<TrackedObject>, HeadingFile), PipelineError> {
    let labels = read_tracking_labels(&label_file(dir, sequence))?;
    let heading_path = heading_file(dir, sequence);
    let heading = if heading_path.is_file() {
        read_json(&heading_path)?
    } else {
        HeadingFile {
            sequence: sequence.to_string(),
            modulo_pi_tracks: BTreeSet::new(),
        }
    };
    Ok((labels, heading))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_data::kitti::KittiObject;

    fn label(frame: u32, track_id: i64) -> TrackedObject {
        let line = "Car 0.00 0 -1.57 599.41 156.40 629.75 189.25 2.85 2.63 12.34 0.47 1.49 69.44 -1.56";
        TrackedObject {
            frame,
            track_id,
            object: KittiObject::parse_object_line(line, Path::new("test"), 1).unwrap(),
        }
    }

    #[test]
    fn a_label_set_round_trips_with_its_heading_file() {
        let dir = tempfile::tempdir().unwrap();
        let labels = vec![label(0, 3), label(1, 3), label(1, 5)];
        let modulo_pi: BTreeSet<i64> = [3].into_iter().collect();
        write_label_set(dir.path(), "0007", &labels, &modulo_pi).unwrap();
        assert!(has_label_set(dir.path(), "0007"));
        let (read, heading) = read_label_set(dir.path(), "0007").unwrap();
        assert_eq!(read.len(), 3);
        assert_eq!(read[2].track_id, 5);
        assert!(heading.is_modulo_pi(3) && !heading.is_modulo_pi(5));
    }

    #[test]
    fn without_a_heading_file_every_heading_is_known() {
        let dir = tempfile::tempdir().unwrap();
        write_tracking_labels(&label_file(dir.path(), "0001"), &[label(0, 1)]).unwrap();
        let (_, heading) = read_label_set(dir.path(), "0001").unwrap();
        assert!(heading.modulo_pi_tracks.is_empty());
    }
}
