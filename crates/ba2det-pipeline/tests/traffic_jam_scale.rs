//! Rendered traffic-jam drives (100 frames), poses estimated (issue 20):
//! - the metric scale from the camera height (seed 3): the road is visible only in a patch in front of the
//!   bumper, too shallow to fix the road plane's pitch; the road normal then comes from the ego-motion
//!   ([`ba2det_geom::sfm::GroundFitConfig::min_depth_spread_h`]); and the height over it is measured in the
//!   world frame (seed 103), where the road points lie along the whole path
//!   ([`ba2det_geom::sfm::GroundFitConfig::world_min_inliers`]);
//! - an initial pair with a wrong rotation (seed 403) is rejected
//!   ([`ba2det_geom::sfm::SfmConfig::init_max_parallax_ratio`]);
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

fn scale_error_percent(ground_fit: GroundFitConfig, data: &std::path::Path) -> Result<f64> {
    let sfm = SfmConfig {
        pose_mode: PoseMode::Estimate,
        ground_fit,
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
        "min_depth_spread_h {}, world_min_inliers {}: ATE {:.4} % of {:.1} m, scale error {:.2} %",
        ground_fit.min_depth_spread_h,
        ground_fit.world_min_inliers,
        t.ate_sim3_percent,
        t.path_length_m,
        t.scale_error_percent
    );
    assert!(
        t.ate_sim3_percent <= 1.0,
        "ATE {} % of the path",
        t.ate_sim3_percent
    );
    Ok(t.scale_error_percent)
}

/// The scale error of jam seed `seed` with the default ground fit (asserted within the 5 % bar) and with
/// `alternative`.
fn default_and_alternative(seed: u64, alternative: GroundFitConfig) -> Result<(f64, f64)> {
    let data = render(seed)?;
    let default = scale_error_percent(GroundFitConfig::default(), data.path())?;
    assert!(default <= 5.0, "seed {seed}: scale error {default} % (bar 5 %)");
    Ok((default, scale_error_percent(alternative, data.path())?))
}

#[test]
fn the_scale_from_the_camera_height_holds_in_a_traffic_jam() {
    // Measured: 1.3 % with the default, 12.1 % with the fitted plane alone (pitched by 2°).
    let fitted_only = GroundFitConfig {
        min_depth_spread_h: 0.0,
        ..GroundFitConfig::default()
    };
    let (default, fitted_only) = default_and_alternative(3, fitted_only).unwrap();
    assert!(
        fitted_only > default,
        "the fitted plane alone ({fitted_only} %) should be worse here than the motion normal ({default} %)"
    );
}

#[test]
fn the_height_measured_in_the_world_frame_survives_a_pitch_error() {
    // Measured: 1.4 % in the world frame, 6.8 % in the camera frame (the cameras' pitch 0.1–0.3° off).
    let camera_frame = GroundFitConfig {
        world_min_inliers: usize::MAX,
        ..GroundFitConfig::default()
    };
    let (default, camera_frame) = default_and_alternative(103, camera_frame).unwrap();
    assert!(
        camera_frame > default + 2.0,
        "the camera-frame height ({camera_frame} %) should be worse here than the world-frame one ({default} %)"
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

#[test]
fn an_initial_pair_whose_rotation_leaves_more_parallax_than_flow_is_rejected() {
    let data = render(403).unwrap();
    // Seed 403: frames 1–7 give an essential matrix turning by 7.2° with 99 px of parallax on 25 px of flow;
    // taken, it registered every frame into a reconstruction 15 % of the path off (ATE). Measured with the gate:
    // frames 1–8 (0.25°), ATE 2.8 % over the 67 frames until the parked truck on the right hides the last static
    // structure.
    let run = |init_max_parallax_ratio: f64| {
        let sfm = SfmConfig {
            pose_mode: PoseMode::Estimate,
            init_max_parallax_ratio,
            ..SfmConfig::default()
        };
        let report = reconstruct(data.path(), &sfm).unwrap();
        let stats = report.stats.clone().unwrap();
        let ate = report.trajectory.unwrap().ate_sim3_percent;
        println!(
            "ratio {init_max_parallax_ratio}: pair {:?}, {} registered, ATE {ate:.3} %",
            stats.initial_pair, stats.registered
        );
        (stats.initial_pair, ate)
    };
    let (pair, ate) = run(SfmConfig::default().init_max_parallax_ratio);
    assert_ne!(pair, Some((1, 7)));
    let (ungated_pair, ungated_ate) = run(1e9);
    assert_eq!(ungated_pair, Some((1, 7)));
    assert!(
        ate < 0.5 * ungated_ate,
        "ATE {ate} % gated, {ungated_ate} % ungated"
    );
}
