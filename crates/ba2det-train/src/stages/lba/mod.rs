//! The `lba` stage: the detector (LBA-Learner) trained on the GBA labels, then 3D tracking and object-centric
//! local BA over its detections → labels for the moving objects the global reconstruction left 2D-only.
//!
//! ```text
//! RUN/pseudo (GBA labels) ──▶ train_detector ──▶ RUN/lba/detector      (summary.json marks it finished)
//!   every training video without 3D GT:
//!     relabel::detect_sequence ──▶ lba::refine_sequence (world-frame tracker, KLT keypoints, local BA,
//!                                  2D gating onto the given 2D boxes)
//!       ──▶ lba::merge_labels(FillMissing) with RUN/pseudo ──▶ RUN/pseudo-lba        (label set, and
//!                                                              provenance/SSSS.json: LbaSequenceProvenance)
//!                                                              RUN/lba/sequences/SSSS.json (per video)
//!   GT videos (semi-supervised mode) are copied unchanged.
//! RUN/lba/metrics.json: the LbaSummary
//! ```
//!
//! Ego poses come from the run's reconstruction (`RUN/reconstruction/SSSS/reconstruction.json`), else from the
//! dataset ([`super::poses::ego_poses`]). A killed run resumes: a finished detector is reused when its
//! resolved config equals the run's and it was trained on the same GBA labels, frames and code version (a
//! fingerprint of their bytes, `RUN/lba/detector/inputs.fingerprint`); under a changed config training resumes
//! from its last checkpoint, under changed labels, frames or code it starts over. A video whose labels exist is not refined again while the detector is
//! reused (`fresh` recomputes everything).
//!
//! When the dataset has 3D ground truth with motion flags (`meta/`), each video also reports the recall of the
//! moving cars at BEV IoU 0.5 of the GBA labels, of the raw detections gated onto the 2D boxes, of the
//! tracked + locally adjusted labels and of the merged labels.
//!
//! Split into its config section (`config.rs`), the detector's training or reuse (`detector.rs`), the
//! provenance of the merged labels (`provenance.rs`), what it reports (`summary.rs`) and the driver [`run_lba`]
//! (this file); the moving-car recall is scored by [`ba2det_eval::labels`].

mod config;
pub(crate) mod detector;
mod provenance;
mod summary;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Instant;

use ba2det_data::io::{read_json, write_json_atomic};
use ba2det_data::kitti::{ObjectClass, TrackedObject, TrackingDataset};
use ba2det_eval::labels::{moving_ground_truth, moving_recall};
use ba2det_pipeline::labels::has_label_set;
use ba2det_pipeline::lba::{gate_detections, merge_labels, refine_sequence};
use burn::prelude::Device;

use self::detector::detector_on_gba_labels;
use self::provenance::lba_provenance;
use super::labels::{labels_done, read_labels, write_labels};
use super::poses::ego_poses;
use super::split::{detector_split, gt_sequences};
use super::{Ba2detConfig, RunLayout, StageOptions};
use crate::relabel::detect_sequence;
use crate::training::FINAL_MODEL_DIR;
use crate::{Predictor, TrainError};

pub use self::config::LbaStageConfig;
pub use self::provenance::{LbaLineSource, LbaSequenceProvenance, LbaSourceCounts, LbaTrackProvenance};
pub use self::summary::{LbaSequenceMetrics, LbaSummary, MovingRecall};
pub use ba2det_eval::labels::{RECALL_BEV_IOU, RecallCount};

/// The stage's summary inside the run folder: `RUN/lba/metrics.json`.
pub const LBA_METRICS_FILE: &str = "metrics.json";
/// Per-video results: `RUN/lba/sequences/SSSS.json`.
pub const LBA_SEQUENCES_DIR: &str = "sequences";

fn count_3d(labels: &[TrackedObject]) -> usize {
    labels.iter().filter(|l| l.object.has_3d()).count()
}

/// Runs the `lba` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// [`TrainError::Selection`] when the GBA labels of a training sequence are missing (run the `gba` stage
/// first); dataset, label, image and training errors naming the file; [`TrainError::MissingPoses`] when a video
/// has neither a reconstruction nor dataset poses; [`TrainError::Refine`] when its refinement fails.
pub fn run_lba(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<LbaSummary, TrainError> {
    let start = Instant::now();
    let layout = RunLayout::new(run);
    // What a killed run left half-written (its finished artefacts are reused below).
    ba2det_data::io::remove_stale_temp_files(run)?;
    let dataset = TrackingDataset::open(data)?;
    let (train_names, detector_config) = detector_split(&dataset.sequence_names(), &config.detector)?;
    let gba_dir = layout.gba_labels();
    let missing: Vec<&String> = train_names
        .iter()
        .filter(|n| !has_label_set(&gba_dir, n))
        .collect();
    if !missing.is_empty() {
        return Err(TrainError::Selection(format!(
            "the lba stage needs the GBA labels of {missing:?} in {} (run the gba stage first)",
            gba_dir.display()
        )));
    }
    let gt_names = gt_sequences(&train_names, config.gt_fraction);

    let (training, detector_reused) =
        detector_on_gba_labels(&layout, &dataset, &detector_config, device, options)?;
    let weights = layout.lba_detector().join(FINAL_MODEL_DIR);
    let predictor = Predictor::load(&weights, device)?;
    let out_dir = layout.lba_labels();
    let stage_dir = run.join("lba");
    let lba = &config.lba;
    // The detector's classes, for the moving-object recall (names the config check accepted).
    let classes: Vec<ObjectClass> = detector_config
        .model
        .classes
        .iter()
        .filter_map(|c| ObjectClass::parse(&c.name))
        .collect();

    let mut summary = LbaSummary {
        detector: weights,
        detector_reused,
        training: Some(training),
        labels: out_dir.clone(),
        ..LbaSummary::default()
    };
    for name in &train_names {
        let metrics_path = stage_dir.join(LBA_SEQUENCES_DIR).join(format!("{name}.json"));
        let provenance_path = RunLayout::provenance_file(&out_dir, name);
        if detector_reused
            && !options.fresh
            && labels_done(&out_dir, name)
            && provenance_path.is_file()
            && metrics_path.is_file()
        {
            summary.sequences.push(read_json(&metrics_path)?);
            summary.sequences_reused += 1;
            continue;
        }
        let seq_start = Instant::now();
        let (base, base_modulo_pi) = read_labels(&gba_dir, name)?;
        let sequence = dataset.load_sequence(name)?;
        let mut metrics = LbaSequenceMetrics {
            sequence: name.clone(),
            ground_truth: gt_names.contains(name),
            frames: sequence.frames.len(),
            labels: base.len(),
            gba_3d: count_3d(&base),
            merged_3d: 0,
            merged_modulo_pi_tracks: 0,
            kept_detections: 0,
            tracks: 0,
            refined_tracks: 0,
            moving_tracks: 0,
            moving_recall_by_class: BTreeMap::new(),
            seconds: 0.0,
        };
        let (labels, modulo_pi, tracked_modulo_pi) = if metrics.ground_truth {
            (base.clone(), base_modulo_pi.clone(), BTreeSet::new())
        } else {
            let poses = ego_poses(&layout, &sequence)?;
            if options.progress {
                eprintln!("lba: detecting, tracking and refining sequence {name}");
            }
            let detections = detect_sequence(
                &predictor,
                &sequence,
                &lba.decode,
                lba.batch_size,
                options.progress,
            )?;
            let refined = refine_sequence(&sequence, &poses, &detections, &lba.refine, options.progress)
                .map_err(|source| TrainError::Refine {
                    sequence: name.clone(),
                    source: Box::new(source),
                })?;
            let (labels, modulo_pi) = merge_labels(&base, &base_modulo_pi, &refined, lba.merge);
            metrics.kept_detections = refined.kept_detections;
            metrics.tracks = refined.tracks.len();
            metrics.refined_tracks = refined.tracks.iter().filter(|t| t.refined).count();
            metrics.moving_tracks = refined.tracks.iter().filter(|t| t.refined && t.moving).count();
            // Scored against the 3D ground truth where the dataset has it (the gating only for that).
            let truths: Vec<(&ObjectClass, _)> = classes
                .iter()
                .filter_map(|class| moving_ground_truth(&sequence, class).map(|gt| (class, gt)))
                .collect();
            let gated = if truths.is_empty() {
                Vec::new()
            } else {
                gate_detections(&sequence, &detections, &lba.refine).0
            };
            for (class, gt) in truths {
                let recall = MovingRecall {
                    gba: moving_recall(&gt, name, &base, class),
                    detections: moving_recall(&gt, name, &gated, class),
                    refined: moving_recall(&gt, name, &refined.labels, class),
                    merged: moving_recall(&gt, name, &labels, class),
                };
                metrics
                    .moving_recall_by_class
                    .insert(class.as_str().to_string(), recall);
            }
            (labels, modulo_pi, refined.modulo_pi_tracks)
        };
        let provenance = lba_provenance(
            name,
            &base,
            &labels,
            &modulo_pi,
            &tracked_modulo_pi,
            metrics.ground_truth,
            lba.merge,
        );
        metrics.merged_3d = count_3d(&labels);
        metrics.merged_modulo_pi_tracks = modulo_pi.len();
        metrics.seconds = seq_start.elapsed().as_secs_f64();
        write_labels(&out_dir, name, &labels, &modulo_pi)?;
        write_json_atomic(&provenance_path, &provenance)?;
        write_json_atomic(&metrics_path, &metrics)?;
        summary.sequences.push(metrics);
    }
    for s in &summary.sequences {
        for (class, r) in &s.moving_recall_by_class {
            summary
                .moving_recall_by_class
                .entry(class.clone())
                .or_default()
                .add(r);
        }
    }
    summary.seconds = start.elapsed().as_secs_f64();
    write_json_atomic(&stage_dir.join(LBA_METRICS_FILE), &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests;
