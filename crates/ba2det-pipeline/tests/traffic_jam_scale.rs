//! Rendered traffic-jam drives (100 frames), poses estimated (issue 20):
//! - the metric scale from the camera height (seed 3): the road is visible only in a patch in front of the
//!   bumper, too shallow to fix the road plane's pitch; the road normal then comes from the ego-motion
//!   ([`ba2det_geom::sfm::GroundFitConfig::min_depth_spread_h`]);
//! - a slow start (seed 1): no initial pair within 14 frames, one within 30
//!   ([`ba2det_geom::sfm::SfmConfig::init_slow_gap_frames`]).

use ba2det_data::synth::{SceneKind, SynthConfig, generate_dataset};
use ba2det_geom::sfm::{GroundFitConfig, PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{SequenceReport, open_sequences, reconstruct_sequence};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn render(seed: u64) -> Result<tempfile::TempDir> {
    let data = tempfile::tempdir()?;
    let config = SynthConfig {
        seed,
        frames: 100,
        sequences: 1,
        scene: SceneKind::TrafficJam,
        ..SynthConfig::default()
    };
    generate_dataset(&config, data.path(), &mut |_| {})?;
    Ok(data)
}

fn reconstruct(data: &std::path::Path, sfm: &SfmConfig) -> Result<SequenceReport> {
    let inputs = open_sequences(data, None)?;
    let out = tempfile::tempdir()?;
    Ok(reconstruct_sequence(&inputs[0], sfm, out.path(), &|_, _| {})?)
}

fn scale_error_percent(min_depth_spread_h: f64, data: &std::path::Path) -> Result<f64> {
    let sfm = SfmConfig {
        pose_mode: PoseMode::Estimate,
        ground_fit: GroundFitConfig {
            min_depth_spread_h,
            ..GroundFitConfig::default()
        },
        ..SfmConfig::default()
    };
    let report = reconstruct(data, &sfm)?;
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
    let data = render(3).unwrap();
    // Measured: 0.1 % with the default, 12.1 % with the fitted plane alone (pitched by 2°).
    let default = scale_error_percent(GroundFitConfig::default().min_depth_spread_h, data.path()).unwrap();
    assert!(default <= 5.0, "scale error {default} % (bar 5 %)");
    let fitted_only = scale_error_percent(0.0, data.path()).unwrap();
    assert!(
        fitted_only > default,
        "the fitted plane alone ({fitted_only} %) should be worse here than the motion normal ({default} %)"
    );
}

#[test]
fn a_slow_start_finds_its_initial_pair_within_the_slow_gap() {
    let data = render(1).unwrap();
    let sfm = SfmConfig {
        pose_mode: PoseMode::Estimate,
        ..SfmConfig::default()
    };
    // Measured: 100/100 frames at 0.13 % ATE and 2.5 % scale error; skipped without the second search.
    let report = reconstruct(data.path(), &sfm).unwrap();
    let stats = report
        .stats
        .as_ref()
        .unwrap_or_else(|| panic!("skipped: {:?}", report.skipped));
    let (a, b) = stats.initial_pair.unwrap();
    println!("initial pair {a}–{b}, {} registered", stats.registered);
    assert!(b - a > sfm.init_max_gap_frames, "pair {a}–{b}");
    assert_eq!(stats.registered, 100);
    let t = report.trajectory.unwrap();
    assert!(t.ate_sim3_percent <= 1.0, "ATE {} %", t.ate_sim3_percent);
    assert!(
        t.scale_error_percent <= 5.0,
        "scale error {} %",
        t.scale_error_percent
    );
    let single_search = SfmConfig {
        init_slow_gap_frames: sfm.init_max_gap_frames,
        ..sfm
    };
    let report = reconstruct(data.path(), &single_search).unwrap();
    assert!(
        report.stats.is_none(),
        "registered without the slow search: {:?}",
        report.stats
    );
}
