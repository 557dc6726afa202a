//! The metric scale from the camera height in dense traffic (issue 20): a rendered traffic-jam drive (seed 3, 100
//! frames), poses estimated. Its road is visible only in a patch in front of the bumper, too shallow to fix the
//! road plane's pitch; the road normal then comes from the ego-motion
//! ([`ba2det_geom::sfm::GroundFitConfig::min_depth_spread_h`]).

use ba2det_data::synth::{SceneKind, SynthConfig, generate_dataset};
use ba2det_geom::sfm::{GroundFitConfig, PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{open_sequences, reconstruct_sequence};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn scale_error_percent(min_depth_spread_h: f64, data: &std::path::Path) -> Result<f64> {
    let inputs = open_sequences(data, None)?;
    let sfm = SfmConfig {
        pose_mode: PoseMode::Estimate,
        ground_fit: GroundFitConfig {
            min_depth_spread_h,
            ..GroundFitConfig::default()
        },
        ..SfmConfig::default()
    };
    let out = tempfile::tempdir()?;
    let report = reconstruct_sequence(&inputs[0], &sfm, out.path(), &|_, _| {})?;
    let stats = report
        .stats
        .as_ref()
        .ok_or_else(|| format!("skipped: {:?}", report.skipped))?;
    assert_eq!(stats.registered, 100, "{stats:?}");
    let t = report.trajectory.ok_or("no trajectory score")?;
    println!(
        "min_depth_spread_h {min_depth_spread_h}: ATE {:.4} % of {:.1} m, scale error {:.2} %",
        t.ate_sim3_percent, t.path_length_m, t.scale_error_percent
    );
    assert!(
        t.ate_sim3_percent <= 1.0,
        "ATE {} % of the path",
        t.ate_sim3_percent
    );
    Ok(t.scale_error_percent)
}

#[test]
fn the_scale_from_the_camera_height_holds_in_a_traffic_jam() {
    let data = tempfile::tempdir().unwrap();
    let config = SynthConfig {
        seed: 3,
        frames: 100,
        sequences: 1,
        scene: SceneKind::TrafficJam,
        ..SynthConfig::default()
    };
    generate_dataset(&config, data.path(), &mut |_| {}).unwrap();
    // Measured: 0.1 % with the default, 12.1 % with the fitted plane alone (pitched by 2°).
    let default = scale_error_percent(GroundFitConfig::default().min_depth_spread_h, data.path()).unwrap();
    assert!(default <= 5.0, "scale error {default} % (bar 5 %)");
    let fitted_only = scale_error_percent(0.0, data.path()).unwrap();
    assert!(
        fitted_only > default,
        "the fitted plane alone ({fitted_only} %) should be worse here than the motion normal ({default} %)"
    );
}
