//! The settings of the Waymo-style metrics.

use ba2det_data::kitti::ObjectClass;
use serde::{Deserialize, Serialize};

use crate::frames::DistanceMeasure;

/// Longitudinal-error-tolerant (LET) settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LetConfig {
    /// Tolerance as a fraction of the GT range (Waymo: 0.1).
    pub longitudinal_tolerance_fraction: f64,
    /// Minimum tolerance, metres (Waymo: 0.5).
    pub min_longitudinal_tolerance_m: f64,
    /// LET-IoU thresholds (Waymo's camera-only challenge: 0.5 for vehicles).
    pub iou_thresholds: Vec<f64>,
}

impl Default for LetConfig {
    /// Waymo's camera-only detection challenge: `T = max(0.1 · range, 0.5 m)`, vehicle LET-IoU 0.5.
    fn default() -> Self {
        Self {
            longitudinal_tolerance_fraction: 0.1,
            min_longitudinal_tolerance_m: 0.5,
            iou_thresholds: vec![0.5],
        }
    }
}

/// Which matching a Waymo-style figure uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaymoMatch {
    /// Plain 3D IoU.
    Iou3d,
    /// Longitudinal-error-tolerant LET-IoU.
    Let,
}

/// Configuration of the Waymo-style metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaymoConfig {
    /// Classes to score (exact class match on both sides; other classes and `DontCare` play no part).
    pub classes: Vec<ObjectClass>,
    /// 3D IoU thresholds for 3D AP / APH.
    pub iou_thresholds: Vec<f64>,
    /// LET settings and thresholds.
    #[serde(rename = "let")]
    pub let_config: LetConfig,
    /// Recall spacing above which Waymo's AP integration inserts points.
    pub max_recall_delta: f64,
    /// Distance bins `[min, max)` for the breakdown, metres.
    pub distance_bins: Vec<[f64; 2]>,
    /// How distance is measured for the bins.
    pub distance: DistanceMeasure,
}

impl Default for WaymoConfig {
    /// Car, 3D IoU 0.05 / 0.5 / 0.7 (the BA²-Det paper reports AP at 0.05 and 0.5), LET-IoU 0.5, Waymo's recall
    /// delta 0.05, depth bins 0–30, 30–50, 50–80 m.
    fn default() -> Self {
        Self {
            classes: vec![ObjectClass::Car],
            iou_thresholds: vec![0.05, 0.5, 0.7],
            let_config: LetConfig::default(),
            max_recall_delta: 0.05,
            distance_bins: vec![[0.0, 30.0], [30.0, 50.0], [50.0, 80.0]],
            distance: DistanceMeasure::Depth,
        }
    }
}
