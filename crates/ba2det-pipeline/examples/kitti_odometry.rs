//! The real-image quality bar: reconstructs `../shared/data/kitti-odometry-seq1` without its poses and prints
//! the trajectory error after a 7-DoF alignment, the scale error of the camera-height scale, and the speed.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example kitti_odometry [-- [--data DIR] [--out DIR] [--poses given|estimate]]
//! ```
//! Defaults: `../shared/data/kitti-odometry-seq1`, the temporary folder's `ba2det-kitti-odometry`, estimated poses.

use std::path::PathBuf;

use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{open_odometry, reconstruct_sequence};
use clap::{Parser, ValueEnum};

/// Where the camera poses come from.
#[derive(Clone, Copy, ValueEnum)]
enum Poses {
    /// The dataset's poses, held fixed.
    Given,
    /// Monocular SfM, scaled by the camera height.
    Estimate,
}

/// Reconstructs a KITTI odometry sequence and prints its trajectory error, scale error and speed.
#[derive(Parser)]
struct Args {
    /// KITTI odometry sequence folder (default: `../shared/data/kitti-odometry-seq1`).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Folder that receives the reconstruction (default: the temporary folder's `ba2det-kitti-odometry`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the camera poses come from.
    #[arg(long, value_enum, default_value_t = Poses::Estimate)]
    poses: Poses,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let data = args.data.unwrap_or_else(|| {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../shared/data/kitti-odometry-seq1"
        ))
    });
    let out = args
        .out
        .unwrap_or_else(|| std::env::temp_dir().join("ba2det-kitti-odometry"));
    let mode = match args.poses {
        Poses::Given => PoseMode::Given,
        Poses::Estimate => PoseMode::Estimate,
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
