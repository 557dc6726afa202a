//! Training G_θ, or reusing the one in `RUN/gba`: a checkpoint there is reused only while the fingerprint of
//! what it was trained on (the `gba` and `pseudo` config sections, the reconstructions and box-fit labels) is
//! the one recorded with it.

use ba2det_data::io::{read_json, write_json_atomic};
use ba2det_model::{GbaLearner, GbaLearnerConfig, load_gba_checkpoint, save_gba_checkpoint};
use burn::prelude::Device;

use super::learner::train_learner;
use super::sequence::{LabelledSequence, complete_objects};
use super::{GbaMode, GbaSummary, LearnerStatus, TRAINING_FILE};
use crate::TrainError;
use crate::stages::fingerprint::{CODE_VERSION, FINGERPRINT_FILE, Fingerprint, forget, record, recorded};
use crate::stages::{Ba2detConfig, RunLayout, StageOptions};

/// The fingerprint of what G_θ trains on: the code version (`version`, [`CODE_VERSION`] but in tests), the
/// `gba` and `pseudo` config sections and, per pseudo-labelled sequence (`names`) in name order, its reconstruction
/// (`RUN/reconstruction/SSSS/reconstruction.json`) and its box-fit labels and provenance (`RUN/pseudo-boxfit`),
/// from which the complete objects are drawn. A cached G_θ is reused only under the same fingerprint, so another
/// release, a changed setting, or recomputed reconstructions or box fits retrain it.
///
/// # Errors
/// [`TrainError::Io`] naming a file that exists but cannot be read.
pub(super) fn learner_inputs(
    version: &str,
    layout: &RunLayout,
    mut names: Vec<&str>,
    config: &Ba2detConfig,
) -> Result<String, TrainError> {
    let mut fingerprint = Fingerprint::new();
    fingerprint
        .bytes(version.as_bytes())
        .json(&config.gba)?
        .json(&config.pseudo)?;
    names.sort_unstable();
    let boxfit = layout.boxfit_labels();
    for name in names {
        fingerprint
            .bytes(name.as_bytes())
            .file(&layout.reconstruction_file(name))?
            .file(&RunLayout::label_file(&boxfit, name))?
            .file(&RunLayout::provenance_file(&boxfit, name))?;
    }
    Ok(fingerprint.hex())
}

/// Pass 2 of the stage: G_θ trained on the complete objects of every sequence, or loaded from `RUN/gba` when
/// its inputs are unchanged; `None` with [`GbaMode::BoxFitOnly`], without a size prior for the learner's class
/// or with too few complete objects. Records what became of it in `summary`.
///
/// # Errors
/// [`TrainError::Io`] for a fingerprint that cannot be read or removed; [`TrainError::Model`] for checkpoint
/// failures; [`TrainError::NonFiniteLoss`] when G_θ diverges.
pub(super) fn trained_or_cached_learner(
    layout: &RunLayout,
    labelled: &[LabelledSequence],
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
    summary: &mut GbaSummary,
) -> Result<Option<(GbaLearner, GbaLearnerConfig)>, TrainError> {
    let prior = config.pseudo.boxfit.prior(&config.gba.class).copied();
    let learner: Option<(GbaLearner, GbaLearnerConfig)> = match (config.gba.mode, prior) {
        (GbaMode::BoxFitOnly, _) => None,
        (GbaMode::Learner, None) => {
            summary.learner = LearnerStatus::TooFewCompleteObjects {
                found: 0,
                needed: config.gba.min_complete_objects,
            };
            None
        }
        (GbaMode::Learner, Some(prior)) => {
            let dir = layout.gba_dir();
            let training_file = dir.join(TRAINING_FILE);
            let cached = dir.join(ba2det_model::gba_learner::checkpoint::GBA_CONFIG_FILE);
            let fingerprint_file = dir.join(FINGERPRINT_FILE);
            let names = labelled.iter().map(|s| s.name.as_str()).collect();
            let inputs = learner_inputs(CODE_VERSION, layout, names, config)?;
            if !options.fresh
                && cached.is_file()
                && recorded(&fingerprint_file).as_deref() == Some(inputs.as_str())
            {
                let loaded = load_gba_checkpoint(&dir, device)?;
                summary.learner = LearnerStatus::Cached;
                summary.training = read_json(&training_file).ok();
                Some(loaded)
            } else {
                forget(&fingerprint_file)?;
                let objects = complete_objects(labelled, &config.gba.class);
                if objects.len() < config.gba.min_complete_objects {
                    tracing::warn!(
                        "only {} complete {} objects (< {}): G_θ not trained, labels are box fit only",
                        objects.len(),
                        config.gba.class,
                        config.gba.min_complete_objects
                    );
                    summary.learner = LearnerStatus::TooFewCompleteObjects {
                        found: objects.len(),
                        needed: config.gba.min_complete_objects,
                    };
                    None
                } else {
                    let (model, model_config, report) = train_learner(
                        &objects,
                        &config.gba,
                        &prior,
                        &config.pseudo.boxfit,
                        device,
                        options.progress,
                    )?;
                    save_gba_checkpoint(&dir, &model, &model_config)?;
                    write_json_atomic(&training_file, &report)?;
                    // Last: the fingerprint marks a checkpoint finished on these inputs.
                    record(&fingerprint_file, &inputs)?;
                    summary.learner = LearnerStatus::Trained;
                    summary.training = Some(report);
                    Some((model, model_config))
                }
            }
        }
    };
    Ok(learner)
}
