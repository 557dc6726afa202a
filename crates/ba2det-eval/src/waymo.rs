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

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_geom::Box3d;
use ba2det_geom::iou::iou_3d;
use ba2det_geom::pose::angle_distance;
use serde::{Deserialize, Serialize};

use crate::frames::{DistanceMeasure, Frames, GtObject, all_keys, is_class, score_of};
use crate::matching::max_weight_matching;

/// Waymo's overlap below which an unmatched prediction is not attributed to a GT's breakdown shard.
const BREAKDOWN_OVERLAP: f64 = 0.01;

/// Longitudinal-error-tolerant (LET) settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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

impl LetConfig {
    /// The longitudinal tolerance for a GT centre at `range` metres.
    pub fn tolerance(&self, range: f64) -> f64 {
        (self.longitudinal_tolerance_fraction * range).max(self.min_longitudinal_tolerance_m)
    }

    /// Longitudinal affinity of a prediction centre against a GT centre (both relative to the camera).
    pub fn longitudinal_affinity(
        &self,
        pred_center: &nalgebra::Point3<f64>,
        gt_center: &nalgebra::Point3<f64>,
    ) -> f64 {
        let g = gt_center.coords;
        let gt_range = g.norm().max(1e-6);
        let along = pred_center.coords.dot(&g) / gt_range;
        let error = (along - gt_range).abs() / self.tolerance(gt_range);
        (1.0 - error).clamp(0.0, 1.0)
    }
}

/// The prediction slid along its line of sight to the point closest to the GT centre (Waymo
/// `TYPE_RANGE_ALIGNED`).
pub fn range_aligned(pred: &Box3d, gt: &Box3d) -> Box3d {
    let p = pred.center().coords;
    let multiplier = p.dot(&gt.center().coords) / p.norm_squared().max(1e-6);
    Box3d::from_center(nalgebra::Point3::from(p * multiplier), pred.dimensions, pred.yaw)
}

/// Heading accuracy `1 − |wrap(Δyaw)| / π`, in `[0, 1]`.
pub fn heading_accuracy(pred_yaw: f64, gt_yaw: f64) -> f64 {
    (1.0 - angle_distance(pred_yaw, gt_yaw) / std::f64::consts::PI).clamp(0.0, 1.0)
}

/// A GT-only breakdown shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Breakdown {
    /// Every object.
    All,
    /// GT whose distance is in `[min, max)` metres.
    Distance {
        /// Lower bound, metres (inclusive).
        min: f64,
        /// Upper bound, metres (exclusive).
        max: f64,
    },
    /// GT marked moving in `meta/SSSS.json`.
    Moving,
    /// GT marked static in `meta/SSSS.json`.
    Static,
    /// GT at most partly occluded (KITTI occlusion level 0 or 1: at most half of the object hidden), like
    /// Waymo's difficulty levels: predictions matched to or overlapping a largely occluded GT count neither as
    /// true nor as false positives here.
    Visible,
}

impl std::fmt::Display for Breakdown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::All => f.write_str("all"),
            Self::Distance { min, max } => write!(f, "{min:.0}-{max:.0} m"),
            Self::Moving => f.write_str("moving"),
            Self::Static => f.write_str("static"),
            Self::Visible => f.write_str("occl. <= 1"),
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
#[serde(default)]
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

/// Waymo's `ComputeMeanAveragePrecision` (in `f64`): area under the monotone PR curve, with points inserted
/// every `max_recall_delta` of recall and the trapezoid rule.
pub fn mean_average_precision(precisions: &[f64], recalls: &[f64], max_recall_delta: f64) -> f64 {
    if precisions.is_empty() {
        return 0.0;
    }
    // recall → max precision at that recall, with the fake (0, 1) point.
    let mut recall_precision: Vec<(f64, f64)> = vec![(0.0, 1.0)];
    recall_precision.extend(recalls.iter().copied().zip(precisions.iter().copied()));
    recall_precision.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut merged: Vec<(f64, f64)> = Vec::with_capacity(recall_precision.len());
    for (r, p) in recall_precision {
        match merged.last_mut() {
            Some(last) if last.0 == r => last.1 = last.1.max(p),
            _ => merged.push((r, p)),
        }
    }
    const K_ERROR: f64 = 1e-6;
    // (precision, recall), recall descending.
    let mut pr: Vec<(f64, f64)> = Vec::new();
    let mut last_recall = merged.last().map_or(0.0, |m| m.0);
    let mut max_precision: f64 = 0.0;
    for &(r, p) in merged.iter().rev() {
        while last_recall - r > max_recall_delta + K_ERROR {
            last_recall -= max_recall_delta;
            pr.push((max_precision, last_recall));
        }
        max_precision = max_precision.max(p);
        pr.push((max_precision, r));
        last_recall = r;
    }
    let n = pr.len();
    if n >= 2 {
        pr[n - 1].0 = pr[n - 2].0;
    }
    pr.windows(2)
        .map(|w| 0.5 * (w[0].1 - w[1].1) * (w[0].0 + w[1].0))
        .sum()
}

/// Counts of one shard at one cutoff.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    tp: i64,
    fp: i64,
    fn_: i64,
    sum_ha: f64,
    sum_aff: f64,
}

impl Counts {
    fn add(&mut self, other: &Counts, sign: i64) {
        self.tp += sign * other.tp;
        self.fp += sign * other.fp;
        self.fn_ += sign * other.fn_;
        self.sum_ha += sign as f64 * other.sum_ha;
        self.sum_aff += sign as f64 * other.sum_aff;
    }
}

/// GT and predictions of one frame for one class, with their pairwise quantities.
struct FramePairs {
    /// Predictions sorted by score, descending: `(score, box)`.
    preds: Vec<(f64, Box3d)>,
    /// GT boxes.
    gts: Vec<Box3d>,
    /// Shard membership of each GT: `gt_shards[g][s]`.
    gt_shards: Vec<Vec<bool>>,
    /// Shard membership of an unattributed prediction: `pred_shards[p][s]`.
    pred_shards: Vec<Vec<bool>>,
}

/// Pairwise numbers for one matching kind: overlap (3D IoU or LET-IoU), affinity and heading accuracy.
struct PairTable {
    overlap: Vec<f64>,
    affinity: Vec<f64>,
    heading: Vec<f64>,
    n_gt: usize,
}

impl PairTable {
    fn new(frame: &FramePairs, matching: WaymoMatch, let_cfg: &LetConfig) -> Self {
        let n_gt = frame.gts.len();
        let n = frame.preds.len() * n_gt;
        let (mut overlap, mut affinity, mut heading) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for (_, p) in &frame.preds {
            for g in &frame.gts {
                heading.push(heading_accuracy(p.yaw, g.yaw));
                match matching {
                    WaymoMatch::Iou3d => {
                        overlap.push(iou_3d(p, g));
                        affinity.push(1.0);
                    }
                    WaymoMatch::Let => {
                        let a = let_cfg.longitudinal_affinity(&p.center(), &g.center());
                        affinity.push(a);
                        overlap.push(if a > 0.0 {
                            iou_3d(&range_aligned(p, g), g)
                        } else {
                            0.0
                        });
                    }
                }
            }
        }
        Self {
            overlap,
            affinity,
            heading,
            n_gt,
        }
    }

    fn at(&self, p: usize, g: usize) -> usize {
        p * self.n_gt + g
    }
}

/// Counts of every shard for the first `k` predictions of a frame.
fn prefix_counts(
    frame: &FramePairs,
    table: &PairTable,
    threshold: f64,
    k: usize,
    n_shards: usize,
) -> Vec<Counts> {
    let n_gt = frame.gts.len();
    let pairs = max_weight_matching(k, n_gt, |p, g| {
        let i = table.at(p, g);
        let matchable = table.affinity[i] > 0.0 && table.overlap[i] >= threshold;
        matchable.then(|| table.overlap[i] * table.affinity[i])
    });
    let mut counts = vec![Counts::default(); n_shards];
    let mut pred_matched = vec![false; k];
    let mut gt_matched = vec![false; n_gt];
    for &(p, g) in &pairs {
        pred_matched[p] = true;
        gt_matched[g] = true;
        let i = table.at(p, g);
        for (s, c) in counts.iter_mut().enumerate() {
            if frame.gt_shards[g][s] {
                c.tp += 1;
                c.sum_ha += table.heading[i];
                c.sum_aff += table.affinity[i];
            }
        }
    }
    for (p, _) in pred_matched.iter().enumerate().filter(|(_, m)| !**m) {
        // Attribute to the GT it overlaps most, if any (Waymo's FindGTWithLargestIoU).
        let mut best: Option<(usize, f64)> = None;
        for g in 0..n_gt {
            let o = table.overlap[table.at(p, g)];
            if o >= BREAKDOWN_OVERLAP && best.is_none_or(|(_, b)| o >= b) {
                best = Some((g, o));
            }
        }
        for (s, c) in counts.iter_mut().enumerate() {
            let in_shard = match best {
                Some((g, _)) => s == 0 || frame.gt_shards[g][s],
                None => frame.pred_shards[p][s],
            };
            if in_shard {
                c.fp += 1;
            }
        }
    }
    for (g, _) in gt_matched.iter().enumerate().filter(|(_, m)| !**m) {
        for (s, c) in counts.iter_mut().enumerate() {
            if frame.gt_shards[g][s] {
                c.fn_ += 1;
            }
        }
    }
    counts
}

/// The shards of this evaluation: all, at most partly occluded, the distance bins, and moving/static when any GT
/// has the flag.
fn shards(cfg: &WaymoConfig, has_motion: bool) -> Vec<Breakdown> {
    let mut s = vec![Breakdown::All, Breakdown::Visible];
    s.extend(
        cfg.distance_bins
            .iter()
            .map(|b| Breakdown::Distance { min: b[0], max: b[1] }),
    );
    if has_motion {
        s.push(Breakdown::Moving);
        s.push(Breakdown::Static);
    }
    s
}

/// Scores predictions against ground truth with the Waymo-style 3D AP/APH and LET-AP/APL/APH.
///
/// Only objects with a 3D box take part; predictions without a score count as score 1.
pub fn evaluate_waymo(gt: &Frames<GtObject>, pred: &Frames<KittiObject>, cfg: &WaymoConfig) -> WaymoReport {
    let mut report = WaymoReport::default();
    let keys = all_keys(gt, pred);
    for class in &cfg.classes {
        let has_motion = gt
            .values()
            .flatten()
            .any(|g| is_class(&g.object, class) && g.moving.is_some());
        let shards = shards(cfg, has_motion);
        let in_shard = |s: &Breakdown,
                        distance: f64,
                        moving: Option<bool>,
                        occluded: i32,
                        attributed_pred: bool| match s {
            Breakdown::All => true,
            Breakdown::Visible => attributed_pred || (0..=1).contains(&occluded),
            Breakdown::Distance { min, max } => distance >= *min && distance < *max,
            Breakdown::Moving => {
                if attributed_pred {
                    true
                } else {
                    moving == Some(true)
                }
            }
            Breakdown::Static => {
                if attributed_pred {
                    true
                } else {
                    moving == Some(false)
                }
            }
        };
        let frames: Vec<FramePairs> = keys
            .iter()
            .map(|k| {
                let mut preds: Vec<(f64, Box3d)> = pred
                    .get(*k)
                    .into_iter()
                    .flatten()
                    .filter(|p| is_class(p, class))
                    .filter_map(|p| p.box3d().map(|b| (score_of(p), b)))
                    .collect();
                preds.sort_by(|a, b| b.0.total_cmp(&a.0));
                let gt_objects: Vec<(&GtObject, Box3d)> = gt
                    .get(*k)
                    .into_iter()
                    .flatten()
                    .filter(|g| is_class(&g.object, class))
                    .filter_map(|g| g.object.box3d().map(|b| (g, b)))
                    .collect();
                let gt_shards = gt_objects
                    .iter()
                    .map(|(g, b)| {
                        let d = cfg.distance.of_center(&b.center());
                        shards
                            .iter()
                            .map(|s| in_shard(s, d, g.moving, g.object.occluded, false))
                            .collect()
                    })
                    .collect();
                let pred_shards = preds
                    .iter()
                    .map(|(_, b)| {
                        let d = cfg.distance.of_center(&b.center());
                        shards.iter().map(|s| in_shard(s, d, None, 0, true)).collect()
                    })
                    .collect();
                FramePairs {
                    preds,
                    gts: gt_objects.into_iter().map(|(_, b)| b).collect(),
                    gt_shards,
                    pred_shards,
                }
            })
            .collect();
        // Global cutoffs: every distinct score, descending.
        let mut cutoffs: Vec<f64> = frames.iter().flat_map(|f| f.preds.iter().map(|p| p.0)).collect();
        cutoffs.sort_by(|a, b| b.total_cmp(a));
        cutoffs.dedup();
        let runs: Vec<(WaymoMatch, f64)> = cfg
            .iou_thresholds
            .iter()
            .map(|t| (WaymoMatch::Iou3d, *t))
            .chain(
                cfg.let_config
                    .iou_thresholds
                    .iter()
                    .map(|t| (WaymoMatch::Let, *t)),
            )
            .collect();
        for matching in [WaymoMatch::Iou3d, WaymoMatch::Let] {
            let tables: Vec<PairTable> = if runs.iter().any(|r| r.0 == matching) {
                frames
                    .iter()
                    .map(|f| PairTable::new(f, matching, &cfg.let_config))
                    .collect()
            } else {
                continue;
            };
            for &(_, threshold) in runs.iter().filter(|r| r.0 == matching) {
                let mut base = vec![Counts::default(); shards.len()];
                let mut deltas = vec![vec![Counts::default(); shards.len()]; cutoffs.len()];
                for (frame, table) in frames.iter().zip(&tables) {
                    let mut previous = prefix_counts(frame, table, threshold, 0, shards.len());
                    for (b, c) in base.iter_mut().zip(&previous) {
                        b.add(c, 1);
                    }
                    let mut k = 0;
                    while k < frame.preds.len() {
                        let score = frame.preds[k].0;
                        while k < frame.preds.len() && frame.preds[k].0 == score {
                            k += 1;
                        }
                        let current = prefix_counts(frame, table, threshold, k, shards.len());
                        let index = cutoffs.partition_point(|c| *c > score);
                        for s in 0..shards.len() {
                            deltas[index][s].add(&current[s], 1);
                            deltas[index][s].add(&previous[s], -1);
                        }
                        previous = current;
                    }
                }
                for (s, shard) in shards.iter().enumerate() {
                    let mut running = base[s];
                    let (mut p, mut r, mut p_ha, mut p_aff) = (vec![], vec![], vec![], vec![]);
                    for delta in &deltas {
                        running.add(&delta[s], 1);
                        let detections = (running.tp + running.fp) as f64;
                        let positives = (running.tp + running.fn_) as f64;
                        let recall = if positives > 0.0 {
                            running.tp as f64 / positives
                        } else {
                            0.0
                        };
                        let ratio = |x: f64| {
                            if recall == 0.0 {
                                1.0
                            } else if detections > 0.0 {
                                x / detections
                            } else {
                                0.0
                            }
                        };
                        r.push(recall);
                        p.push(ratio(running.tp as f64));
                        p_ha.push(ratio(running.sum_ha));
                        p_aff.push(ratio(running.sum_aff));
                    }
                    let delta = cfg.max_recall_delta;
                    let tp = running.tp.max(0) as usize;
                    let num_gt = (running.tp + running.fn_).max(0) as usize;
                    if num_gt == 0 && *shard != Breakdown::All {
                        // An empty breakdown shard has no AP; it is left out of the report.
                        continue;
                    }
                    report.results.push(WaymoResult {
                        class: class.clone(),
                        matching,
                        iou_threshold: threshold,
                        breakdown: shard.clone(),
                        ap: mean_average_precision(&p, &r, delta),
                        aph: mean_average_precision(&p_ha, &r, delta),
                        apl: mean_average_precision(&p_aff, &r, delta),
                        num_gt,
                        tp,
                        fp: running.fp.max(0) as usize,
                        max_recall: r.last().copied().unwrap_or(0.0),
                        mean_heading_accuracy: (tp > 0).then(|| running.sum_ha / tp as f64),
                        mean_longitudinal_affinity: (tp > 0).then(|| running.sum_aff / tp as f64),
                    });
                }
            }
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    use crate::frames::FrameKey;
    use ba2det_geom::{Box2d, Dimensions};
    use nalgebra::Point3;
    use proptest::prelude::*;

    fn car(x: f64, z: f64, score: Option<f64>) -> KittiObject {
        let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), 0.0);
        KittiObject {
            score,
            ..KittiObject::new_3d(ObjectClass::Car, Box2d::new(0.0, 0.0, 50.0, 50.0), &b)
        }
    }

    /// The Waymo-style report at 3D IoU 0.5 only (no LET matching).
    fn iou3d_report(gt: &Frames<GtObject>, pred: &Frames<KittiObject>) -> WaymoReport {
        let cfg = WaymoConfig {
            iou_thresholds: vec![0.5],
            let_config: LetConfig {
                iou_thresholds: vec![],
                ..LetConfig::default()
            },
            ..WaymoConfig::default()
        };
        evaluate_waymo(gt, pred, &cfg)
    }

    /// `(num_gt, tp, fp)` of cars at 3D IoU 0.5 in breakdown `b`, if the report has it.
    fn iou3d_counts(report: &WaymoReport, b: Breakdown) -> Option<(usize, usize, usize)> {
        report
            .get(&ObjectClass::Car, WaymoMatch::Iou3d, 0.5, &b)
            .map(|r| (r.num_gt, r.tp, r.fp))
    }

    #[test]
    fn the_visible_breakdown_ignores_largely_occluded_gt_and_the_predictions_on_it() {
        let key = FrameKey::new("0000", 0);
        let occluded = |x: f64, z: f64, level: i32| GtObject {
            object: KittiObject {
                occluded: level,
                ..car(x, z, None)
            },
            track_id: None,
            moving: None,
        };
        // GT1 visible and found; GT2 largely occluded and found; GT3 largely occluded, a wrong box near it;
        // GT4 partly occluded and missed; P4 overlaps nothing.
        let gt = Frames::from([(
            key.clone(),
            vec![
                occluded(0.0, 10.0, 0),
                occluded(-6.0, 20.0, 2),
                occluded(6.0, 30.0, 2),
                occluded(12.0, 40.0, 1),
            ],
        )]);
        let pred = Frames::from([(
            key,
            vec![
                car(0.0, 10.0, Some(0.9)),
                car(-6.0, 20.0, Some(0.8)),
                car(8.5, 30.0, Some(0.7)),
                car(-20.0, 15.0, Some(0.6)),
            ],
        )]);
        let report = iou3d_report(&gt, &pred);
        let counts = |b: Breakdown| iou3d_counts(&report, b);
        assert_eq!(counts(Breakdown::All), Some((4, 2, 2)));
        // Visible: GT1 (TP) and GT4 (FN); P2 on GT2 and P3 near GT3 are ignored, P4 stays a false positive.
        assert_eq!(counts(Breakdown::Visible), Some((2, 1, 1)));
    }

    #[test]
    fn breakdowns_count_tp_and_fn_by_their_gt_and_false_positives_by_overlap_or_own_distance() {
        let key = FrameKey::new("0000", 0);
        let gt = Frames::from([(
            key.clone(),
            vec![
                GtObject {
                    object: car(0.0, 10.0, None),
                    track_id: Some(1),
                    moving: Some(true),
                },
                GtObject {
                    object: car(5.0, 40.0, None),
                    track_id: Some(2),
                    moving: Some(false),
                },
            ],
        )]);
        // P1 = GT1; P2 overlaps GT2 with 3D IoU 1.4/6.4 (below 0.5, above 0.01); P3 overlaps nothing, at 70 m.
        let pred = Frames::from([(
            key,
            vec![
                car(0.0, 10.0, Some(0.9)),
                car(7.5, 40.0, Some(0.8)),
                car(0.0, 70.0, Some(0.5)),
            ],
        )]);
        let report = iou3d_report(&gt, &pred);
        let counts = |b: Breakdown| iou3d_counts(&report, b);
        assert_eq!(counts(Breakdown::All), Some((2, 1, 2)));
        assert_eq!(
            counts(Breakdown::Distance { min: 0.0, max: 30.0 }),
            Some((1, 1, 0))
        );
        assert_eq!(
            counts(Breakdown::Distance { min: 30.0, max: 50.0 }),
            Some((1, 0, 1))
        );
        assert_eq!(
            counts(Breakdown::Distance { min: 50.0, max: 80.0 }),
            None,
            "no GT: no AP"
        );
        assert_eq!(counts(Breakdown::Moving), Some((1, 1, 1)));
        assert_eq!(counts(Breakdown::Static), Some((1, 0, 2)));
        // All: cutoff 0.9 → P 1, R 0.5; 0.8 → 1/2, 0.5; 0.5 → 1/3, 0.5: AP = 0.5.
        let all = report
            .get(&ObjectClass::Car, WaymoMatch::Iou3d, 0.5, &Breakdown::All)
            .unwrap();
        assert!((all.ap - 0.5).abs() < 1e-12, "{all:?}");
    }

    proptest! {
        #[test]
        fn average_precision_is_bounded_by_the_largest_recall(
            points in proptest::collection::vec((0.0..=1.0f64, 0.0..=1.0f64), 1..30)
        ) {
            let (p, r): (Vec<f64>, Vec<f64>) = points.into_iter().unzip();
            let ap = mean_average_precision(&p, &r, 0.05);
            let max_recall = r.iter().copied().fold(0.0, f64::max);
            prop_assert!((0.0..=max_recall + 1e-12).contains(&ap), "AP {} max recall {}", ap, max_recall);
        }
    }

    #[test]
    fn mean_average_precision_matches_waymos_unit_tests() {
        // metrics_utils_test.cc, ComputeMeanAveragePrecision.
        assert_relative_eq!(mean_average_precision(&[], &[], 0.05), 0.0);
        assert_relative_eq!(
            mean_average_precision(&[0.1], &[0.2], 0.05),
            0.2 * 0.1,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            mean_average_precision(&[0.1, 0.05], &[0.2, 1.0], 0.05),
            0.05 * 0.8 + 0.1 * 0.2 + (0.1 - 0.05) * 0.5 * 0.05,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            mean_average_precision(&[0.1, 0.05], &[0.2, 1.0], 1.0),
            0.2 * 0.1 + 0.5 * (0.1 + 0.05) * 0.8,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            mean_average_precision(&[0.1, 0.0, 0.05], &[0.2, 0.4, 1.0], 0.05),
            0.05 * 0.8 + 0.1 * 0.2 + (0.1 - 0.05) * 0.5 * 0.05,
            epsilon = 1e-9
        );
    }

    #[test]
    fn perfect_precision_up_to_recall_r_gives_ap_r() {
        let r = [0.1, 0.25, 0.5];
        assert_relative_eq!(
            mean_average_precision(&[1.0, 1.0, 1.0], &r, 0.05),
            0.5,
            epsilon = 1e-12
        );
    }

    #[test]
    fn heading_accuracy_is_one_for_equal_and_zero_for_opposite_yaws() {
        assert_relative_eq!(heading_accuracy(0.3, 0.3), 1.0);
        assert_relative_eq!(
            heading_accuracy(0.3, 0.3 + std::f64::consts::PI),
            0.0,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            heading_accuracy(3.0, -3.0),
            1.0 - (2.0 * std::f64::consts::PI - 6.0) / std::f64::consts::PI,
            epsilon = 1e-12
        );
    }

    #[test]
    fn range_alignment_slides_a_prediction_onto_the_gt_line_of_sight() {
        let dims = ba2det_geom::Dimensions::new(1.5, 1.6, 3.9);
        let gt = Box3d::from_center(nalgebra::Point3::new(4.0, 1.0, 30.0), dims, 0.2);
        let far = Box3d::from_center(nalgebra::Point3::new(4.0 * 1.1, 1.1, 33.0), dims, 0.2);
        let aligned = range_aligned(&far, &gt);
        assert_relative_eq!((aligned.center() - gt.center()).norm(), 0.0, epsilon = 1e-9);
        // Error 0.1·|G| = T: affinity 0.
        let cfg = LetConfig::default();
        assert_relative_eq!(
            cfg.longitudinal_affinity(&far.center(), &gt.center()),
            0.0,
            epsilon = 1e-9
        );
        let half = Box3d::from_center(nalgebra::Point3::from(gt.center().coords * 1.05), dims, 0.2);
        assert_relative_eq!(
            cfg.longitudinal_affinity(&half.center(), &gt.center()),
            0.5,
            epsilon = 1e-9
        );
    }
}
