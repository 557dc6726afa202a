//! Rendered traffic-jam drives (100 frames), poses estimated (issue 20). Each test shows one setting doing its
//! job on a seed where it matters, against the same reconstruction without it:
//! - masked frames are tracked on a finer grid outside their boxes (seed 513): enough road points for the
//!   camera-height scale ([`ba2det_geom::sfm::KltConfig::masked_free_fraction`]);
//! - an initial pair with less parallax where the near structure is all boxed (seed 512)
//!   ([`ba2det_geom::sfm::SfmConfig::init_fallback_parallax_px`]);
//! - a fitted road plane tilted against the motion is replaced by the motion normal (seed 602)
//!   ([`ba2det_geom::sfm::GroundFitConfig::max_motion_angle_deg`]).
//!
//! And, on the coarse grid of unmasked frames (`masked_free_fraction = 0`), where these seeds were found before
//! the finer grid existed:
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
use ba2det_geom::sfm::{KltConfig, PoseMode, SfmConfig, SfmStats};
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

/// The estimate mode with the defaults, changed by `change`.
fn estimate(change: impl FnOnce(&mut SfmConfig)) -> SfmConfig {
    let mut sfm = SfmConfig {
        pose_mode: PoseMode::Estimate,
        ..SfmConfig::default()
    };
    change(&mut sfm);
    sfm
}

/// Every frame on the coarse grid of unmasked frames (the tracking before masked frames got a finer one).
fn coarse_grid(sfm: &mut SfmConfig) {
    sfm.klt = KltConfig {
        masked_free_fraction: 0.0,
        ..KltConfig::default()
    };
}

/// Reconstructs `data` with `sfm`: the stats, the ATE in % of the path and the scale error in %; asserts
/// every frame registered.
fn scored(data: &std::path::Path, sfm: &SfmConfig, what: &str) -> Result<(SfmStats, f64, f64)> {
    let report = reconstruct(data, sfm)?;
    let stats = report
        .stats
        .clone()
        .ok_or_else(|| format!("{what}: skipped: {:?}", report.skipped))?;
    let t = report.trajectory.ok_or("no trajectory score")?;
    println!(
        "{what}: pair {:?}, {}/{} registered, ATE {:.4} % of {:.1} m, scale error {:.2} %",
        stats.initial_pair,
        stats.registered,
        stats.frames,
        t.ate_sim3_percent,
        t.path_length_m,
        t.scale_error_percent
    );
    Ok((stats, t.ate_sim3_percent, t.scale_error_percent))
}

/// Seed `seed` with `with` meets the bars (every frame, ATE ≤ 1 %, scale within 5 %); returns its scale error
/// and the scale error with `without`.
fn scale_with_and_without(seed: u64, with: &SfmConfig, without: &SfmConfig) -> Result<(f64, f64)> {
    let data = render(seed)?;
    let (stats, ate, scale) = scored(data.path(), with, &format!("seed {seed} with"))?;
    assert_eq!(stats.registered, 100, "seed {seed}");
    assert!(ate <= 1.0, "seed {seed}: ATE {ate} % of the path");
    assert!(scale <= 5.0, "seed {seed}: scale error {scale} % (bar 5 %)");
    let (_, _, other) = scored(data.path(), without, &format!("seed {seed} without"))?;
    Ok((scale, other))
}

#[test]
fn a_masked_view_is_tracked_densely_enough_for_the_road_scale() {
    // Measured: 0.9 % with the finer grid outside boxes, 22.3 % on the coarse grid (6 road points outside boxes).
    let (default, coarse) = scale_with_and_without(513, &estimate(|_| {}), &estimate(coarse_grid)).unwrap();
    assert!(
        coarse > default + 5.0,
        "coarse grid {coarse} % against {default} % on the finer grid"
    );
}

#[test]
fn an_initial_pair_is_found_where_only_the_far_background_is_left_outside_boxes() {
    let data = render(512).unwrap();
    // Measured: 100/100 frames, ATE 0.09 %, scale 1.2 % off from frames with 10–15 px of parallax; skipped
    // without the fallback (no pair with 20 px within 30 frames).
    let (stats, ate, scale) = scored(data.path(), &estimate(|_| {}), "default").unwrap();
    assert_eq!(stats.registered, 100);
    assert!(ate <= 1.0 && scale <= 5.0, "ATE {ate} %, scale {scale} %");
    let without = reconstruct(data.path(), &estimate(|s| s.init_fallback_parallax_px = 0.0)).unwrap();
    assert!(
        without.stats.is_none(),
        "registered without the fallback: {:?}",
        without.stats.map(|s| s.registered)
    );
}

#[test]
fn a_fitted_road_plane_tilted_against_the_motion_gives_way_to_the_motion_normal() {
    // Measured: the fitted plane 3.8° from the motion normal: 27.9 % with it, 2.6 % with the motion normal.
    let without = estimate(|s| s.ground_fit.max_motion_angle_deg = 0.0);
    let (default, fitted) = scale_with_and_without(602, &estimate(|_| {}), &without).unwrap();
    assert!(
        fitted > default + 5.0,
        "the tilted fitted plane {fitted} % against {default} %"
    );
}

#[test]
fn the_scale_from_the_camera_height_holds_in_a_traffic_jam() {
    // Measured (coarse grid): 1.3 % with the default, 12.1 % with the fitted plane alone (pitched by 2°).
    let fitted_only = estimate(|s| {
        coarse_grid(s);
        s.ground_fit.min_depth_spread_h = 0.0;
    });
    let (default, fitted_only) = scale_with_and_without(3, &estimate(coarse_grid), &fitted_only).unwrap();
    assert!(
        fitted_only > default,
        "the fitted plane alone ({fitted_only} %) should be worse here than the motion normal ({default} %)"
    );
}

#[test]
fn the_height_measured_in_the_world_frame_survives_a_pitch_error() {
    // Measured (coarse grid): 1.4 % in the world frame, 6.8 % in the camera frame (the cameras' pitch 0.1–0.3°
    // off).
    let camera_frame = estimate(|s| {
        coarse_grid(s);
        s.ground_fit.world_min_inliers = usize::MAX;
    });
    let (default, camera_frame) = scale_with_and_without(103, &estimate(coarse_grid), &camera_frame).unwrap();
    assert!(
        camera_frame > default + 2.0,
        "the camera-frame height ({camera_frame} %) should be worse here than the world-frame one ({default} %)"
    );
}

#[test]
fn a_slow_start_finds_its_initial_pair_within_the_slow_gap() {
    let data = render(1).unwrap();
    // The fallback search with less parallax would find a pair for the single search too.
    let sfm = estimate(|s| {
        coarse_grid(s);
        s.init_fallback_parallax_px = 0.0;
    });
    // Measured: 100/100 frames at 0.13 % ATE and 2.5 % scale error; skipped without the second search.
    let (stats, ate, scale) = scored(data.path(), &sfm, "slow search").unwrap();
    let (a, b) = stats.initial_pair.unwrap();
    assert!(b - a > sfm.init_max_gap_frames, "pair {a}–{b}");
    assert_eq!(stats.registered, 100);
    assert!(ate <= 1.0, "ATE {ate} %");
    assert!(scale <= 5.0, "scale error {scale} %");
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
    // Seed 403 (coarse grid): frames 1–7 give an essential matrix turning by 7.2° with 99 px of parallax on 25 px
    // of flow; taken, it registered every frame into a reconstruction 15 % of the path off (ATE). Measured with
    // the gate: frames 1–8 (0.25°), ATE 2.8 % over the 67 frames until the parked truck on the right hides the
    // last static structure.
    let run = |init_max_parallax_ratio: f64| {
        let sfm = estimate(|s| {
            coarse_grid(s);
            s.init_max_parallax_ratio = init_max_parallax_ratio;
        });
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
