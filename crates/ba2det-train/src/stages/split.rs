//! Which training videos a stage works on: the train / validation split every stage's detector trains on,
//! and the share of videos whose 3D ground truth is used (semi-supervised mode).

use crate::dataset::split_sequences;
use crate::{TrainError, TrainingConfig};

/// The sequences whose 3D ground truth is used at `gt_fraction`: the first `ceil(F · N)` of `train` in name
/// order.
pub fn gt_sequences(train: &[String], gt_fraction: f64) -> Vec<String> {
    let mut names = train.to_vec();
    names.sort();
    let count = ((gt_fraction.clamp(0.0, 1.0) * names.len() as f64) - 1e-9)
        .ceil()
        .max(0.0) as usize;
    names.truncate(count);
    names
}

/// The training sequences of a stage and the detector training config with that split written out.
///
/// `available` are the dataset's sequence names; `detector.data` picks the training and validation sequences
/// as [`split_sequences`] says. The returned config names both lists explicitly: naming only the training
/// sequences would leave its validation split empty. The `lba` and `retrain` stages both train on this split,
/// so the sequences they pseudo-label are exactly those their detectors train on.
///
/// # Errors
/// [`TrainError::Selection`] when a named sequence does not exist or the training split is empty.
pub(crate) fn detector_split(
    available: &[String],
    detector: &TrainingConfig,
) -> Result<(Vec<String>, TrainingConfig), TrainError> {
    let (train_names, val_names) = split_sequences(
        available,
        &detector.data.train_sequences,
        &detector.data.val_sequences,
    )?;
    let mut config = detector.clone();
    config.data.train_sequences = train_names.clone();
    config.data.val_sequences = val_names;
    Ok((train_names, config))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_gt_fraction_picks_the_first_sequences_rounding_up() {
        let train = names(&["0003", "0001", "0002", "0000"]);
        assert!(gt_sequences(&train, 0.0).is_empty());
        assert_eq!(gt_sequences(&train, 0.1), names(&["0000"]));
        assert_eq!(gt_sequences(&train, 0.5), names(&["0000", "0001"]));
        assert_eq!(
            gt_sequences(&train, 1.0),
            names(&["0000", "0001", "0002", "0003"])
        );
    }

    #[test]
    fn the_detector_split_names_both_the_training_and_the_validation_sequences() {
        let available = names(&["0000", "0001", "0002"]);
        let (train, config) = detector_split(&available, &TrainingConfig::default()).unwrap();
        assert_eq!(train, names(&["0000", "0001"]));
        assert_eq!(config.data.train_sequences, train);
        assert_eq!(config.data.val_sequences, names(&["0002"]));
        let mut unknown = TrainingConfig::default();
        unknown.data.val_sequences = names(&["0009"]);
        let err = detector_split(&available, &unknown).unwrap_err().to_string();
        assert!(err.contains("0009"), "{err}");
    }
}
