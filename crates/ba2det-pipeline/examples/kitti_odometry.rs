//! The real-image quality bar: reconstructs `../shared/data/kitti-odometry-seq1` without its poses and prints
//! the trajectory error after a 7-DoF alignment, the scale error of the camera-height scale, and the speed.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example kitti_odometry [-- DATA_DIR [OUT_DIR] [given|estimate]]
//! ```

use std::path::PathBuf;

use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{open_odometry, reconstruct_sequence};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let data = args.get(1).map_or_else(
        || {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../../shared/data/kitti-odometry-seq1"
            ))
        },
        PathBuf::from,
    );
    let out = args.get(2).map_or_else(
        || std::env::temp_dir().join("ba2det-kitti-odometry"),
        PathBuf::from,
    );
    let mode = match args.get(3).map(String::as_str) {
        Some("given") => PoseMode::Given,
        _ => PoseMode::Estimate,
    };
    if !data.is_dir() {
        println!("skipping: {data:?} not found");
        return Ok(());
    }
    std::fs::create_dir_all(&out)?;
    let input = open_odometry(&data)?;
    let config = SfmConfig {
        pose_mode: mode,
        ..SfmConfig::default()
    };
    let report = reconstruct_sequence(&input, &config, &out, &|_, _| {})?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    if let Some(s) = &report.stats {
        println!(
            "registered {}/{} frames, {} points ({} ground, {} dynamic), reprojection RMSE {:.3} px, global BA {} iterations",
            s.registered,
            s.frames,
            s.points,
            s.ground_points,
            s.dynamic_points,
            s.reprojection_rmse_px,
            s.global_ba_iterations
        );
        let t = &s.times;
        println!(
            "stages (s): tracking {:.2}, init {:.2}, registration {:.2}, global BA {:.2}, dynamics {:.2}, ground {:.2}; image loading {:.2}",
            t.tracking_s,
            t.initialisation_s,
            t.registration_s,
            t.global_ba_s,
            t.dynamics_s,
            t.ground_s,
            report.image_loading_s
        );
    }
    if let Some(t) = &report.trajectory {
        println!(
            "ATE (sim3) {:.4} m = {:.4} % of {:.1} m (bar 0.1 %); scale error {:.2} % (bar 5 %); ATE with estimated scale {:.3} m",
            t.ate_sim3_m, t.ate_sim3_percent, t.path_length_m, t.scale_error_percent, t.ate_se3_m
        );
    }
    println!(
        "speed {:.2} frames/s end to end (bar 5); outputs in {out:?}",
        report.frames_per_second
    );
    Ok(())
}
