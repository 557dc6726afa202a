//! The figures of the demo report: detectors scored on held-out sequences, label sets scored against the
//! hidden ground truth of the training sequences, the overlay picture, and the markdown report itself.
//!
//! Detectors are scored exactly as per-epoch validation does (the same resizing and decoding, cars within the
//! configured distance, Waymo-style 3D AP@0.5 and LET-AP/APL/APH@0.5). Label sets are scored with
//! [`ba2det_eval::pseudo_label_quality`] at BEV IoU 0.5.

use std::fmt::Write as _;
use std::path::Path;

use ba2det_data::kitti::{KittiObject, ObjectClass, TrackingDataset};
use ba2det_data::viz::{self, BevCanvas};
use ba2det_eval::{
    Breakdown, Frames, GtObject, Layout, MotionFilter, PseudoLabelConfig, WaymoMatch, load_labels,
    pseudo_label_quality,
};
use ba2det_model::{DecodeConfig, load_checkpoint};
use burn::prelude::Device;
use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::batcher::{DetectionBatcher, load_rgb, resized_camera};
use crate::config::DataConfig;
use crate::dataset::{DetectionDataset, DetectionItem};
use crate::validation::{evaluate_items, frame_objects, predict_items_scored};

/// The BEV / LET IoU threshold of every figure in the report.
pub const REPORT_IOU: f64 = 0.5;
/// Below this LET-AP of the fully supervised detector the report says its comparisons are noise.
pub const NOISE_LET_AP: f64 = 0.05;

/// Held-out figures of one detector (fractions in [0, 1]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectorMetrics {
    /// Waymo-style 3D AP at 3D IoU 0.5, cars.
    pub ap3d_05: f64,
    /// LET-AP at LET-IoU 0.5.
    pub let_ap: f64,
    /// LET-APL (longitudinal-affinity weighted) at LET-IoU 0.5.
    pub let_apl: f64,
    /// LET-APH (heading weighted) at LET-IoU 0.5.
    pub let_aph: f64,
    /// Frames scored.
    pub frames: usize,
    /// Ground-truth objects scored (all classes after the distance filter).
    pub gt_objects: usize,
    /// Predictions scored.
    pub predictions: usize,
}

impl DetectorMetrics {
    /// Whether every figure is a finite number.
    pub fn is_finite(&self) -> bool {
        [self.ap3d_05, self.let_ap, self.let_apl, self.let_aph]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// Scores per-frame predictions of `items` against their labels: cars within `max_distance` metres.
pub fn detector_metrics(
    items: &[DetectionItem],
    predictions: &[Vec<KittiObject>],
    max_distance: f64,
) -> DetectorMetrics {
    let report = evaluate_items(items, predictions, max_distance);
    let waymo = |matching| {
        report
            .waymo
            .get(&ObjectClass::Car, matching, REPORT_IOU, &Breakdown::All)
            .cloned()
    };
    let (iou3d, let_match) = (waymo(WaymoMatch::Iou3d), waymo(WaymoMatch::Let));
    let clamp = |v: Option<f64>| v.unwrap_or(0.0).max(0.0);
    DetectorMetrics {
        ap3d_05: clamp(iou3d.as_ref().map(|r| r.ap)),
        let_ap: clamp(let_match.as_ref().map(|r| r.ap)),
        let_apl: clamp(let_match.as_ref().map(|r| r.apl)),
        let_aph: clamp(let_match.as_ref().map(|r| r.aph)),
        frames: report.summary.frames,
        gt_objects: report.summary.gt_objects,
        predictions: report.summary.predictions,
    }
}

/// A detector's predictions on held-out frames, with their figures.
#[derive(Debug, Clone)]
pub struct HeldOutEvaluation {
    /// The figures.
    pub metrics: DetectorMetrics,
    /// The frames scored.
    pub items: Vec<DetectionItem>,
    /// Each frame's predictions.
    pub predictions: Vec<Vec<KittiObject>>,
    /// The heatmap score of each of `predictions` (their `score` includes the depth confidence when the decode
    /// config asks for it).
    pub heatmap_scores: Vec<Vec<f64>>,
}

/// Runs the checkpoint `weights` on every `frame_step`-th frame of `sequences` of the KITTI tracking folder
/// `data_root` and scores it (cars within `max_distance` metres).
///
/// # Errors
/// The checkpoint's error naming the file; dataset and image errors naming the file.
pub fn evaluate_detector(
    weights: &Path,
    data_root: &Path,
    sequences: &[String],
    frame_step: usize,
    decode: &DecodeConfig,
    max_distance: f64,
    device: &Device,
) -> Result<HeldOutEvaluation, TrainError> {
    let (model, model_config) = load_checkpoint(weights, device)?;
    let dataset = TrackingDataset::open(data_root)?;
    let items = DetectionDataset::from_tracking(&dataset, sequences, frame_step, false)?
        .items()
        .to_vec();
    let batcher = DetectionBatcher::new(
        model_config,
        // Each held-out image is read once: nothing to cache.
        DataConfig {
            image_cache_mib: 0,
            ..DataConfig::default()
        },
    );
    let scored = predict_items_scored(&model, &batcher, &items, decode, 4, device)?;
    let heatmap_scores = scored
        .iter()
        .map(|frame| frame.iter().map(|s| s.heatmap_score).collect())
        .collect();
    let predictions = frame_objects(scored);
    Ok(HeldOutEvaluation {
        metrics: detector_metrics(&items, &predictions, max_distance),
        items,
        predictions,
        heatmap_scores,
    })
}

/// How well a label set matches the hidden ground truth (cars, BEV IoU 0.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelQuality {
    /// 3D labels within the distance limit.
    pub labels: usize,
    /// Ground-truth cars within the distance limit.
    pub gt: usize,
    /// Recall of all cars.
    pub recall: f64,
    /// Precision.
    pub precision: f64,
    /// Recall of the static cars.
    pub recall_static: f64,
    /// Recall of the moving cars.
    pub recall_moving: f64,
    /// Median centre error of the pairs matched at BEV IoU 0.25, metres (`None` without pairs).
    pub median_center_error_m: Option<f64>,
    /// Precision of the labels at any distance up to `far_distance` (where far false positives show).
    pub precision_far: f64,
    /// 3D labels up to `far_distance`.
    pub labels_far: usize,
    /// The distance limit of `precision_far`, metres.
    pub far_distance: f64,
}

/// Which cars a label set is scored on: within `max_distance` (the headline figures) and within
/// `far_distance` (where the 74–75 m filter acts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelScoring {
    /// Distance limit of recall, precision and errors, metres.
    pub max_distance: f64,
    /// Distance limit of the far precision, metres.
    pub far_distance: f64,
}

/// The ground truth of `sequences` in a KITTI tracking folder, with the motion flags of `meta/`.
///
/// # Errors
/// [`TrainError::Output`] naming the folder or file that cannot be read.
pub fn read_ground_truth(data_root: &Path, sequences: &[String]) -> Result<Frames<GtObject>, TrainError> {
    let set = load_labels(data_root, Layout::Tracking)
        .map_err(|e| TrainError::Output(format!("ground truth {}: {e}", data_root.display())))?;
    Ok(set
        .frames
        .into_iter()
        .filter(|(k, _)| sequences.contains(&k.sequence))
        .collect())
}

/// Scores the label set `labels` (a folder holding `label_02/`) on `sequences` against `gt`.
///
/// # Errors
/// [`TrainError::Output`] naming the label folder when it cannot be read.
pub fn label_set_quality(
    gt: &Frames<GtObject>,
    labels: &Path,
    sequences: &[String],
    scoring: &LabelScoring,
) -> Result<LabelQuality, TrainError> {
    let set = load_labels(labels, Layout::Tracking)
        .map_err(|e| TrainError::Output(format!("label set {}: {e}", labels.display())))?;
    let frames: Frames<KittiObject> = set
        .frames
        .into_iter()
        .filter(|(k, _)| sequences.contains(&k.sequence))
        .map(|(k, v)| (k, v.into_iter().map(|o| o.object).collect()))
        .collect();
    Ok(label_quality(gt, &frames, scoring))
}

/// Scores labels against `gt` (see [`LabelQuality`]).
pub fn label_quality(
    gt: &Frames<GtObject>,
    labels: &Frames<KittiObject>,
    scoring: &LabelScoring,
) -> LabelQuality {
    let config = |motion, max_distance| PseudoLabelConfig {
        bev_iou_thresholds: vec![REPORT_IOU],
        max_distance: Some(max_distance),
        motion,
        ..PseudoLabelConfig::default()
    };
    let near = pseudo_label_quality(
        gt,
        labels,
        &config(MotionFilter::All, scoring.max_distance),
        |_| true,
    );
    let recall_of = |motion| {
        pseudo_label_quality(gt, labels, &config(motion, scoring.max_distance), |_| true).recall[0].recall
    };
    let far = pseudo_label_quality(
        gt,
        labels,
        &config(MotionFilter::All, scoring.far_distance),
        |_| true,
    );
    LabelQuality {
        labels: near.num_labels,
        gt: near.num_gt,
        recall: near.recall[0].recall,
        precision: near.recall[0].precision,
        recall_static: recall_of(MotionFilter::Static),
        recall_moving: recall_of(MotionFilter::Moving),
        median_center_error_m: near.center_error_m.median,
        precision_far: far.recall[0].precision,
        labels_far: far.num_labels,
        far_distance: scoring.far_distance,
    }
}

/// Overlays are drawn on the frame enlarged to at least this width, pixels (small synthetic frames stay
/// readable).
pub const OVERLAY_MIN_WIDTH: u32 = 900;
/// Predictions whose heatmap score is below this are not drawn. It is compared with the heatmap score, not
/// with the depth-confidence-weighted score, whose scale depends on how sure the depth head is: a weakly trained
/// detector's weighted scores can all lie below any fixed threshold.
pub const OVERLAY_MIN_SCORE: f64 = 0.3;

/// A held-out frame with its ground-truth 2D boxes (green) and the predicted 3D boxes with heatmap score ≥
/// [`OVERLAY_MIN_SCORE`] (magenta), beside a bird's-eye view of both (GT footprints green, predictions
/// magenta), titled `title`. `heatmap_scores[i]` is the heatmap score of `predictions[i]`.
///
/// # Errors
/// [`TrainError::Image`] naming the frame when it cannot be read; [`TrainError::Output`] when drawing fails.
pub fn overlay_picture(
    item: &DetectionItem,
    predictions: &[KittiObject],
    heatmap_scores: &[f64],
    title: &str,
) -> Result<RgbImage, TrainError> {
    let draw_error = |e: viz::VizError| TrainError::Output(format!("drawing the overlay: {e}"));
    let original = load_rgb(&item.image_path)?;
    let factor = (OVERLAY_MIN_WIDTH as f64 / original.width().max(1) as f64).max(1.0);
    let (w, h) = (
        (original.width() as f64 * factor).round() as u32,
        (original.height() as f64 * factor).round() as u32,
    );
    let mut frame = if factor > 1.0 {
        image::imageops::resize(&original, w, h, image::imageops::FilterType::Triangle)
    } else {
        original.clone()
    };
    let camera = resized_camera(
        &ba2det_geom::PinholeCamera {
            width: original.width(),
            height: original.height(),
            ..item.camera
        },
        w,
        h,
    );
    let (sx, sy) = (
        w as f64 / original.width().max(1) as f64,
        h as f64 / original.height().max(1) as f64,
    );
    for o in item.objects.iter().filter(|o| o.class != ObjectClass::DontCare) {
        viz::draw_box2d(&mut frame, &o.bbox.scaled(sx, sy), viz::GREEN);
    }
    let shown: Vec<&KittiObject> = predictions
        .iter()
        .zip(heatmap_scores)
        .filter(|(_, heat)| **heat >= OVERLAY_MIN_SCORE)
        .map(|(p, _)| p)
        .collect();
    for p in &shown {
        if let Some(b) = p.box3d() {
            viz::draw_box3d(&mut frame, &b, &camera, viz::MAGENTA);
        }
    }
    viz::draw_label(&mut frame, title, 4, 4, 14, viz::WHITE, viz::DARK).map_err(draw_error)?;
    let mut bev = BevCanvas::with_height((-25.0, 25.0), (0.0, 60.0), frame.height().max(300), viz::DARK)
        .map_err(draw_error)?;
    bev.draw_grid(10.0, viz::GRID);
    for b in item.objects.iter().filter_map(KittiObject::box3d) {
        bev.draw_footprint(&b, viz::GREEN);
    }
    for b in shown.iter().filter_map(|p| p.box3d()) {
        bev.draw_footprint(&b, viz::MAGENTA);
    }
    Ok(viz::hstack(&[frame, bev.into_image()], viz::DARK))
}

/// One detector in the headline table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectorRow {
    /// The run's fraction of training videos with 3D ground truth.
    pub gt_fraction: f64,
    /// Training sequences with 3D ground truth / all training sequences.
    pub gt_sequences: (usize, usize),
    /// Which detector: `lba` (trained on the GBA labels) or `round N`.
    pub detector: String,
    /// The checkpoint folder, relative to the report.
    pub checkpoint: String,
    /// Held-out figures; `None` when the detector is missing.
    pub metrics: Option<DetectorMetrics>,
    /// Why the detector is missing.
    pub missing: Option<String>,
}

/// One label set in the pseudo-label ablation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelRow {
    /// What produced the labels.
    pub stage: String,
    /// The label folder, relative to the report.
    pub labels: String,
    /// Its quality; `None` when the label set is missing.
    pub quality: Option<LabelQuality>,
    /// Why the label set is missing.
    pub missing: Option<String>,
}

/// Wall time and outcome of one step of the demo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTiming {
    /// The run (or `data` for the dataset).
    pub run: String,
    /// The step.
    pub step: String,
    /// Wall time, seconds (0 when skipped).
    pub seconds: f64,
    /// `done`, `reused` or the error.
    pub outcome: String,
}

/// Everything the demo report shows (also written as `metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct DemoReport {
    /// The command that made it.
    pub command: String,
    /// The dataset: training and held-out sequences, frames, image size.
    pub dataset: String,
    /// Held-out sequences.
    pub held_out: Vec<String>,
    /// Distance limit of the figures, metres.
    pub max_distance: f64,
    /// Every detector of every run.
    pub detectors: Vec<DetectorRow>,
    /// The pseudo-label ablation (on the run without 3D ground truth).
    pub labels: Vec<LabelRow>,
    /// The run the ablation is from.
    pub ablation_run: String,
    /// Wall times.
    pub timings: Vec<StepTiming>,
    /// Total wall time, seconds.
    pub total_seconds: f64,
    /// Pictures, relative to the report, with captions.
    pub pictures: Vec<(String, String)>,
}

fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

impl DemoReport {
    /// The final (last available) detector of each run, in run order.
    pub fn final_detectors(&self) -> Vec<&DetectorRow> {
        let mut fractions: Vec<f64> = Vec::new();
        for d in &self.detectors {
            if !fractions.iter().any(|f| (f - d.gt_fraction).abs() < 1e-12) {
                fractions.push(d.gt_fraction);
            }
        }
        fractions
            .iter()
            .filter_map(|f| {
                let rows: Vec<&DetectorRow> = self
                    .detectors
                    .iter()
                    .filter(|d| (d.gt_fraction - f).abs() < 1e-12)
                    .collect();
                rows.iter()
                    .rev()
                    .find(|d| d.metrics.is_some())
                    .or(rows.last())
                    .copied()
            })
            .collect()
    }

    /// The report as markdown.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# ba2det demo report\n");
        let _ = writeln!(s, "Made by `{}` in {:.0} s.\n", self.command, self.total_seconds);
        let _ = writeln!(s, "Dataset: {}.\n", self.dataset);
        let _ = writeln!(
            s,
            "## Headline: 3D detection on held-out sequences {:?} (cars within {} m, IoU {REPORT_IOU}, %)\n",
            self.held_out, self.max_distance
        );
        let finals = self.final_detectors();
        let reference = finals
            .iter()
            .find(|d| (d.gt_fraction - 1.0).abs() < 1e-12)
            .and_then(|d| d.metrics.clone());
        let _ = writeln!(
            s,
            "| 3D GT | GT videos | detector | 3D AP@0.5 | LET-AP | LET-APL | LET-APH | LET-AP / 100 % GT |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for d in &finals {
            let ratio = match (&d.metrics, &reference) {
                (Some(m), Some(r)) if r.let_ap >= NOISE_LET_AP => format!("{:.2}", m.let_ap / r.let_ap),
                (Some(_), Some(_)) => "noise".into(),
                _ => "–".into(),
            };
            let _ = writeln!(
                s,
                "| {:.0} % | {}/{} | {} | {} | {ratio} |",
                100.0 * d.gt_fraction,
                d.gt_sequences.0,
                d.gt_sequences.1,
                d.detector,
                metric_cells(d)
            );
        }
        if reference.as_ref().is_some_and(|r| r.let_ap < NOISE_LET_AP) {
            let _ = writeln!(
                s,
                "\nThe fully supervised detector itself reaches LET-AP < {:.0} % here: at this training length the \
                 figures and ratios are noise, not a comparison; `--config configs/ba2det_cpu_synth.toml` runs \
                 the same report at benchmark size.",
                100.0 * NOISE_LET_AP
            );
        }
        let _ = writeln!(s, "\n### Every detector\n");
        let _ = writeln!(
            s,
            "| 3D GT | detector | 3D AP@0.5 | LET-AP | LET-APL | LET-APH | predictions | checkpoint |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for d in &self.detectors {
            let _ = writeln!(
                s,
                "| {:.0} % | {} | {} | {} | `{}` |",
                100.0 * d.gt_fraction,
                d.detector,
                metric_cells(d),
                d.metrics
                    .as_ref()
                    .map_or("–".into(), |m| m.predictions.to_string()),
                d.checkpoint
            );
        }
        let _ = writeln!(
            s,
            "\n## Pseudo labels per stage, run `{}` (training sequences vs their hidden 3D GT, cars, BEV IoU {REPORT_IOU})\n",
            self.ablation_run
        );
        let far = self
            .labels
            .iter()
            .find_map(|l| l.quality.as_ref().map(|q| q.far_distance))
            .unwrap_or(80.0);
        let _ = writeln!(
            s,
            "Recall, precision and centre error over cars within {} m; the last two columns count every label up to {far} m (where the 74–75 m filter acts).\n",
            self.max_distance
        );
        let _ = writeln!(
            s,
            "| labels | # labels | recall | precision | recall static | recall moving | median centre err (m) | # labels ≤ {far} m | precision ≤ {far} m |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for l in &self.labels {
            match (&l.quality, &l.missing) {
                (Some(q), _) => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                        l.stage,
                        q.labels,
                        pct(q.recall),
                        pct(q.precision),
                        pct(q.recall_static),
                        pct(q.recall_moving),
                        q.median_center_error_m.map_or("–".into(), |e| format!("{e:.2}")),
                        q.labels_far,
                        pct(q.precision_far)
                    );
                }
                (None, missing) => {
                    let _ = writeln!(
                        s,
                        "| {} | missing: {} | | | | | | | |",
                        l.stage,
                        missing.as_deref().unwrap_or("not produced")
                    );
                }
            }
        }
        if !self.pictures.is_empty() {
            let _ = writeln!(s, "\n## Pictures\n");
            for (path, caption) in &self.pictures {
                let _ = writeln!(s, "![{caption}]({path})\n\n*{caption}*\n");
            }
        }
        let _ = writeln!(s, "## Wall time per step\n");
        let _ = writeln!(s, "| run | step | seconds | outcome |");
        let _ = writeln!(s, "|---|---|---|---|");
        for t in &self.timings {
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} | {} |",
                t.run,
                t.step,
                t.seconds,
                t.outcome.replace('|', "/").replace('\n', " ")
            );
        }
        s
    }
}

/// The four metric cells of a detector row (`missing: …` when it has none).
fn metric_cells(d: &DetectorRow) -> String {
    match &d.metrics {
        Some(m) => format!(
            "{} | {} | {} | {}",
            pct(m.ap3d_05),
            pct(m.let_ap),
            pct(m.let_apl),
            pct(m.let_aph)
        ),
        None => format!(
            "missing: {} | | |",
            d.missing
                .as_deref()
                .unwrap_or("not trained")
                .replace('|', "/")
                .replace('\n', " ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_eval::FrameKey;
    use ba2det_geom::{Box2d, Box3d, Dimensions};
    use nalgebra::Point3;

    fn car(x: f64, z: f64) -> KittiObject {
        let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 4.0), 0.2);
        let mut o = KittiObject::new_3d(ObjectClass::Car, Box2d::new(10.0, 10.0, 60.0, 50.0), &b);
        o.score = Some(0.9);
        o
    }

    fn item(objects: Vec<KittiObject>) -> DetectionItem {
        DetectionItem {
            sequence: "0000".into(),
            frame: 0,
            image_path: "none.png".into(),
            camera: ba2det_geom::PinholeCamera::new(
                ba2det_geom::Intrinsics {
                    fx: 700.0,
                    fy: 700.0,
                    cx: 600.0,
                    cy: 180.0,
                },
                1242,
                375,
            ),
            objects,
            headings: Vec::new(),
        }
    }

    #[test]
    fn predictions_equal_to_the_ground_truth_score_one_and_empty_ones_zero() {
        let items = vec![item(vec![car(0.0, 10.0), car(4.0, 30.0)])];
        let perfect = detector_metrics(&items, &[items[0].objects.clone()], 50.0);
        for v in [perfect.ap3d_05, perfect.let_ap, perfect.let_apl, perfect.let_aph] {
            assert!((v - 1.0).abs() < 1e-9, "{perfect:?}");
        }
        let none = detector_metrics(&items, &[Vec::new()], 50.0);
        assert!(
            none.is_finite() && none.let_ap == 0.0 && none.ap3d_05 == 0.0,
            "{none:?}"
        );
    }

    #[test]
    fn a_far_false_label_lowers_only_the_far_precision() {
        let gt: Frames<GtObject> = Frames::from([(
            FrameKey::new("0000", 0),
            vec![GtObject {
                object: car(0.0, 10.0),
                track_id: Some(1),
                moving: Some(false),
            }],
        )]);
        let labels = Frames::from([(FrameKey::new("0000", 0), vec![car(0.0, 10.0), car(3.0, 74.5)])]);
        let q = label_quality(
            &gt,
            &labels,
            &LabelScoring {
                max_distance: 50.0,
                far_distance: 80.0,
            },
        );
        assert_eq!((q.labels, q.gt, q.labels_far), (1, 1, 2), "{q:?}");
        assert!(
            (q.recall - 1.0).abs() < 1e-12 && (q.precision - 1.0).abs() < 1e-12,
            "{q:?}"
        );
        assert!(
            (q.recall_static - 1.0).abs() < 1e-12 && q.recall_moving == 0.0,
            "{q:?}"
        );
        assert!((q.precision_far - 0.5).abs() < 1e-12, "{q:?}");
    }

    #[test]
    fn the_markdown_has_the_headline_ratio_and_names_missing_detectors() {
        let metrics = |let_ap: f64| DetectorMetrics {
            ap3d_05: 0.1,
            let_ap,
            let_apl: 0.2,
            let_aph: 0.3,
            frames: 10,
            gt_objects: 50,
            predictions: 70,
        };
        let row = |f: f64, detector: &str, m: Option<DetectorMetrics>| DetectorRow {
            gt_fraction: f,
            gt_sequences: ((f * 10.0) as usize, 10),
            detector: detector.into(),
            checkpoint: "x".into(),
            missing: m.is_none().then(|| "the retrain stage is not built yet".into()),
            metrics: m,
        };
        let report = DemoReport {
            detectors: vec![
                row(0.0, "lba", Some(metrics(0.2))),
                row(0.0, "round 1", None),
                row(1.0, "lba", Some(metrics(0.4))),
            ],
            ..DemoReport::default()
        };
        let finals = report.final_detectors();
        assert_eq!(finals.len(), 2);
        assert_eq!(
            finals[0].detector, "lba",
            "the last detector with metrics is the final one"
        );
        let md = report.to_markdown();
        assert!(
            md.contains("| 0 % | 0/10 | lba | 10.0 | 20.0 | 20.0 | 30.0 | 0.50 |"),
            "{md}"
        );
        assert!(md.contains("missing: the retrain stage is not built yet"), "{md}");
    }

    #[test]
    fn the_overlay_draws_predictions_by_their_heatmap_score_not_the_weighted_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut frame = item(Vec::new());
        frame.image_path = dir.path().join("frame.png");
        RgbImage::from_pixel(1242, 375, image::Rgb([90, 90, 90]))
            .save(&frame.image_path)
            .unwrap();
        let magenta = |picture: &RgbImage| picture.pixels().filter(|p| **p == viz::MAGENTA).count();
        // A confident peak whose depth confidence pushed the written score far below the threshold.
        let mut weak_depth = car(0.0, 15.0);
        weak_depth.score = Some(0.05);
        let drawn = overlay_picture(&frame, std::slice::from_ref(&weak_depth), &[0.9], "t").unwrap();
        assert!(magenta(&drawn) > 100, "{} magenta pixels", magenta(&drawn));
        // A weak peak is not drawn, whatever its score.
        let mut weak_peak = car(0.0, 15.0);
        weak_peak.score = Some(0.9);
        let hidden = overlay_picture(&frame, std::slice::from_ref(&weak_peak), &[0.1], "t").unwrap();
        assert_eq!(magenta(&hidden), 0);
    }
}
