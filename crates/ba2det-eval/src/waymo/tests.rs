//! Tests of the Waymo-style metrics: breakdown counting, AP integration against Waymo's unit tests, heading
//! accuracy and range alignment.

use super::*;
use approx::assert_relative_eq;
use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_geom::Box3d;

use crate::frames::{FrameKey, Frames, GtObject};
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
