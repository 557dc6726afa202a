//! Metrics on the real KITTI tracking labels (../shared/data/kitti-tracking-labels, CC BY-NC-SA 3.0): the
//! ground truth scored against itself and against hand-checkable perturbations of itself.

use std::f64::consts::PI;
use std::path::PathBuf;

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_eval::kitti::{Difficulty, KittiConfig, KittiMetric};
use ba2det_eval::waymo::{Breakdown, LetConfig, WaymoConfig, WaymoMatch};
use ba2det_eval::{
    EvalConfig, Frames, GtObject, Layout, evaluate, evaluate_kitti, evaluate_waymo, load_labels,
};
use ba2det_geom::pose::wrap_angle;

fn labels_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels/label_02"
    ));
    if dir.is_dir() {
        Some(dir)
    } else {
        println!(
            "skipped: the real KITTI tracking labels are not at {}",
            dir.display()
        );
        None
    }
}

fn ground_truth() -> Option<Frames<GtObject>> {
    match load_labels(&labels_dir()?, Layout::Tracking) {
        Ok(set) => Some(set.frames),
        Err(e) => panic!("reading the real labels: {e}"),
    }
}

/// The ground truth as predictions (score 1), transformed.
fn as_predictions(
    gt: &Frames<GtObject>,
    f: impl Fn(&KittiObject) -> Option<KittiObject>,
) -> Frames<KittiObject> {
    gt.iter()
        .map(|(k, v)| (k.clone(), v.iter().filter_map(|g| f(&g.object)).collect()))
        .collect()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn ground_truth_against_itself_scores_one_everywhere() {
    let Some(gt) = ground_truth() else { return };
    let pred = as_predictions(&gt, |o| Some(o.clone()));
    let report = evaluate(&gt, &pred, &EvalConfig::default());
    assert_eq!(
        report.kitti.results.len(),
        3 * 2 * 3 * 4,
        "every class, threshold, difficulty and metric"
    );
    for r in &report.kitti.results {
        assert!(r.num_gt >= 40, "{r:?}: too few GT for the devkit's 41 samples");
        assert!(
            close(r.ap_r40, 1.0, 1e-12) && close(r.ap_r11, 1.0, 1e-12),
            "{:?} {} {:?} {:?}: R40 {} R11 {}",
            r.class,
            r.iou_threshold,
            r.metric,
            r.difficulty,
            r.ap_r40,
            r.ap_r11
        );
    }
    assert!(!report.waymo.results.is_empty());
    for r in &report.waymo.results {
        assert!(
            close(r.ap, 1.0, 1e-9) && close(r.aph, 1.0, 1e-9) && close(r.apl, 1.0, 1e-9),
            "{r:?}"
        );
        assert_eq!(r.tp, r.num_gt, "{r:?}");
    }
    let car = report
        .waymo
        .get(&ObjectClass::Car, WaymoMatch::Iou3d, 0.7, &Breakdown::All)
        .unwrap();
    assert!(car.num_gt > 25_000, "Car GT with 3D boxes: {}", car.num_gt);
}

#[test]
fn boxes_turned_by_half_a_turn_keep_ap_and_lose_aph_and_aos() {
    let Some(gt) = ground_truth() else { return };
    let pred = as_predictions(&gt, |o| {
        let mut p = o.clone();
        if p.has_3d() {
            p.rotation_y = wrap_angle(p.rotation_y + PI);
            p.alpha = wrap_angle(p.alpha + PI);
        }
        Some(p)
    });
    let report = evaluate(&gt, &pred, &EvalConfig::default().for_class(ObjectClass::Car));
    for r in &report.kitti.results {
        let expected = if r.metric == KittiMetric::Aos { 0.0 } else { 1.0 };
        assert!(
            close(r.ap_r40, expected, 1e-9),
            "{:?} {} {:?} {:?}: R40 {} expected {expected}",
            r.class,
            r.iou_threshold,
            r.metric,
            r.difficulty,
            r.ap_r40
        );
    }
    assert!(report.kitti.results.iter().any(|r| r.metric == KittiMetric::Aos));
    for r in &report.waymo.results {
        assert!(close(r.ap, 1.0, 1e-9) && r.aph.abs() < 1e-9, "{r:?}");
    }
}

#[test]
fn a_half_metre_slide_along_the_line_of_sight_keeps_let_ap_and_costs_the_affinity() {
    let Some(gt) = ground_truth() else { return };
    // Cars nearer than 5 m get the minimum tolerance T = 0.5 m, where a 0.5 m error has affinity 0 and cannot
    // match (Waymo's rule); keep cars from 6 m on, on both sides.
    let far: Frames<GtObject> = gt
        .iter()
        .map(|(k, v)| {
            let kept = v
                .iter()
                .filter(|g| g.object.class == ObjectClass::Car)
                .filter(|g| g.object.box3d().is_some_and(|b| b.center().coords.norm() >= 6.0))
                .cloned()
                .collect();
            (k.clone(), kept)
        })
        .collect();
    let shift = 0.5;
    let pred = as_predictions(&far, |o| {
        let b = o.box3d()?;
        let direction = b.center().coords.normalize();
        let mut p = o.clone();
        p.location += direction * shift;
        Some(p)
    });
    let cfg = WaymoConfig {
        iou_thresholds: vec![],
        let_config: LetConfig::default(),
        ..WaymoConfig::default()
    };
    let report = evaluate_waymo(&far, &pred, &cfg);
    let r = report
        .get(&ObjectClass::Car, WaymoMatch::Let, 0.5, &Breakdown::All)
        .unwrap();
    // With one score, the PR curve is one point (recall 1, precision Σ affinity / N): LET-APL = mean affinity.
    let affinities: Vec<f64> = far
        .values()
        .flatten()
        .filter_map(|g| g.object.box3d())
        .map(|b| {
            let tolerance = (0.1 * b.center().coords.norm()).max(0.5);
            (1.0 - shift / tolerance).clamp(0.0, 1.0)
        })
        .collect();
    let expected_apl = affinities.iter().sum::<f64>() / affinities.len() as f64;
    assert_eq!(r.num_gt, affinities.len());
    assert!(
        close(r.ap, 1.0, 1e-9),
        "LET-AP {} (TP {} of {})",
        r.ap,
        r.tp,
        r.num_gt
    );
    assert!(
        close(r.apl, expected_apl, 1e-9),
        "LET-APL {} expected {expected_apl}",
        r.apl
    );
    assert!(
        expected_apl < 0.95,
        "the perturbation must be visible: {expected_apl}"
    );
    assert!(close(r.aph, 1.0, 1e-9), "LET-APH {}", r.aph);
}

/// The devkit's R40 AP for a detector with precision 1 and `tp` ≥ 2 of `n` > 60 GT found.
///
/// `getThresholds` pushes the score of detection m (recall m/n) for the recall target k/40 when m is the first
/// count with (m+1)/n − k/40 ≥ k/40 − m/n, i.e. m = max(1, ⌈k·n/40 − 1/2⌉) (distinct for distinct k when
/// n > 60), or when m is the last detection. Targets
/// served before the last detection are those with k/40 ≤ (tp − 1/2)/n, so there are ⌊40·tp/n − 20/n⌋ + 1
/// of them plus the last one; all precision samples up to there are 1, and R40 skips sample 0.
fn expected_r40(tp: usize, n: usize) -> f64 {
    let served = ((40.0 * tp as f64 - 20.0) / n as f64).floor() as usize + 1;
    (served.min(40)) as f64 / 40.0
}

#[test]
fn dropping_every_other_car_halves_recall_and_gives_the_matching_r40() {
    let Some(gt) = ground_truth() else { return };
    // Keep every other Car (in file order), all other objects.
    let mut index = 0usize;
    let mut kept_flags = Vec::new();
    let pred: Frames<KittiObject> = gt
        .iter()
        .map(|(k, v)| {
            let kept = v
                .iter()
                .filter(|g| {
                    if g.object.class != ObjectClass::Car {
                        return true;
                    }
                    index += 1;
                    let keep = index % 2 == 1;
                    kept_flags.push((g.object.clone(), keep));
                    keep
                })
                .map(|g| g.object.clone())
                .collect();
            (k.clone(), kept)
        })
        .collect();
    // Waymo-style: precision 1 at one score, so AP equals the recall exactly.
    let waymo = evaluate_waymo(
        &gt,
        &pred,
        &WaymoConfig {
            iou_thresholds: vec![0.7],
            ..WaymoConfig::default()
        },
    );
    let r = waymo
        .get(&ObjectClass::Car, WaymoMatch::Iou3d, 0.7, &Breakdown::All)
        .unwrap();
    let kept_3d = kept_flags.iter().filter(|(o, keep)| *keep && o.has_3d()).count();
    let all_3d = kept_flags.iter().filter(|(o, _)| o.has_3d()).count();
    assert!(
        close(r.max_recall, kept_3d as f64 / all_3d as f64, 1e-12),
        "recall {}",
        r.max_recall
    );
    assert!(close(r.max_recall, 0.5, 1e-3), "recall {}", r.max_recall);
    assert!(
        close(r.ap, r.max_recall, 1e-9),
        "AP {} recall {}",
        r.ap,
        r.max_recall
    );
    // KITTI 3D at 0.7 (2D boxes of distinct cars may overlap by more than 0.7, 3D boxes do not).
    let kitti = evaluate_kitti(
        &gt,
        &pred,
        &KittiConfig {
            classes: vec![ObjectClass::Car],
            ..KittiConfig::default()
        },
    );
    for d in Difficulty::ALL {
        let valid = |o: &KittiObject| {
            o.occluded <= d.max_occlusion()
                && o.truncated <= d.max_truncation()
                && o.bbox.y2 - o.bbox.y1 >= d.min_height()
        };
        let n = kept_flags.iter().filter(|(o, _)| valid(o)).count();
        let tp = kept_flags.iter().filter(|(o, keep)| *keep && valid(o)).count();
        assert!(
            n >= 40 && (40 * tp - 20) % n != 0,
            "{d:?}: n {n} tp {tp} is a rounding tie"
        );
        let r = kitti.get(&ObjectClass::Car, 0.7, KittiMetric::ThreeD, d).unwrap();
        assert_eq!(r.num_gt, n, "{d:?}");
        let expected = expected_r40(tp, n);
        assert!(
            close(r.ap_r40, expected, 1e-12),
            "{d:?}: R40 {} expected {expected} (tp {tp} of {n}, recall {})",
            r.ap_r40,
            tp as f64 / n as f64
        );
        assert!(close(expected, 0.5, 1.0 / 40.0 + 1e-12), "{d:?}: {expected}");
    }
}
