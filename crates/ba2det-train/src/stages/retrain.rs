//! The `retrain` stage: rounds of relabelling the training videos with the detector and retraining it
//! → `RUN/round-N`.
//!
//! ```text
//! round r = 1..=R:
//!   detector of round r−1 (RUN/lba/detector for r = 1)
//!     └▶ every frame of each training video without 3D GT           relabel::detect_sequence
//!          └▶ 3D tracking + object-centric local BA, depth cap,     lba::refine_sequence
//!             gated onto the given 2D boxes (2D IoU)
//!               └▶ fills the lines without a 3D box in the previous   lba::merge_labels(retrain.merge)
//!                  labels (or replaces every 3D box: merge = "replace")
//!                  (RUN/pseudo-lba for r = 1); GT videos copied
//!                    └▶ RUN/round-r/labels ──▶ train_detector ──▶ RUN/round-r/detector
//!                                                                 RUN/round-r/metrics.json (marks the round done)
//! ```
//!
//! Videos whose 3D ground truth is used (semi-supervised mode, [`super::gt_sequences`]) pass through every round
//! unchanged, so `gt_fraction` 0 and 1 take the same path; when no video is left to relabel (`gt_fraction` 1)
//! the round's labels equal the previous ones and the previous detector is copied instead of retrained. A round
//! is reused only under the fingerprint of its inputs (`RUN/round-N/inputs.fingerprint`: code version, config,
//! the relabelling detector's weights, the labels it starts from); otherwise its folder is recomputed. A killed
//! run resumes: a round with `metrics.json` is skipped, a sequence whose round labels and relabelling counts (`RUN/round-N/relabel/SSSS.json`) exist is
//! not relabelled again, and training resumes from its last checkpoint (all recomputed with `fresh`).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{copy_atomic, read_json, write_json_atomic};
use ba2det_data::kitti::{Sequence, TrackedObject, TrackingDataset};
use ba2det_geom::WorldFromCamera;
use ba2det_model::DecodeConfig;
use ba2det_pipeline::labels::heading_file;
use ba2det_pipeline::lba::{LbaConfig, MergePolicy, merge_labels, refine_sequence};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::fingerprint::{CODE_VERSION, FINGERPRINT_FILE, Fingerprint, record, recorded};
use super::labels::{labels_done, read_labels, write_labels};
use super::poses::ego_poses;
use super::split::{detector_split, gt_sequences};
use super::{Ba2detConfig, RunLayout, StageOptions};
use crate::relabel::detect_sequence;
use crate::training::{FINAL_MODEL_DIR, LabelSource, SUMMARY_FILE, TrainOptions, train_detector};
use crate::{Predictor, TrainError, TrainSummary, TrainingConfig, ValidationMetrics};

/// The file that marks a finished round: `RUN/round-N/metrics.json`.
pub const ROUND_METRICS_FILE: &str = "metrics.json";
/// The labels of a round without the 74–75 m filter (only with [`RetrainConfig::write_unfiltered`]):
/// `RUN/round-N/labels-unfiltered`.
pub const UNFILTERED_LABELS_DIR: &str = "labels-unfiltered";

/// Settings of self-retraining.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetrainConfig {
    /// Relabel-and-retrain rounds.
    pub rounds: usize,
    /// Decoding of the detector while relabelling (default [`DecodeConfig::max_pool_peaks_heatmap_scored`]: the tracker's score
    /// filter `refine.min_score` was set on heatmap scores of 3×3 max-pool peaks).
    pub decode: DecodeConfig,
    /// Images per forward pass while relabelling.
    pub batch_size: usize,
    /// Tracking, local BA, gating and the depth cap of the relabelled detections (`refine.max_depth`,
    /// `refine.drop_last_m`: 0–75 m with the last metre dropped by default).
    pub refine: LbaConfig,
    /// Epochs of each retraining (`None`: `detector.epochs`). Each round trains from scratch.
    pub epochs: Option<usize>,
    /// Also write the round's labels without the last-metre drop to `RUN/round-N/labels-unfiltered` (for the
    /// ablation of the 74–75 m filter; costs a second tracking + local BA pass per video).
    pub write_unfiltered: bool,
    /// How the relabelled boxes join the labels the round starts from: [`MergePolicy::FillMissing`] (default:
    /// only lines that had no 3D box take one) or [`MergePolicy::Replace`] (every relabelled 3D box replaces the
    /// earlier one; on the benchmark it lowered label precision 83.1 → 72.1 % and the detector's LET-AP
    /// 35.5 → 26.2 %; measured: README, "How the defaults were chosen").
    pub merge: MergePolicy,
}

impl Default for RetrainConfig {
    /// One round; [`DecodeConfig::max_pool_peaks_heatmap_scored`] (3×3 peaks, top 50, heatmap score ≥ 0.1), 4 images per
    /// pass; the refinement defaults of [`LbaConfig`] (scores ≥ 0.5, 2D gate IoU 0.5, depth 0–75 m with
    /// 74–75 m dropped); the detector's epochs; no unfiltered labels.
    fn default() -> Self {
        Self {
            rounds: 1,
            decode: DecodeConfig::max_pool_peaks_heatmap_scored(),
            batch_size: 4,
            refine: LbaConfig::default(),
            epochs: None,
            write_unfiltered: false,
            merge: MergePolicy::FillMissing,
        }
    }
}

/// Label counts of a label set over some sequences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct LabelCounts {
    /// Label lines (DontCare excluded).
    pub lines: usize,
    /// Lines with a 3D box.
    pub with_3d: usize,
    /// Lines with a 3D box whose heading is known only modulo π.
    pub modulo_pi: usize,
}

impl LabelCounts {
    fn add(&mut self, labels: &[TrackedObject], modulo_pi: &BTreeSet<i64>) {
        for l in labels
            .iter()
            .filter(|l| l.object.class != ba2det_data::kitti::ObjectClass::DontCare)
        {
            self.lines += 1;
            if l.object.has_3d() {
                self.with_3d += 1;
                if modulo_pi.contains(&l.track_id) {
                    self.modulo_pi += 1;
                }
            }
        }
    }
}

/// What relabelling one video found (`RUN/round-N/relabel/SSSS.json`, written after its labels): read back
/// when a resumed round finds the video's labels done, so that the round's sums are those of an uninterrupted
/// run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RelabelCounts {
    kept_detections: usize,
    tracks: usize,
    refined_tracks: usize,
}

/// Per-video [`RelabelCounts`] of a round: `RUN/round-N/relabel`.
const RELABEL_COUNTS_DIR: &str = "relabel";

/// What one round did (`RUN/round-N/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundMetrics {
    /// The round (1-based).
    pub round: usize,
    /// The detector that relabelled.
    pub relabelled_by: PathBuf,
    /// Videos relabelled (no 3D GT).
    pub relabelled: Vec<String>,
    /// Videos passed through with their 3D GT.
    pub ground_truth: Vec<String>,
    /// Labels of the previous round (all training videos).
    pub previous_labels: LabelCounts,
    /// Labels of this round (all training videos).
    pub labels: LabelCounts,
    /// Detections kept after the score filter and depth cap, summed over the relabelled videos (those of a
    /// killed invocation included).
    pub kept_detections: usize,
    /// 3D tracks, summed over the relabelled videos.
    pub tracks: usize,
    /// Tracks refined by local BA.
    pub refined_tracks: usize,
    /// The retrained detector (its final checkpoint).
    pub detector: PathBuf,
    /// Its validation after each validated epoch (1-based epoch, metrics).
    pub validation: Vec<(usize, ValidationMetrics)>,
    /// Wall time of relabelling, seconds.
    pub relabel_seconds: f64,
    /// Wall time of training, seconds.
    pub train_seconds: f64,
}

/// What the `retrain` stage reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RetrainSummary {
    /// Every round, in order (rounds reused from an earlier invocation included).
    pub rounds: Vec<RoundMetrics>,
    /// Rounds skipped because they were already finished.
    pub reused: usize,
}

impl std::fmt::Display for RetrainSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "stage retrain: {} round(s) ({} reused)",
            self.rounds.len(),
            self.reused
        )?;
        for r in &self.rounds {
            let last = r.validation.last().map(|(_, m)| m);
            write!(
                f,
                "\n  round {}: relabelled {} video(s), {} GT; labels {} → {} with 3D ({} modulo π); {} tracks ({} \
                 refined); relabel {:.0} s, train {:.0} s",
                r.round,
                r.relabelled.len(),
                r.ground_truth.len(),
                r.previous_labels.with_3d,
                r.labels.with_3d,
                r.labels.modulo_pi,
                r.tracks,
                r.refined_tracks,
                r.relabel_seconds,
                r.train_seconds
            )?;
            if let Some(m) = last {
                write!(
                    f,
                    "; held-out LET-AP@0.5 {:.3}, 3D AP@0.5 {:.3}",
                    m.let_ap, m.ap3d_05
                )?;
            }
        }
        Ok(())
    }
}

/// The detector that relabels round `round`: round `round − 1`'s, or the `lba` stage's for round 1.
pub fn previous_detector(layout: &RunLayout, round: usize) -> PathBuf {
    if round <= 1 {
        layout.lba_detector()
    } else {
        layout.round_detector(round - 1)
    }
}

/// The labels round `round` starts from: round `round − 1`'s, or the `lba` stage's for round 1.
pub fn previous_labels(layout: &RunLayout, round: usize) -> PathBuf {
    if round <= 1 {
        layout.lba_labels()
    } else {
        layout.round_labels(round - 1)
    }
}

/// Relabels one video: detect → refine (tracking, local BA, depth cap, 2D gating) → merge into `base`.
struct Relabelled {
    labels: Vec<TrackedObject>,
    modulo_pi: BTreeSet<i64>,
    kept_detections: usize,
    tracks: usize,
    refined_tracks: usize,
}

fn relabel_sequence(
    sequence: &Sequence,
    poses: &[WorldFromCamera],
    detections: &[Vec<ba2det_data::kitti::KittiObject>],
    base: &(Vec<TrackedObject>, BTreeSet<i64>),
    refine: &LbaConfig,
    merge: MergePolicy,
    progress: bool,
) -> Result<Relabelled, TrainError> {
    let refined = refine_sequence(sequence, poses, detections, refine, progress).map_err(|source| {
        TrainError::Refine {
            sequence: sequence.name.clone(),
            source: Box::new(source),
        }
    })?;
    let (labels, modulo_pi) = merge_labels(&base.0, &base.1, &refined, merge);
    Ok(Relabelled {
        labels,
        modulo_pi,
        kept_detections: refined.kept_detections,
        tracks: refined.tracks.len(),
        refined_tracks: refined.tracks.iter().filter(|t| t.skipped.is_none()).count(),
    })
}

/// Copies a finished detector run folder (its final checkpoint, summary, logs and curves; not the per-epoch
/// checkpoints) from `from` to `to`.
fn copy_detector(from: &Path, to: &Path) -> Result<(), TrainError> {
    for dir in [to.to_path_buf(), to.join(FINAL_MODEL_DIR)] {
        std::fs::create_dir_all(&dir).map_err(|e| TrainError::io("creating", &dir, e))?;
    }
    let mut files: Vec<PathBuf> = ["config.toml", "train_log.csv", "validation.csv", "curves.png"]
        .iter()
        .map(PathBuf::from)
        .collect();
    let model_dir = from.join(FINAL_MODEL_DIR);
    let list = |e| TrainError::io("listing", &model_dir, e);
    for entry in std::fs::read_dir(&model_dir).map_err(list)? {
        let name = entry.map_err(list)?.file_name();
        files.push(Path::new(FINAL_MODEL_DIR).join(name));
    }
    // The summary goes last: its presence marks a finished detector.
    files.push(PathBuf::from(SUMMARY_FILE));
    for file in files {
        let source = from.join(&file);
        if source.is_file() {
            // Atomically: a killed copy leaves no truncated weights for the next run to keep.
            copy_atomic(&source, &to.join(&file))?;
        }
    }
    Ok(())
}

/// The fingerprint of what round `round` is made from: the code version, the whole-run config (its `retrain`
/// and `detector` sections and the GT fraction), the weights of the detector that relabels and, per training
/// sequence in name order, the labels it starts from. A finished round (or a killed one's labels and
/// checkpoints) is reused only under the same fingerprint: a retrained lba detector or previous round, or
/// changed labels or settings, recompute the round.
///
/// # Errors
/// [`TrainError::Io`] naming a file that exists but cannot be read.
fn round_inputs(
    layout: &RunLayout,
    round: usize,
    train_names: &[String],
    config: &Ba2detConfig,
    detector_config: &TrainingConfig,
) -> Result<String, TrainError> {
    let mut fingerprint = Fingerprint::new();
    fingerprint
        .bytes(CODE_VERSION.as_bytes())
        .json(&config.retrain)?
        .json(detector_config)?
        .json(&config.gt_fraction)?;
    let weights = previous_detector(layout, round).join(FINAL_MODEL_DIR);
    fingerprint
        .file(&weights.join(ba2det_model::checkpoint::WEIGHTS_FILE))?
        .file(&weights.join(ba2det_model::checkpoint::CONFIG_FILE))?;
    let base = previous_labels(layout, round);
    let mut names: Vec<&String> = train_names.iter().collect();
    names.sort_unstable();
    for name in names {
        fingerprint
            .bytes(name.as_bytes())
            .file(&RunLayout::label_file(&base, name))?
            .file(&heading_file(&base, name))?;
    }
    Ok(fingerprint.hex())
}

/// Runs the `retrain` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// [`TrainError::Selection`] when the `lba` stage's detector or labels are missing; dataset, label, image and
/// training errors naming the file.
pub fn run_retrain(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<RetrainSummary, TrainError> {
    let layout = RunLayout::new(run);
    // What a killed run left half-written (its finished rounds and labels are reused below).
    ba2det_data::io::remove_stale_temp_files(run)?;
    let dataset = TrackingDataset::open(data)?;
    let (train_names, mut detector_config) = detector_split(&dataset.sequence_names(), &config.detector)?;
    let gt_names = gt_sequences(&train_names, config.gt_fraction);
    if let Some(epochs) = config.retrain.epochs {
        detector_config.epochs = epochs;
    }
    let mut unfiltered = config.retrain.refine.clone();
    unfiltered.drop_last_m = 0.0;

    let mut summary = RetrainSummary::default();
    for round in 1..=config.retrain.rounds {
        let round_dir = layout.round_dir(round);
        let metrics_path = round_dir.join(ROUND_METRICS_FILE);
        let fingerprint_file = round_dir.join(FINGERPRINT_FILE);
        let inputs = round_inputs(&layout, round, &train_names, config, &detector_config)?;
        let same_inputs = recorded(&fingerprint_file).as_deref() == Some(inputs.as_str());
        if metrics_path.is_file() && same_inputs && !options.fresh {
            summary.rounds.push(read_json(&metrics_path)?);
            summary.reused += 1;
            continue;
        }
        let detector = previous_detector(&layout, round);
        let base_dir = previous_labels(&layout, round);
        if !detector.join(FINAL_MODEL_DIR).is_dir() {
            return Err(TrainError::Selection(format!(
                "round {round} needs the detector {} (run the {} first)",
                detector.join(FINAL_MODEL_DIR).display(),
                if round == 1 { "lba stage" } else { "previous round" }
            )));
        }
        let labels_dir = layout.round_labels(round);
        let unfiltered_dir = round_dir.join(UNFILTERED_LABELS_DIR);
        // What an earlier invocation left here was made from other inputs (or is asked to be recomputed): it
        // goes, and the fingerprint of these inputs marks what follows (a killed run resumes under it).
        if (options.fresh || !same_inputs) && round_dir.exists() {
            std::fs::remove_dir_all(&round_dir).map_err(|e| TrainError::io("removing", &round_dir, e))?;
        }
        record(&fingerprint_file, &inputs)?;

        let relabel_start = Instant::now();
        let predictor = Predictor::load(&detector.join(FINAL_MODEL_DIR), device)?;
        let mut metrics = RoundMetrics {
            round,
            relabelled_by: detector.join(FINAL_MODEL_DIR),
            relabelled: Vec::new(),
            ground_truth: Vec::new(),
            previous_labels: LabelCounts::default(),
            labels: LabelCounts::default(),
            kept_detections: 0,
            tracks: 0,
            refined_tracks: 0,
            detector: layout.round_detector(round).join(FINAL_MODEL_DIR),
            validation: Vec::new(),
            relabel_seconds: 0.0,
            train_seconds: 0.0,
        };
        for name in &train_names {
            let base = read_labels(&base_dir, name)?;
            metrics.previous_labels.add(&base.0, &base.1);
            let is_gt = gt_names.contains(name);
            let counts_path = round_dir.join(RELABEL_COUNTS_DIR).join(format!("{name}.json"));
            let done = labels_done(&labels_dir, name)
                && (is_gt
                    || ((!config.retrain.write_unfiltered || labels_done(&unfiltered_dir, name))
                        && counts_path.is_file()));
            if is_gt {
                metrics.ground_truth.push(name.clone());
            } else {
                metrics.relabelled.push(name.clone());
            }
            if done && !is_gt {
                let counts: RelabelCounts = read_json(&counts_path)?;
                metrics.kept_detections += counts.kept_detections;
                metrics.tracks += counts.tracks;
                metrics.refined_tracks += counts.refined_tracks;
            }
            if !done {
                if is_gt {
                    write_labels(&labels_dir, name, &base.0, &base.1)?;
                } else {
                    let sequence = dataset.load_sequence(name)?;
                    let poses = ego_poses(&layout, &sequence)?;
                    if options.progress {
                        eprintln!("retrain round {round}: relabelling sequence {name}");
                    }
                    let detections = detect_sequence(
                        &predictor,
                        &sequence,
                        &config.retrain.decode,
                        config.retrain.batch_size,
                        options.progress,
                    )?;
                    let r = relabel_sequence(
                        &sequence,
                        &poses,
                        &detections,
                        &base,
                        &config.retrain.refine,
                        config.retrain.merge,
                        options.progress,
                    )?;
                    metrics.kept_detections += r.kept_detections;
                    metrics.tracks += r.tracks;
                    metrics.refined_tracks += r.refined_tracks;
                    if config.retrain.write_unfiltered {
                        let u = relabel_sequence(
                            &sequence,
                            &poses,
                            &detections,
                            &base,
                            &unfiltered,
                            config.retrain.merge,
                            false,
                        )?;
                        write_labels(&unfiltered_dir, name, &u.labels, &u.modulo_pi)?;
                    }
                    write_labels(&labels_dir, name, &r.labels, &r.modulo_pi)?;
                    // Last: with the labels, it marks the video relabelled.
                    let counts = RelabelCounts {
                        kept_detections: r.kept_detections,
                        tracks: r.tracks,
                        refined_tracks: r.refined_tracks,
                    };
                    write_json_atomic(&counts_path, &counts)?;
                }
            }
            let (labels, modulo_pi) = read_labels(&labels_dir, name)?;
            metrics.labels.add(&labels, &modulo_pi);
        }
        metrics.relabel_seconds = relabel_start.elapsed().as_secs_f64();

        let train_start = Instant::now();
        let same_training = round > 1 || config.retrain.epochs.is_none_or(|e| e == config.detector.epochs);
        if metrics.relabelled.is_empty() && same_training {
            // Every video uses its 3D GT: the labels are the previous round's, so retraining (same config,
            // same seed) would reproduce the previous detector; it is copied instead.
            let target = layout.round_detector(round);
            copy_detector(&detector, &target)?;
            let previous: TrainSummary = read_json(&detector.join(SUMMARY_FILE))?;
            metrics.validation = previous.validation;
            metrics.detector = target.join(FINAL_MODEL_DIR);
            write_json_atomic(&metrics_path, &metrics)?;
            summary.rounds.push(metrics);
            continue;
        }
        let train_options = TrainOptions {
            resume: !options.fresh,
            skip_bad: options.skip_bad,
            progress: options.progress,
        };
        let trained = train_detector(
            &layout.round_detector(round),
            data,
            &LabelSource::LabelSet(labels_dir.clone()),
            &detector_config,
            device,
            &train_options,
        )?;
        metrics.train_seconds = train_start.elapsed().as_secs_f64();
        metrics.detector = trained.checkpoint;
        metrics.validation = trained.validation;
        write_json_atomic(&metrics_path, &metrics)?;
        summary.rounds.push(metrics);
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_one_starts_from_the_lba_stage_and_later_rounds_from_the_previous_round() {
        let layout = RunLayout::new("/r");
        assert_eq!(previous_detector(&layout, 1), PathBuf::from("/r/lba/detector"));
        assert_eq!(previous_labels(&layout, 1), PathBuf::from("/r/pseudo-lba"));
        assert_eq!(
            previous_detector(&layout, 3),
            PathBuf::from("/r/round-2/detector")
        );
        assert_eq!(previous_labels(&layout, 2), PathBuf::from("/r/round-1/labels"));
    }

    #[test]
    fn the_default_config_caps_depth_at_75_m_dropping_the_last_metre() {
        let c = RetrainConfig::default();
        assert!(c.refine.depth_kept(73.9) && !c.refine.depth_kept(74.5) && !c.refine.depth_kept(75.5));
        assert!(!c.refine.depth_kept(-0.1));
        let back: RetrainConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    /// A tiny dataset (3 sequences: 2 train, 1 held out), a 1-step detector in `RUN/lba/detector` and the
    /// training GT as `RUN/pseudo-lba`.
    fn tiny_run(dir: &Path) -> (PathBuf, PathBuf, Ba2detConfig) {
        let data = dir.join("data");
        ba2det_data::synth::render_and_open(&data, 1, 3, 3, 0.25).unwrap();
        let mut config = Ba2detConfig::default();
        config.detector.model = ba2det_model::DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..ba2det_model::DetectorConfig::default()
        };
        config.detector.epochs = 1;
        config.detector.max_steps = Some(1);
        config.detector.data.batch_size = 2;
        let run = dir.join("run");
        let layout = RunLayout::new(&run);
        train_detector(
            &layout.lba_detector(),
            &data,
            &LabelSource::GroundTruth,
            &config.detector,
            &Device::default(),
            &TrainOptions::default(),
        )
        .unwrap();
        let dataset = TrackingDataset::open(&data).unwrap();
        for name in ["0000", "0001"] {
            let sequence = dataset.load_sequence(name).unwrap();
            write_labels(&layout.lba_labels(), name, &sequence.labels, &BTreeSet::new()).unwrap();
        }
        (run, data, config)
    }

    #[test]
    fn all_gt_copies_labels_and_detector_and_no_gt_relabels_through_the_same_rounds() {
        let dir = tempfile::tempdir().unwrap();
        let (run, data, mut config) = tiny_run(dir.path());
        let layout = RunLayout::new(&run);
        let device = Device::default();
        config.gt_fraction = 1.0;
        let s = run_retrain(&run, &data, &config, &device, &StageOptions::default()).unwrap();
        let r = &s.rounds[0];
        assert_eq!((r.relabelled.len(), r.ground_truth.len()), (0, 2), "{r:?}");
        assert_eq!(r.labels, r.previous_labels, "GT labels pass through unchanged");
        assert!(layout.round_detector(1).join("model/model.safetensors").is_file());
        // A finished round is reused.
        let again = run_retrain(&run, &data, &config, &device, &StageOptions::default()).unwrap();
        assert_eq!(again.reused, 1);
        assert_eq!(again.rounds, s.rounds);

        // No GT: the same rounds relabel both videos and train.
        config.gt_fraction = 0.0;
        let fresh = StageOptions {
            fresh: true,
            ..StageOptions::default()
        };
        let s = run_retrain(&run, &data, &config, &device, &fresh).unwrap();
        let r = &s.rounds[0];
        assert_eq!((r.relabelled.len(), r.ground_truth.len()), (2, 0), "{r:?}");
        assert_eq!(
            r.labels.lines, r.previous_labels.lines,
            "every given 2D box keeps its line"
        );
        for name in ["0000", "0001"] {
            assert!(labels_done(&layout.round_labels(1), name), "{name}");
        }
        assert!(layout.round_dir(1).join(ROUND_METRICS_FILE).is_file());
    }

    /// A finished round is reused only while what it was made from is unchanged: other lba labels, another lba
    /// detector or another setting recompute it (with its relabelling counts those of the new labels).
    #[test]
    fn a_finished_round_is_recomputed_when_its_labels_detector_or_settings_change() {
        let dir = tempfile::tempdir().unwrap();
        let (run, data, mut config) = tiny_run(dir.path());
        let layout = RunLayout::new(&run);
        let (device, options) = (Device::default(), StageOptions::default());
        let first = run_retrain(&run, &data, &config, &device, &options).unwrap();
        assert_eq!(first.reused, 0);
        let again = run_retrain(&run, &data, &config, &device, &options).unwrap();
        assert_eq!((again.reused, &again.rounds), (1, &first.rounds));

        // The lba stage ran again and one video lost a line.
        let (labels, modulo_pi) = read_labels(&layout.lba_labels(), "0000").unwrap();
        write_labels(&layout.lba_labels(), "0000", &labels[1..], &modulo_pi).unwrap();
        let relabelled = run_retrain(&run, &data, &config, &device, &options).unwrap();
        assert_eq!(relabelled.reused, 0);
        assert_eq!(
            relabelled.rounds[0].previous_labels.lines + 1,
            first.rounds[0].previous_labels.lines
        );
        assert_eq!(
            run_retrain(&run, &data, &config, &device, &options)
                .unwrap()
                .reused,
            1
        );

        // Another lba detector (one more step).
        config.detector.max_steps = Some(2);
        train_detector(
            &layout.lba_detector(),
            &data,
            &LabelSource::GroundTruth,
            &config.detector,
            &device,
            &TrainOptions::default(),
        )
        .unwrap();
        config.detector.max_steps = Some(1);
        assert_eq!(
            run_retrain(&run, &data, &config, &device, &options)
                .unwrap()
                .reused,
            0
        );
        assert_eq!(
            run_retrain(&run, &data, &config, &device, &options)
                .unwrap()
                .reused,
            1
        );

        // Another relabelling setting.
        config.retrain.batch_size += 1;
        assert_eq!(
            run_retrain(&run, &data, &config, &device, &options)
                .unwrap()
                .reused,
            0
        );
    }

    #[test]
    fn a_missing_lba_detector_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        ba2det_data::synth::render_and_open(&data, 1, 2, 2, 0.2).unwrap();
        let run = dir.path().join("run");
        let err = run_retrain(
            &run,
            &data,
            &Ba2detConfig::default(),
            &Device::default(),
            &StageOptions::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("lba/detector/model"), "{err}");
    }
}
