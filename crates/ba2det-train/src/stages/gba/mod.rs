//! The `gba` stage: reconstruction (cached per sequence), DoubleClustering, box fitting, GBA-Learner training
//! and completion → `RUN/pseudo` (issue 7).
//!
//! ```text
//! training sequences ─┬ gt_fraction's share ─ 3D ground truth ───────────────────────────────┐
//!                     └ the rest ─ SfM (RUN/reconstruction/SSSS, cached) ─ clustering + box fit ┤
//!                                          │                  └▶ RUN/pseudo-boxfit (ablation)  │
//!       complete objects of a class ─ degraded copies ─ train its G_θ (RUN/gba/learners/CLASS, cached) │
//!       incomplete objects of the class ─ its G_θ ─ confident boxes ───────────────────────────▶ RUN/pseudo
//! ```
//! No 3D ground truth is read for the pseudo-labelled sequences (it is drawn in the pictures only). Moving
//! objects and objects without a usable cluster stay 2D-only. With fewer complete objects than
//! [`GbaConfig::min_complete_objects`] a class's learner is not trained and its objects get the box-fit
//! labels. One G_θ per class of [`GbaConfig::classes`]; a checkpoint in `RUN/gba/learners/CLASS` is reused only
//! while the fingerprint of its inputs (config, reconstructions, box-fit labels, as 64-bit FNV-1a) is the one
//! recorded with it.
//!
//! Split into the config section (`config.rs`), the reconstruction step (`reconstruction.rs`), the box-fit step
//! (`sequence.rs`), the object evidence and its encoding ([`evidence`]), the training samples ([`occlusion`]),
//! the learner's training and prediction ([`learner`]), training or reusing it (`cache.rs`), the size priors
//! estimated from complete objects for the classes that ask for it (`priors.rs`, before pass 1), the completion
//! step (`completion.rs`), the label sets written ([`output`]), what the stage reports (`summary.rs`) and the
//! driver [`run_gba`] (this file).

mod cache;
mod completion;
mod config;
pub mod evidence;
pub mod funnel;
pub mod learner;
pub mod occlusion;
pub mod output;
mod priors;
mod reconstruction;
mod sequence;
mod summary;

use std::path::Path;
use std::time::Instant;

use ba2det_data::io::{write_atomic, write_json_atomic};
use ba2det_data::kitti::TrackingDataset;
use ba2det_data::kitti::dataset::Sequence;
use ba2det_pipeline::pseudo::{frame_labels, pseudo_label};
use burn::prelude::Device;

use self::cache::trained_or_cached_learners;
use self::output::{
    ProvenanceCounts, write_boxfit_set, write_final_set, write_ground_truth_set, write_two_d_set,
};
use self::reconstruction::reconstruction;
use self::sequence::fitted_tracks;
use super::split::{detector_split, gt_sequences};
use super::{Ba2detConfig, RunLayout, StageOptions};
use crate::TrainError;

pub use self::completion::{complete_sequence, with_contacts};
pub use self::config::{GbaConfig, GbaMode};
pub use self::learner::ClassLearner;
pub use self::priors::PRIORS_FILE;
pub use self::sequence::{LabelledSequence, complete_objects};
pub use self::summary::{GbaSummary, GbaTimings, LearnerStatus, LearnerSummary};

/// File of a learner's training report inside `RUN/gba/learners/CLASS`.
pub const TRAINING_FILE: &str = "training.json";
/// File of the stage's metrics inside `RUN/gba`.
pub const METRICS_FILE: &str = "metrics.json";
/// File of the label funnel inside `RUN/gba` (datasets with 3D ground truth: [`funnel`]).
pub const FUNNEL_FILE: &str = "funnel.json";

/// Runs the `gba` stage on the training sequences of `data` into `run` (see the module docs).
///
/// # Errors
/// Dataset errors naming the file (a bad sequence is skipped with a warning under `options.skip_bad`);
/// [`TrainError::Selection`] for an empty training split; [`TrainError::Io`] or [`TrainError::Dataset`] when the
/// run folder cannot be written; [`TrainError::Pipeline`] when reconstruction or box fitting fails; [`TrainError::Model`] for checkpoint failures; [`TrainError::NonFiniteLoss`] when G_θ diverges.
pub fn run_gba(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<GbaSummary, TrainError> {
    let start = Instant::now();
    let layout = RunLayout::new(run);
    std::fs::create_dir_all(layout.gba_dir()).map_err(|e| TrainError::io("creating", layout.gba_dir(), e))?;
    // What a killed run left half-written (its finished artefacts are reused under their fingerprints).
    ba2det_data::io::remove_stale_temp_files(run)?;
    let dataset = TrackingDataset::open(data)?;
    let (train, _) = detector_split(&dataset.sequence_names(), &config.detector)?;
    let gt = gt_sequences(&train, config.gt_fraction);

    // Pass 0: size priors estimated from complete objects, for the classes that ask for it.
    let t = Instant::now();
    let pseudo_labelled: Vec<String> = train.iter().filter(|n| !gt.contains(*n)).cloned().collect();
    let estimated =
        priors::with_estimated_priors(&layout, data, &dataset, &pseudo_labelled, config, options)?;
    let (config, prior_estimates) = match &estimated {
        Some((resolved, estimates)) => (resolved, estimates.clone()),
        None => (config, Vec::new()),
    };
    let prior_estimate_s = t.elapsed().as_secs_f64();
    let toml = config.to_toml().map_err(|reason| TrainError::Config {
        path: layout.config_file(),
        reason,
    })?;
    write_atomic(&layout.config_file(), toml.as_bytes())?;
    let write_incomplete = config.pseudo.incomplete == ba2det_pipeline::pseudo::IncompletePolicy::FittedBox;
    let mut timings = GbaTimings {
        prior_estimate_s,
        ..GbaTimings::default()
    };
    let mut summary = GbaSummary {
        sequences: Vec::new(),
        gt_sequences: Vec::new(),
        cached_reconstructions: Vec::new(),
        skipped: Vec::new(),
        boxfit_counts: ProvenanceCounts::default(),
        final_counts: ProvenanceCounts::default(),
        labels_3d: (0, 0),
        learners: Vec::new(),
        completion: (0, 0),
        timings,
        labels: layout.gba_labels(),
        funnel: None,
        priors: prior_estimates,
    };

    // Pass 1: ground truth, or reconstruction + clustering + box fit, per sequence.
    let mut labelled: Vec<LabelledSequence> = Vec::new();
    let mut metas = Vec::new();
    for name in &train {
        let sequence: Sequence = match dataset.load_sequence(name) {
            Ok(s) => s,
            Err(e) if options.skip_bad => {
                tracing::warn!("skipping sequence {name}: {e}");
                summary.skipped.push((name.clone(), e.to_string()));
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        summary.sequences.push(name.clone());
        let frames = frame_labels(&sequence);
        if gt.contains(name) {
            let counts = write_ground_truth_set(&layout, name, &sequence.labels)?;
            summary.gt_sequences.push(name.clone());
            summary.boxfit_counts += counts;
            summary.final_counts += counts;
            continue;
        }
        let t = Instant::now();
        let (recon, cached) = match reconstruction(&layout, data, name, config, options) {
            Ok(r) => r,
            Err(e) if options.skip_bad => {
                tracing::warn!("sequence {name} not reconstructed: {e}");
                (Err(e.to_string()), false)
            }
            Err(e) => return Err(e),
        };
        timings.reconstruction_s += if cached { 0.0 } else { t.elapsed().as_secs_f64() };
        if cached {
            summary.cached_reconstructions.push(name.clone());
        }
        let reconstruction = match recon {
            Ok(r) => r,
            Err(reason) => {
                tracing::warn!("sequence {name}: no reconstruction ({reason}); its labels are 2D-only");
                let counts = write_two_d_set(&layout, name, &frames)?;
                summary.boxfit_counts += counts;
                summary.final_counts += counts;
                summary.skipped.push((name.clone(), reason));
                continue;
            }
        };
        let t = Instant::now();
        let result = pseudo_label(name, &reconstruction, &frames, &config.pseudo)?;
        timings.pseudo_s += t.elapsed().as_secs_f64();
        let modulo_pi = fitted_tracks(&result, write_incomplete);
        write_boxfit_set(&layout, &reconstruction, &result, &frames, &modulo_pi)?;
        summary.boxfit_counts += ProvenanceCounts::of(&result.provenance.objects);
        metas.push(sequence.meta.clone());
        labelled.push(LabelledSequence {
            name: name.clone(),
            frames,
            reconstruction,
            result,
        });
    }

    // Pass 2: one learner per class, trained on that class's complete objects of every sequence (or loaded
    // from the run).
    let t = Instant::now();
    let learners = trained_or_cached_learners(&layout, &labelled, config, device, options, &mut summary)?;
    timings.training_s = t.elapsed().as_secs_f64();

    // Pass 3: completion and the final label set.
    let t = Instant::now();
    let mut funnel = funnel::FunnelReport::default();
    let funnel_classes: Vec<&str> = config.pseudo.boxfit.priors.keys().map(String::as_str).collect();
    for (sequence, meta) in labelled.iter().zip(&metas) {
        let mut learned = vec![None; sequence.result.provenance.objects.len()];
        for learner in &learners {
            let (of_class, asked) =
                complete_sequence(sequence, learner, &config.gba, &config.pseudo.boxfit, device)?;
            let confident = of_class.iter().flatten().count();
            if let Some(s) = summary.learners.iter_mut().find(|s| s.class == learner.class) {
                s.completion.0 += asked;
                s.completion.1 += confident;
            }
            summary.completion.0 += asked;
            summary.completion.1 += confident;
            // Each learner asks only for the objects of its class, so their boxes never meet.
            for (slot, l) in learned.iter_mut().zip(of_class) {
                if l.is_some() {
                    *slot = l;
                }
            }
        }
        let learned = with_contacts(sequence, learned, &config.pseudo);
        let (counts, result) = write_final_set(&layout, sequence, &learned, write_incomplete)?;
        summary.final_counts += counts;
        if let Some(f) =
            funnel::sequence_funnel(sequence, &result, meta.as_ref(), funnel_classes.iter().copied())
        {
            funnel.add(&sequence.name, f);
        }
    }
    if !funnel.sequences.is_empty() {
        write_json_atomic(&layout.gba_dir().join(FUNNEL_FILE), &funnel)?;
        summary.funnel = Some(funnel);
    }
    timings.completion_s = t.elapsed().as_secs_f64();
    summary.labels_3d = output::count_3d_lines(&layout, &summary.sequences)?;
    timings.total_s = start.elapsed().as_secs_f64();
    summary.timings = timings;
    write_json_atomic(&layout.gba_dir().join(METRICS_FILE), &summary)?;
    Ok(summary)
}

/// One sequence's reconstruction, computed or cached in `RUN/reconstruction/SSSS` as pass 1 does it: the work
/// of `--stage gba --shard I/N` ([`super::shard`]).
pub(crate) fn shard_reconstruction(
    layout: &RunLayout,
    data: &Path,
    name: &str,
    config: &Ba2detConfig,
    options: &StageOptions,
) -> Result<(Result<ba2det_geom::Reconstruction, String>, bool), TrainError> {
    reconstruction(layout, data, name, config, options)
}

#[cfg(test)]
mod tests;
