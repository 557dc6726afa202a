//! Synthetic tracking scenes: constant-velocity cars seen from a moving camera with noisy, missing and flipped
//! detections.

use std::collections::{HashMap, HashSet};
use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::*;
use crate::pose::{angle_distance, rotation_about_y};
use crate::{Box3d, CameraFromWorld, Dimensions, GeometryError};

/// A draw of a zero-mean normal with standard deviation `std`.
fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    std * rng.sample::<f64, _>(StandardNormal)
}

struct Car {
    start: Point3<f64>,
    velocity: Vector3<f64>,
    yaw: f64,
}

impl Car {
    fn box_at(&self, t: f64) -> Box3d {
        Box3d::new(
            self.start + self.velocity * t,
            Dimensions::new(1.5, 1.6, 3.9),
            self.yaw,
        )
    }
}

/// Three cars (same direction, oncoming, crossing) and a camera driving forward at 10 m/s along world z.
fn scene() -> Vec<Car> {
    vec![
        Car {
            start: Point3::new(-3.5, 1.6, 20.0),
            velocity: Vector3::new(0.0, 0.0, 8.0),
            yaw: -FRAC_PI_2,
        },
        Car {
            start: Point3::new(3.5, 1.6, 80.0),
            velocity: Vector3::new(0.0, 0.0, -10.0),
            yaw: FRAC_PI_2,
        },
        Car {
            start: Point3::new(-15.0, 1.6, 70.0),
            velocity: Vector3::new(5.0, 0.0, 0.0),
            yaw: 0.0,
        },
    ]
}

fn camera_from_world(t: f64) -> CameraFromWorld {
    CameraFromWorld::from_parts(rotation_about_y(0.0), Vector3::new(0.0, 0.0, -10.0 * t))
}

struct Run {
    /// Per frame: (gt car, reported box).
    matches: Vec<Vec<(usize, TrackedBox)>>,
}

/// Runs the tracker over 30 frames. Car 0 is occluded in frames 12..20; each other detection is dropped with
/// probability `drop`, has its yaw flipped by π with probability `flip`, and is perturbed by `noise_m`.
fn run(config: Tracker3dConfig, seed: u64, drop: f64, flip: f64, noise_m: f64) -> Run {
    let cars = scene();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut tracker = Tracker3d::new(config).unwrap();
    let mut matches = Vec::new();
    for frame in 0..30u32 {
        let t = f64::from(frame) * 0.1;
        let pose = camera_from_world(t);
        let mut detections = Vec::new();
        let mut owner = Vec::new();
        for (i, car) in cars.iter().enumerate() {
            if (i == 0 && (12..20).contains(&frame)) || rng.random_range(0.0..1.0) < drop {
                continue;
            }
            let mut b = car.box_at(t).transformed(&pose.relabel());
            b.bottom_center += Vector3::new(gaussian(&mut rng, noise_m), 0.0, gaussian(&mut rng, noise_m));
            b.yaw += gaussian(&mut rng, 0.05);
            if rng.random_range(0.0..1.0) < flip {
                b.yaw += PI;
            }
            detections.push(Detection3d {
                box_in_camera: b,
                score: 0.9,
            });
            owner.push(i);
        }
        let out = tracker.update(frame, &pose, &detections).unwrap();
        matches.push(
            out.into_iter()
                .filter_map(|tb| tb.detection_index.map(|d| (owner[d], tb)))
                .collect::<Vec<_>>(),
        );
    }
    Run { matches }
}

#[test]
fn ids_survive_noise_missed_frames_and_an_occlusion_gap() {
    let run = run(Tracker3dConfig::default(), 7, 0.15, 0.0, 0.2);
    let mut ids: HashMap<usize, HashSet<u64>> = HashMap::new();
    for (car, tb) in run.matches.iter().flatten() {
        ids.entry(*car).or_default().insert(tb.track_id);
    }
    for car in 0..3 {
        let set = &ids[&car];
        assert_eq!(set.len(), 1, "car {car} got track ids {set:?}");
    }
    let all: HashSet<u64> = ids.values().flatten().copied().collect();
    assert_eq!(all.len(), 3, "distinct ids {all:?}");
    // Car 0 is reported again right after its occlusion.
    assert!(
        run.matches[20].iter().any(|(c, _)| *c == 0),
        "car 0 not reported in frame 20"
    );
}

#[test]
fn velocity_is_estimated_in_the_world_frame() {
    let run = run(Tracker3dConfig::default(), 11, 0.0, 0.0, 0.2);
    let cars = scene();
    for (car, tb) in &run.matches[29] {
        let err = (tb.velocity_in_world - cars[*car].velocity).norm();
        assert!(
            err < 1.0,
            "car {car}: velocity {:?} vs {:?}, error {err:.2} m/s",
            tb.velocity_in_world,
            cars[*car].velocity
        );
    }
    assert_eq!(
        run.matches[29].len(),
        3,
        "all three cars matched in the last frame"
    );
}

#[test]
fn flipped_detections_keep_the_track_heading() {
    let run = run(Tracker3dConfig::default(), 3, 0.0, 0.3, 0.1);
    let cars = scene();
    let mut flips = 0;
    // The first detection fixes a track's heading modulo π; afterwards it must never flip.
    let mut reference: HashMap<usize, bool> = HashMap::new();
    for (frame, per_frame) in run.matches.iter().enumerate() {
        for (car, tb) in per_frame {
            flips += usize::from(tb.yaw_flipped);
            let err = angle_distance(tb.box_in_world.yaw, cars[*car].yaw);
            let reversed = *reference.entry(*car).or_insert(err > FRAC_PI_2);
            let err_to_reference = if reversed { PI - err } else { err };
            assert!(
                err_to_reference < 0.2,
                "frame {frame} car {car}: yaw {:.3} vs {:.3} (track born reversed: {reversed})",
                tb.box_in_world.yaw,
                cars[*car].yaw
            );
        }
    }
    assert!(flips > 5, "only {flips} flipped detections were seen");
}

#[test]
fn predictions_are_reported_only_when_the_policy_allows() {
    let pose = CameraFromWorld::identity();
    let det = Detection3d {
        box_in_camera: scene()[0].box_at(0.0),
        score: 0.9,
    };
    let mut tracker = Tracker3d::new(Tracker3dConfig::default()).unwrap();
    tracker.update(0, &pose, &[det]).unwrap();
    let silent = tracker.update(1, &pose, &[]).unwrap();
    assert!(
        silent.is_empty(),
        "default policy reported a pure prediction: {silent:?}"
    );
    assert_eq!(tracker.tracks().len(), 1, "the unmatched track must be kept");

    let mut config = Tracker3dConfig::default();
    config.output.max_frames_since_match = 3;
    let mut tracker = Tracker3d::new(config).unwrap();
    tracker.update(0, &pose, &[det]).unwrap();
    let reported: Vec<usize> = (1..6)
        .map(|f| tracker.update(f, &pose, &[]).unwrap().len())
        .collect();
    assert_eq!(
        reported,
        vec![1, 1, 1, 0, 0],
        "reported tracks per frame after the last match"
    );
}

#[test]
fn low_scores_and_duplicates_are_filtered() {
    let mut tracker = Tracker3d::new(Tracker3dConfig::default()).unwrap();
    let b = scene()[0].box_at(0.0);
    let mut dup = b;
    dup.bottom_center.x += 0.1;
    let dets = [
        Detection3d {
            box_in_camera: b,
            score: 0.8,
        },
        Detection3d {
            box_in_camera: dup,
            score: 0.7,
        },
        Detection3d {
            box_in_camera: scene()[1].box_at(0.0),
            score: 0.3,
        },
    ];
    let out = tracker.update(0, &CameraFromWorld::identity(), &dets).unwrap();
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!(out[0].detection_index, Some(0));
}

#[test]
fn frames_must_increase_and_detections_must_be_finite() {
    let mut tracker = Tracker3d::new(Tracker3dConfig::default()).unwrap();
    tracker.update(5, &CameraFromWorld::identity(), &[]).unwrap();
    let err = tracker.update(5, &CameraFromWorld::identity(), &[]).unwrap_err();
    assert!(
        matches!(err, GeometryError::Invalid { .. }) && err.to_string().contains("5 after 5"),
        "{err}"
    );
    let mut bad = scene()[0].box_at(0.0);
    bad.yaw = f64::NAN;
    let err = tracker.update(
        6,
        &CameraFromWorld::identity(),
        &[Detection3d {
            box_in_camera: bad,
            score: 1.0,
        }],
    );
    assert!(err.is_err());
}

#[test]
fn config_round_trips_through_json_and_rejects_bad_values() {
    let mut config = Tracker3dConfig {
        fallback: FallbackAssociation::CenterDistance { max_distance_m: 2.0 },
        ..Tracker3dConfig::default()
    };
    let json = serde_json::to_string(&config).unwrap();
    let back: Tracker3dConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, config);
    config.max_iou_cost = 1.5;
    assert!(Tracker3d::new(config).is_err());
}

#[test]
fn fallback_relinks_a_far_noisy_object_that_iou_misses() {
    // A small box whose detections jump by 1.2 m: 3D IoU with the prediction is often 0.
    let make = |fallback| {
        let mut tracker = Tracker3d::new(Tracker3dConfig {
            fallback,
            ..Tracker3dConfig::default()
        })
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut ids = HashSet::new();
        for frame in 0..20u32 {
            let mut b = Box3d::new(Point3::new(0.0, 1.6, 40.0), Dimensions::new(1.7, 0.6, 0.8), 0.0);
            b.bottom_center.z += gaussian(&mut rng, 1.2);
            let out = tracker.update(
                frame,
                &CameraFromWorld::identity(),
                &[Detection3d {
                    box_in_camera: b,
                    score: 1.0,
                }],
            );
            ids.extend(out.unwrap().iter().map(|t| t.track_id));
        }
        ids.len()
    };
    let without = make(FallbackAssociation::None);
    let with = make(FallbackAssociation::CenterDistance { max_distance_m: 4.0 });
    assert_eq!(with, 1, "with the fallback: {with} ids");
    assert!(
        without > 1,
        "without the fallback: {without} ids (the test scene is too easy)"
    );
}
