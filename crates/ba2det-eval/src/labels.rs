//! Label sets scored against the hidden ground truth of the training videos: the pseudo-label ablation's
//! [`LabelQuality`] (recall, precision, centre error, far precision) and the moving-car recall of the `lba`
//! stage ([`RecallCount`]).
//!
//! Both are [`pseudo_label_quality`] at one BEV IoU over cars; this module only picks the filters and reads the
//! folders. Ground truth comes with the motion flags of `meta/` ([`read_ground_truth`], [`moving_ground_truth`]).

use std::path::Path;

use ba2det_data::kitti::{KittiObject, ObjectClass, Sequence, TrackedObject};
use serde::{Deserialize, Serialize};

use crate::pseudo::pseudo_label_quality;
use crate::{EvalError, FrameKey, Frames, GtObject, Layout, MotionFilter, PseudoLabelConfig, load_labels};

/// The BEV IoU at which [`label_quality`] matches labels to ground truth.
pub const LABEL_BEV_IOU: f64 = 0.5;
/// The BEV IoU at which moving-car recall ([`moving_recall`]) is reported.
pub const RECALL_BEV_IOU: f64 = 0.5;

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
/// [`EvalError`] naming the folder or file that cannot be read.
pub fn read_ground_truth(data_root: &Path, sequences: &[String]) -> Result<Frames<GtObject>, EvalError> {
    let set = load_labels(data_root, Layout::Tracking)?;
    Ok(set
        .frames
        .into_iter()
        .filter(|(k, _)| sequences.contains(&k.sequence))
        .collect())
}

/// Scores the label set `labels` (a folder holding `label_02/`) on `sequences` against `gt`.
///
/// # Errors
/// [`EvalError`] naming the label folder or file when it cannot be read.
pub fn label_set_quality(
    gt: &Frames<GtObject>,
    labels: &Path,
    sequences: &[String],
    scoring: &LabelScoring,
) -> Result<LabelQuality, EvalError> {
    let set = load_labels(labels, Layout::Tracking)?;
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
        bev_iou_thresholds: vec![LABEL_BEV_IOU],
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

    /// Adds the counts of `other` (e.g. of another video).
    pub fn add(&mut self, other: &Self) {
        self.matched += other.matched;
        self.gt += other.gt;
    }
}

/// A sequence's ground truth with its motion flags, for [`moving_recall`] of `class`, or `None` when the sequence
/// has no 3D ground truth of a moving object of that class.
pub fn moving_ground_truth(sequence: &Sequence, class: &ObjectClass) -> Option<Frames<GtObject>> {
    let meta = sequence.meta.as_ref()?;
    let mut gt: Frames<GtObject> = Frames::new();
    let mut any = false;
    for f in &sequence.frames {
        gt.insert(FrameKey::new(sequence.name.clone(), f.index), Vec::new());
    }
    for l in &sequence.labels {
        let moving = meta.is_moving(l.track_id);
        any |= moving == Some(true) && l.object.has_3d() && l.object.class == *class;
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

/// Recall of the moving objects of `class` by `labels` (the label lines of sequence `sequence`) against `gt` at
/// [`RECALL_BEV_IOU`].
pub fn moving_recall(
    gt: &Frames<GtObject>,
    sequence: &str,
    labels: &[TrackedObject],
    class: &ObjectClass,
) -> RecallCount {
    let mut frames: Frames<KittiObject> = Frames::new();
    for l in labels {
        frames
            .entry(FrameKey::new(sequence, l.frame))
            .or_default()
            .push(l.object.clone());
    }
    let cfg = PseudoLabelConfig {
        class: class.clone(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::{Box2d, Box3d, Dimensions};
    use nalgebra::Point3;

    fn car(x: f64, z: f64) -> KittiObject {
        let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 4.0), 0.2);
        let mut o = KittiObject::new_3d(ObjectClass::Car, Box2d::new(10.0, 10.0, 60.0, 50.0), &b);
        o.score = Some(0.9);
        o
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
    fn moving_recall_counts_only_the_moving_cars_and_adds_up() {
        let moving = |id: i64, moving: bool, x: f64| GtObject {
            object: car(x, 20.0),
            track_id: Some(id),
            moving: Some(moving),
        };
        let gt: Frames<GtObject> = Frames::from([(
            FrameKey::new("0000", 0),
            vec![moving(1, true, 0.0), moving(2, false, 6.0)],
        )]);
        let line = |x: f64| TrackedObject {
            frame: 0,
            track_id: 1,
            object: car(x, 20.0),
        };
        let car = ObjectClass::Car;
        let hit = moving_recall(&gt, "0000", &[line(0.0), line(6.0)], &car);
        assert_eq!((hit.matched, hit.gt), (1, 1), "{hit:?}");
        let vans = moving_recall(&gt, "0000", &[line(0.0)], &ObjectClass::Van);
        assert_eq!((vans.matched, vans.gt), (0, 0), "{vans:?}");
        let mut total = moving_recall(&gt, "0000", &[line(6.0)], &car);
        assert_eq!((total.matched, total.gt), (0, 1), "{total:?}");
        total.add(&hit);
        assert_eq!((total.matched, total.gt, total.recall()), (1, 2, 0.5));
        assert_eq!(RecallCount::default().recall(), 0.0);
    }
}
