//! The `lba` stage's detector (LBA-Learner): trained on the GBA labels into `RUN/lba/detector`, or reused
//! when its config and the fingerprint of the labels it trained on are unchanged.

use std::path::Path;

use ba2det_data::io::read_json;
use ba2det_data::kitti::TrackingDataset;
use ba2det_pipeline::labels::heading_file;
use burn::prelude::Device;

use crate::stages::fingerprint::{CODE_VERSION, FINGERPRINT_FILE, Fingerprint, record, recorded};
use crate::stages::{RunLayout, StageOptions};
use crate::training::{
    FINAL_MODEL_DIR, LabelSource, RUN_CONFIG_FILE, SUMMARY_FILE, TrainOptions, train_detector,
};
use crate::{TrainError, TrainSummary, TrainingConfig};

/// The fingerprint of what the detector trains on but its config: the code version (`version`,
/// [`CODE_VERSION`] but in tests) and, per training sequence in name order, the bytes of its GBA label file and
/// heading file in `RUN/pseudo` and of its frames in `data`. The config is compared on its own (a changed config
/// may resume the old checkpoints; changed labels, images or code may not).
///
/// # Errors
/// [`TrainError::Io`] naming a file that exists but cannot be read; dataset errors naming a sequence whose
/// frames cannot be listed.
pub(super) fn detector_inputs(
    version: &str,
    dataset: &TrackingDataset,
    gba_dir: &Path,
    train_names: &[String],
) -> Result<String, TrainError> {
    let mut names: Vec<&String> = train_names.iter().collect();
    names.sort_unstable();
    let mut fingerprint = Fingerprint::new();
    fingerprint.bytes(version.as_bytes());
    for name in names {
        fingerprint
            .bytes(name.as_bytes())
            .file(&RunLayout::label_file(gba_dir, name))?
            .file(&heading_file(gba_dir, name))?;
        for frame in dataset.load_sequence(name)?.frames {
            fingerprint.file(&frame.image_path)?;
        }
    }
    Ok(fingerprint.hex())
}

/// Trains (or reuses) the detector on the GBA labels; returns its summary and whether it was reused.
///
/// A finished detector is reused when its config is `detector_config` and it was trained on the same labels,
/// frames and code (the fingerprint in `RUN/lba/detector/inputs.fingerprint`). Otherwise it trains, resuming
/// the checkpoints there only when those are the same.
pub(super) fn detector_on_gba_labels(
    layout: &RunLayout,
    dataset: &TrackingDataset,
    detector_config: &TrainingConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<(TrainSummary, bool), TrainError> {
    detector_on(
        &layout.lba_detector(),
        &LabelSource::LabelSet(layout.gba_labels()),
        dataset,
        detector_config,
        device,
        options,
    )
}

/// Trains (or reuses) a detector in `dir` on `labels` (the training sequences of `detector_config`); returns its
/// summary and whether it was reused: as [`detector_on_gba_labels`], with the fingerprint over the label files
/// of `labels` (a label set's, or the dataset's own `label_02`).
///
/// # Errors
/// As [`detector_inputs`] and [`train_detector`]; [`TrainError::Io`] when the old summary cannot be removed.
pub(crate) fn detector_on(
    dir: &Path,
    labels: &LabelSource,
    dataset: &TrackingDataset,
    detector_config: &TrainingConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<(TrainSummary, bool), TrainError> {
    let summary_path = dir.join(SUMMARY_FILE);
    let fingerprint_file = dir.join(FINGERPRINT_FILE);
    let label_dir = match labels {
        LabelSource::GroundTruth => dataset.root(),
        LabelSource::LabelSet(d) => d.as_path(),
    };
    let inputs = detector_inputs(
        CODE_VERSION,
        dataset,
        label_dir,
        &detector_config.data.train_sequences,
    )?;
    let same_inputs = recorded(&fingerprint_file).as_deref() == Some(inputs.as_str());
    let finished = !options.fresh
        && same_inputs
        && summary_path.is_file()
        && dir.join(FINAL_MODEL_DIR).is_dir()
        && TrainingConfig::from_toml_file(&dir.join(RUN_CONFIG_FILE)).is_ok_and(|c| &c == detector_config);
    if finished {
        tracing::info!("reusing the finished detector in {}", dir.display());
        return Ok((read_json(&summary_path)?, true));
    }
    // The summary marks a finished detector: removed before the new fingerprint is recorded, so that a killed
    // run never pairs the old weights with the new labels.
    if summary_path.is_file() {
        std::fs::remove_file(&summary_path).map_err(|e| TrainError::io("removing", &summary_path, e))?;
    }
    record(&fingerprint_file, &inputs)?;
    let train_options = TrainOptions {
        resume: !options.fresh && same_inputs,
        skip_bad: options.skip_bad,
        progress: options.progress,
    };
    let summary = train_detector(
        dir,
        dataset.root(),
        labels,
        detector_config,
        device,
        &train_options,
    )?;
    Ok((summary, false))
}
