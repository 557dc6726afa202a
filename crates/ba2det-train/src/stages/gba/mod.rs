//! The `gba` stage: reconstruction (cached per sequence), DoubleClustering, box fitting, GBA-Learner training
//! and completion → `RUN/pseudo` (issue 7).
//!
//! ```text
//! training sequences ─┬ gt_fraction's share ─ 3D ground truth ───────────────────────────────┐
//!                     └ the rest ─ SfM (RUN/reconstruction/SSSS, cached) ─ clustering + box fit ┤
//!                                          │                  └▶ RUN/pseudo-boxfit (ablation)  │
//!                complete objects ─ degraded copies ─ train G_θ (RUN/gba, cached)              │
//!                incomplete objects ─ G_θ ─ confident boxes ─────────────────────────────────▶ RUN/pseudo
//! ```
//! No 3D ground truth is read for the pseudo-labelled sequences (it is drawn in the pictures only). Moving
//! objects and objects without a usable cluster stay 2D-only. With fewer complete objects than
//! [`GbaConfig::min_complete_objects`] the learner is not trained and `RUN/pseudo` gets the box-fit labels.
//! A G_θ checkpoint in `RUN/gba` is reused only while the fingerprint of its inputs (config, reconstructions,
//! box-fit labels, as 64-bit FNV-1a) is the one recorded with it.
//!
//! Split into the object evidence and its encoding ([`evidence`]), the training samples ([`occlusion`]),
//! the learner's training and prediction ([`learner`]) and the stage driver (this file and [`output`]).

pub mod evidence;
pub mod learner;
pub mod occlusion;
pub mod output;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{read_json, write_atomic, write_json_atomic};
use ba2det_data::kitti::TrackingDataset;
use ba2det_data::kitti::dataset::Sequence;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::sfm::PoseMode;
use ba2det_geom::track2d::LabelledBox;
use ba2det_geom::{Box2d, Reconstruction};
use ba2det_model::{GbaLearner, GbaLearnerConfig, load_gba_checkpoint, save_gba_checkpoint};
use ba2det_pipeline::PipelineError;
use ba2det_pipeline::pseudo::{FrameLabels, Provenance, PseudoLabels, frame_labels, pseudo_label};
use ba2det_pipeline::reconstruct::{SequenceReport, open_sequences, reconstruct_sequence};
use burn::prelude::Device;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use self::evidence::ObjectEvidence;
use self::learner::{
    CompleteObject, CompletionSource, LearnedBox, TrainReport, predict_boxes, train_learner,
};
use self::occlusion::OcclusionConfig;
use self::output::{
    ProvenanceCounts, write_boxfit_set, write_final_set, write_ground_truth_set, write_two_d_set,
};
use super::fingerprint::{FINGERPRINT_FILE, Fingerprint, forget, record, recorded};
use super::{Ba2detConfig, RunLayout, StageOptions, gt_sequences};
use crate::TrainError;
use crate::dataset::split_sequences;

/// Whether the GBA-Learner completes the incomplete objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GbaMode {
    /// Train G_θ and add its confident boxes.
    Learner,
    /// Box-fit labels only (the ablation baseline).
    BoxFitOnly,
}

/// Settings of the GBA-Learner and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GbaConfig {
    /// Learner or box fit only.
    pub mode: GbaMode,
    /// The class G_θ learns (its box-fit prior is the size reference); other classes keep their box-fit labels.
    pub class: String,
    /// Network sizes (its feature counts and prior are set by the stage).
    pub model: GbaLearnerConfig,
    /// How complete objects are degraded into training samples.
    pub occlusion: OcclusionConfig,
    /// Degraded copies of each complete object per epoch (plus the object itself).
    pub samples_per_object: usize,
    /// Training epochs (fresh degraded copies every epoch).
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch_size: usize,
    /// AdamW learning rate (decayed linearly to a tenth).
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Stop after this many optimiser steps (`None`: every epoch).
    pub max_steps: Option<usize>,
    /// Fewest complete objects to train G_θ on; with fewer the stage falls back to box-fit labels.
    pub min_complete_objects: usize,
    /// Fewest cluster points an incomplete object needs to be completed.
    pub min_points: usize,
    /// G_θ boxes with a lower confidence are not written (the object stays as box fit left it).
    pub min_confidence: f64,
    /// G_θ boxes whose projections agree less than this with the object's 2D boxes (trimmed mean 2D IoU,
    /// [`ba2det_geom::boxfit::box_agreement`]) are not written either; 0 switches the check off. The network's
    /// confidence is learned on degraded copies of the training objects themselves and passes nearly every
    /// box; the 2D boxes are independent evidence. Default 0.7 (`examples/gba_ablation --rendered-only
    /// --sequences=12`): against 0.6, precision 0.62–0.80 → 0.74–0.85 and recall 0.21–0.34 → 0.13–0.26 on seeds
    /// 401, 402, 404; on the fresh seeds 405–407 precision 0.75 / 0.85 / 0.84 (pooled 0.82) at recall 0.15–0.24
    /// against 0.03–0.07 from box fitting alone.
    pub min_agreement: f64,
    /// G_θ's box has its side faces refined against the 2D boxes, as box fitting refines its own
    /// ([`ba2det_geom::boxfit::refine_to_boxes`]).
    pub refine_learned: bool,
    /// An incomplete object's fitted box (prior-completed, refined) competes with G_θ's on the agreement with
    /// the 2D boxes; the better one is written.
    pub select_by_agreement: bool,
    /// A prediction counts as right, for the confidence target, at this BEV IoU with its target.
    pub correct_iou: f64,
    /// Seed of the sample generation.
    pub seed: u64,
}

impl Default for GbaConfig {
    /// Learner on, cars, 12 degraded copies per complete object, 40 epochs of batches of 32 at AdamW 2e-3
    /// (≈ 1 min on 2 cores for ~40 complete objects), at least 5 complete objects and 8 points, confidence
    /// ≥ 0.5, "right" at BEV IoU ≥ 0.5.
    fn default() -> Self {
        Self {
            mode: GbaMode::Learner,
            class: "Car".into(),
            model: GbaLearnerConfig::default(),
            occlusion: OcclusionConfig::default(),
            samples_per_object: 12,
            epochs: 40,
            batch_size: 32,
            learning_rate: 2e-3,
            weight_decay: 1e-4,
            max_steps: None,
            min_complete_objects: 5,
            min_points: 8,
            min_confidence: 0.5,
            min_agreement: 0.7,
            refine_learned: true,
            select_by_agreement: true,
            correct_iou: 0.5,
            seed: 7,
        }
    }
}

/// What became of the learner in this run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LearnerStatus {
    /// Trained in this invocation.
    Trained,
    /// Loaded from `RUN/gba` (a resumed run whose reconstructions, box fits and config are unchanged).
    Cached,
    /// [`GbaMode::BoxFitOnly`] (or not run yet).
    #[default]
    Disabled,
    /// Too few complete objects: the labels are box-fit only.
    TooFewCompleteObjects {
        /// Complete objects found.
        found: usize,
        /// [`GbaConfig::min_complete_objects`].
        needed: usize,
    },
}

/// Wall times of the stage's parts, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GbaTimings {
    /// Reconstructions (0 when all were cached).
    pub reconstruction_s: f64,
    /// Clustering and box fitting.
    pub pseudo_s: f64,
    /// G_θ training.
    pub training_s: f64,
    /// G_θ prediction and writing the label sets.
    pub completion_s: f64,
    /// The whole stage.
    pub total_s: f64,
}

/// What the `gba` stage reports (also `RUN/gba/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct GbaSummary {
    /// Training sequences labelled.
    pub sequences: Vec<String>,
    /// Those labelled with their 3D ground truth.
    pub gt_sequences: Vec<String>,
    /// Sequences whose reconstruction was reused from the run folder.
    pub cached_reconstructions: Vec<String>,
    /// Sequences that could not be reconstructed (all their labels 2D-only), with the reason.
    pub skipped: Vec<(String, String)>,
    /// Objects by provenance in `RUN/pseudo-boxfit`.
    pub boxfit_counts: ProvenanceCounts,
    /// Objects by provenance in `RUN/pseudo`.
    pub final_counts: ProvenanceCounts,
    /// Label lines with 3D fields in `RUN/pseudo-boxfit` and `RUN/pseudo`.
    pub labels_3d: (usize, usize),
    /// What became of the learner.
    pub learner: LearnerStatus,
    /// Its training, when trained now or cached with the run.
    pub training: Option<TrainReport>,
    /// Incomplete objects G_θ was asked to complete, and how many it was confident about.
    pub completion: (usize, usize),
    /// Timings.
    pub timings: GbaTimings,
    /// `RUN/pseudo`.
    pub labels: PathBuf,
}

impl std::fmt::Display for GbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "stage gba: {} sequences ({} with 3D ground truth, {} reconstructions cached, {} skipped) → {}",
            self.sequences.len(),
            self.gt_sequences.len(),
            self.cached_reconstructions.len(),
            self.skipped.len(),
            self.labels.display()
        )?;
        writeln!(
            f,
            "  box fit: {}; {} 3D label lines",
            self.boxfit_counts, self.labels_3d.0
        )?;
        let learner = match &self.learner {
            LearnerStatus::Trained => "trained".to_string(),
            LearnerStatus::Cached => "loaded from the run folder".to_string(),
            LearnerStatus::Disabled => "off (box fit only)".to_string(),
            LearnerStatus::TooFewCompleteObjects { found, needed } => {
                format!("not trained: {found} complete objects < {needed} needed; labels are box fit only")
            }
        };
        write!(f, "  G_θ {learner}")?;
        if let Some(t) = &self.training {
            write!(
                f,
                " on {} objects ({} samples/epoch, {} epochs, {} steps, {:.0} s): loss {:.3} → {:.3}, {:.0} % right",
                t.objects,
                t.samples_per_epoch,
                t.epochs,
                t.steps,
                t.seconds,
                t.first_epoch_loss[0],
                t.last_epoch_loss[0],
                100.0 * t.last_epoch_correct
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "  completion: {} of {} incomplete objects confident; final: {}; {} 3D label lines",
            self.completion.1, self.completion.0, self.final_counts, self.labels_3d.1
        )?;
        write!(
            f,
            "  time: reconstruction {:.0} s, clustering {:.1} s, training {:.0} s, completion {:.1} s, total {:.0} s",
            self.timings.reconstruction_s,
            self.timings.pseudo_s,
            self.timings.training_s,
            self.timings.completion_s,
            self.timings.total_s
        )
    }
}

/// File of the training report inside `RUN/gba`.
pub const TRAINING_FILE: &str = "training.json";
/// File of the stage's metrics inside `RUN/gba`.
pub const METRICS_FILE: &str = "metrics.json";

fn pipeline_error(e: PipelineError) -> TrainError {
    match e {
        PipelineError::Dataset(d) => TrainError::Dataset(d),
        other => TrainError::Output(other.to_string()),
    }
}

/// One pseudo-labelled sequence, held in memory between the stage's passes.
pub struct LabelledSequence {
    /// The sequence's name.
    pub name: String,
    /// Its 2D labels frame by frame.
    pub frames: Vec<FrameLabels>,
    /// Its reconstruction.
    pub reconstruction: Reconstruction,
    /// Clustering and box fitting.
    pub result: PseudoLabels,
}

impl LabelledSequence {
    /// Pseudo-labels a reconstruction whose 2D boxes come as [`LabelledBox`]es (e.g. a synthetic scene of
    /// [`ba2det_geom::cluster::synthetic`], for measurements); frame `i` of the labels is frame `i` of the
    /// reconstruction.
    ///
    /// # Errors
    /// [`TrainError::Output`] when the reconstruction and the boxes disagree on the number of frames.
    pub fn from_boxes(
        name: &str,
        reconstruction: Reconstruction,
        boxes_per_frame: &[Vec<LabelledBox>],
        pseudo: &ba2det_pipeline::pseudo::PseudoConfig,
    ) -> Result<Self, TrainError> {
        let frames: Vec<FrameLabels> = boxes_per_frame
            .iter()
            .enumerate()
            .map(|(f, boxes)| FrameLabels {
                frame: f as u32,
                labels: boxes
                    .iter()
                    .map(|b| TrackedObject {
                        frame: f as u32,
                        track_id: b.track_id.unwrap_or(-1),
                        object: KittiObject::new_2d(
                            ObjectClass::parse(&b.class).unwrap_or(ObjectClass::DontCare),
                            b.bbox,
                        ),
                    })
                    .collect(),
            })
            .collect();
        let result = pseudo_label(name, &reconstruction, &frames, pseudo).map_err(pipeline_error)?;
        Ok(Self {
            name: name.to_string(),
            frames,
            reconstruction,
            result,
        })
    }

    /// The 2D boxes of each frame, as the clustering indexes them.
    pub fn boxes(&self) -> Vec<Vec<Box2d>> {
        self.frames
            .iter()
            .map(|f| f.labels.iter().map(|l| l.object.bbox).collect())
            .collect()
    }

    /// The evidence of object `index` of the clustering.
    pub fn evidence(&self, index: usize, boxes: &[Vec<Box2d>]) -> Option<ObjectEvidence> {
        let object = self.result.objects.get(index)?;
        Some(ObjectEvidence::from_cluster(&self.reconstruction, object, boxes))
    }
}

/// The complete objects of `class` in `sequences`: training data for G_θ.
pub fn complete_objects(sequences: &[LabelledSequence], class: &str) -> Vec<CompleteObject> {
    let mut out = Vec::new();
    for s in sequences {
        let boxes = s.boxes();
        for (i, record) in s.result.provenance.objects.iter().enumerate() {
            if record.provenance != Provenance::Complete || record.class != class {
                continue;
            }
            let (Some(target), Some(evidence)) = (record.box_in_world, s.evidence(i, &boxes)) else {
                continue;
            };
            out.push(CompleteObject {
                evidence,
                target_in_world: target,
                ground: s.reconstruction.ground_plane,
                camera: s.reconstruction.camera,
            });
        }
    }
    out
}

/// Whether G_θ should complete object `record`: an incomplete fit, or a plausible static cluster with enough
/// points that got no box, of the learner's class.
fn wants_completion(record: &ba2det_pipeline::pseudo::ObjectProvenance, config: &GbaConfig) -> bool {
    record.class == config.class
        && record.point_count >= config.min_points
        && match record.provenance {
            Provenance::Incomplete => true,
            Provenance::TwoDOnly => record.outcome == ba2det_geom::cluster::ClusterOutcome::Object,
            _ => false,
        }
}

/// Completes the incomplete objects of one sequence with G_θ: the boxes per object index (`None`: not asked
/// or not confident), and how many were asked.
///
/// # Errors
/// [`TrainError::Model`] for batching or readback failures.
pub fn complete_sequence(
    sequence: &LabelledSequence,
    model: &GbaLearner,
    model_config: &GbaLearnerConfig,
    config: &GbaConfig,
    boxfit: &ba2det_geom::boxfit::BoxFitConfig,
    device: &Device,
) -> Result<(Vec<Option<LearnedBox>>, usize), TrainError> {
    let records = &sequence.result.provenance.objects;
    let mut out = vec![None; records.len()];
    let Some(prior) = boxfit.priors.get(&config.class) else {
        return Ok((out, 0));
    };
    let boxes = sequence.boxes();
    let asked: Vec<(usize, ObjectEvidence)> = records
        .iter()
        .enumerate()
        .filter(|(_, r)| wants_completion(r, config))
        .filter_map(|(i, _)| sequence.evidence(i, &boxes).map(|e| (i, e)))
        .collect();
    let ground = sequence.reconstruction.ground_plane;
    let inputs: Vec<(&ObjectEvidence, Option<&ba2det_geom::Plane>)> =
        asked.iter().map(|(_, e)| (e, ground.as_ref())).collect();
    let predicted = predict_boxes(
        model,
        model_config,
        &inputs,
        &sequence.reconstruction.camera,
        prior,
        boxfit,
        config.seed,
        device,
    )?;
    for ((i, _), p) in asked.iter().zip(predicted) {
        out[*i] = choose_box(sequence, *i, p, boxfit, config);
    }
    Ok((out, asked.len()))
}

/// The box written for object `index`, chosen with the 2D boxes as the judge.
///
/// Candidates: G_θ's box when its confidence reaches [`GbaConfig::min_confidence`] (its side faces refined
/// against the 2D boxes, as box fitting does, when [`GbaConfig::refine_learned`] and the object was seen over
/// the refinement's view span), and, with [`GbaConfig::select_by_agreement`], the object's own fitted box when
/// box fitting gave one. The candidate agreeing best with the object's 2D boxes (trimmed mean 2D IoU of its
/// projections, [`ba2det_geom::boxfit::box_agreement`]) wins when it reaches [`GbaConfig::min_agreement`].
/// Objects with too few untruncated frames to score keep G_θ's box on its confidence alone; with
/// `min_agreement` 0 G_θ's confident box is taken as it is.
fn choose_box(
    sequence: &LabelledSequence,
    index: usize,
    learned: Option<LearnedBox>,
    boxfit: &ba2det_geom::boxfit::BoxFitConfig,
    config: &GbaConfig,
) -> Option<LearnedBox> {
    let confident = learned.filter(|l| l.confidence >= config.min_confidence);
    if config.min_agreement <= 0.0 {
        return confident;
    }
    let object = sequence.result.objects.get(index)?;
    let record = sequence.result.provenance.objects.get(index)?;
    let annotated: Vec<(usize, Box2d)> = object
        .boxes
        .iter()
        .filter_map(|b| {
            let label = sequence.frames.get(b.frame)?.labels.get(b.box_index)?;
            Some((b.frame, label.object.bbox))
        })
        .collect();
    let reconstruction = &sequence.reconstruction;
    let agreement = |b: &ba2det_geom::Box3d| {
        ba2det_geom::boxfit::box_agreement(b, reconstruction, annotated.iter().copied(), &boxfit.agreement)
            .trimmed_mean_iou
    };
    let mut candidates: Vec<(LearnedBox, Option<f64>)> = Vec::new();
    if let Some(mut l) = confident {
        if config.refine_learned
            && let Some(prior) = boxfit.priors.get(&record.class)
        {
            let points: Vec<nalgebra::Point3<f64>> = object
                .points
                .iter()
                .map(|&p| reconstruction.points[p].position_in_world)
                .collect();
            let span = record.view_span_deg.unwrap_or(0.0).to_radians();
            l.box_in_world = ba2det_geom::boxfit::refine_with_prior(
                &l.box_in_world,
                span,
                reconstruction,
                &annotated,
                &points,
                prior,
                boxfit,
            );
        }
        let a = agreement(&l.box_in_world);
        l.agreement = a;
        candidates.push((l, a));
    }
    if config.select_by_agreement
        && record.provenance == Provenance::Incomplete
        && let Some(fitted) = record.box_in_world
    {
        let a = agreement(&fitted);
        if a.is_some() {
            candidates.push((
                LearnedBox {
                    box_in_world: fitted,
                    confidence: confident.map_or(0.0, |l| l.confidence),
                    agreement: a,
                    source: CompletionSource::BoxFit,
                },
                a,
            ));
        }
    }
    let best = candidates
        .iter()
        .filter(|(_, a)| a.is_some())
        .max_by(|x, y| x.1.unwrap_or(0.0).total_cmp(&y.1.unwrap_or(0.0)));
    match best {
        Some((l, Some(a))) => (*a >= config.min_agreement).then_some(*l),
        // Nothing could be scored: G_θ's confident box stands on its confidence.
        _ => candidates.first().map(|(l, _)| *l),
    }
}

/// The sequence's reconstruction: the cached `reconstruction.json` unless `fresh`, else SfM with the dataset's
/// poses when it has them for every frame. `Ok(None)` with the reason when it cannot be reconstructed.
fn reconstruction(
    layout: &RunLayout,
    data: &Path,
    name: &str,
    config: &Ba2detConfig,
    options: &StageOptions,
) -> Result<(Result<Reconstruction, String>, bool), TrainError> {
    let dir = layout.reconstruction_dir(name);
    let cached = layout.reconstruction_file(name);
    let report_path = dir.join("report.json");
    if !options.fresh {
        if cached.is_file() {
            return Ok((Ok(read_json(&cached)?), true));
        }
        if report_path.is_file() {
            let report: SequenceReport = read_json(&report_path)?;
            if let Some(reason) = report.skipped {
                return Ok((Err(reason), true));
            }
        }
    }
    let input = open_sequences(data, Some(name))
        .map_err(pipeline_error)?
        .into_iter()
        .next()
        .ok_or_else(|| TrainError::Selection(format!("no sequence {name} in {}", data.display())))?;
    let mut sfm = config.sfm.clone();
    sfm.pose_mode = match &input.poses {
        Some(p) if p.len() >= input.image_paths.len() => PoseMode::Given,
        _ => PoseMode::Estimate,
    };
    let bar = if options.progress {
        ProgressBar::new(input.image_paths.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "reconstruct {name} {{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} frames"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = reconstruct_sequence(&input, &sfm, &dir, &|done, _| bar.set_position(done as u64))
        .map_err(pipeline_error)?;
    bar.finish_and_clear();
    if let Some(reason) = report.skipped {
        return Ok((Err(reason), false));
    }
    Ok((Ok(read_json(&cached)?), false))
}

/// The fingerprint of what G_θ trains on: the `gba` and `pseudo` config sections and, per pseudo-labelled
/// sequence in name order, its reconstruction (`RUN/reconstruction/SSSS/reconstruction.json`) and its box-fit
/// labels and provenance (`RUN/pseudo-boxfit`), from which the complete objects are drawn. A cached G_θ is
/// reused only under the same fingerprint, so recomputed reconstructions or box fits retrain it.
///
/// # Errors
/// [`TrainError::Output`] naming a file that exists but cannot be read.
fn learner_inputs(
    layout: &RunLayout,
    labelled: &[LabelledSequence],
    config: &Ba2detConfig,
) -> Result<String, TrainError> {
    let mut fingerprint = Fingerprint::new();
    fingerprint.json(&config.gba)?.json(&config.pseudo)?;
    let mut names: Vec<&str> = labelled.iter().map(|s| s.name.as_str()).collect();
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

/// The modulo-π track ids of a box-fit result: every object whose label lines carry a fitted box.
fn fitted_tracks(result: &PseudoLabels, write_incomplete: bool) -> BTreeSet<i64> {
    result
        .provenance
        .objects
        .iter()
        .filter(|r| match r.provenance {
            Provenance::Complete => true,
            Provenance::Incomplete => write_incomplete,
            _ => false,
        })
        .map(|r| r.track_id)
        .collect()
}

/// Runs the `gba` stage on the training sequences of `data` into `run` (see the module docs).
///
/// # Errors
/// Dataset errors naming the file (a bad sequence is skipped with a warning under `options.skip_bad`);
/// [`TrainError::Selection`] for an empty training split; [`TrainError::Output`] when the run folder cannot be
/// written; [`TrainError::Model`] for checkpoint failures; [`TrainError::NonFiniteLoss`] when G_θ diverges.
pub fn run_gba(
    run: &Path,
    data: &Path,
    config: &Ba2detConfig,
    device: &Device,
    options: &StageOptions,
) -> Result<GbaSummary, TrainError> {
    let start = Instant::now();
    let layout = RunLayout::new(run);
    std::fs::create_dir_all(layout.gba_dir())
        .map_err(|e| TrainError::Output(format!("{}: {e}", layout.gba_dir().display())))?;
    let toml = config.to_toml().map_err(TrainError::Output)?;
    write_atomic(&layout.config_file(), toml.as_bytes())?;

    let dataset = TrackingDataset::open(data)?;
    let (train, _val) = split_sequences(
        &dataset.sequence_names(),
        &config.detector.data.train_sequences,
        &config.detector.data.val_sequences,
    )?;
    let gt = gt_sequences(&train, config.gt_fraction);
    let write_incomplete = config.pseudo.incomplete == ba2det_pipeline::pseudo::IncompletePolicy::FittedBox;
    let mut timings = GbaTimings::default();
    let mut summary = GbaSummary {
        sequences: Vec::new(),
        gt_sequences: Vec::new(),
        cached_reconstructions: Vec::new(),
        skipped: Vec::new(),
        boxfit_counts: ProvenanceCounts::default(),
        final_counts: ProvenanceCounts::default(),
        labels_3d: (0, 0),
        learner: LearnerStatus::Disabled,
        training: None,
        completion: (0, 0),
        timings,
        labels: layout.gba_labels(),
    };

    // Pass 1: ground truth, or reconstruction + clustering + box fit, per sequence.
    let mut labelled: Vec<LabelledSequence> = Vec::new();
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
        let result = pseudo_label(name, &reconstruction, &frames, &config.pseudo).map_err(pipeline_error)?;
        timings.pseudo_s += t.elapsed().as_secs_f64();
        let modulo_pi = fitted_tracks(&result, write_incomplete);
        write_boxfit_set(&layout, &reconstruction, &result, &frames, &modulo_pi)?;
        summary.boxfit_counts += ProvenanceCounts::of(&result.provenance.objects);
        labelled.push(LabelledSequence {
            name: name.clone(),
            frames,
            reconstruction,
            result,
        });
    }

    // Pass 2: the learner, trained on the complete objects of every sequence (or loaded from the run).
    let t = Instant::now();
    let prior = config.pseudo.boxfit.priors.get(&config.gba.class).copied();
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
            let inputs = learner_inputs(&layout, &labelled, config)?;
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
                let objects = complete_objects(&labelled, &config.gba.class);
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
    timings.training_s = t.elapsed().as_secs_f64();

    // Pass 3: completion and the final label set.
    let t = Instant::now();
    for sequence in &labelled {
        let (learned, asked) = match &learner {
            Some((model, model_config)) => complete_sequence(
                sequence,
                model,
                model_config,
                &config.gba,
                &config.pseudo.boxfit,
                device,
            )?,
            None => (vec![None; sequence.result.provenance.objects.len()], 0),
        };
        summary.completion.0 += asked;
        summary.completion.1 += learned.iter().flatten().count();
        let counts = write_final_set(&layout, sequence, &learned, write_incomplete)?;
        summary.final_counts += counts;
    }
    timings.completion_s = t.elapsed().as_secs_f64();
    summary.labels_3d = output::count_3d_lines(&layout, &summary.sequences)?;
    timings.total_s = start.elapsed().as_secs_f64();
    summary.timings = timings;
    write_json_atomic(&layout.gba_dir().join(METRICS_FILE), &summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests;
