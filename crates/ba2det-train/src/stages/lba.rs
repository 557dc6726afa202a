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
//! dataset ([`super::retrain::ego_poses`]). A killed run resumes: a finished detector is reused when its
//! resolved config equals the run's and it was trained on the same GBA labels (a fingerprint of their bytes,
//! `RUN/lba/detector/inputs.fingerprint`); under a changed config training resumes from its last checkpoint,
//! under changed labels it starts over. A video whose labels exist is not refined again while the detector is
//! reused (`fresh` recomputes everything).
//!
//! When the dataset has 3D ground truth with motion flags (`meta/`), each video also reports the recall of the
//! moving cars at BEV IoU 0.5 of the GBA labels, of the raw detections gated onto the 2D boxes, of the
//! tracked + locally adjusted labels and of the merged labels.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{read_json, write_json_atomic};
use ba2det_data::kitti::{ObjectClass, Sequence, TrackedObject, TrackingDataset};
use ba2det_eval::{FrameKey, Frames, GtObject, MotionFilter, PseudoLabelConfig, pseudo_label_quality};
use ba2det_model::DecodeConfig;
use ba2det_pipeline::labels::{has_label_set, heading_file, read_label_set, write_label_set};
use ba2det_pipeline::lba::{LbaConfig, MergePolicy, gate_detections, merge_labels, refine_sequence};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::fingerprint::{FINGERPRINT_FILE, Fingerprint, record, recorded};
use super::retrain::ego_poses;
use super::{Ba2detConfig, RunLayout, StageOptions, detector_split, gt_sequences};
use crate::relabel::detect_sequence;
use crate::training::{
    FINAL_MODEL_DIR, LabelSource, RUN_CONFIG_FILE, SUMMARY_FILE, TrainOptions, train_detector,
};
use crate::{Predictor, TrainError, TrainSummary, TrainingConfig, ValidationMetrics};

/// The stage's summary inside the run folder: `RUN/lba/metrics.json`.
pub const LBA_METRICS_FILE: &str = "metrics.json";
/// Per-video results: `RUN/lba/sequences/SSSS.json`.
pub const LBA_SEQUENCES_DIR: &str = "sequences";
/// The BEV IoU at which moving-car recall is reported.
pub const RECALL_BEV_IOU: f64 = 0.5;

/// Settings of the `lba` stage after training the detector (`Ba2detConfig::detector` trains it).
///
/// `Default`: [`DecodeConfig::heatmap_only`] (top 50, heatmap score ≥ 0.1, no depth confidence: the tracker's
/// own score filter `refine.min_score` was set on heatmap scores), 8 images per forward pass, [`LbaConfig::default`], and
/// [`MergePolicy::FillMissing`] (only GBA lines without a 3D box take a tracked box).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbaStageConfig {
    /// Decoding of the detector over the training videos (default [`DecodeConfig::heatmap_only`]: the
    /// tracker's score filter was set on heatmap scores of 3×3 max-pool peaks).
    pub decode: DecodeConfig,
    /// Images per forward pass.
    pub batch_size: usize,
    /// Tracking, keypoints, object-centric local BA and 2D gating.
    pub refine: LbaConfig,
    /// How the refined labels combine with the GBA labels.
    pub merge: MergePolicy,
}

impl Default for LbaStageConfig {
    fn default() -> Self {
        Self {
            decode: DecodeConfig::heatmap_only(),
            batch_size: 8,
            refine: LbaConfig::default(),
            merge: MergePolicy::FillMissing,
        }
    }
}

/// Matched / total moving GT cars at BEV IoU [`RECALL_BEV_IOU`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct RecallCount {
    /// Matched moving GT cars.
    pub matched: usize,
    /// Moving GT cars (with a 3D box).
    pub gt: usize,
}

impl RecallCount {
    /// `matched / gt` (0 without GT).
    pub fn recall(&self) -> f64 {
        if self.gt == 0 {
            0.0
        } else {
            self.matched as f64 / self.gt as f64
        }
    }

    fn add(&mut self, other: &Self) {
        self.matched += other.matched;
        self.gt += other.gt;
    }
}

/// Moving-car recall of the label variants of one or more videos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct MovingRecall {
    /// The GBA labels (`RUN/pseudo`).
    pub gba: RecallCount,
    /// The detector's raw boxes gated onto the 2D labels (no tracking, no local BA).
    pub detections: RecallCount,
    /// Tracking + object-centric local BA, gated onto the 2D labels.
    pub refined: RecallCount,
    /// The merged labels written to `RUN/pseudo-lba`.
    pub merged: RecallCount,
}

impl MovingRecall {
    fn add(&mut self, other: &Self) {
        self.gba.add(&other.gba);
        self.detections.add(&other.detections);
        self.refined.add(&other.refined);
        self.merged.add(&other.merged);
    }
}

/// What the stage did with one training video.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaSequenceMetrics {
    /// Sequence name.
    pub sequence: String,
    /// Whether its 3D ground truth was used (copied unchanged, not refined).
    pub ground_truth: bool,
    /// Frames.
    pub frames: usize,
    /// Label lines (DontCare included).
    pub labels: usize,
    /// GBA label lines with a 3D box.
    pub gba_3d: usize,
    /// Merged label lines with a 3D box.
    pub merged_3d: usize,
    /// Track ids with a heading known only modulo π in the merged labels.
    pub merged_modulo_pi_tracks: usize,
    /// Detections left after the score filter and depth cap.
    pub kept_detections: usize,
    /// 3D tracks.
    pub tracks: usize,
    /// Tracks local BA refined.
    pub refined_tracks: usize,
    /// Refined tracks whose heading came from their motion.
    pub moving_tracks: usize,
    /// Moving-car recall, when the dataset has 3D ground truth with motion flags.
    pub moving_recall: Option<MovingRecall>,
    /// Wall time of detection + refinement, seconds.
    pub seconds: f64,
}

/// What the `lba` stage reports (also `RUN/lba/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct LbaSummary {
    /// The detector's final checkpoint.
    pub detector: PathBuf,
    /// Whether a finished detector was reused instead of trained in this invocation.
    pub detector_reused: bool,
    /// The detector's training summary.
    pub training: Option<TrainSummary>,
    /// The label set written.
    pub labels: PathBuf,
    /// Per training video.
    pub sequences: Vec<LbaSequenceMetrics>,
    /// Videos whose labels were reused from an earlier invocation.
    pub sequences_reused: usize,
    /// Moving-car recall summed over the videos that have ground truth (refined videos only).
    pub moving_recall: Option<MovingRecall>,
    /// Wall time of this invocation, seconds.
    pub seconds: f64,
}

impl LbaSummary {
    /// The last validation of the detector.
    pub fn last_validation(&self) -> Option<&(usize, ValidationMetrics)> {
        self.training.as_ref()?.validation.last()
    }
}

impl std::fmt::Display for LbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stage lba: detector {}", self.detector.display())?;
        if let Some(t) = &self.training {
            write!(
                f,
                " ({} after {} epochs / {} steps, {:.0} s",
                if self.detector_reused { "reused" } else { "trained" },
                t.epochs,
                t.steps,
                t.seconds
            )?;
            if let Some((epoch, m)) = self.last_validation() {
                write!(
                    f,
                    "; epoch {epoch} val LET-AP@0.5 {:.4}, 3D AP@0.5 {:.4}",
                    m.let_ap, m.ap3d_05
                )?;
            }
            write!(f, ")")?;
        }
        let sum = |g: fn(&LbaSequenceMetrics) -> usize| self.sequences.iter().map(g).sum::<usize>();
        write!(
            f,
            "\n  labels {}: {} videos ({} reused), {} lines, 3D {} → {}; {} kept detections, {} tracks, {} \
             refined ({} moving)",
            self.labels.display(),
            self.sequences.len(),
            self.sequences_reused,
            sum(|s| s.labels),
            sum(|s| s.gba_3d),
            sum(|s| s.merged_3d),
            sum(|s| s.kept_detections),
            sum(|s| s.tracks),
            sum(|s| s.refined_tracks),
            sum(|s| s.moving_tracks),
        )?;
        if let Some(r) = &self.moving_recall {
            write!(
                f,
                "\n  moving cars, recall at BEV IoU {RECALL_BEV_IOU} ({} GT): GBA labels {:.3}, raw detections \
                 {:.3}, tracking + local BA {:.3}, merged {:.3}",
                r.merged.gt,
                r.gba.recall(),
                r.detections.recall(),
                r.refined.recall(),
                r.merged.recall()
            )?;
        }
        Ok(())
    }
}

/// Where the 3D box of a label line of `RUN/pseudo-lba` came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LbaLineSource {
    /// The sequence's 3D ground truth (semi-supervised mode), copied unchanged.
    GroundTruth,
    /// The GBA stage's label (`RUN/pseudo`), kept.
    Gba,
    /// A 3D track of the detector's detections (tracking, and local BA where it ran), gated onto the 2D box.
    Tracking,
    /// No 3D box: the line supervises the 2D box only.
    TwoDOnly,
}

/// Label lines of one sequence by [`LbaLineSource`] (DontCare lines not counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct LbaSourceCounts {
    /// [`LbaLineSource::GroundTruth`] lines.
    pub ground_truth: usize,
    /// [`LbaLineSource::Gba`] lines.
    pub gba: usize,
    /// [`LbaLineSource::Tracking`] lines.
    pub tracking: usize,
    /// Those of them whose track is moving (heading from the direction of motion).
    pub tracking_moving: usize,
    /// [`LbaLineSource::TwoDOnly`] lines.
    pub two_d_only: usize,
}

/// One track of a sequence of `RUN/pseudo-lba`: the frames of its lines by source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaTrackProvenance {
    /// The label track id.
    pub track_id: i64,
    /// Its class.
    pub class: ObjectClass,
    /// Whether its 3D heading is known only modulo π (as the label set's heading file says).
    pub modulo_pi: bool,
    /// For a track with [`LbaLineSource::Tracking`] lines: whether their boxes are a moving object's, with the
    /// heading from the direction of motion (local BA found it moving; otherwise the heading is modulo π).
    /// `None` without tracking lines.
    pub moving: Option<bool>,
    /// Frames of its [`LbaLineSource::GroundTruth`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ground_truth_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::Gba`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gba_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::Tracking`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tracking_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::TwoDOnly`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub two_d_only_frames: Vec<u32>,
}

/// `RUN/pseudo-lba/provenance/SSSS.json`: where every 3D box of a sequence's labels came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaSequenceProvenance {
    /// The sequence.
    pub sequence: String,
    /// How tracked boxes were merged into the GBA labels.
    pub merge: MergePolicy,
    /// Label lines written (DontCare included).
    pub labels: usize,
    /// Lines by source.
    pub counts: LbaSourceCounts,
    /// One record per non-DontCare track, by track id.
    pub tracks: Vec<LbaTrackProvenance>,
}

/// The provenance of one sequence's merged labels. `merged[i]` is the merge of `base[i]` (what
/// [`merge_labels`] returns: one line per base line, in its order); a line whose 3D box differs from its base
/// line's took a tracked box. `tracked_modulo_pi` are the track ids whose tracked boxes have a heading known
/// only modulo π (the others moved); `ground_truth` marks a sequence copied from its 3D ground truth.
fn lba_provenance(
    sequence: &str,
    base: &[TrackedObject],
    merged: &[TrackedObject],
    merged_modulo_pi: &BTreeSet<i64>,
    tracked_modulo_pi: &BTreeSet<i64>,
    ground_truth: bool,
    merge: MergePolicy,
) -> LbaSequenceProvenance {
    let mut counts = LbaSourceCounts::default();
    let mut tracks: std::collections::BTreeMap<i64, LbaTrackProvenance> = std::collections::BTreeMap::new();
    for (b, m) in base.iter().zip(merged) {
        if m.object.class == ObjectClass::DontCare {
            continue;
        }
        let source = match (m.object.has_3d(), ground_truth) {
            (false, _) => LbaLineSource::TwoDOnly,
            (true, true) => LbaLineSource::GroundTruth,
            (true, false) if m.object == b.object => LbaLineSource::Gba,
            (true, false) => LbaLineSource::Tracking,
        };
        let moving = !tracked_modulo_pi.contains(&m.track_id);
        let track = tracks.entry(m.track_id).or_insert_with(|| LbaTrackProvenance {
            track_id: m.track_id,
            class: m.object.class.clone(),
            modulo_pi: merged_modulo_pi.contains(&m.track_id),
            moving: None,
            ground_truth_frames: Vec::new(),
            gba_frames: Vec::new(),
            tracking_frames: Vec::new(),
            two_d_only_frames: Vec::new(),
        });
        match source {
            LbaLineSource::GroundTruth => {
                counts.ground_truth += 1;
                track.ground_truth_frames.push(m.frame);
            }
            LbaLineSource::Gba => {
                counts.gba += 1;
                track.gba_frames.push(m.frame);
            }
            LbaLineSource::Tracking => {
                counts.tracking += 1;
                counts.tracking_moving += usize::from(moving);
                track.moving = Some(moving);
                track.tracking_frames.push(m.frame);
            }
            LbaLineSource::TwoDOnly => {
                counts.two_d_only += 1;
                track.two_d_only_frames.push(m.frame);
            }
        }
    }
    LbaSequenceProvenance {
        sequence: sequence.to_string(),
        merge,
        labels: merged.len(),
        counts,
        tracks: tracks.into_values().collect(),
    }
}

fn output_error(e: impl std::fmt::Display) -> TrainError {
    TrainError::Output(e.to_string())
}

/// Whether a sequence's labels are complete in `dir` (the heading file is written after the label file).
fn labels_done(dir: &Path, name: &str) -> bool {
    has_label_set(dir, name) && heading_file(dir, name).is_file()
}

fn read_labels(dir: &Path, name: &str) -> Result<(Vec<TrackedObject>, BTreeSet<i64>), TrainError> {
    read_label_set(dir, name)
        .map(|(labels, heading)| (labels, heading.modulo_pi_tracks))
        .map_err(|e| output_error(format!("label set {} sequence {name}: {e}", dir.display())))
}

fn count_3d(labels: &[TrackedObject]) -> usize {
    labels.iter().filter(|l| l.object.has_3d()).count()
}

/// The moving cars of a sequence's ground truth with their motion flags, or `None` when the sequence has no 3D
/// ground truth of a moving car.
fn moving_ground_truth(sequence: &Sequence) -> Option<Frames<GtObject>> {
    let meta = sequence.meta.as_ref()?;
    let mut gt: Frames<GtObject> = Frames::new();
    let mut any = false;
    for f in &sequence.frames {
        gt.insert(FrameKey::new(sequence.name.clone(), f.index), Vec::new());
    }
    for l in &sequence.labels {
        let moving = meta.is_moving(l.track_id);
        any |= moving == Some(true) && l.object.has_3d() && l.object.class == ObjectClass::Car;
        if let Some(frame) = gt.get_mut(&FrameKey::new(sequence.name.clone(), l.frame)) {
            frame.push(GtObject {
                object: l.object.clone(),
                track_id: Some(l.track_id),
                moving,
            });
        }
    }
    any.then_some(gt)
}

/// Moving-car recall of `labels` against `gt` at [`RECALL_BEV_IOU`].
fn moving_recall(gt: &Frames<GtObject>, sequence: &str, labels: &[TrackedObject]) -> RecallCount {
    let mut frames: Frames<ba2det_data::kitti::KittiObject> = Frames::new();
    for l in labels {
        frames
            .entry(FrameKey::new(sequence, l.frame))
            .or_default()
            .push(l.object.clone());
    }
    let cfg = PseudoLabelConfig {
        bev_iou_thresholds: vec![RECALL_BEV_IOU],
        motion: MotionFilter::Moving,
        ..PseudoLabelConfig::default()
    };
    let report = pseudo_label_quality(gt, &frames, &cfg, |_| true);
    RecallCount {
        matched: report.recall.first().map_or(0, |r| r.matched),
        gt: report.num_gt,
    }
}

/// The fingerprint of the detector's training labels: per training sequence in name order, the bytes of its
/// GBA label file and heading file in `RUN/pseudo`. The config is compared on its own (a changed config may
/// resume the old checkpoints; changed labels may not).
///
/// # Errors
/// [`TrainError::Output`] naming a file that exists but cannot be read.
fn detector_inputs(gba_dir: &Path, train_names: &[String]) -> Result<String, TrainError> {
    let mut names: Vec<&String> = train_names.iter().collect();
    names.sort_unstable();
    let mut fingerprint = Fingerprint::new();
    for name in names {
        fingerprint
            .bytes(name.as_bytes())
            .file(&RunLayout::label_file(gba_dir, name))?
            .file(&heading_file(gba_dir, name))?;
    }
    Ok(fingerprint.hex())
}

/// Trains (or reuses) the detector on the GBA labels; returns its summary and whether it was reused.
///
/// A finished detector is reused when its config is `detector_config` and it was trained on the same labels
/// (the fingerprint in `RUN/lba/detector/inputs.fingerprint`). Otherwise it trains, resuming the checkpoints
/// there only when the labels are the same.
fn detector_on_gba_labels(
    layout: &RunLayout,
    data: &Path,
    detector_config: &TrainingConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<(TrainSummary, bool), TrainError> {
    let dir = layout.lba_detector();
    let summary_path = dir.join(SUMMARY_FILE);
    let fingerprint_file = dir.join(FINGERPRINT_FILE);
    let inputs = detector_inputs(&layout.gba_labels(), &detector_config.data.train_sequences)?;
    let same_inputs = recorded(&fingerprint_file).as_deref() == Some(inputs.as_str());
    let finished = !options.fresh
        && same_inputs
        && summary_path.is_file()
        && dir.join(FINAL_MODEL_DIR).is_dir()
        && TrainingConfig::from_toml_file(&dir.join(RUN_CONFIG_FILE)).is_ok_and(|c| &c == detector_config);
    if finished {
        tracing::info!("lba: reusing the finished detector in {}", dir.display());
        return Ok((read_json(&summary_path)?, true));
    }
    // The summary marks a finished detector: removed before the new fingerprint is recorded, so that a killed
    // run never pairs the old weights with the new labels.
    if summary_path.is_file() {
        std::fs::remove_file(&summary_path)
            .map_err(|e| output_error(format!("{}: {e}", summary_path.display())))?;
    }
    record(&fingerprint_file, &inputs)?;
    let train_options = TrainOptions {
        resume: !options.fresh && same_inputs,
        skip_bad: options.skip_bad,
        progress: options.progress,
    };
    let labels = LabelSource::LabelSet(layout.gba_labels());
    let summary = train_detector(&dir, data, &labels, detector_config, device, &train_options)?;
    Ok((summary, false))
}

/// Runs the `lba` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// [`TrainError::Selection`] when the GBA labels of a training sequence are missing (run the `gba` stage
/// first); dataset, label, image and training errors naming the file; [`TrainError::Output`] when a video has
/// neither a reconstruction nor dataset poses, or its refinement fails.
pub fn run_lba(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<LbaSummary, TrainError> {
    let start = Instant::now();
    let layout = RunLayout::new(run);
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
        detector_on_gba_labels(&layout, data, &detector_config, device, options)?;
    let weights = layout.lba_detector().join(FINAL_MODEL_DIR);
    let predictor = Predictor::load(&weights, device)?;
    let out_dir = layout.lba_labels();
    let stage_dir = run.join("lba");
    let lba = &config.lba;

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
            moving_recall: None,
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
                .map_err(|e| output_error(format!("refining sequence {name}: {e}")))?;
            let (labels, modulo_pi) = merge_labels(&base, &base_modulo_pi, &refined, lba.merge);
            metrics.kept_detections = refined.kept_detections;
            metrics.tracks = refined.tracks.len();
            metrics.refined_tracks = refined.tracks.iter().filter(|t| t.refined).count();
            metrics.moving_tracks = refined.tracks.iter().filter(|t| t.refined && t.moving).count();
            if let Some(gt) = moving_ground_truth(&sequence) {
                let (gated, _) = gate_detections(&sequence, &detections, &lba.refine);
                metrics.moving_recall = Some(MovingRecall {
                    gba: moving_recall(&gt, name, &base),
                    detections: moving_recall(&gt, name, &gated),
                    refined: moving_recall(&gt, name, &refined.labels),
                    merged: moving_recall(&gt, name, &labels),
                });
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
        write_label_set(&out_dir, name, &labels, &modulo_pi).map_err(|e| {
            output_error(format!(
                "writing labels of {name} into {}: {e}",
                out_dir.display()
            ))
        })?;
        write_json_atomic(&provenance_path, &provenance)?;
        write_json_atomic(&metrics_path, &metrics)?;
        summary.sequences.push(metrics);
    }
    let mut total: Option<MovingRecall> = None;
    for r in summary.sequences.iter().filter_map(|s| s.moving_recall.as_ref()) {
        total.get_or_insert_with(MovingRecall::default).add(r);
    }
    summary.moving_recall = total;
    summary.seconds = start.elapsed().as_secs_f64();
    write_json_atomic(&stage_dir.join(LBA_METRICS_FILE), &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_data::kitti::KittiObject;
    use ba2det_data::synth::render_and_open;
    use ba2det_model::DetectorConfig;

    /// A stand-in for the GBA stage: the ground truth with the moving tracks 2D-only and the rest modulo π.
    fn write_gba_labels(data: &Path, layout: &RunLayout) {
        let dataset = TrackingDataset::open(data).unwrap();
        for name in dataset.sequence_names() {
            let s = dataset.load_sequence(&name).unwrap();
            let meta = s.meta.clone().unwrap();
            let mut modulo_pi = BTreeSet::new();
            let labels: Vec<TrackedObject> = s
                .labels
                .iter()
                .map(|l| {
                    let mut l = l.clone();
                    if meta.is_moving(l.track_id) == Some(true) {
                        l.object = KittiObject::new_2d(l.object.class.clone(), l.object.bbox);
                    } else if l.object.has_3d() {
                        modulo_pi.insert(l.track_id);
                    }
                    l
                })
                .collect();
            write_label_set(&layout.gba_labels(), &name, &labels, &modulo_pi).unwrap();
        }
    }

    /// A 128 × 64 detector trained for one step of 2 images.
    fn tiny_config() -> Ba2detConfig {
        let mut config = Ba2detConfig::default();
        config.detector.model = DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        };
        config.detector.data.batch_size = 2;
        config.detector.epochs = 1;
        config.detector.max_steps = Some(1);
        config
    }

    #[test]
    fn the_lba_section_round_trips_through_toml() {
        let mut config = Ba2detConfig::default();
        config.lba.refine.min_score = 0.4;
        config.lba.merge = MergePolicy::Replace;
        let text = config.to_toml().unwrap();
        let back: Ba2detConfig = toml::from_str(&text).unwrap();
        assert_eq!(back.lba, config.lba, "{text}");
        let partial: Ba2detConfig =
            toml::from_str("[lba]\nbatch_size = 2\n[lba.refine]\ngate_iou = 0.6\n").unwrap();
        assert_eq!((partial.lba.batch_size, partial.lba.refine.gate_iou), (2, 0.6));
        assert_eq!(partial.lba.refine.min_score, LbaConfig::default().min_score);
    }

    #[test]
    fn moving_recall_is_one_for_the_ground_truth_and_zero_for_2d_only_moving_lines() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let dataset = render_and_open(&data, 1, 1, 3, 0.25).unwrap();
        let layout = RunLayout::new(dir.path().join("run"));
        write_gba_labels(&data, &layout);
        let s = dataset.load_sequence(&dataset.sequence_names()[0]).unwrap();
        let gt = moving_ground_truth(&s).expect("the synthetic sequence has moving cars");
        let all = moving_recall(&gt, &s.name, &s.labels);
        assert!(all.gt > 0 && all.matched == all.gt, "{all:?}");
        let (gba, _) = read_label_set(&layout.gba_labels(), &s.name).unwrap();
        let none = moving_recall(&gt, &s.name, &gba);
        assert_eq!((none.matched, none.gt), (0, all.gt), "{none:?}");
    }

    #[test]
    fn the_stage_writes_a_label_set_and_metrics_and_a_second_run_reuses_them() {
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("data"), dir.path().join("run"));
        render_and_open(&data, 1, 2, 4, 0.25).unwrap();
        let layout = RunLayout::new(&run);
        let mut config = tiny_config();
        let options = StageOptions::default();
        let device = Device::default();

        let err = run_lba(&run, &data, &config, &device, &options).unwrap_err();
        assert!(err.to_string().contains("run the gba stage first"), "{err}");

        write_gba_labels(&data, &layout);
        let first = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(!first.detector_reused && first.sequences_reused == 0, "{first}");
        // Validation scores the held-out sequence's ground truth.
        let training = first.training.as_ref().unwrap();
        assert!(
            training.val_frames > 0 && training.validation.len() == 1,
            "{training:?}"
        );
        // The default split holds the last sequence out: one training video.
        assert_eq!(first.sequences.len(), 1, "{first}");
        let name = &first.sequences[0].sequence;
        let (labels, _) = read_label_set(&layout.lba_labels(), name).unwrap();
        let (base, _) = read_label_set(&layout.gba_labels(), name).unwrap();
        assert_eq!(labels.len(), base.len());
        // FillMissing never removes a GBA 3D box.
        assert!(
            first.sequences[0].merged_3d >= first.sequences[0].gba_3d,
            "{first}"
        );
        assert!(first.sequences[0].moving_recall.is_some(), "{first}");
        assert!(run.join("lba").join(LBA_METRICS_FILE).is_file());
        let provenance: LbaSequenceProvenance =
            read_json(&RunLayout::provenance_file(&layout.lba_labels(), name)).unwrap();
        let c = provenance.counts;
        assert_eq!(
            (provenance.labels, c.gba + c.tracking),
            (labels.len(), first.sequences[0].merged_3d),
            "{c:?}"
        );
        assert_eq!(c.gba, first.sequences[0].gba_3d, "{c:?}");

        let second = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(second.detector_reused && second.sequences_reused == 1, "{second}");
        assert_eq!(second.sequences, first.sequences);
        // A changed detector config trains on (resuming its checkpoint) and refines again.
        config.detector.epochs = 2;
        config.detector.max_steps = Some(2);
        let third = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(!third.detector_reused && third.sequences_reused == 0, "{third}");
        assert_eq!(third.training.as_ref().map(|t| t.steps), Some(2), "{third}");
    }

    /// The finished detector is reused only while the GBA labels it trained on are unchanged: new GBA labels
    /// under the same config train it again from scratch and refine every video again.
    #[test]
    fn changed_gba_labels_retrain_the_finished_detector_under_the_same_config() {
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("data"), dir.path().join("run"));
        render_and_open(&data, 1, 2, 4, 0.25).unwrap();
        let layout = RunLayout::new(&run);
        let config = tiny_config();
        let (device, options) = (Device::default(), StageOptions::default());
        write_gba_labels(&data, &layout);
        let first = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(!first.detector_reused, "{first}");
        let again = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(again.detector_reused && again.sequences_reused == 1, "{again}");

        // The GBA stage ran again and one track lost its labels.
        let name = &first.sequences[0].sequence;
        let (labels, heading) = read_label_set(&layout.gba_labels(), name).unwrap();
        let dropped = labels[0].track_id;
        let kept: Vec<TrackedObject> = labels.into_iter().filter(|l| l.track_id != dropped).collect();
        write_label_set(&layout.gba_labels(), name, &kept, &heading.modulo_pi_tracks).unwrap();
        let changed = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(
            !changed.detector_reused && changed.sequences_reused == 0,
            "{changed}"
        );
        // Started over and took its step (resuming the finished checkpoint would take none).
        let training = changed.training.as_ref().unwrap();
        assert!(
            training.steps == 1 && training.steps_per_second > 0.0,
            "{training:?}"
        );
        assert_eq!(changed.sequences[0].labels, kept.len(), "{changed}");
        let last = run_lba(&run, &data, &config, &device, &options).unwrap();
        assert!(last.detector_reused, "{last}");
    }

    /// Base: the ground truth with the moving cars 2D-only; merged: the ground truth, as if tracking had filled
    /// every moving car with a moving box and one static track with a modulo-π box.
    #[test]
    fn provenance_names_the_gba_and_the_tracked_lines_and_the_moving_tracks() {
        let dir = tempfile::tempdir().unwrap();
        let dataset = render_and_open(&dir.path().join("data"), 1, 1, 3, 0.25).unwrap();
        let s = dataset.load_sequence("0000").unwrap();
        let meta = s.meta.clone().unwrap();
        let is_moving = |l: &TrackedObject| meta.is_moving(l.track_id) == Some(true);
        let mut base = s.labels.clone();
        let static_track = s
            .labels
            .iter()
            .find(|l| l.object.has_3d() && !is_moving(l) && l.object.class != ObjectClass::DontCare)
            .unwrap()
            .track_id;
        for l in base
            .iter_mut()
            .filter(|l| is_moving(l) || l.track_id == static_track)
        {
            l.object = KittiObject::new_2d(l.object.class.clone(), l.object.bbox);
        }
        let merged = s.labels.clone();
        let tracked_modulo_pi = BTreeSet::from([static_track]);
        let p = lba_provenance(
            "0000",
            &base,
            &merged,
            &BTreeSet::new(),
            &tracked_modulo_pi,
            false,
            MergePolicy::FillMissing,
        );
        let cared = |l: &&TrackedObject| l.object.class != ObjectClass::DontCare;
        let moving_3d = merged
            .iter()
            .filter(cared)
            .filter(|l| l.object.has_3d() && is_moving(l))
            .count();
        let static_lines = merged.iter().filter(|l| l.track_id == static_track).count();
        assert!(moving_3d > 0, "the synthetic sequence has moving cars");
        assert_eq!(p.labels, merged.len());
        assert_eq!(
            (p.counts.tracking, p.counts.tracking_moving),
            (moving_3d + static_lines, moving_3d),
            "{:?}",
            p.counts
        );
        assert_eq!(
            p.counts.gba + p.counts.tracking + p.counts.two_d_only,
            merged.iter().filter(cared).count(),
            "{:?}",
            p.counts
        );
        assert_eq!(p.counts.gba, count_3d(&base), "{:?}", p.counts);
        let track = p.tracks.iter().find(|t| t.track_id == static_track).unwrap();
        assert_eq!(
            (track.moving, track.tracking_frames.len()),
            (Some(false), static_lines)
        );
        for t in &p.tracks {
            let tracked = !t.tracking_frames.is_empty();
            assert_eq!(t.moving.is_some(), tracked, "{t:?}");
            if t.moving == Some(true) {
                assert_eq!(meta.is_moving(t.track_id), Some(true), "{t:?}");
            }
        }
        // Copied ground truth is ground truth, whatever the tracker thought.
        let gt = lba_provenance(
            "0000",
            &merged,
            &merged,
            &BTreeSet::new(),
            &BTreeSet::new(),
            true,
            MergePolicy::FillMissing,
        );
        assert_eq!(gt.counts.ground_truth, count_3d(&merged), "{:?}", gt.counts);
        assert_eq!(gt.counts.gba + gt.counts.tracking, 0, "{:?}", gt.counts);
    }
}
