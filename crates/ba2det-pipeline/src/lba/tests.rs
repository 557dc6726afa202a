//! Tests of tracking + local BA + gating on synthetic scenes with known ground truth, and of the merge policies.

use std::collections::BTreeSet;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::PathBuf;

use ba2det_data::kitti::dataset::{Frame, Sequence};
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_data::synth::synth_calib;
use ba2det_geom::pose::{angle_distance, rotation_about_y, wrap_angle};
use ba2det_geom::sfm::tracker::Track;
use ba2det_geom::{Box2d, Box3d, CameraFromCamera, Dimensions, PinholeCamera, WorldFromCamera};
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::*;

/// A draw from the normal distribution of mean 0 and standard deviation `std`.
fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    std * rng.sample::<f64, _>(StandardNormal)
}

fn camera() -> PinholeCamera {
    PinholeCamera::kitti()
}

/// A sequence of `frames` frames (no images) with the given label lines and ego poses.
fn sequence(frames: usize, labels: Vec<TrackedObject>, poses: Vec<WorldFromCamera>) -> Sequence {
    let camera = camera();
    Sequence {
        name: "0000".into(),
        calib: synth_calib(&camera),
        camera,
        frames: (0..frames as u32)
            .map(|index| Frame {
                index,
                image_path: PathBuf::from(format!("/nonexistent/{index:06}.png")),
            })
            .collect(),
        labels,
        poses: Some(poses),
        meta: None,
    }
}

const FRAMES: usize = 20;
const DT: f64 = 0.1;
const MOVING_ID: i64 = 7;
const PARKED_ID: i64 = 9;

/// The ego camera drives at 10 m/s along world z.
fn world_from_camera(frame: usize) -> WorldFromCamera {
    WorldFromCamera::from_parts(
        rotation_about_y(0.0),
        Vector3::new(0.0, 0.0, 10.0 * DT * frame as f64),
    )
}

/// Ground truth in the world: a car driving ahead at 14 m/s in the next lane, and a parked car on the left.
fn gt_in_world(track_id: i64, frame: usize) -> Box3d {
    let t = DT * frame as f64;
    let yaw = -FRAC_PI_2; // heading (cos θ, 0, −sin θ) = +z, the ego's direction
    match track_id {
        MOVING_ID => Box3d::new(
            Point3::new(3.5, 1.65, 15.0 + 14.0 * t),
            Dimensions::new(1.5, 1.7, 4.2),
            yaw,
        ),
        _ => Box3d::new(Point3::new(-4.0, 1.65, 30.0), Dimensions::new(1.5, 1.8, 4.5), yaw),
    }
}

fn gt_in_camera(track_id: i64, frame: usize) -> Box3d {
    let camera_from_world: CameraFromCamera = world_from_camera(frame).inverse().relabel();
    gt_in_world(track_id, frame).transformed(&camera_from_world)
}

struct Scene {
    sequence: Sequence,
    poses: Vec<WorldFromCamera>,
    detections: Vec<Vec<KittiObject>>,
    features: Vec<Track>,
}

/// Two cars, a DontCare line per frame, detections with ~5 % depth noise, 0.1 rad yaw noise, a fifth of the yaws
/// flipped by π, and KLT-like feature tracks: 60 points on each car (0.5 px noise) plus 40 static background points
/// behind them (which a rigid-object model of either car cannot explain).
fn scene(seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cam = camera();
    let mut labels = Vec::new();
    let mut detections = vec![Vec::new(); FRAMES];
    for (frame, dets) in detections.iter_mut().enumerate() {
        for id in [MOVING_ID, PARKED_ID] {
            let gt = gt_in_camera(id, frame);
            let bbox = gt.project_to_image(&cam).unwrap();
            labels.push(TrackedObject {
                frame: frame as u32,
                track_id: id,
                object: KittiObject::new_2d(ObjectClass::Car, bbox),
            });
            let factor = 1.0 + gaussian(&mut rng, 0.05);
            let c = gt.bottom_center;
            let mut yaw = gt.yaw + gaussian(&mut rng, 0.1);
            if rng.random_bool(0.2) {
                yaw += PI;
            }
            let d = gt.dimensions;
            let x = c.x * factor + gaussian(&mut rng, 0.1);
            let mut scale = || 1.0 + gaussian(&mut rng, 0.05);
            let noisy = Box3d::new(
                Point3::new(x, c.y, c.z * factor),
                Dimensions::new(d.height * scale(), d.width * scale(), d.length * scale()),
                wrap_angle(yaw),
            );
            let jitter = |rng: &mut ChaCha8Rng| gaussian(rng, 1.5);
            let detected_bbox = Box2d::new(
                bbox.x1 + jitter(&mut rng),
                bbox.y1 + jitter(&mut rng),
                bbox.x2 + jitter(&mut rng),
                bbox.y2 + jitter(&mut rng),
            );
            let mut det = KittiObject::new_3d(ObjectClass::Car, detected_bbox, &noisy);
            det.score = Some(0.9);
            dets.push(det);
        }
        labels.push(TrackedObject {
            frame: frame as u32,
            track_id: -1,
            object: KittiObject::new_2d(ObjectClass::DontCare, Box2d::new(0.0, 0.0, 40.0, 40.0)),
        });
    }
    let poses: Vec<WorldFromCamera> = (0..FRAMES).map(world_from_camera).collect();

    let mut features = Vec::new();
    let mut add = |rng: &mut ChaCha8Rng, in_world: &dyn Fn(usize) -> Point3<f64>| {
        let pixels: Vec<Point2<f64>> = (0..FRAMES)
            .map_while(|k| {
                let in_camera = poses[k].inverse().transform_point(&in_world(k));
                cam.project(&in_camera)
                    .filter(|p| cam.contains(p))
                    .map(|p| Point2::new(p.x + gaussian(rng, 0.5), p.y + gaussian(rng, 0.5)))
            })
            .collect();
        if pixels.len() >= 2 {
            features.push(Track {
                first_frame: 0,
                pixels,
                intensity: 0,
            });
        }
    };
    for id in [MOVING_ID, PARKED_ID] {
        for _ in 0..60 {
            let b = gt_in_world(id, 0);
            let d = b.dimensions;
            // A point on the box surface (rear, sides or top) in the object frame: x along the length, y down.
            let (u, v): (f64, f64) = (rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
            let in_object = match rng.random_range(0..4) {
                0 => Vector3::new(-0.5 * d.length, -d.height * (v + 0.5), u * d.width),
                1 => Vector3::new(u * d.length, -d.height * (v + 0.5), 0.5 * d.width),
                2 => Vector3::new(u * d.length, -d.height * (v + 0.5), -0.5 * d.width),
                _ => Vector3::new(u * d.length, -d.height, v * d.width),
            };
            add(&mut rng, &|k| {
                let b = gt_in_world(id, k);
                b.bottom_center + rotation_about_y(b.yaw) * in_object
            });
        }
    }
    for _ in 0..40 {
        let p = Point3::new(rng.random_range(-6.0..6.0), rng.random_range(-1.0..1.6), 60.0);
        add(&mut rng, &|_| p);
    }
    Scene {
        sequence: sequence(FRAMES, labels, poses.clone()),
        poses,
        detections,
        features,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn tracking_and_local_ba_recover_a_moving_car_and_gate_it_onto_its_labels() {
    let s = scene(11);
    let config = LbaConfig::default();
    let refined =
        refine_with_features(&s.sequence, &s.poses, &s.detections, Some(&s.features), &config).unwrap();
    assert_eq!(refined.tracks.len(), 2, "tracks: {:#?}", refined.tracks);
    assert!(
        refined
            .tracks
            .iter()
            .all(|t| t.refined && t.frames.len() == FRAMES)
    );
    let moving: Vec<bool> = refined.tracks.iter().map(|t| t.moving).collect();
    assert_eq!(
        moving.iter().filter(|m| **m).count(),
        1,
        "moving flags {moving:?}"
    );
    let keypoints: Vec<usize> = refined.tracks.iter().map(|t| t.keypoints).collect();
    assert!(
        keypoints.iter().all(|k| *k >= 10),
        "keypoints per track {keypoints:?}"
    );

    // Every car line took a 3D box, DontCare stayed 2D-only, ids and 2D boxes are the labels'.
    assert_eq!(refined.labels.len(), s.sequence.labels.len());
    for (out, input) in refined.labels.iter().zip(&s.sequence.labels) {
        assert_eq!(
            (out.frame, out.track_id, out.object.bbox),
            (input.frame, input.track_id, input.object.bbox)
        );
        assert_eq!(
            out.object.has_3d(),
            input.object.class != ObjectClass::DontCare,
            "{out:?}"
        );
    }
    assert_eq!(refined.modulo_pi_tracks, BTreeSet::from([PARKED_ID]));

    for id in [MOVING_ID, PARKED_ID] {
        let (mut raw, mut after, mut yaw) = (Vec::new(), Vec::new(), Vec::new());
        for out in refined.labels.iter().filter(|l| l.track_id == id) {
            let f = out.frame as usize;
            let gt = gt_in_camera(id, f);
            let det = s.detections[f][if id == MOVING_ID { 0 } else { 1 }]
                .box3d()
                .unwrap();
            let b = out.object.box3d().unwrap();
            raw.push((det.center() - gt.center()).norm());
            after.push((b.center() - gt.center()).norm());
            yaw.push(angle_distance(b.yaw, gt.yaw));
        }
        let (raw, after, yaw) = (median(raw), median(after), median(yaw).to_degrees());
        println!("track {id}: median centre error {raw:.2} → {after:.2} m, median yaw error {yaw:.1}°");
        assert!(
            after < 0.7 * raw && after < 0.5,
            "track {id}: centre error {raw:.2} → {after:.2} m"
        );
        if id == MOVING_ID {
            assert!(yaw < 5.0, "moving car: heading from motion off by {yaw:.1}°");
        }
    }
}

#[test]
fn keypoint_assignment_keeps_object_points_and_drops_background_drifting_through_the_box() {
    let s = scene(12);
    let cam = camera();
    let boxes: Vec<(usize, Box2d)> = (0..FRAMES)
        .map(|f| (f, gt_in_camera(MOVING_ID, f).project_to_image(&cam).unwrap()))
        .collect();
    let observations = track_observations(&boxes, &s.features, &KeypointConfig::default());
    let points: BTreeSet<usize> = observations.iter().map(|o| o.point_index).collect();
    // Which features are background: the last 40 (static, 60 m away) — find them by matching pixel tracks.
    let background: Vec<&Track> = s.features.iter().rev().take(40).collect();
    let mut from_background = 0;
    for p in &points {
        let obs: Vec<_> = observations.iter().filter(|o| o.point_index == *p).collect();
        let o = obs[0];
        let f = boxes[o.frame_index].0;
        if background
            .iter()
            .any(|t| t.pixel(f).is_some_and(|px| (px - o.pixel).norm() < 1e-9))
        {
            from_background += 1;
        }
    }
    assert!(points.len() >= 25, "only {} keypoints assigned", points.len());
    assert_eq!(
        from_background, 0,
        "{from_background} background features assigned to the car"
    );
}

#[test]
fn gating_is_one_to_one_per_frame_and_by_best_iou() {
    let label = |id: i64, x: f64| TrackedObject {
        frame: 0,
        track_id: id,
        object: KittiObject::new_2d(ObjectClass::Car, Box2d::new(x, 100.0, x + 100.0, 200.0)),
    };
    let seq = sequence(
        1,
        vec![label(1, 100.0), label(2, 110.0)],
        vec![world_from_camera(0)],
    );
    let candidate = |x: f64, class: ObjectClass, z: f64| GateCandidate {
        class,
        bbox: Box2d::new(x, 100.0, x + 100.0, 200.0),
        projected: None,
        box_in_camera: Box3d::new(Point3::new(0.0, 1.65, z), Dimensions::new(1.5, 1.7, 4.2), 0.0),
        modulo_pi: false,
    };
    // One candidate overlapping both labels (IoU 1 and 0.82): only the better label takes it.
    let (labels, _) = gate_labels(&seq, &[vec![candidate(100.0, ObjectClass::Car, 10.0)]], 0.5, 0.0);
    assert_eq!(labels[0].object.location.z, 10.0);
    assert!(
        !labels[1].object.has_3d(),
        "the second label must stay 2D-only: {:?}",
        labels[1]
    );
    // Two candidates: each label its best one, even when listed the other way round.
    let two = vec![
        candidate(111.0, ObjectClass::Car, 20.0),
        candidate(101.0, ObjectClass::Car, 10.0),
    ];
    let (labels, modulo) = gate_labels(&seq, &[two], 0.5, 0.0);
    assert_eq!(
        (labels[0].object.location.z, labels[1].object.location.z),
        (10.0, 20.0)
    );
    assert!(modulo.is_empty());
    // Another class, or an overlap below gate_iou, gives nothing.
    let (labels, _) = gate_labels(
        &seq,
        &[vec![candidate(100.0, ObjectClass::Pedestrian, 10.0)]],
        0.5,
        0.0,
    );
    assert!(labels.iter().all(|l| !l.object.has_3d()));
    let (labels, _) = gate_labels(&seq, &[vec![candidate(160.0, ObjectClass::Car, 10.0)]], 0.5, 0.0);
    assert!(
        labels.iter().all(|l| !l.object.has_3d()),
        "IoU 0.25 must not gate"
    );
}

#[test]
fn an_edge_tolerance_lets_a_small_loosely_annotated_box_take_its_detection() {
    // A far car, 30 × 20 px; the annotator drew its box 6 px loose on every side: IoU 600 / 1344 ≈ 0.45.
    let label = TrackedObject {
        frame: 0,
        track_id: 1,
        object: KittiObject::new_2d(ObjectClass::Car, Box2d::new(94.0, 94.0, 136.0, 126.0)),
    };
    let seq = sequence(1, vec![label], vec![world_from_camera(0)]);
    let detection = GateCandidate {
        class: ObjectClass::Car,
        bbox: Box2d::new(100.0, 100.0, 130.0, 120.0),
        projected: None,
        box_in_camera: Box3d::new(Point3::new(0.0, 1.65, 40.0), Dimensions::new(1.5, 1.7, 4.2), 0.0),
        modulo_pi: false,
    };
    let (strict, _) = gate_labels(&seq, &[vec![detection.clone()]], 0.5, 0.0);
    assert!(
        !strict[0].object.has_3d(),
        "IoU 0.45 must not gate without tolerance"
    );
    let (tolerant, _) = gate_labels(&seq, &[vec![detection]], 0.5, 5.0);
    assert_eq!(
        tolerant[0].object.location.z, 40.0,
        "5 px of the 6 forgiven: IoU 0.86"
    );
}

#[test]
fn the_depth_cap_drops_the_last_metre_and_beyond_and_negative_depths() {
    let config = LbaConfig::default();
    let det = |z: f64, score: f64| {
        let b = Box3d::new(Point3::new(0.0, 1.65, z), Dimensions::new(1.5, 1.7, 4.2), 0.0);
        let mut d = KittiObject::new_3d(ObjectClass::Car, Box2d::new(600.0, 170.0, 620.0, 185.0), &b);
        d.score = Some(score);
        d
    };
    let depths = [74.5, 73.0, -1.0, 74.0, 80.0, 75.0, 30.0];
    let mut frame: Vec<KittiObject> = depths.iter().map(|&z| det(z, 0.9)).collect();
    frame.push(det(30.0, 0.4)); // below min_score
    let kept = kept_detections(&[frame.clone()], &config);
    let kept_depths: Vec<f64> = kept[0].iter().map(|&i| frame[i].location.z).collect();
    assert_eq!(kept_depths, vec![73.0, 74.0, 30.0]);

    // Through the gating baseline: a label whose only detection is at 74.5 m stays 2D-only, at 73 m it gets 3D.
    for (z, gated) in [(74.5, false), (73.0, true)] {
        let d = det(z, 0.9);
        let seq = sequence(
            1,
            vec![TrackedObject {
                frame: 0,
                track_id: 3,
                object: KittiObject::new_2d(ObjectClass::Car, d.bbox),
            }],
            vec![world_from_camera(0)],
        );
        let (labels, _) = gate_detections(&seq, &[vec![d]], &config);
        assert_eq!(labels[0].object.has_3d(), gated, "detection at {z} m");
    }
}

#[test]
fn refine_sequence_refuses_lists_that_disagree_with_the_frames() {
    let seq = sequence(3, Vec::new(), (0..3).map(world_from_camera).collect());
    let err = refine_sequence(
        &seq,
        &seq.poses.clone().unwrap(),
        &[Vec::new(), Vec::new()],
        &LbaConfig::default(),
        false,
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("3 frames but 2 detection lists"),
        "{err}"
    );
}

fn line(track_id: i64, z: Option<f64>, class: ObjectClass) -> TrackedObject {
    let bbox = Box2d::new(100.0, 100.0, 150.0, 140.0);
    let object = match z {
        Some(z) => KittiObject::new_3d(
            class,
            bbox,
            &Box3d::new(Point3::new(1.0, 1.65, z), Dimensions::new(1.5, 1.7, 4.2), 0.3),
        ),
        None => KittiObject::new_2d(class, bbox),
    };
    TrackedObject {
        frame: 4,
        track_id,
        object,
    }
}

#[test]
fn merge_policies_fill_only_2d_lines_or_replace_every_refined_one() {
    // Base: track 1 static with a (modulo-π) GBA box, track 2 moving and 2D-only, a DontCare line.
    let base = vec![
        line(1, Some(20.0), ObjectClass::Car),
        line(2, None, ObjectClass::Car),
        line(-1, None, ObjectClass::DontCare),
    ];
    let base_modulo: BTreeSet<i64> = [1].into();
    let refined = RefinedSequence {
        labels: vec![
            line(1, Some(21.0), ObjectClass::Car),
            line(2, Some(35.0), ObjectClass::Car),
            line(-1, None, ObjectClass::DontCare),
        ],
        modulo_pi_tracks: BTreeSet::new(),
        tracks: Vec::new(),
        kept_detections: 2,
    };
    let (fill, fill_modulo) = merge_labels(&base, &base_modulo, &refined, MergePolicy::FillMissing);
    let z = |l: &TrackedObject| l.object.has_3d().then_some(l.object.location.z);
    assert_eq!(
        fill.iter().map(z).collect::<Vec<_>>(),
        vec![Some(20.0), Some(35.0), None]
    );
    assert_eq!(fill_modulo, BTreeSet::from([1]));
    assert_eq!(fill[2], base[2]);

    let (replace, replace_modulo) = merge_labels(&base, &base_modulo, &refined, MergePolicy::Replace);
    assert_eq!(
        replace.iter().map(z).collect::<Vec<_>>(),
        vec![Some(21.0), Some(35.0), None]
    );
    assert!(
        replace_modulo.is_empty(),
        "track 1's box now comes from a moving refined track: {replace_modulo:?}"
    );

    // A refined line with no 3D never removes a base box, and refined modulo-π headings carry over.
    let refined = RefinedSequence {
        labels: vec![
            line(1, None, ObjectClass::Car),
            line(2, Some(35.0), ObjectClass::Car),
        ],
        modulo_pi_tracks: [2].into(),
        ..refined
    };
    let (replace, modulo) = merge_labels(&base, &base_modulo, &refined, MergePolicy::Replace);
    assert_eq!(
        replace.iter().map(z).collect::<Vec<_>>(),
        vec![Some(20.0), Some(35.0), None]
    );
    assert_eq!(modulo, BTreeSet::from([1, 2]));
}

#[test]
fn the_config_reads_from_partial_toml_and_rejects_unknown_fields() {
    let config: LbaConfig = toml::from_str("gate_iou = 0.6\n[keypoints]\nbox_margin = 0.05\n").unwrap();
    assert_eq!(config.gate_iou, 0.6);
    assert_eq!(config.keypoints.box_margin, 0.05);
    assert_eq!(config.max_depth, 75.0);
    assert_eq!(config.tracker3d, LbaConfig::default().tracker3d);
    let back: LbaConfig = toml::from_str(&toml::to_string(&LbaConfig::default()).unwrap()).unwrap();
    assert_eq!(back, LbaConfig::default());
    assert!(toml::from_str::<LbaConfig>("gate_io = 0.6").is_err());
}
