//! Tests of the pseudo-label stage on synthetic reconstructions with known ground truth.

use ba2det_data::kitti::tracking::read_tracking_labels;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::cluster::synthetic::{SceneConfig, SyntheticScene};
use ba2det_geom::iou::bev_iou;
use ba2det_geom::pose::CameraFromCamera;

use super::*;

/// The scene's 2D labels as label lines; with `with_3d`, the ground-truth 3D box of each frame's camera too.
fn frames_of(scene: &SyntheticScene, with_3d: bool) -> Vec<FrameLabels> {
    scene
        .boxes_per_frame
        .iter()
        .enumerate()
        .map(|(i, boxes)| {
            let camera_from_world: CameraFromCamera =
                scene.reconstruction.camera_from_world(i).unwrap().relabel(); // the world is a y-down camera-style frame
            let labels = boxes
                .iter()
                .map(|b| {
                    let id = b.track_id.unwrap();
                    let truth = scene
                        .objects
                        .iter()
                        .find(|o| o.track_id == id)
                        .unwrap()
                        .boxes_in_world[i];
                    let object = if with_3d {
                        KittiObject::new_3d(ObjectClass::Car, b.bbox, &truth.transformed(&camera_from_world))
                    } else {
                        KittiObject::new_2d(ObjectClass::Car, b.bbox)
                    };
                    TrackedObject {
                        frame: i as u32,
                        track_id: id,
                        object,
                    }
                })
                .collect();
            FrameLabels {
                frame: i as u32,
                labels,
            }
        })
        .collect()
}

#[test]
fn complete_pseudo_labels_match_the_hidden_boxes_in_every_frame() {
    let scene = SyntheticScene::generate(&SceneConfig {
        seed: 31,
        ..SceneConfig::default()
    })
    .unwrap();
    let truth = frames_of(&scene, true);
    let result = pseudo_label(
        "0031",
        &scene.reconstruction,
        &frames_of(&scene, false),
        &PseudoConfig::default(),
    )
    .unwrap();
    assert_eq!(
        result.labels.len(),
        truth.iter().map(|f| f.labels.len()).sum::<usize>()
    );
    let truth_lines: Vec<&TrackedObject> = truth.iter().flat_map(|f| f.labels.iter()).collect();
    let (mut good, mut total) = (0usize, 0usize);
    for (label, gt) in result.labels.iter().zip(&truth_lines) {
        assert_eq!(
            (label.frame, label.object.bbox),
            (gt.frame, gt.object.bbox),
            "lines keep the input order"
        );
        if let Some(b) = label.object.box3d() {
            total += 1;
            good += usize::from(bev_iou(&b, &gt.object.box3d().unwrap()) >= 0.5);
        }
    }
    let counts = result.provenance.counts;
    assert!(
        total >= 100,
        "only {total} 3D label lines; provenance counts {counts:?}"
    );
    assert!(
        good as f64 >= 0.9 * total as f64,
        "{good} of {total} 3D lines at BEV IoU ≥ 0.5"
    );
    assert!(counts[3] >= 1, "the moving cars are reported moving: {counts:?}");
}

#[test]
fn ground_truth_3d_fields_are_never_read() {
    let scene = SyntheticScene::generate(&SceneConfig {
        seed: 32,
        frames: 25,
        ..SceneConfig::default()
    })
    .unwrap();
    let config = PseudoConfig::default();
    let with = pseudo_label("s", &scene.reconstruction, &frames_of(&scene, true), &config).unwrap();
    let without = pseudo_label("s", &scene.reconstruction, &frames_of(&scene, false), &config).unwrap();
    assert_eq!(with.labels, without.labels);
    assert_eq!(with.provenance, without.provenance);
}

#[test]
fn outputs_are_written_and_read_back() {
    let scene = SyntheticScene::generate(&SceneConfig {
        seed: 33,
        frames: 25,
        ..SceneConfig::default()
    })
    .unwrap();
    let frames = frames_of(&scene, false);
    let config = PseudoConfig {
        incomplete: IncompletePolicy::FittedBox,
        ..PseudoConfig::default()
    };
    let result = pseudo_label("0033", &scene.reconstruction, &frames, &config).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let truth = frames_of(&scene, true);
    let outputs = write_pseudo_labels(dir.path(), &scene.reconstruction, &result, Some(&truth)).unwrap();
    let back = read_tracking_labels(&outputs.labels).unwrap();
    assert_eq!(back.len(), result.labels.len());
    let with_3d = back.iter().filter(|l| l.object.has_3d()).count();
    assert_eq!(with_3d, result.provenance.labels_3d);
    // With the fitted-box policy every complete and incomplete object's lines carry 3D fields.
    let fitted: usize = result
        .provenance
        .objects
        .iter()
        .filter(|o| matches!(o.provenance, Provenance::Complete | Provenance::Incomplete))
        .map(|o| o.boxes)
        .sum();
    assert_eq!(with_3d, fitted);
    let provenance: SequenceProvenance = ba2det_data::io::read_json(&outputs.provenance).unwrap();
    // JSON keeps floats to the last few ulps, so compare the records field by field.
    let expected = &result.provenance;
    assert_eq!(
        (provenance.labels, provenance.labels_3d, provenance.counts),
        (expected.labels, expected.labels_3d, expected.counts)
    );
    assert_eq!(provenance.objects.len(), expected.objects.len());
    for (read, written) in provenance.objects.iter().zip(&expected.objects) {
        assert_eq!(
            (read.track_id, read.provenance, read.point_count),
            (written.track_id, written.provenance, written.point_count)
        );
        if let (Some(a), Some(b)) = (read.box_in_world, written.box_in_world) {
            assert!(
                (a.bottom_center - b.bottom_center).norm() < 1e-9 && (a.yaw - b.yaw).abs() < 1e-9,
                "{a:?} vs {b:?}"
            );
        }
    }
    let png = image::open(&outputs.bev).unwrap();
    assert!(
        png.width() > 200 && png.height() > 200,
        "{}x{}",
        png.width(),
        png.height()
    );
}

#[test]
fn a_frame_count_mismatch_is_an_error() {
    let scene = SyntheticScene::generate(&SceneConfig {
        seed: 34,
        frames: 10,
        ..SceneConfig::default()
    })
    .unwrap();
    let mut frames = frames_of(&scene, false);
    frames.pop();
    let error = pseudo_label("x", &scene.reconstruction, &frames, &PseudoConfig::default()).unwrap_err();
    assert!(
        error
            .to_string()
            .contains("9 labelled frames but the reconstruction has 10"),
        "{error}"
    );
}

#[test]
fn the_config_file_holds_the_defaults() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/pseudo_labels.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let config: PseudoConfig = toml::from_str(&text).unwrap();
    assert_eq!(config, PseudoConfig::default());
}

/// The scene's 2D labels with every object of odd track id relabelled `class` (the rest stay cars).
fn frames_with_second_class(scene: &SyntheticScene, class: &str) -> Vec<FrameLabels> {
    let mut frames = frames_of(scene, false);
    for f in &mut frames {
        for l in &mut f.labels {
            if l.track_id % 2 == 1 {
                l.object.class = ObjectClass::parse(class).unwrap();
            }
        }
    }
    frames
}

#[test]
fn an_estimated_prior_matches_the_hidden_sizes_and_gives_its_class_complete_boxes() {
    use ba2det_geom::boxfit::PriorSetting;
    let mut config = PseudoConfig::default();
    config.boxfit.priors.insert("Bus".into(), PriorSetting::Estimate);
    let scenes: Vec<SyntheticScene> = [31, 32, 33]
        .iter()
        .map(|&seed| {
            SyntheticScene::generate(&SceneConfig {
                seed,
                ..SceneConfig::default()
            })
            .unwrap()
        })
        .collect();
    // Before the estimate the class has no prior: 2D-only.
    let before = pseudo_label(
        "0031",
        &scenes[0].reconstruction,
        &frames_with_second_class(&scenes[0], "Bus"),
        &config,
    )
    .unwrap();
    assert!(
        before
            .labels
            .iter()
            .all(|l| l.object.class.as_str() != "Bus" || !l.object.has_3d()),
        "a class still to be estimated got 3D labels"
    );

    let mut estimator = PriorEstimator::new(&config).unwrap();
    assert_eq!(estimator.classes(), vec!["Bus"]);
    for (i, scene) in scenes.iter().enumerate() {
        estimator
            .add(
                &format!("{i:04}"),
                &scene.reconstruction,
                &frames_with_second_class(scene, "Bus"),
            )
            .unwrap();
    }
    let (resolved, estimates) = estimator.finish(&config).unwrap();
    assert_eq!(estimates.len(), 1);
    let estimate = &estimates[0];
    // The hidden sizes of the relabelled (static) objects.
    let truth: Vec<ba2det_geom::Dimensions> = scenes
        .iter()
        .flat_map(|s| s.objects.iter())
        .filter(|o| o.track_id % 2 == 1 && !o.moving)
        .map(|o| o.boxes_in_world[0].dimensions)
        .collect();
    let median = |get: fn(&ba2det_geom::Dimensions) -> f64| {
        let mut v: Vec<f64> = truth.iter().map(get).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (m, p) = (&estimate.prior.mean, &estimate.prior);
    println!(
        "{estimate:?} vs hidden medians h {} w {} l {}",
        median(|d| d.height),
        median(|d| d.width),
        median(|d| d.length)
    );
    assert!(estimate.objects >= 8 && estimate.sequences >= 2, "{estimate:?}");
    for (got, want, what) in [
        (m.height, median(|d| d.height), "height"),
        (m.width, median(|d| d.width), "width"),
        (m.length, median(|d| d.length), "length"),
    ] {
        assert!(
            (got - want).abs() <= 0.1 * want,
            "{what}: estimated {got:.2}, hidden median {want:.2}"
        );
    }
    assert!(
        p.min.length < m.length && m.length < p.max.length && p.max.length < 8.0,
        "{p:?}"
    );
    // With the estimate in place the class gets complete boxes that match its hidden boxes.
    let after = pseudo_label(
        "0031",
        &scenes[0].reconstruction,
        &frames_with_second_class(&scenes[0], "Bus"),
        &resolved,
    )
    .unwrap();
    let complete: Vec<_> = after
        .provenance
        .objects
        .iter()
        .filter(|r| r.class == "Bus" && r.provenance == Provenance::Complete)
        .collect();
    assert!(complete.len() >= 2, "{} complete Bus objects", complete.len());
    let right = complete
        .iter()
        .filter(|r| {
            scenes[0].objects.iter().any(|o| {
                r.label_track_ids.contains(&o.track_id)
                    && bev_iou(&r.box_in_world.unwrap(), &o.boxes_in_world[0]) >= 0.5
            })
        })
        .count();
    assert!(
        right as f64 >= 0.8 * complete.len() as f64,
        "{right} of {} right",
        complete.len()
    );

    // Too few complete fits: the error names the class, the count and the way out.
    let mut strict = config.clone();
    strict.boxfit.prior_estimate.min_objects = 10_000;
    let mut estimator = PriorEstimator::new(&strict).unwrap();
    estimator
        .add(
            "0031",
            &scenes[0].reconstruction,
            &frames_with_second_class(&scenes[0], "Bus"),
        )
        .unwrap();
    let err = estimator.finish(&strict).unwrap_err().to_string();
    assert!(
        err.contains("pseudo.boxfit.priors.Bus")
            && err.contains("at least 10000")
            && err.contains("1 training videos")
            && err.contains("min_objects"),
        "{err}"
    );
}

/// A car in the next lane whose box touches the box of the van ahead (which reaches lower in the image): its right
/// and bottom edges lie inside the van's box and count as hidden, unless the label says the car is fully visible.
#[test]
fn a_fully_visible_label_keeps_the_edges_a_nearer_box_overlaps() {
    use ba2det_geom::Box2d;
    let van = Box2d::new(434.0, 45.0, 751.0, 374.0);
    let mut car = KittiObject::new_2d(ObjectClass::Car, Box2d::new(144.0, 193.0, 436.0, 341.0));
    car.occluded = 0;
    let observed = |car: &KittiObject, trust: bool| run::contact_observation(7, car, [&van], trust);
    let visible = observed(&car, true);
    assert_eq!(visible.hidden_edges, [false; 4]);
    assert!(!visible.occluded);
    assert_eq!(visible.frame, 7);
    // The same box with the flag not trusted (a detector that writes 0 everywhere), or marked partly occluded.
    assert_eq!(observed(&car, false).hidden_edges, [false, false, true, true]);
    car.occluded = 1;
    let partly = observed(&car, true);
    assert_eq!(partly.hidden_edges, [false, false, true, true]);
    assert!(partly.occluded);
}
