//! Reading and writing one sequence of a run's label sets, as the `lba` and `retrain` stages do: the
//! [`ba2det_pipeline::labels`] calls with the errors naming the folder and sequence, and whether a sequence's
//! labels are complete (what lets a killed run resume).

use std::collections::BTreeSet;
use std::path::Path;

use ba2det_data::kitti::TrackedObject;
use ba2det_pipeline::labels::{has_label_set, heading_file, read_label_set, write_label_set};

use crate::TrainError;

/// Whether a sequence's labels are complete in `dir` (the heading file is written after the label file).
pub(crate) fn labels_done(dir: &Path, name: &str) -> bool {
    has_label_set(dir, name) && heading_file(dir, name).is_file()
}

/// The labels of sequence `name` in the label set `dir`, with the track ids whose heading is known only
/// modulo π.
///
/// # Errors
/// [`TrainError::LabelSet`] naming the folder and sequence (and the file) when they cannot be read.
pub(crate) fn read_labels(dir: &Path, name: &str) -> Result<(Vec<TrackedObject>, BTreeSet<i64>), TrainError> {
    read_label_set(dir, name)
        .map(|(labels, heading)| (labels, heading.modulo_pi_tracks))
        .map_err(|source| TrainError::LabelSet {
            action: "reading",
            dir: dir.to_path_buf(),
            sequence: name.to_string(),
            source: Box::new(source),
        })
}

/// Writes the labels of sequence `name` into the label set `dir`.
///
/// # Errors
/// [`TrainError::LabelSet`] naming the folder and sequence (and the file) when they cannot be written.
pub(crate) fn write_labels(
    dir: &Path,
    name: &str,
    labels: &[TrackedObject],
    modulo_pi: &BTreeSet<i64>,
) -> Result<(), TrainError> {
    write_label_set(dir, name, labels, modulo_pi).map_err(|source| TrainError::LabelSet {
        action: "writing",
        dir: dir.to_path_buf(),
        sequence: name.to_string(),
        source: Box::new(source),
    })
}
