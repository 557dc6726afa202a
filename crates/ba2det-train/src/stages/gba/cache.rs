//! Training G_θ, one network per class, or reusing the one in `RUN/gba/learners/CLASS`: a checkpoint there is
//! reused only while the fingerprint of what it was trained on (the `gba` and `pseudo` config sections, the
//! reconstructions and box-fit labels) is the one recorded with it.

use ba2det_data::io::{read_json, write_json_atomic};
use ba2det_model::{load_gba_checkpoint, save_gba_checkpoint};
use burn::prelude::Device;

use super::learner::{ClassLearner, TrainReport, train_learner};
use super::sequence::{LabelledSequence, complete_objects};
use super::summary::LearnerSummary;
use super::{GbaConfig, GbaMode, GbaSummary, LearnerStatus, TRAINING_FILE};
use crate::TrainError;
use crate::stages::fingerprint::{CODE_VERSION, FINGERPRINT_FILE, Fingerprint, forget, record, recorded};
use crate::stages::{Ba2detConfig, RunLayout, StageOptions};

/// The fingerprint of what class `class`'s G_θ trains on: the code version (`version`, [`CODE_VERSION`] but in
/// tests), the `gba` config section as it applies to that class (its other classes left out, so adding a class
/// does not retrain the others), the `pseudo` section and, per pseudo-labelled sequence (`names`) in name order,
/// its reconstruction (`RUN/reconstruction/SSSS/reconstruction.json`) and its box-fit labels and provenance
/// (`RUN/pseudo-boxfit`), from which the complete objects are drawn. A cached G_θ is reused only under the same
/// fingerprint, so another release, a changed setting, or recomputed reconstructions or box fits retrain it.
///
/// # Errors
/// [`TrainError::Io`] naming a file that exists but cannot be read.
pub(super) fn learner_inputs(
    version: &str,
    layout: &RunLayout,
    mut names: Vec<&str>,
    config: &Ba2detConfig,
    class: &str,
) -> Result<String, TrainError> {
    let gba = GbaConfig {
        classes: vec![class.to_string()],
        ..config.gba.clone()
    };
    let mut fingerprint = Fingerprint::new();
    fingerprint
        .bytes(version.as_bytes())
        .json(&gba)?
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

/// Pass 2 of the stage: for each class of [`GbaConfig::classes`], G_θ trained on that class's complete objects
/// of every sequence, or loaded from `RUN/gba/learners/CLASS` when its inputs are unchanged. A class is left out
/// with [`GbaMode::BoxFitOnly`], without a size prior or with too few complete objects. Records what became of
/// each in `summary.learners`.
///
/// # Errors
/// [`TrainError::Io`] for a fingerprint that cannot be read or removed; [`TrainError::Model`] for checkpoint
/// failures; [`TrainError::NonFiniteLoss`] when G_θ diverges.
pub(super) fn trained_or_cached_learners(
    layout: &RunLayout,
    labelled: &[LabelledSequence],
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
    summary: &mut GbaSummary,
) -> Result<Vec<ClassLearner>, TrainError> {
    let mut learners = Vec::new();
    if config.gba.mode == GbaMode::BoxFitOnly {
        return Ok(learners);
    }
    for class in &config.gba.classes {
        let (status, training, learner) =
            trained_or_cached(layout, labelled, config, class, device, options)?;
        summary.learners.push(LearnerSummary {
            class: class.clone(),
            status,
            training,
            completion: (0, 0),
        });
        learners.extend(learner);
    }
    Ok(learners)
}

/// [`trained_or_cached_learners`] for one class: what became of it, its training report, and the network.
fn trained_or_cached(
    layout: &RunLayout,
    labelled: &[LabelledSequence],
    config: &Ba2detConfig,
    class: &str,
    device: &Device,
    options: &StageOptions,
) -> Result<(LearnerStatus, Option<TrainReport>, Option<ClassLearner>), TrainError> {
    let needed = config.gba.min_complete_objects;
    let Some(prior) = config.pseudo.boxfit.prior(class).copied() else {
        return Ok((
            LearnerStatus::TooFewCompleteObjects { found: 0, needed },
            None,
            None,
        ));
    };
    let dir = layout.gba_learner_dir(class);
    let training_file = dir.join(TRAINING_FILE);
    let cached = dir.join(ba2det_model::gba_learner::checkpoint::GBA_CONFIG_FILE);
    let fingerprint_file = dir.join(FINGERPRINT_FILE);
    let names = labelled.iter().map(|s| s.name.as_str()).collect();
    let inputs = learner_inputs(CODE_VERSION, layout, names, config, class)?;
    let learner = |(model, config)| ClassLearner {
        class: class.to_string(),
        model,
        config,
    };
    if !options.fresh && cached.is_file() && recorded(&fingerprint_file).as_deref() == Some(inputs.as_str()) {
        let loaded = load_gba_checkpoint(&dir, device)?;
        return Ok((
            LearnerStatus::Cached,
            read_json(&training_file).ok(),
            Some(learner(loaded)),
        ));
    }
    forget(&fingerprint_file)?;
    let objects = complete_objects(labelled, class);
    if objects.len() < needed {
        tracing::warn!(
            "only {} complete {class} objects (< {needed}): G_θ not trained for {class}, its labels are box fit only",
            objects.len(),
        );
        let status = LearnerStatus::TooFewCompleteObjects {
            found: objects.len(),
            needed,
        };
        return Ok((status, None, None));
    }
    std::fs::create_dir_all(&dir).map_err(|e| TrainError::io("creating", &dir, e))?;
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
    Ok((
        LearnerStatus::Trained,
        Some(report),
        Some(learner((model, model_config))),
    ))
}
