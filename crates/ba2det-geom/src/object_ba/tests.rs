//! Synthetic tracks: a car driving ahead of a moving camera, keypoints on its visible faces with 0.5 px noise,
//! detector boxes off by ~0.7 m and ~10°.

use std::f64::consts::PI;

use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::pose::{angle_distance, angle_distance_mod_pi, rotation_about_y};
use crate::{Box3d, CameraFromWorld, Dimensions, GeometryError, PinholeCamera, WorldFromCamera};

fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    std * (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn camera() -> PinholeCamera {
    PinholeCamera::kitti()
}

const FRAMES: u32 = 20;
const DT: f64 = 0.1;
const DIMS: Dimensions = Dimensions {
    height: 1.5,
    width: 1.7,
    length: 4.2,
};

/// The ego camera: 10 m/s forward along world z, turning slowly (0.05 rad/s).
fn camera_from_world(t: f64) -> CameraFromWorld {
    let world_from_camera =
        WorldFromCamera::from_parts(rotation_about_y(0.05 * t), Vector3::new(0.0, 0.0, 10.0 * t));
    world_from_camera.inverse()
}

/// The car: 12 m/s along its heading, accelerating at 1 m/s², 14 m ahead and 3 m right of the camera at t = 0;
/// `speed_scale` 0 parks it 35 m ahead.
fn gt_box_in_world(t: f64, speed_scale: f64) -> Box3d {
    let yaw = (-12.0f64).atan2(1.0); // heading (cos θ, 0, −sin θ) ∝ (1, 0, 12)
    let heading = Vector3::new(yaw.cos(), 0.0, -yaw.sin());
    let s = speed_scale * (12.0 * t + 0.5 * t * t);
    let start_z = if speed_scale == 0.0 { 35.0 } else { 14.0 };
    Box3d::new(Point3::new(3.0, 1.6, start_z) + heading * s, DIMS, yaw)
}

struct Scene {
    track: ObjectTrack,
    gt: Vec<Box3d>,
    clean_observations: usize,
}

/// Builds the track. `outlier_fraction` of the observations are replaced by random pixels inside the object's 2D
/// box; with `reverse_detections` every detector yaw is off by π.
fn scene(seed: u64, outlier_fraction: f64, reverse_detections: bool, speed_scale: f64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cam = camera();
    // 80 points on the box surface (object frame: x along the length, y down from the bottom, z along the width).
    let points: Vec<(Point3<f64>, Vector3<f64>)> = (0..80)
        .map(|_| {
            let (l, w, h) = (DIMS.length, DIMS.width, DIMS.height);
            let (u, v): (f64, f64) = (rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
            match rng.random_range(0..5) {
                0 => (Point3::new(0.5 * l, -h * (v + 0.5), u * w), Vector3::x()),
                1 => (Point3::new(-0.5 * l, -h * (v + 0.5), u * w), -Vector3::x()),
                2 => (Point3::new(u * l, -h * (v + 0.5), 0.5 * w), Vector3::z()),
                3 => (Point3::new(u * l, -h * (v + 0.5), -0.5 * w), -Vector3::z()),
                _ => (Point3::new(u * l, -h, v * w), -Vector3::y()),
            }
        })
        .collect();
    let mut frames = Vec::new();
    let mut observations = Vec::new();
    let mut gt = Vec::new();
    let mut clean = 0;
    for f in 0..FRAMES {
        let t = f64::from(f) * DT;
        let pose = camera_from_world(t);
        let box_w = gt_box_in_world(t, speed_scale);
        gt.push(box_w);
        let box_c = box_w.transformed(&pose.relabel());
        let camera_from_object = rotation_about_y(box_c.yaw);
        let bbox = box_c.project_to_image(&cam).unwrap();
        let index = frames.len();
        for (j, (x, normal)) in points.iter().enumerate() {
            let in_camera = box_c.bottom_center + camera_from_object * x.coords;
            let normal_c = camera_from_object * normal;
            if normal_c.dot(&in_camera.coords) >= 0.0 {
                continue; // back face
            }
            let Some(px) = cam.project(&in_camera) else {
                continue;
            };
            if !cam.contains(&px) {
                continue;
            }
            let pixel = if rng.random_range(0.0..1.0) < outlier_fraction {
                Point2::new(
                    rng.random_range(bbox.x1..bbox.x2),
                    rng.random_range(bbox.y1..bbox.y2),
                )
            } else {
                clean += 1;
                Point2::new(px.x + gaussian(&mut rng, 0.5), px.y + gaussian(&mut rng, 0.5))
            };
            observations.push(ObjectObservation {
                frame_index: index,
                point_index: j,
                pixel,
            });
        }
        let mut det = box_c;
        det.bottom_center += Vector3::new(
            gaussian(&mut rng, 0.7),
            gaussian(&mut rng, 0.1),
            gaussian(&mut rng, 0.7),
        );
        det.yaw += gaussian(&mut rng, 10f64.to_radians()) + if reverse_detections { PI } else { 0.0 };
        det.dimensions.length += gaussian(&mut rng, 0.2);
        det.dimensions.width += gaussian(&mut rng, 0.1);
        frames.push(ObjectFrame {
            frame: f + 100,
            camera_from_world: pose,
            initial_box: det,
        });
    }
    // Frames are numbered from 100: the GT times are relative to the first frame.
    Scene {
        track: ObjectTrack { frames, observations },
        gt,
        clean_observations: clean,
    }
}

struct Errors {
    centre_m: f64,
    yaw_rad: f64,
}

/// Mean bottom-centre error (world) and mean yaw error, modulo 2π (`full_heading`) or modulo π.
fn errors(boxes: impl Iterator<Item = Box3d>, gt: &[Box3d], full_heading: bool) -> Errors {
    let (mut c, mut y, mut n) = (0.0, 0.0, 0.0);
    for (b, g) in boxes.zip(gt) {
        c += (b.bottom_center - g.bottom_center).norm();
        y += if full_heading {
            angle_distance(b.yaw, g.yaw)
        } else {
            angle_distance_mod_pi(b.yaw, g.yaw)
        };
        n += 1.0;
    }
    Errors {
        centre_m: c / n,
        yaw_rad: y / n,
    }
}

fn initial_boxes_in_world(track: &ObjectTrack) -> Vec<Box3d> {
    track
        .frames
        .iter()
        .map(|f| {
            f.initial_box
                .transformed(&f.camera_from_world.inverse().relabel())
        })
        .collect()
}

fn config() -> ObjectBaConfig {
    ObjectBaConfig {
        frame_interval_s: DT,
        ..ObjectBaConfig::default()
    }
}

#[test]
fn local_ba_recovers_a_moving_car_from_noisy_boxes_and_keypoints() {
    let s = scene(1, 0.0, false, 1.0);
    let result = refine_object_track(&camera(), &s.track, &config()).unwrap();
    let before = errors(initial_boxes_in_world(&s.track).into_iter(), &s.gt, false);
    let after = errors(result.frames.iter().map(|f| f.box_in_world), &s.gt, true);
    let r = result.report;
    println!(
        "local BA, clean: centre {:.3} → {:.3} m, yaw {:.2}° (mod π) → {:.2}° (mod 2π), {r:?}",
        before.centre_m,
        after.centre_m,
        before.yaw_rad.to_degrees(),
        after.yaw_rad.to_degrees()
    );
    assert!(r.converged && r.final_cost < r.initial_cost, "{r:?}");
    assert!(
        after.centre_m < 0.35 && after.centre_m < 0.5 * before.centre_m,
        "centre {:.3} → {:.3} m",
        before.centre_m,
        after.centre_m
    );
    assert!(
        after.yaw_rad < 2f64.to_radians() && after.yaw_rad < 0.5 * before.yaw_rad,
        "yaw {:.2}° → {:.2}°",
        before.yaw_rad.to_degrees(),
        after.yaw_rad.to_degrees()
    );
    assert!(
        r.inliers as f64 >= 0.98 * r.observations as f64 && r.inlier_rms_px < 1.0,
        "{r:?}"
    );
    assert_eq!(result.heading, HeadingSource::Motion { flipped: false });
    // Velocity along the heading, ~12–14 m/s.
    let v = result.frames[10].velocity_in_world;
    let expected = 12.0 + 1.0 * 10.0 * DT;
    assert!(
        (v.norm() - expected).abs() < 0.5,
        "speed {:.2} vs {expected:.2} m/s",
        v.norm()
    );
    // The camera-frame box agrees with the camera-from-object pose.
    let f = &result.frames[5];
    let origin = f.camera_from_object.transform_point(&Point3::origin());
    assert!((origin - f.box_in_camera.bottom_center).norm() < 1e-9);
}

#[test]
fn local_ba_resists_outlier_keypoints() {
    let s = scene(2, 0.2, false, 1.0);
    let result = refine_object_track(&camera(), &s.track, &config()).unwrap();
    let before = errors(initial_boxes_in_world(&s.track).into_iter(), &s.gt, false);
    let after = errors(result.frames.iter().map(|f| f.box_in_world), &s.gt, true);
    let r = result.report;
    println!(
        "local BA, 20 % outliers: centre {:.3} → {:.3} m, yaw {:.2}° → {:.2}°, clean {} {r:?}",
        before.centre_m,
        after.centre_m,
        before.yaw_rad.to_degrees(),
        after.yaw_rad.to_degrees(),
        s.clean_observations
    );
    assert!(
        after.centre_m < 0.35 && after.centre_m < 0.6 * before.centre_m,
        "centre {:.3} → {:.3} m",
        before.centre_m,
        after.centre_m
    );
    assert!(
        after.yaw_rad < 3f64.to_radians(),
        "yaw {:.2}°",
        after.yaw_rad.to_degrees()
    );
    let outliers = r.observations - s.clean_observations;
    assert!(
        r.inliers as f64 >= 0.95 * s.clean_observations as f64
            && r.inliers as f64 <= s.clean_observations as f64 + 0.2 * outliers as f64,
        "inliers {} of {} clean + {outliers} outliers",
        r.inliers,
        s.clean_observations
    );
}

#[test]
fn heading_from_motion_fixes_reversed_detections() {
    let s = scene(3, 0.0, true, 1.0);
    let result = refine_object_track(&camera(), &s.track, &config()).unwrap();
    let after = errors(result.frames.iter().map(|f| f.box_in_world), &s.gt, true);
    let per_frame: Vec<String> = result
        .frames
        .iter()
        .zip(&s.gt)
        .map(|(f, g)| format!("{:.1}", angle_distance(f.box_in_world.yaw, g.yaw).to_degrees()))
        .collect();
    println!(
        "reversed detections: yaw errors (°) {per_frame:?}, {:?}",
        result.report
    );
    assert_eq!(result.heading, HeadingSource::Motion { flipped: true });
    assert!(
        after.yaw_rad < 3f64.to_radians(),
        "yaw error {:.2}° after the flip",
        after.yaw_rad.to_degrees()
    );
}

#[test]
fn parked_car_keeps_the_detector_heading_and_still_improves() {
    let s = scene(4, 0.0, false, 0.0);
    let result = refine_object_track(&camera(), &s.track, &config()).unwrap();
    let before = errors(initial_boxes_in_world(&s.track).into_iter(), &s.gt, false);
    let after = errors(result.frames.iter().map(|f| f.box_in_world), &s.gt, false);
    assert_eq!(result.heading, HeadingSource::Detections);
    assert!(
        after.centre_m < 0.5 * before.centre_m,
        "centre {:.3} → {:.3} m",
        before.centre_m,
        after.centre_m
    );
    let speed = result.frames[10].velocity_in_world.norm();
    assert!(speed < 0.5, "parked car moves at {speed:.2} m/s");
}

#[test]
fn bad_tracks_are_rejected_with_the_offending_values() {
    let s = scene(5, 0.0, false, 1.0);
    let mut track = s.track.clone();
    track.observations[0].frame_index = 99;
    let err = refine_object_track(&camera(), &track, &config()).unwrap_err();
    assert!(
        matches!(err, GeometryError::Invalid { .. }) && err.to_string().contains("99"),
        "{err}"
    );
    let mut track = s.track.clone();
    track.frames[3].frame = track.frames[2].frame;
    assert!(refine_object_track(&camera(), &track, &config()).is_err());
    let empty = ObjectTrack {
        frames: Vec::new(),
        observations: Vec::new(),
    };
    assert!(refine_object_track(&camera(), &empty, &config()).is_err());
    let bad = ObjectBaConfig {
        pixel_std: 0.0,
        ..config()
    };
    assert!(refine_object_track(&camera(), &s.track, &bad).is_err());
}

#[test]
fn robust_losses_match_least_squares_near_zero_and_down_weight_outliers() {
    for loss in [
        RobustLoss::Huber { scale: 2.0 },
        RobustLoss::Cauchy { scale: 2.0 },
    ] {
        let small = 0.01;
        assert!(
            (loss.cost(small) - small).abs() < 1e-4 && (loss.weight(small) - 1.0).abs() < 0.01,
            "{loss:?}"
        );
        assert!(loss.weight(100.0) < 0.25 && loss.cost(100.0) < 100.0, "{loss:?}");
        // The weight is the derivative of the cost.
        let (s, h) = (9.0, 1e-6);
        let numeric = (loss.cost(s + h) - loss.cost(s - h)) / (2.0 * h);
        assert!(
            (numeric - loss.weight(s)).abs() < 1e-6,
            "{loss:?}: ρ' {numeric} vs weight {}",
            loss.weight(s)
        );
    }
}

/// Accuracy over 12 seeds, clean and with 20 % outlier keypoints. Prints the figures:
/// `cargo test --release -p ba2det-geom --lib object_ba::tests::accuracy_over_seeds -- --nocapture`.
#[test]
fn accuracy_over_seeds() {
    for outliers in [0.0, 0.2] {
        let (mut c0, mut c1, mut y0, mut y1, mut worst_c, mut worst_y, mut conv) =
            (0.0, 0.0, 0.0, 0.0, 0.0f64, 0.0f64, 0);
        let seeds = 10..22u64;
        let n = seeds.clone().count() as f64;
        for seed in seeds {
            let s = scene(seed, outliers, false, 1.0);
            let result = refine_object_track(&camera(), &s.track, &config()).unwrap();
            let before = errors(initial_boxes_in_world(&s.track).into_iter(), &s.gt, false);
            let after = errors(result.frames.iter().map(|f| f.box_in_world), &s.gt, true);
            c0 += before.centre_m / n;
            c1 += after.centre_m / n;
            y0 += before.yaw_rad.to_degrees() / n;
            y1 += after.yaw_rad.to_degrees() / n;
            worst_c = worst_c.max(after.centre_m);
            worst_y = worst_y.max(after.yaw_rad.to_degrees());
            conv += usize::from(result.report.converged);
        }
        println!(
            "local BA over {n} seeds, {:.0} % outliers: mean centre error {c0:.3} → {c1:.3} m (worst {worst_c:.3}), \
             mean yaw error {y0:.2}° (mod π) → {y1:.2}° (mod 2π, worst {worst_y:.2}°), converged {conv}/{n}",
            100.0 * outliers
        );
        assert!(
            c1 < 0.45 * c0 && worst_c < 0.7,
            "centre {c0:.3} → {c1:.3} m, worst {worst_c:.3}"
        );
        assert!(
            y1 < 0.3 * y0 && worst_y < 4.0,
            "yaw {y0:.2}° → {y1:.2}°, worst {worst_y:.2}°"
        );
    }
}
