//! Points on objects in a reconstruction of a synthetic drive (`ba2det_data::synth`, 20 frames at 1242 × 375,
//! dataset poses held fixed), judged against the hidden 3D labels: the dense detection inside 2D boxes puts
//! points on parked cars, and the points on moving cars are flagged dynamic (issue 4's bar: ≥ 90 %).

use std::collections::HashSet;

use ba2det_data::kitti::TrackingDataset;
use ba2det_data::synth::{SynthConfig, render_and_open};
use ba2det_geom::pose::{CameraFromCamera, rotation_about_y};
use ba2det_geom::sfm::{PoseMode, SfmConfig, SfmOutcome};
use ba2det_geom::{Box3d, PointStatus};
use ba2det_pipeline::reconstruct::{open_sequences, run_sfm};
use nalgebra::{Point3, Vector3};

/// Distance along `ray` from `origin` to where it enters `b` (both in b's camera frame), if it does.
fn ray_hits(b: &Box3d, origin: &Point3<f64>, ray: &Vector3<f64>) -> Option<f64> {
    let r = rotation_about_y(b.yaw).inverse();
    let (o, d) = (r * (origin - b.bottom_center), r * ray);
    let lo = [
        -0.5 * b.dimensions.length,
        -b.dimensions.height,
        -0.5 * b.dimensions.width,
    ];
    let hi = [0.5 * b.dimensions.length, 0.0, 0.5 * b.dimensions.width];
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (a, c) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1).then_some(t0)
}

#[test]
fn points_on_moving_cars_are_flagged_dynamic_and_parked_cars_get_points() {
    let data = tempfile::tempdir().unwrap();
    render_and_open(data.path(), SynthConfig::default().seed, 1, 20, 1.0).unwrap();
    let input = open_sequences(data.path(), None).unwrap().remove(0);
    let sfm = SfmConfig {
        pose_mode: PoseMode::Given,
        ..SfmConfig::default()
    };
    let (outcome, _) = run_sfm(&input, &sfm, &|_, _| {}).unwrap();
    let SfmOutcome::Reconstructed(result) = outcome else {
        panic!("skipped: {outcome:?}");
    };
    let recon = &result.reconstruction;
    let sequence = TrackingDataset::open(data.path())
        .unwrap()
        .load_sequence(&input.name)
        .unwrap();
    let meta = sequence.meta.clone().unwrap_or_default();
    let moving: HashSet<i64> = meta
        .tracks
        .iter()
        .filter(|t| t.moving)
        .map(|t| t.track_id)
        .collect();
    let origin = Point3::from(-recon.camera.offset);

    // A point is on a moving car when the rays of most of its observations enter that car's box first.
    let mut on_moving = [0usize; 3];
    for p in &recon.points {
        let votes = p
            .observations
            .iter()
            .filter(|o| {
                let frame = sequence.frames[o.frame].index;
                let ray = recon.camera.ray(&o.pixel);
                sequence
                    .labels_in_frame(frame)
                    .iter()
                    .filter_map(|l| Some((ray_hits(&l.object.box3d()?, &origin, &ray)?, l.track_id)))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .is_some_and(|(_, id)| moving.contains(&id))
            })
            .count();
        if 2 * votes > p.observations.len() {
            on_moving[p.status as usize] += 1;
        }
    }
    let total: usize = on_moving.iter().sum();
    let flagged = on_moving[PointStatus::Dynamic as usize] as f64 / total.max(1) as f64;

    // Static points inside the boxes of parked cars (world frame, 0.3 m slack), per car seen within 30 m.
    let mut per_car = Vec::new();
    let mut seen = HashSet::new();
    for l in &sequence.labels {
        let (Some(b), Some(pose)) = (l.object.box3d(), sequence.pose(l.frame)) else {
            continue;
        };
        if moving.contains(&l.track_id) || l.object.class.as_str() != "Car" || b.bottom_center.z > 30.0 {
            continue;
        }
        if !seen.insert(l.track_id) {
            continue;
        }
        let world_from_camera: CameraFromCamera = pose.relabel();
        let in_world = b.transformed(&world_from_camera);
        per_car.push(
            recon
                .points
                .iter()
                .filter(|p| p.status == PointStatus::Static && in_world.contains(&p.position_in_world, 0.3))
                .count(),
        );
    }
    per_car.sort_unstable();
    let median = per_car.get(per_car.len() / 2).copied().unwrap_or(0);
    println!(
        "points on moving cars {total}: static/ground/dynamic {on_moving:?}, flagged {flagged:.3}; static points \
         per parked car within 30 m {per_car:?}; box tracks {:?}",
        result.stats.box_tracks
    );
    assert!(total >= 200, "only {total} points on moving cars");
    assert!(
        flagged >= 0.9,
        "{flagged:.3} of the points on moving cars flagged dynamic (bar 0.9)"
    );
    assert!(per_car.len() >= 4, "{} parked cars within 30 m", per_car.len());
    assert!(
        median >= 30,
        "median {median} static points per parked car: {per_car:?}"
    );
}
