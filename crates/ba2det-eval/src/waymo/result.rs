//! The figures of a Waymo-style evaluation.

use ba2det_data::kitti::ObjectClass;
use serde::{Deserialize, Serialize};

use super::breakdown::Breakdown;
use super::config::WaymoMatch;

/// One Waymo-style figure set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaymoResult {
    /// Class scored.
    pub class: ObjectClass,
    /// 3D or LET matching.
    pub matching: WaymoMatch,
    /// IoU (or LET-IoU) threshold.
    pub iou_threshold: f64,
    /// Breakdown shard.
    pub breakdown: Breakdown,
    /// AP (LET-AP for LET matching), in `[0, 1]`.
    pub ap: f64,
    /// Heading-weighted AP (APH / LET-APH).
    pub aph: f64,
    /// Longitudinal-affinity-weighted AP (LET-APL; equals `ap` for 3D matching).
    pub apl: f64,
    /// GT objects in the shard.
    pub num_gt: usize,
    /// True positives at the lowest cutoff (all predictions).
    pub tp: usize,
    /// False positives at the lowest cutoff.
    pub fp: usize,
    /// Recall at the lowest cutoff.
    pub max_recall: f64,
    /// Mean heading accuracy of the TPs at the lowest cutoff (`None` without TP).
    pub mean_heading_accuracy: Option<f64>,
    /// Mean longitudinal affinity of the TPs at the lowest cutoff (`None` without TP; 1 for 3D matching).
    pub mean_longitudinal_affinity: Option<f64>,
}

/// All Waymo-style figures of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct WaymoReport {
    /// One entry per (class, matching, threshold, breakdown); breakdown shards without GT are left out.
    pub results: Vec<WaymoResult>,
}

impl WaymoReport {
    /// The entry for (class, matching, threshold, breakdown), if computed.
    pub fn get(
        &self,
        class: &ObjectClass,
        matching: WaymoMatch,
        iou_threshold: f64,
        breakdown: &Breakdown,
    ) -> Option<&WaymoResult> {
        self.results.iter().find(|r| {
            &r.class == class
                && r.matching == matching
                && (r.iou_threshold - iou_threshold).abs() < 1e-12
                && &r.breakdown == breakdown
        })
    }
}
