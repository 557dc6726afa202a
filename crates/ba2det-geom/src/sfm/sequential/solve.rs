//! One segment through the stages: poses given (held fixed) or estimated (initial pair, then registration of
//! the other frames with windowed adjustment), then global adjustment, the dynamic tests, the road plane and
//! the metric scale, and the output.

use std::time::Instant;

use crate::PinholeCamera;
use crate::sfm::config::{PoseMode, SfmConfig};
use crate::sfm::report::{LostTrack, SfmResult, SfmStats, SkipReason, StageTimes};
use crate::sfm::tracker::Track;

use super::FrameInput;
use super::solver::{Solver, physical_from_reference};

/// Where registration of a segment was lost, in its frame numbers ([`solve_segment`]).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Losses {
    /// Going forward from the initial pair: the frames from there on are left unregistered.
    pub forward: Option<LostTrack>,
    /// Going backward from it: the frames up to and including it are left unregistered.
    pub backward: Option<LostTrack>,
}

/// Reconstructs one segment: `frames` and `tracks` numbered from 0. Returns the result and, in the estimate mode,
/// where registration was lost going forward and backward from the initial pair.
pub(super) fn solve_segment(
    camera: &PinholeCamera,
    config: &SfmConfig,
    frames: &[FrameInput],
    tracks: Vec<Track>,
    times: &mut StageTimes,
) -> Result<(SfmResult, Losses), SkipReason> {
    let camera = *camera;
    let mut losses = Losses::default();
    let n = frames.len();
    let mut solver = Solver::new(&camera, config, frames, tracks);
    let mut stats = SfmStats {
        frames: n,
        tracks: solver.tracks.len(),
        ..SfmStats::default()
    };
    let phys_from_ref = physical_from_reference(&camera);

    match config.pose_mode {
        PoseMode::Given => {
            let start = Instant::now();
            let mut poses = Vec::with_capacity(n);
            for (i, f) in frames.iter().enumerate() {
                let Some(w) = f.world_from_camera else {
                    return Err(SkipReason::MissingPoses { frame: i });
                };
                poses.push(w);
            }
            let path: f64 = poses
                .windows(2)
                .map(|w| (w[1].translation() - w[0].translation()).norm())
                .sum();
            if path < config.min_path_m {
                return Err(SkipReason::NoEgoMotion {
                    detail: format!("given poses travel {path:.3} m < {:.3} m", config.min_path_m),
                });
            }
            for (i, w) in poses.iter().enumerate() {
                solver.poses[i] = Some(phys_from_ref * w.inverse());
                solver.registered_order.push(i);
            }
            solver.fixed_frames = (0..n).collect();
            let tri_start = Instant::now();
            for t in 0..solver.tracks.len() {
                if !solver.tracks[t].in_box {
                    solver.try_triangulate(t, &config.triangulation);
                }
            }
            solver.triangulation_s += tri_start.elapsed().as_secs_f64();
            times.registration_s += start.elapsed().as_secs_f64();
        }
        PoseMode::Estimate => {
            let start = Instant::now();
            let Some((a, b)) = solver.initialise() else {
                return Err(SkipReason::NoEgoMotion {
                    detail: format!(
                        "no frame pair within {} frames with median rotation-compensated parallax ≥ {:.1} px \
                         (median track displacement ≥ {:.1} px) and ≥ {} essential-matrix inliers among the \
                         tracks outside boxes",
                        config.init_max_gap_frames.max(config.init_slow_gap_frames),
                        config.init_min_parallax_px,
                        config.init_min_flow_px,
                        config.init_min_inliers
                    ),
                });
            };
            stats.initial_pair = Some((a, b));
            times.initialisation_s += start.elapsed().as_secs_f64();
            let start = Instant::now();
            let order: Vec<usize> = (a + 1..b).chain(b + 1..n).chain((0..a).rev()).collect();
            for f in order {
                // Frames after a lost one (in the same direction) cannot be predicted: forward, the rest are
                // skipped and registration goes on backward from `a`; backward, it stops.
                if f > b && losses.forward.is_some() {
                    continue;
                }
                // The neighbour on the side registration comes from: the frame before, or after before `a`.
                let from = if f > a { f - 1 } else { f + 1 };
                match solver.register(f, Some(from)) {
                    Err(lost) => {
                        stats.lost.get_or_insert(lost);
                        if f > b {
                            losses.forward = Some(lost);
                        } else if f < a {
                            losses.backward = Some(lost);
                            break;
                        }
                        continue;
                    }
                    // A stationary frame adds nothing to adjust.
                    Ok(true) => continue,
                    Ok(false) => {}
                }
                if config.window_ba_every > 0
                    && solver
                        .registered_order
                        .len()
                        .is_multiple_of(config.window_ba_every)
                {
                    solver.window_ba();
                }
            }
            times.registration_s += start.elapsed().as_secs_f64();
        }
    }

    let start = Instant::now();
    stats.global_ba_iterations += solver.global_ba();
    // Estimate → reject dynamic → re-estimate: admitted box points that the adjusted poses do not explain
    // leave before the second adjustment.
    solver.box_stats.demoted += solver.demote_inconsistent_box_points();
    solver.remove_outliers(config.outlier_px);
    stats.global_ba_iterations += solver.global_ba();
    solver.remove_outliers(config.outlier_px);
    times.global_ba_s += start.elapsed().as_secs_f64();

    let start = Instant::now();
    solver.triangulate_box_tracks();
    solver.flag_dynamic();
    times.dynamics_s += start.elapsed().as_secs_f64();

    let start = Instant::now();
    let (plane, scale_source) = solver.ground(&camera, &mut stats);
    solver.flag_dynamic_objects(plane.as_ref());
    times.ground_s += start.elapsed().as_secs_f64();

    stats.stationary_frames = solver.stationary_at.iter().filter(|a| a.is_some()).count();
    times.triangulation_s += solver.triangulation_s;
    times.window_ba_s += solver.window_ba_s;
    stats.times = *times;
    let reconstruction = solver.output(&camera, plane, scale_source, &mut stats);
    Ok((
        SfmResult {
            reconstruction,
            stats,
            other_segments: Vec::new(),
        },
        losses,
    ))
}
