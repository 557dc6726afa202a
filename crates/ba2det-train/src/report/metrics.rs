//! Detectors scored on held-out sequences, exactly as per-epoch validation scores them.

use std::path::Path;

use ba2det_data::kitti::{KittiObject, ObjectClass, TrackingDataset};
use ba2det_eval::{Breakdown, WaymoMatch};
use ba2det_model::{DecodeConfig, load_checkpoint};
use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::REPORT_IOU;
use crate::TrainError;
use crate::batcher::DetectionBatcher;
use crate::config::DataConfig;
use crate::dataset::{DetectionDataset, DetectionItem};
use crate::validation::{evaluate_items, frame_objects, predict_items_scored};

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
    let report = evaluate_items(items, predictions, max_distance, &[ObjectClass::Car]);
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
