//! Waymo-style 3D detection metrics: 3D AP / APH, and the camera-only LET-AP / LET-APL / LET-APH.
//!
//! Follows the Waymo Open Dataset metrics code (`metrics/detection_metrics.cc`, `matcher.cc`, `iou.cc`,
//! `metrics_utils.cc`):
//!
//! - **Matching**, per frame and per score cutoff: among the predictions scoring at least the cutoff, a
//!   Hungarian matching that maximises the summed weight over the pairs allowed to match. 3D: a pair may match
//!   when its 3D IoU is at least the threshold, weight = IoU. LET: a pair may match when its longitudinal
//!   affinity is above 0 and its LET-IoU is at least the threshold, weight = LET-IoU × affinity. Weights are
//!   quantised to 10⁻⁶ ([`crate::matching`]).
//! - **LET**: with the sensor at the camera origin, the tolerance is `T = max(0.1 · |G|, 0.5 m)` for the GT
//!   centre `G`; the longitudinal error is `|P·G/|G| − |G||` for the prediction centre `P` (its range along the
//!   GT's line of sight); affinity `clamp(1 − error / T, 0, 1)`; LET-IoU is the 3D IoU after sliding the
//!   prediction along its own line of sight to the point closest to `G` (`P' = (P·G / |P|²) P`).
//!   Centres are geometric box centres in the label's camera frame.
//! - **Counts**: a matched prediction is a TP, an unmatched one an FP, an unmatched GT an FN. Heading accuracy
//!   of a TP is `1 − |wrap(Δyaw)| / π`. Precision = TP / (TP + FP); APH and APL replace TP in the numerator by
//!   the sum of heading accuracies / longitudinal affinities; recall is TP / (TP + FN) for all three (as
//!   Waymo). Where recall is 0 precision is set to 1.
//! - **AP**: Waymo's `ComputeMeanAveragePrecision`: precision made monotone (maximum at any recall ≥ r), extra
//!   points inserted wherever two recalls are more than `max_recall_delta` (0.05) apart, the fake (0, 1) point
//!   given the precision of the lowest real recall, then the trapezoid rule.
//!
//! Deviations, all documented here: every distinct prediction score is a cutoff (exact sweep; Waymo uses 100
//! quantile cutoffs), arithmetic is `f64` (Waymo `f32`), a matchable pair whose weight rounds to 0 gets weight
//! 1, and there are no LiDAR difficulty levels or no-label zones (every GT of the class with a 3D box counts).
//! Waymo's `min_heading_accuracy` filter is off.
//!
//! **Breakdowns** (GT-only, Waymo's rule for ground-truth breakdowns): matching always uses every GT; a TP or FN
//! counts in a shard when its GT is in it; an unmatched prediction counts as FP in the shard of the GT it
//! overlaps most (3D or LET-IoU ≥ 0.01), and when it overlaps none, in the distance bin of its own distance and
//! in both motion shards.
//!
//! The files: `config` holds the settings, `let_metrics` the pairwise measures (LET tolerance and affinity, range
//! alignment, heading accuracy), `pairs` one frame's prediction–GT table and its matching and counts at a score
//! cutoff, `breakdown` the shards, `ap` Waymo's AP integration, `result` the report types, and `evaluate` the
//! sweep over cutoffs that ties them together.

mod ap;
mod breakdown;
mod config;
mod evaluate;
mod let_metrics;
mod pairs;
mod result;
#[cfg(test)]
mod tests;

pub use ap::mean_average_precision;
pub use breakdown::Breakdown;
pub use config::{LetConfig, WaymoConfig, WaymoMatch};
pub use evaluate::evaluate_waymo;
pub use let_metrics::{heading_accuracy, range_aligned};
pub use result::{WaymoReport, WaymoResult};
