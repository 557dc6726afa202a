//! KITTI object-detection metrics, computed as the official devkit (`evaluate_object_3d_offline.cpp`) does.
//!
//! For each class, difficulty and IoU threshold, and for each of the 2D box, bird's-eye-view and 3D overlaps:
//!
//! 1. **Clean the data** (`cleanData`). A ground-truth (GT) object of the class is *valid* when its occlusion,
//!    truncation and 2D height are within the [`Difficulty`] limits; a GT of the class outside them, or of the
//!    neighbouring class (Van for Car, Person_sitting for Pedestrian), is *ignored*: it counts neither as a
//!    miss nor as a hit, and a detection assigned to it is no false positive. Other classes play no part.
//!    A detection of the class lower than the difficulty's minimum height is ignored (the height is truncated to
//!    whole pixels first, as the devkit's `int32_t height` does). `DontCare` regions are collected.
//! 2. **Score thresholds** (`getThresholds`): every GT is assigned the highest-scoring unassigned detection
//!    overlapping it by more than the IoU threshold; the scores of the true positives, sorted, are sampled at
//!    the 41 recall positions 0, 1/40, …, 1 (the devkit walks them with a floating-point accumulator; so do we).
//! 3. **Statistics per threshold** (`computeStatistics`): detections scoring below the threshold are dropped,
//!    each GT takes the unassigned detection with the largest overlap (a non-ignored one preferred), true
//!    positives, false negatives and false positives are counted, and unassigned detections overlapping a
//!    `DontCare` region (intersection over the *detection's* area above the IoU threshold) are removed from the
//!    false positives. AOS sums `(1 + cos Δα) / 2` over the true positives.
//! 4. **Interpolation**: precision at threshold `i` becomes the maximum precision at thresholds `≥ i`; AP R40 is
//!    the mean of samples 1…40, AP R11 the mean of samples 0, 4, …, 40 (the devkit's 11-point AP comes from the
//!    same 41 samples). AOS is interpolated the same way.
//!
//! Faithful quirks, kept on purpose: with fewer true positives than recall steps (under about 40 GT), the
//! devkit fills only as many of the 41 precision samples as there are thresholds, so a perfect detector on a
//! handful of objects scores below 1; `DontCare` regions act on the 2D metric only (in the KITTI object files
//! they carry no 3D box, so the devkit's BEV/3D overlap with them is zero; our tracking-layout `DontCare`
//! lines carry `-1000` sizes, which are treated as "no 3D box" the same way); a detection without a 3D box
//! overlaps nothing in BEV/3D. AOS is reported only when every detection of the class has a valid `alpha`.
//!
//! Differences from the devkit: numbers are fractions in `[0, 1]` (the devkit prints percentages), and one IoU
//! threshold applies to all three overlaps of a row (the devkit's single setting is Car 0.7 / Pedestrian and
//! Cyclist 0.5; OpenPCDet's "loose" setting keeps 2D at 0.7 / 0.5 while BEV/3D use 0.5 / 0.25 — here a row at
//! 0.5 scores 2D at 0.5 too).

use ba2det_data::kitti::{KittiObject, ObjectClass, UNKNOWN_ANGLE};
use ba2det_geom::Box2d;
use ba2det_geom::iou::{bev_iou, iou_3d};
use serde::{Deserialize, Serialize};

use crate::frames::{FrameKey, Frames, GtObject, all_keys, score_of};

/// Number of recall samples of the devkit (`N_SAMPLE_PTS`).
pub const N_SAMPLE_PTS: usize = 41;

/// The devkit's score of "no detection assigned yet" (`NO_DETECTION`).
const NO_DETECTION: f64 = -10_000_000.0;

/// A KITTI difficulty level. Levels nest: every object valid for Easy is valid for Moderate and Hard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Difficulty {
    /// Min 2D height 40 px, fully visible (occlusion 0), truncation ≤ 0.15.
    Easy,
    /// Min 2D height 25 px, occlusion ≤ 1, truncation ≤ 0.30.
    Moderate,
    /// Min 2D height 25 px, occlusion ≤ 2, truncation ≤ 0.50.
    Hard,
}

impl Difficulty {
    /// Easy, Moderate, Hard.
    pub const ALL: [Difficulty; 3] = [Self::Easy, Self::Moderate, Self::Hard];

    /// Minimum 2D box height, pixels (`MIN_HEIGHT`).
    pub fn min_height(&self) -> f64 {
        match self {
            Self::Easy => 40.0,
            Self::Moderate | Self::Hard => 25.0,
        }
    }

    /// Maximum occlusion level (`MAX_OCCLUSION`).
    pub fn max_occlusion(&self) -> i32 {
        match self {
            Self::Easy => 0,
            Self::Moderate => 1,
            Self::Hard => 2,
        }
    }

    /// Maximum truncation (`MAX_TRUNCATION`). Tracking label files store truncation as a level 0/1/2, so there
    /// only level 0 passes.
    pub fn max_truncation(&self) -> f64 {
        match self {
            Self::Easy => 0.15,
            Self::Moderate => 0.3,
            Self::Hard => 0.5,
        }
    }

    /// Short name for tables.
    pub fn short_name(&self) -> &'static str {
        match self {
            Self::Easy => "Easy",
            Self::Moderate => "Mod.",
            Self::Hard => "Hard",
        }
    }
}

/// Which overlap a KITTI AP uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KittiMetric {
    /// 2D image boxes (`bbox`).
    Bbox,
    /// Average orientation similarity, on the 2D-box assignment.
    Aos,
    /// Rotated bird's-eye-view footprints (`bev`, the devkit's "ground").
    Bev,
    /// 3D boxes: footprint intersection times height overlap.
    ThreeD,
}

impl KittiMetric {
    /// Table name.
    pub fn short_name(&self) -> &'static str {
        match self {
            Self::Bbox => "2D",
            Self::Aos => "AOS",
            Self::Bev => "BEV",
            Self::ThreeD => "3D",
        }
    }
}

/// IoU thresholds at which one class is scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassIouThresholds {
    /// The class.
    pub class: ObjectClass,
    /// The thresholds; an overlap must be strictly above one to count (the devkit's `>`).
    pub iou: Vec<f64>,
}

/// Configuration of the KITTI metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KittiConfig {
    /// Classes to score.
    pub classes: Vec<ObjectClass>,
    /// IoU thresholds per class; a class not listed gets 0.7 for Car-like rigid classes (Car, Van, Truck, Tram)
    /// and 0.5 otherwise.
    pub iou_thresholds: Vec<ClassIouThresholds>,
}

impl Default for KittiConfig {
    /// The KITTI benchmark classes (Car, Pedestrian, Cyclist) at the devkit's thresholds (Car 0.7,
    /// Pedestrian/Cyclist 0.5) and the loose ones used in papers (Car 0.5, Pedestrian/Cyclist 0.25).
    fn default() -> Self {
        Self {
            classes: vec![ObjectClass::Car, ObjectClass::Pedestrian, ObjectClass::Cyclist],
            iou_thresholds: vec![
                ClassIouThresholds {
                    class: ObjectClass::Car,
                    iou: vec![0.7, 0.5],
                },
                ClassIouThresholds {
                    class: ObjectClass::Pedestrian,
                    iou: vec![0.5, 0.25],
                },
                ClassIouThresholds {
                    class: ObjectClass::Cyclist,
                    iou: vec![0.5, 0.25],
                },
            ],
        }
    }
}

impl KittiConfig {
    /// The thresholds for `class`.
    pub fn thresholds_for(&self, class: &ObjectClass) -> Vec<f64> {
        self.iou_thresholds
            .iter()
            .find(|t| &t.class == class)
            .map(|t| t.iou.clone())
            .unwrap_or_else(|| match class {
                ObjectClass::Car | ObjectClass::Van | ObjectClass::Truck | ObjectClass::Tram => vec![0.7],
                _ => vec![0.5],
            })
    }
}

/// One KITTI AP figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KittiResult {
    /// Class scored.
    pub class: ObjectClass,
    /// IoU threshold.
    pub iou_threshold: f64,
    /// Difficulty.
    pub difficulty: Difficulty,
    /// Overlap.
    pub metric: KittiMetric,
    /// 40-recall-point AP, in `[0, 1]`.
    pub ap_r40: f64,
    /// 11-recall-point AP, in `[0, 1]`.
    pub ap_r11: f64,
    /// Number of valid GT objects (the recall denominator).
    pub num_gt: usize,
    /// Number of score thresholds found (≤ 41).
    pub num_thresholds: usize,
    /// The 41 interpolated precision (or orientation-similarity) samples.
    pub curve: Vec<f64>,
}

/// All KITTI figures of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct KittiReport {
    /// One entry per (class, IoU threshold, difficulty, metric); AOS entries only where every detection of the
    /// class has a valid `alpha`.
    pub results: Vec<KittiResult>,
}

impl KittiReport {
    /// The entry for a (class, IoU threshold, metric, difficulty), if computed.
    pub fn get(
        &self,
        class: &ObjectClass,
        iou_threshold: f64,
        metric: KittiMetric,
        difficulty: Difficulty,
    ) -> Option<&KittiResult> {
        self.results.iter().find(|r| {
            &r.class == class
                && (r.iou_threshold - iou_threshold).abs() < 1e-12
                && r.metric == metric
                && r.difficulty == difficulty
        })
    }
}

/// Whether `gt_class` is the neighbouring class of the evaluated `class` (devkit `cleanData`).
fn is_neighbour(class: &ObjectClass, gt_class: &ObjectClass) -> bool {
    matches!(
        (class, gt_class),
        (ObjectClass::Car, ObjectClass::Van) | (ObjectClass::Pedestrian, ObjectClass::PersonSitting)
    )
}

/// The devkit's `imageBoxOverlap(a, b, criterion)`: `criterion` −1 is IoU, 0 intersection over `a`'s area.
fn image_overlap(a: &Box2d, b: &Box2d, over_first: bool) -> f64 {
    let w = a.x2.min(b.x2) - a.x1.max(b.x1);
    let h = a.y2.min(b.y2) - a.y1.max(b.y1);
    if w <= 0.0 || h <= 0.0 {
        return 0.0;
    }
    let inter = w * h;
    let a_area = (a.x2 - a.x1) * (a.y2 - a.y1);
    let b_area = (b.x2 - b.x1) * (b.y2 - b.y1);
    if over_first {
        inter / a_area
    } else {
        inter / (a_area + b_area - inter)
    }
}

/// Ignore state of a GT for one difficulty: `Some(false)` valid, `Some(true)` ignored (`ignored_gt` 0 / 1).
fn gt_state(class: &ObjectClass, gt: &KittiObject, difficulty: Difficulty) -> Option<bool> {
    let valid_class = if &gt.class == class {
        true
    } else if is_neighbour(class, &gt.class) {
        false
    } else {
        return None;
    };
    let height = gt.bbox.y2 - gt.bbox.y1;
    let ignore = gt.occluded > difficulty.max_occlusion()
        || gt.truncated > difficulty.max_truncation()
        || height < difficulty.min_height();
    Some(!valid_class || ignore)
}

/// Whether a detection of the class is ignored for being too small (`ignored_det` 1); the devkit truncates the
/// height to an integer first.
fn det_ignored(det: &KittiObject, difficulty: Difficulty) -> bool {
    let height = (det.bbox.y1 - det.bbox.y2).abs().trunc();
    height < difficulty.min_height()
}

/// One frame, reduced to the objects that matter for one class, with overlaps precomputed.
struct ClassFrame {
    /// GT alpha, in order.
    gt_alpha: Vec<f64>,
    /// Per difficulty: GT ignored (`true`) or valid.
    gt_ignored: [Vec<bool>; 3],
    /// Detection scores, alphas, and per-difficulty ignore flags.
    det_score: Vec<f64>,
    det_alpha: Vec<f64>,
    det_ignored: [Vec<bool>; 3],
    /// Per overlap kind (2D, BEV, 3D): `overlap[k][d * n_gt + g]`.
    overlap: [Vec<f64>; 3],
    /// Per detection: the largest intersection-over-detection-area with a `DontCare` region (2D only).
    dc_overlap: Vec<f64>,
}

impl ClassFrame {
    fn new(class: &ObjectClass, gts: &[GtObject], dets: &[KittiObject]) -> Self {
        let gt: Vec<&KittiObject> = gts
            .iter()
            .map(|g| &g.object)
            .filter(|g| gt_state(class, g, Difficulty::Hard).is_some())
            .collect();
        let dc: Vec<&Box2d> = gts
            .iter()
            .filter(|g| g.object.class == ObjectClass::DontCare)
            .map(|g| &g.object.bbox)
            .collect();
        let det: Vec<&KittiObject> = dets.iter().filter(|d| &d.class == class).collect();
        let gt_boxes: Vec<_> = gt.iter().map(|g| g.box3d()).collect();
        let det_boxes: Vec<_> = det.iter().map(|d| d.box3d()).collect();
        let n = gt.len() * det.len();
        let mut overlap = [
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        ];
        for (d, db) in det.iter().zip(&det_boxes) {
            for (g, gb) in gt.iter().zip(&gt_boxes) {
                overlap[0].push(image_overlap(&d.bbox, &g.bbox, false));
                let (bev, full) = match (db, gb) {
                    (Some(a), Some(b)) => (bev_iou(a, b), iou_3d(a, b)),
                    _ => (0.0, 0.0),
                };
                overlap[1].push(bev);
                overlap[2].push(full);
            }
        }
        let dc_overlap = det
            .iter()
            .map(|d| {
                dc.iter()
                    .map(|c| image_overlap(&d.bbox, c, true))
                    .fold(0.0, f64::max)
            })
            .collect();
        let per_difficulty_gt = |k: usize| {
            gt.iter()
                .map(|g| gt_state(class, g, Difficulty::ALL[k]).unwrap_or(true))
                .collect::<Vec<bool>>()
        };
        let per_difficulty_det = |k: usize| {
            det.iter()
                .map(|d| det_ignored(d, Difficulty::ALL[k]))
                .collect::<Vec<bool>>()
        };
        Self {
            gt_alpha: gt.iter().map(|g| g.alpha).collect(),
            gt_ignored: [per_difficulty_gt(0), per_difficulty_gt(1), per_difficulty_gt(2)],
            det_score: det.iter().map(|d| score_of(d)).collect(),
            det_alpha: det.iter().map(|d| d.alpha).collect(),
            det_ignored: [
                per_difficulty_det(0),
                per_difficulty_det(1),
                per_difficulty_det(2),
            ],
            overlap,
            dc_overlap,
        }
    }
}

/// Per-frame counts of `computeStatistics`.
#[derive(Debug, Default, Clone, Copy)]
struct Stats {
    tp: usize,
    fp: usize,
    fn_: usize,
    similarity: f64,
}

/// The devkit's `computeStatistics` for one frame. `threshold` is `None` for the first pass (collecting true
/// positive scores into `scores`), `Some(t)` for the pass that counts false positives.
fn compute_statistics(
    frame: &ClassFrame,
    kind: usize,
    difficulty: usize,
    min_overlap: f64,
    threshold: Option<f64>,
    compute_aos: bool,
    scores: &mut Vec<f64>,
) -> Stats {
    let n_gt = frame.gt_alpha.len();
    let n_det = frame.det_score.len();
    let gt_ignored = &frame.gt_ignored[difficulty];
    let det_ignored = &frame.det_ignored[difficulty];
    let overlap = &frame.overlap[kind];
    let mut assigned = vec![false; n_det];
    let below = |j: usize| threshold.is_some_and(|t| frame.det_score[j] < t);
    let mut stats = Stats::default();
    for i in 0..n_gt {
        let mut det_idx: Option<usize> = None;
        let mut valid_detection = NO_DETECTION;
        let mut max_iou = 0.0;
        let mut assigned_ignored_det = false;
        for j in 0..n_det {
            if assigned[j] || below(j) {
                continue;
            }
            let o = overlap[j * n_gt + i];
            if threshold.is_none() {
                if o > min_overlap && frame.det_score[j] > valid_detection {
                    det_idx = Some(j);
                    valid_detection = frame.det_score[j];
                }
            } else if o > min_overlap && (o > max_iou || assigned_ignored_det) && !det_ignored[j] {
                max_iou = o;
                det_idx = Some(j);
                valid_detection = 1.0;
                assigned_ignored_det = false;
            } else if o > min_overlap && valid_detection == NO_DETECTION && det_ignored[j] {
                det_idx = Some(j);
                valid_detection = 1.0;
                assigned_ignored_det = true;
            }
        }
        match det_idx {
            None => {
                if !gt_ignored[i] {
                    stats.fn_ += 1;
                }
            }
            Some(j) if gt_ignored[i] || det_ignored[j] => assigned[j] = true,
            Some(j) => {
                stats.tp += 1;
                scores.push(frame.det_score[j]);
                if compute_aos {
                    stats.similarity += (1.0 + (frame.gt_alpha[i] - frame.det_alpha[j]).cos()) / 2.0;
                }
                assigned[j] = true;
            }
        }
    }
    if threshold.is_some() {
        // False positives: unassigned, not too small, above the threshold, and not inside a DontCare region
        // (2D only; the devkit's BEV/3D overlap with DontCare boxes is zero).
        for j in 0..n_det {
            if assigned[j] || det_ignored[j] || below(j) {
                continue;
            }
            let in_dont_care = kind == 0 && frame.dc_overlap[j] > min_overlap;
            if !in_dont_care {
                stats.fp += 1;
            }
        }
    }
    stats
}

/// The devkit's `getThresholds`: scores sampled at the 41 recall positions.
pub fn get_thresholds(mut scores: Vec<f64>, num_gt: usize) -> Vec<f64> {
    scores.sort_by(|a, b| b.total_cmp(a));
    let n = num_gt as f64;
    let mut thresholds = Vec::new();
    let mut current_recall = 0.0;
    for (i, &score) in scores.iter().enumerate() {
        let last = i + 1 == scores.len();
        let l_recall = (i + 1) as f64 / n;
        let r_recall = if !last { (i + 2) as f64 / n } else { l_recall };
        if (r_recall - current_recall) < (current_recall - l_recall) && !last {
            continue;
        }
        thresholds.push(score);
        current_recall += 1.0 / (N_SAMPLE_PTS as f64 - 1.0);
    }
    thresholds
}

/// AP from the 41 interpolated samples: `(R40, R11)`.
pub fn ap_from_samples(samples: &[f64]) -> (f64, f64) {
    let r40 = samples.iter().skip(1).take(N_SAMPLE_PTS - 1).sum::<f64>() / 40.0;
    let r11 = samples.iter().step_by(4).take(11).sum::<f64>() / 11.0;
    (r40, r11)
}

/// The devkit's `eval_class` for one overlap kind: the interpolated precision samples, the AOS samples, the
/// number of valid GT and the number of thresholds.
fn eval_class(
    frames: &[ClassFrame],
    kind: usize,
    difficulty: usize,
    min_overlap: f64,
    compute_aos: bool,
) -> (Vec<f64>, Vec<f64>, usize, usize) {
    let mut scores = Vec::new();
    let mut num_gt = 0;
    for f in frames {
        num_gt += f.gt_ignored[difficulty]
            .iter()
            .filter(|&&ignored| !ignored)
            .count();
        compute_statistics(f, kind, difficulty, min_overlap, None, false, &mut scores);
    }
    let thresholds = get_thresholds(scores, num_gt);
    let mut totals = vec![Stats::default(); thresholds.len()];
    let mut sink = Vec::new();
    for f in frames {
        for (t, total) in thresholds.iter().zip(totals.iter_mut()) {
            sink.clear();
            let s = compute_statistics(f, kind, difficulty, min_overlap, Some(*t), compute_aos, &mut sink);
            total.tp += s.tp;
            total.fp += s.fp;
            total.fn_ += s.fn_;
            total.similarity += s.similarity;
        }
    }
    let mut precision = vec![0.0; N_SAMPLE_PTS];
    let mut aos = vec![0.0; N_SAMPLE_PTS];
    for (i, s) in totals.iter().enumerate().take(N_SAMPLE_PTS) {
        let detections = (s.tp + s.fp) as f64;
        if detections > 0.0 {
            precision[i] = s.tp as f64 / detections;
            aos[i] = s.similarity / detections;
        }
    }
    for i in 0..thresholds.len().min(N_SAMPLE_PTS) {
        precision[i] = precision[i..].iter().copied().fold(0.0, f64::max);
        aos[i] = aos[i..].iter().copied().fold(0.0, f64::max);
    }
    (precision, aos, num_gt, thresholds.len())
}

/// Scores predictions against ground truth with the KITTI object metrics.
///
/// Frames present in only one of the inputs take part with no objects on the other side. Detections without
/// a score count as score 1. Ground truth keeps its label-file order within a frame (it decides ties in the
/// devkit's greedy assignment).
pub fn evaluate_kitti(gt: &Frames<GtObject>, pred: &Frames<KittiObject>, cfg: &KittiConfig) -> KittiReport {
    let keys = all_keys(gt, pred);
    let empty_gt: Vec<GtObject> = Vec::new();
    let empty_pred: Vec<KittiObject> = Vec::new();
    let mut report = KittiReport::default();
    for class in &cfg.classes {
        let frames: Vec<ClassFrame> = keys
            .iter()
            .map(|k: &&FrameKey| {
                ClassFrame::new(
                    class,
                    gt.get(*k).unwrap_or(&empty_gt),
                    pred.get(*k).unwrap_or(&empty_pred),
                )
            })
            .collect();
        let compute_aos = pred
            .values()
            .flatten()
            .filter(|d| &d.class == class)
            .all(|d| (d.alpha - UNKNOWN_ANGLE).abs() > 1e-9);
        for iou in cfg.thresholds_for(class) {
            for (k, difficulty) in Difficulty::ALL.iter().enumerate() {
                for (kind, metric) in [KittiMetric::Bbox, KittiMetric::Bev, KittiMetric::ThreeD]
                    .iter()
                    .enumerate()
                {
                    let aos_here = compute_aos && kind == 0;
                    let (precision, aos, num_gt, num_thresholds) =
                        eval_class(&frames, kind, k, iou, aos_here);
                    let mut push = |metric: KittiMetric, curve: Vec<f64>| {
                        let (ap_r40, ap_r11) = ap_from_samples(&curve);
                        report.results.push(KittiResult {
                            class: class.clone(),
                            iou_threshold: iou,
                            difficulty: *difficulty,
                            metric,
                            ap_r40,
                            ap_r11,
                            num_gt,
                            num_thresholds,
                            curve,
                        });
                    };
                    push(*metric, precision);
                    if aos_here {
                        push(KittiMetric::Aos, aos);
                    }
                }
            }
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn car(bbox: Box2d, occluded: i32, truncated: f64) -> KittiObject {
        let mut o = KittiObject::new_2d(ObjectClass::Car, bbox);
        o.occluded = occluded;
        o.truncated = truncated;
        o
    }

    #[test]
    fn difficulty_limits_follow_the_devkit_and_nest() {
        let moderate_only = car(Box2d::new(0.0, 0.0, 50.0, 30.0), 1, 0.0);
        assert_eq!(
            gt_state(&ObjectClass::Car, &moderate_only, Difficulty::Easy),
            Some(true)
        );
        assert_eq!(
            gt_state(&ObjectClass::Car, &moderate_only, Difficulty::Moderate),
            Some(false)
        );
        assert_eq!(
            gt_state(&ObjectClass::Car, &moderate_only, Difficulty::Hard),
            Some(false)
        );
        let truncated = car(Box2d::new(0.0, 0.0, 50.0, 60.0), 0, 0.31);
        assert_eq!(
            gt_state(&ObjectClass::Car, &truncated, Difficulty::Moderate),
            Some(true)
        );
        assert_eq!(
            gt_state(&ObjectClass::Car, &truncated, Difficulty::Hard),
            Some(false)
        );
        let mut van = truncated.clone();
        van.class = ObjectClass::Van;
        assert_eq!(
            gt_state(&ObjectClass::Car, &van, Difficulty::Hard),
            Some(true),
            "Van is ignored for Car"
        );
        assert_eq!(
            gt_state(&ObjectClass::Pedestrian, &van, Difficulty::Hard),
            None,
            "Van plays no part"
        );
        let mut sitting = van;
        sitting.class = ObjectClass::PersonSitting;
        assert_eq!(
            gt_state(&ObjectClass::Pedestrian, &sitting, Difficulty::Hard),
            Some(true)
        );
    }

    #[test]
    fn detection_height_is_truncated_to_whole_pixels_but_gt_height_is_not() {
        // 24.9 px: the detection counts as 24 px (ignored at Moderate); a 25.0 px one passes.
        assert!(det_ignored(
            &car(Box2d::new(0.0, 100.0, 10.0, 124.9), 0, 0.0),
            Difficulty::Moderate
        ));
        assert!(!det_ignored(
            &car(Box2d::new(0.0, 100.0, 10.0, 125.0), 0, 0.0),
            Difficulty::Moderate
        ));
        assert!(!det_ignored(
            &car(Box2d::new(0.0, 100.5, 10.0, 125.9), 0, 0.0),
            Difficulty::Moderate
        ));
        let gt = car(Box2d::new(0.0, 100.5, 10.0, 125.4), 0, 0.0);
        assert_eq!(
            gt_state(&ObjectClass::Car, &gt, Difficulty::Moderate),
            Some(true),
            "24.9 px GT is too small"
        );
    }

    #[test]
    fn dont_care_overlap_is_measured_over_the_detection_area() {
        let det = Box2d::new(0.0, 0.0, 10.0, 10.0);
        let region = Box2d::new(-100.0, -100.0, 8.0, 100.0);
        assert!((image_overlap(&det, &region, true) - 0.8).abs() < 1e-12);
        assert!(image_overlap(&det, &region, false) < 0.1);
        assert_eq!(
            image_overlap(&det, &Box2d::new(20.0, 0.0, 30.0, 10.0), false),
            0.0
        );
    }

    #[test]
    fn thresholds_sample_the_recall_steps_of_many_ground_truths() {
        // 80 GT, 80 true positives with distinct scores: one threshold per recall step of 1/40.
        let scores: Vec<f64> = (0..80).map(|i| 1.0 - i as f64 / 100.0).collect();
        let t = get_thresholds(scores, 80);
        assert_eq!(t.len(), 41, "{t:?}");
        // Target k/40 takes detection m = ceil(2k − 1/2) = 2k (k ≥ 1): score 1 − (2k − 1)/100.
        assert!(
            (t[1] - 0.99).abs() < 1e-12 && (t[40] - 0.21).abs() < 1e-12,
            "{t:?}"
        );
    }

    proptest! {
        /// With n > 60 GT and tp ≥ 2 true positives, the devkit finds ⌊(40·tp − 20)/n⌋ + 2 thresholds (capped at
        /// 41): target k/40 takes detection m = max(1, ⌈k·n/40 − 1/2⌉), targets with m < tp are served before
        /// the last detection, which serves one more. (For n ≤ 60 targets 0 and 1 both want detection 1 and the
        /// count shifts by one.)
        /// Exact ties ((40·tp − 20) divisible by n) depend on the floating-point accumulator and are skipped.
        #[test]
        fn threshold_count_follows_the_closed_form(n in 61usize..600, frac in 0.01f64..1.0) {
            let tp = ((n as f64 * frac).round() as usize).clamp(2, n);
            prop_assume!((40 * tp).saturating_sub(20) % n != 0);
            let scores: Vec<f64> = (0..tp).map(|i| 1.0 - i as f64 / (tp as f64 + 1.0)).collect();
            let count = get_thresholds(scores, n).len();
            let expected = (((40 * tp) as f64 - 20.0) / n as f64).floor() as usize + 2;
            prop_assert_eq!(count, expected.min(41), "n {} tp {}", n, tp);
        }
    }
}
