use super::*;
use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_data::viz;
use ba2det_geom::{Box2d, Box3d, Dimensions};
use image::RgbImage;
use nalgebra::Point3;

use crate::dataset::DetectionItem;

fn car(x: f64, z: f64) -> KittiObject {
    let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 4.0), 0.2);
    let mut o = KittiObject::new_3d(ObjectClass::Car, Box2d::new(10.0, 10.0, 60.0, 50.0), &b);
    o.score = Some(0.9);
    o
}

fn item(objects: Vec<KittiObject>) -> DetectionItem {
    DetectionItem {
        sequence: "0000".into(),
        frame: 0,
        image_path: "none.png".into(),
        camera: ba2det_geom::PinholeCamera::new(
            ba2det_geom::Intrinsics {
                fx: 700.0,
                fy: 700.0,
                cx: 600.0,
                cy: 180.0,
            },
            1242,
            375,
        ),
        objects,
        headings: Vec::new(),
    }
}

#[test]
fn predictions_equal_to_the_ground_truth_score_one_and_empty_ones_zero() {
    let items = vec![item(vec![car(0.0, 10.0), car(4.0, 30.0)])];
    let perfect = detector_metrics(&items, &[items[0].objects.clone()], 50.0);
    for v in [perfect.ap3d_05, perfect.let_ap, perfect.let_apl, perfect.let_aph] {
        assert!((v - 1.0).abs() < 1e-9, "{perfect:?}");
    }
    let none = detector_metrics(&items, &[Vec::new()], 50.0);
    assert!(
        none.is_finite() && none.let_ap == 0.0 && none.ap3d_05 == 0.0,
        "{none:?}"
    );
}

#[test]
fn the_markdown_has_the_headline_ratio_and_names_missing_detectors() {
    let metrics = |let_ap: f64| DetectorMetrics {
        ap3d_05: 0.1,
        let_ap,
        let_apl: 0.2,
        let_aph: 0.3,
        frames: 10,
        gt_objects: 50,
        predictions: 70,
    };
    let row = |f: f64, detector: &str, m: Option<DetectorMetrics>| DetectorRow {
        gt_fraction: f,
        gt_sequences: ((f * 10.0) as usize, 10),
        detector: detector.into(),
        checkpoint: "x".into(),
        missing: m.is_none().then(|| "the retrain stage is not built yet".into()),
        metrics: m,
    };
    let report = DemoReport {
        detectors: vec![
            row(0.0, "lba", Some(metrics(0.2))),
            row(0.0, "round 1", None),
            row(1.0, "lba", Some(metrics(0.4))),
        ],
        ..DemoReport::default()
    };
    let finals = report.final_detectors();
    assert_eq!(finals.len(), 2);
    assert_eq!(
        finals[0].detector, "lba",
        "the last detector with metrics is the final one"
    );
    let md = report.to_markdown();
    assert!(
        md.contains("| 0 % | 0/10 | lba | 10.0 | 20.0 | 20.0 | 30.0 | 0.50 | 1.00 |"),
        "{md}"
    );
    assert!(md.contains("missing: the retrain stage is not built yet"), "{md}");
    assert_eq!(report.ratio_to_full(finals[0]), Some((0.5, Some(1.0))));
    // Below the noise floor there is no ratio.
    let mut weak = report.clone();
    weak.detectors[2].metrics = Some(metrics(0.01));
    assert_eq!(weak.ratio_to_full(weak.final_detectors()[0]), None);
    assert!(weak.to_markdown().contains("| noise | noise |"));
}

#[test]
fn the_overlay_draws_predictions_by_their_heatmap_score_not_the_weighted_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut frame = item(Vec::new());
    frame.image_path = dir.path().join("frame.png");
    RgbImage::from_pixel(1242, 375, image::Rgb([90, 90, 90]))
        .save(&frame.image_path)
        .unwrap();
    let magenta = |picture: &RgbImage| picture.pixels().filter(|p| **p == viz::MAGENTA).count();
    // A confident peak whose depth confidence pushed the written score far below the threshold.
    let mut weak_depth = car(0.0, 15.0);
    weak_depth.score = Some(0.05);
    let drawn = overlay_picture(&frame, std::slice::from_ref(&weak_depth), &[0.9], "t").unwrap();
    assert!(magenta(&drawn) > 100, "{} magenta pixels", magenta(&drawn));
    // A weak peak is not drawn, whatever its score.
    let mut weak_peak = car(0.0, 15.0);
    weak_peak.score = Some(0.9);
    let hidden = overlay_picture(&frame, std::slice::from_ref(&weak_peak), &[0.1], "t").unwrap();
    assert_eq!(magenta(&hidden), 0);
}
