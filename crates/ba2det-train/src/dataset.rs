//! Training items from the KITTI tracking layout: one item per frame, holding the image path, the camera and
//! the label lines. Images are not read here; the [`crate::batcher`] decodes them.

use std::path::PathBuf;

use ba2det_data::kitti::{KittiObject, TrackingDataset};
use ba2det_geom::PinholeCamera;

use crate::TrainError;

/// One frame with its labels, as stored on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionItem {
    /// Sequence name.
    pub sequence: String,
    /// Frame index.
    pub frame: u32,
    /// The image file.
    pub image_path: PathBuf,
    /// The camera of the full-size image.
    pub camera: PinholeCamera,
    /// The labels of the frame (every class, `DontCare` included).
    pub objects: Vec<KittiObject>,
}

/// The frames of some sequences of a KITTI tracking folder.
#[derive(Debug, Clone, Default)]
pub struct DetectionDataset {
    items: Vec<DetectionItem>,
}

impl DetectionDataset {
    /// Collects every `frame_step`-th frame of `sequences`.
    ///
    /// With `skip_bad`, a sequence whose files cannot be read is skipped with a warning; otherwise the first
    /// such error stops, naming the file.
    ///
    /// # Errors
    /// The dataset's error naming the file (calibration, labels, image folder).
    pub fn from_tracking(
        dataset: &TrackingDataset,
        sequences: &[String],
        frame_step: usize,
        skip_bad: bool,
    ) -> Result<Self, TrainError> {
        let mut items = Vec::new();
        for name in sequences {
            let sequence = match dataset.load_sequence(name) {
                Ok(s) => s,
                Err(e) if skip_bad => {
                    tracing::warn!("skipping sequence {name}: {e}");
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            for frame in sequence.frames.iter().step_by(frame_step.max(1)) {
                items.push(DetectionItem {
                    sequence: sequence.name.clone(),
                    frame: frame.index,
                    image_path: frame.image_path.clone(),
                    camera: sequence.camera,
                    objects: sequence
                        .labels_in_frame(frame.index)
                        .into_iter()
                        .map(|t| t.object.clone())
                        .collect(),
                });
            }
        }
        Ok(Self { items })
    }

    /// Builds a dataset from items.
    pub fn from_items(items: Vec<DetectionItem>) -> Self {
        Self { items }
    }

    /// The items.
    pub fn items(&self) -> &[DetectionItem] {
        &self.items
    }
}

impl burn::data::dataset::Dataset<DetectionItem, TrainError> for DetectionDataset {
    fn get(&self, index: usize) -> Result<DetectionItem, TrainError> {
        self.items
            .get(index)
            .cloned()
            .ok_or_else(|| TrainError::Selection(format!("item {index} of {} requested", self.items.len())))
    }

    fn len(&self) -> usize {
        self.items.len()
    }
}

/// Splits the dataset's sequences into training and validation names as [`crate::DataConfig`] says.
///
/// # Errors
/// [`TrainError::Selection`] when a named sequence does not exist or the training split is empty.
pub fn split_sequences(
    available: &[String],
    train: &[String],
    val: &[String],
) -> Result<(Vec<String>, Vec<String>), TrainError> {
    for name in train.iter().chain(val) {
        if !available.contains(name) {
            return Err(TrainError::Selection(format!(
                "no sequence {name:?}; the dataset has {available:?}"
            )));
        }
    }
    let val: Vec<String> = if val.is_empty() && available.len() >= 2 && train.is_empty() {
        available.last().cloned().into_iter().collect()
    } else {
        val.to_vec()
    };
    let train: Vec<String> = if train.is_empty() {
        available.iter().filter(|n| !val.contains(n)).cloned().collect()
    } else {
        train.to_vec()
    };
    if train.is_empty() {
        return Err(TrainError::Selection(format!(
            "no training sequence among {available:?}"
        )));
    }
    Ok((train, val))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn by_default_the_last_sequence_is_held_out() {
        let (t, v) = split_sequences(&names(&["0000", "0001", "0002"]), &[], &[]).unwrap();
        assert_eq!(t, names(&["0000", "0001"]));
        assert_eq!(v, names(&["0002"]));
    }

    #[test]
    fn an_unknown_sequence_is_named() {
        let err = split_sequences(&names(&["0000"]), &names(&["0009"]), &[]).unwrap_err();
        assert!(err.to_string().contains("0009"), "{err}");
    }
}
