//! The hand-made fixture in `tests/data/fixture` (see its README), scored by hand.
//!
//! Objects (frame 0): A Car easy, B Car occluded 1 (h 30 px), C Car occluded 2 / truncated 0.4 (h 30), D Van,
//! F Car 20 px high, E DontCare. Frame 1: G, H Cars easy. Detections and scores: a→A 0.90, b→B 0.80 (alpha off
//! by π/2), c→C 0.60, d on the Van 0.85, e→F 0.99, f inside E 0.95 (3D box far from everything), g FP 0.70;
//! frame 1: h→G 0.50, i FP 0.40.
//!
//! Worked values, 2D boxes at IoU 0.7 (devkit rules; `p` = precision at each threshold, then max-to-the-right):
//!
//! - **Easy** (h ≥ 40, occ 0, trunc ≤ 0.15): valid A, G, H (n = 3); B, C, F and the Van are ignored GT; b, c
//!   (30 px) and e (20 px) are ignored detections. True-positive scores [0.90, 0.50] → thresholds [0.90, 0.50].
//!   t = 0.90: TP A; f is inside the DontCare region → no FP; p = 1. t = 0.50: TP A, G; d is assigned to the
//!   ignored Van; FP g; p = 2/3. Samples [1, 2/3, 0, …]: R40 = (2/3)/40 = 1/60, R11 = 1/11.
//! - **Moderate** (h ≥ 25, occ ≤ 1, trunc ≤ 0.3): valid A, B, G, H (n = 4). TP scores [0.90, 0.80, 0.50] →
//!   3 thresholds. p = 1 (A), 1 (A, B), 3/4 (A, B, G; FP g). R40 = (1 + 3/4)/40 = 0.04375, R11 = 1/11.
//!   AOS: similarities A 1, B (1 + cos π/2)/2 = 1/2, G 1 → 1/1, 1.5/2, 2.5/4 → R40 = (0.75 + 0.625)/40.
//! - **Hard** (h ≥ 25, occ ≤ 2, trunc ≤ 0.5): valid A, B, C, G, H (n = 5). Thresholds [0.90, 0.80, 0.60, 0.50]:
//!   p = 1, 1, 3/4 (FP g scores 0.70 ≥ 0.60), 4/5 → interpolated [1, 1, 4/5, 4/5]: R40 = 2.6/40 = 0.065,
//!   R11 = 1/11.
//! - **BEV, Moderate**: as 2D, but DontCare regions have no 3D extent, so f (0.95) is a false positive whenever
//!   it passes the threshold: p = 1/2, 2/3, 3/5 → interpolated [2/3, 2/3, 3/5]: R40 = (2/3 + 3/5)/40 = 19/600,
//!   R11 = (2/3)/11 = 2/33. 3D is the same (all boxes are exact copies at the same height).

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_eval::kitti::{ClassIouThresholds, KittiConfig};
use ba2det_eval::{Difficulty, Frames, KittiMetric, Layout, evaluate_kitti, load_labels};

fn fixture() -> (ba2det_eval::LabelSet, Frames<KittiObject>) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fixture");
    let load = |name: &str| match load_labels(&dir.join(name), Layout::Object) {
        Ok(set) => set,
        Err(e) => panic!("reading the fixture: {e}"),
    };
    let (gt, pred) = (load("gt"), load("pred"));
    let pred = pred
        .frames
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|o| o.object).collect()))
        .collect();
    (gt, pred)
}

#[test]
fn hand_worked_fixture_gives_the_devkit_values() {
    let (gt, pred) = fixture();
    let cfg = KittiConfig {
        classes: vec![ObjectClass::Car],
        iou_thresholds: vec![ClassIouThresholds {
            class: ObjectClass::Car,
            iou: vec![0.7],
        }],
    };
    let report = evaluate_kitti(&gt.frames, &pred, &cfg);
    let check = |metric: KittiMetric, difficulty: Difficulty, n: usize, r40: f64, r11: f64| {
        let r = report.get(&ObjectClass::Car, 0.7, metric, difficulty).unwrap();
        assert_eq!(r.num_gt, n, "{metric:?} {difficulty:?}: #GT");
        // alpha 1.570796 (6 decimals) is π/2 to 3e-7, so AOS figures carry that error.
        let tol = if metric == KittiMetric::Aos { 1e-7 } else { 1e-12 };
        assert!(
            (r.ap_r40 - r40).abs() < tol,
            "{metric:?} {difficulty:?}: R40 {} expected {r40}; {:?}",
            r.ap_r40,
            r.curve
        );
        assert!(
            (r.ap_r11 - r11).abs() < tol,
            "{metric:?} {difficulty:?}: R11 {} expected {r11}; {:?}",
            r.ap_r11,
            r.curve
        );
    };
    check(KittiMetric::Bbox, Difficulty::Easy, 3, 1.0 / 60.0, 1.0 / 11.0);
    check(
        KittiMetric::Bbox,
        Difficulty::Moderate,
        4,
        1.75 / 40.0,
        1.0 / 11.0,
    );
    check(KittiMetric::Bbox, Difficulty::Hard, 5, 2.6 / 40.0, 1.0 / 11.0);
    check(
        KittiMetric::Aos,
        Difficulty::Moderate,
        4,
        (0.75 + 0.625) / 40.0,
        1.0 / 11.0,
    );
    check(
        KittiMetric::Bev,
        Difficulty::Moderate,
        4,
        19.0 / 600.0,
        2.0 / 33.0,
    );
    check(
        KittiMetric::ThreeD,
        Difficulty::Moderate,
        4,
        19.0 / 600.0,
        2.0 / 33.0,
    );
    let hard = report
        .get(&ObjectClass::Car, 0.7, KittiMetric::Bbox, Difficulty::Hard)
        .unwrap();
    assert_eq!(hard.num_thresholds, 4);
    assert_eq!(
        &hard.curve[..5],
        &[1.0, 1.0, 0.8, 0.8, 0.0],
        "max-to-the-right interpolation"
    );
}
