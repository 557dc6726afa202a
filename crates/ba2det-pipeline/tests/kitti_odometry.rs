//! Reconstruction of real KITTI odometry frames (`../shared/data/kitti-odometry-seq1`, CC BY-NC-SA 3.0) without
//! their poses, scored against them. Skips with a message when the data is absent.
//!
//! The full 51-frame bar (ATE ≤ 0.1 % of the path after a similarity alignment, scale error ≤ 5 %) is the
//! ignored test `full_sequence_meets_the_accuracy_bars`; run it with
//! `cargo test --release -p ba2det-pipeline --test kitti_odometry -- --ignored --nocapture`.

use std::path::PathBuf;

use ba2det_geom::Box2d;
use ba2det_geom::sfm::{BoxTrackPolicy, PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{SequenceInput, open_odometry, reconstruct_sequence};

fn data_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-odometry-seq1"
    ));
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("skipping: {dir:?} is absent");
        None
    }
}

fn first_frames(input: &SequenceInput, n: usize) -> SequenceInput {
    let mut short = input.clone();
    short.image_paths.truncate(n);
    short.boxes.truncate(n);
    if let Some(p) = &mut short.poses {
        p.truncate(n);
    }
    short
}

#[test]
fn twenty_real_frames_reconstruct_within_a_fifth_of_a_percent_of_the_path() {
    let Some(dir) = data_dir() else { return };
    let input = first_frames(&open_odometry(&dir).unwrap(), 20);
    let out = tempfile::tempdir().unwrap();
    let report = reconstruct_sequence(&input, &SfmConfig::default(), out.path(), &|_, _| {}).unwrap();
    let stats = report
        .stats
        .as_ref()
        .unwrap_or_else(|| panic!("skipped: {:?}", report.skipped));
    assert_eq!(stats.registered, 20, "{stats:?}");
    assert!(
        stats.reprojection_rmse_px < 1.0,
        "RMSE {} px",
        stats.reprojection_rmse_px
    );
    let t = report.trajectory.unwrap();
    println!(
        "20 frames: ATE {:.4} m = {:.4} % of {:.1} m, scale error {:.2} %",
        t.ate_sim3_m, t.ate_sim3_percent, t.path_length_m, t.scale_error_percent
    );
    assert!(
        t.ate_sim3_percent < 0.2,
        "ATE {} % of the path",
        t.ate_sim3_percent
    );
    assert!(
        t.scale_error_percent < 15.0,
        "scale error {} %",
        t.scale_error_percent
    );
    for file in [
        "cameras.txt",
        "images.txt",
        "points3D.txt",
        "points.ply",
        "reconstruction.json",
        "report.json",
        "bev.png",
    ] {
        assert!(out.path().join(file).is_file(), "{file} missing");
    }
    let points3d = std::fs::read_to_string(out.path().join("points3D.txt")).unwrap();
    let lines = points3d.lines().filter(|l| !l.starts_with('#')).count();
    assert_eq!(lines, stats.points, "points3D.txt lines vs points");
}

/// Two boxes fixed in the image, left and right from a quarter of the height down, masking `fraction` of every
/// frame (as trucks driving beside the car would; the scene behind them here is static).
fn mask_sides(input: &mut SequenceInput, fraction: f64) {
    let (w, h) = (f64::from(input.camera.width), f64::from(input.camera.height));
    let side = fraction * w / 1.5;
    for boxes in &mut input.boxes {
        boxes.push(Box2d::new(0.0, 0.25 * h, side, h));
        boxes.push(Box2d::new(w - side, 0.25 * h, w, h));
    }
}

#[test]
fn real_frames_with_boxes_masking_most_of_the_view_reconstruct_from_verified_box_tracks() {
    let Some(dir) = data_dir() else { return };
    let mut input = first_frames(&open_odometry(&dir).unwrap(), 20);
    mask_sides(&mut input, 0.6);
    let out = tempfile::tempdir().unwrap();
    let config = SfmConfig {
        box_tracks: BoxTrackPolicy::Verified,
        ..SfmConfig::default()
    };
    let report = reconstruct_sequence(&input, &config, out.path(), &|_, _| {}).unwrap();
    let stats = report
        .stats
        .as_ref()
        .unwrap_or_else(|| panic!("skipped: {:?}", report.skipped));
    let t = report.trajectory.unwrap();
    println!(
        "20 frames, 60 % masked: {} registered, {} box points in pose estimation ({} dropped again), ATE {:.4} m = \
         {:.4} % of {:.1} m, scale error {:.2} %",
        stats.registered,
        stats.box_tracks.pose_points,
        stats.box_tracks.demoted,
        t.ate_sim3_m,
        t.ate_sim3_percent,
        t.path_length_m,
        t.scale_error_percent
    );
    assert_eq!(stats.registered, 20, "{stats:?}");
    assert!(stats.box_tracks.pose_points > 100, "{:?}", stats.box_tracks);
    assert!(
        t.ate_sim3_percent < 0.5,
        "ATE {} % of the path",
        t.ate_sim3_percent
    );
    assert!(
        t.scale_error_percent < 15.0,
        "scale error {} %",
        t.scale_error_percent
    );
}

#[test]
fn given_poses_give_a_metric_cloud_with_the_camera_near_its_height() {
    let Some(dir) = data_dir() else { return };
    let input = first_frames(&open_odometry(&dir).unwrap(), 20);
    let out = tempfile::tempdir().unwrap();
    let config = SfmConfig {
        pose_mode: PoseMode::Given,
        ..SfmConfig::default()
    };
    let report = reconstruct_sequence(&input, &config, out.path(), &|_, _| {}).unwrap();
    let stats = report.stats.unwrap();
    assert_eq!(stats.registered, 20);
    let h = stats.frame_height_median.unwrap();
    assert!(
        (h - 1.65).abs() < 0.15,
        "camera {h} m over the road (KITTI: 1.65 m)"
    );
}

#[test]
#[ignore = "full 51-frame quality bar, ~10 s in release; run with --ignored --nocapture"]
fn full_sequence_meets_the_accuracy_bars() {
    let Some(dir) = data_dir() else { return };
    let input = open_odometry(&dir).unwrap();
    let out = tempfile::tempdir().unwrap();
    let report = reconstruct_sequence(&input, &SfmConfig::default(), out.path(), &|_, _| {}).unwrap();
    let stats = report.stats.as_ref().unwrap();
    let t = report.trajectory.unwrap();
    println!(
        "{}/{} frames, {} points, RMSE {:.3} px; ATE {:.4} m = {:.4} % of {:.1} m (bar 0.1 %), scale error {:.2} % (bar 5 %), {:.2} frames/s",
        stats.registered,
        stats.frames,
        stats.points,
        stats.reprojection_rmse_px,
        t.ate_sim3_m,
        t.ate_sim3_percent,
        t.path_length_m,
        t.scale_error_percent,
        report.frames_per_second
    );
    assert_eq!(stats.registered, stats.frames);
    assert!(t.ate_sim3_percent <= 0.1, "ATE {} %", t.ate_sim3_percent);
    assert!(
        t.scale_error_percent <= 5.0,
        "scale error {} %",
        t.scale_error_percent
    );
}
