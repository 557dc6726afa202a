//! Sparse Levenberg–Marquardt bundle adjustment in `f64`: robust (Huber) reprojection residuals, the point
//! blocks eliminated by the Schur complement so that only the reduced camera system (6 × free cameras) is
//! factorised, poses optionally held fixed. The reduced system is stored and factorised by its envelope
//! (the private `ba::envelope` module): in camera order a driving sequence's system is banded, so a 1000-frame global
//! adjustment costs megabytes and a fraction of a second per step instead of a dense 6000 × 6000 Cholesky. Pass
//! the poses in time order to keep the band narrow (any order is correct, only slower).
//!
//! Written here rather than calling kornia-3d's `bundle_adjust_schur` because that solver stores its state in
//! `f32`; on a 60 m drive the centimetre-level trajectory accuracy we aim for is close to `f32` resolution of
//! world coordinates (see ARCHITECTURE.md). The residual is [`crate::ba::residual`], Jacobians tested there.

use nalgebra::{Matrix3, Matrix6, Matrix6x3, Point2, Point3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::ba::envelope::EnvelopeMatrix;
use crate::ba::residual::reprojection_terms;
use crate::{CameraFromWorld, GeometryError, Intrinsics};

/// Settings of [`bundle_adjust`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaConfig {
    /// Most Levenberg–Marquardt iterations (accepted or rejected steps).
    pub max_iterations: usize,
    /// Huber knee, pixels.
    pub huber_px: f64,
    /// Initial damping, relative to the diagonal of the normal equations.
    pub initial_lambda: f64,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub relative_tolerance: f64,
}

impl Default for BaConfig {
    /// 30 iterations, 1 px Huber knee: tuned for KLT tracks (≈ 0.3 px noise) on KITTI-sized images.
    fn default() -> Self {
        Self {
            max_iterations: 30,
            huber_px: 1.0,
            initial_lambda: 1e-4,
            relative_tolerance: 1e-7,
        }
    }
}

/// One measurement: point `point` seen in pose `pose` at `pixel`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaObservation {
    /// Index into the poses.
    pub pose: usize,
    /// Index into the points.
    pub point: usize,
    /// Measured pixel.
    pub pixel: Point2<f64>,
}

/// What a bundle adjustment did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaReport {
    /// Iterations run (accepted and rejected steps).
    pub iterations: usize,
    /// Whether the relative tolerance was reached.
    pub converged: bool,
    /// Robust cost before.
    pub initial_cost: f64,
    /// Robust cost after.
    pub final_cost: f64,
    /// Reprojection RMSE before, pixels (all observations in front of their camera).
    pub initial_rmse_px: f64,
    /// Reprojection RMSE after, pixels.
    pub final_rmse_px: f64,
}

fn huber_cost(sq: f64, knee: f64) -> f64 {
    let k2 = knee * knee;
    if sq <= k2 { sq } else { 2.0 * knee * sq.sqrt() - k2 }
}

/// Cost and RMSE of the current estimate. Observations behind their camera count with a large fixed penalty.
fn evaluate(
    intrinsics: &Intrinsics,
    poses: &[CameraFromWorld],
    points: &[Point3<f64>],
    observations: &[BaObservation],
    knee: f64,
) -> (f64, f64) {
    let mut cost = 0.0;
    let mut sq_sum = 0.0;
    let mut n = 0usize;
    for o in observations {
        match reprojection_terms(intrinsics, &poses[o.pose], &points[o.point], &o.pixel) {
            Some(t) => {
                let sq = t.residual.norm_squared();
                cost += huber_cost(sq, knee);
                sq_sum += sq;
                n += 1;
            }
            None => cost += huber_cost(1e6, knee),
        }
    }
    (cost, if n > 0 { (sq_sum / n as f64).sqrt() } else { 0.0 })
}

/// Refines `poses` (those not `fixed`) and all `points` in place.
///
/// The gauge is the caller's: fix at least one pose (or all of them, which reduces to independent point
/// refinement) — scale stays free in monocular use and is held by the damping.
///
/// # Errors
/// [`GeometryError::Invalid`] when an observation indexes outside `poses`/`points` or `fixed` has the wrong
/// length.
pub fn bundle_adjust(
    intrinsics: &Intrinsics,
    poses: &mut [CameraFromWorld],
    fixed: &[bool],
    points: &mut [Point3<f64>],
    observations: &[BaObservation],
    config: &BaConfig,
) -> Result<BaReport, GeometryError> {
    if fixed.len() != poses.len() {
        return Err(GeometryError::Invalid {
            what: "fixed-pose mask length",
            value: format!("{} for {} poses", fixed.len(), poses.len()),
        });
    }
    if let Some(o) = observations
        .iter()
        .find(|o| o.pose >= poses.len() || o.point >= points.len())
    {
        return Err(GeometryError::Invalid {
            what: "observation index",
            value: format!(
                "pose {} / point {} with {} poses, {} points",
                o.pose,
                o.point,
                poses.len(),
                points.len()
            ),
        });
    }
    let knee = config.huber_px;
    // Free camera numbering.
    let mut free_index = vec![usize::MAX; poses.len()];
    let mut free = 0usize;
    for (i, f) in fixed.iter().enumerate() {
        if !f {
            free_index[i] = free;
            free += 1;
        }
    }
    let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); points.len()];
    for (k, o) in observations.iter().enumerate() {
        by_point[o.point].push(k);
    }
    // Envelope of the reduced camera system: free camera c couples with the free cameras that share a point.
    let mut first_block: Vec<usize> = (0..free).collect();
    for obs in &by_point {
        let Some(lowest) = obs.iter().map(|&k| free_index[observations[k].pose]).min() else {
            continue;
        };
        for &k in obs {
            let c = free_index[observations[k].pose];
            if c != usize::MAX {
                first_block[c] = first_block[c].min(lowest);
            }
        }
    }
    let first_row: Vec<usize> = (0..6 * free).map(|r| 6 * first_block[r / 6]).collect();

    let (initial_cost, initial_rmse) = evaluate(intrinsics, poses, points, observations, knee);
    let mut cost = initial_cost;
    let mut lambda = config.initial_lambda;
    let mut converged = false;
    let mut iterations = 0;

    'outer: while iterations < config.max_iterations {
        // Linearise.
        let mut u = vec![Matrix6::<f64>::zeros(); free];
        let mut gc = vec![Vector6::<f64>::zeros(); free];
        let mut v = vec![Matrix3::<f64>::zeros(); points.len()];
        let mut gp = vec![Vector3::<f64>::zeros(); points.len()];
        let mut w: Vec<Matrix6x3<f64>> = vec![Matrix6x3::zeros(); observations.len()];
        for (k, o) in observations.iter().enumerate() {
            let Some(t) = reprojection_terms(intrinsics, &poses[o.pose], &points[o.point], &o.pixel) else {
                continue;
            };
            let norm = t.residual.norm();
            let weight = if norm <= knee { 1.0 } else { knee / norm };
            v[o.point] += weight * t.d_point.transpose() * t.d_point;
            gp[o.point] += weight * t.d_point.transpose() * t.residual;
            let c = free_index[o.pose];
            if c != usize::MAX {
                u[c] += weight * t.d_pose.transpose() * t.d_pose;
                gc[c] += weight * t.d_pose.transpose() * t.residual;
                w[k] = weight * t.d_pose.transpose() * t.d_point;
            }
        }
        // Try steps with increasing damping until one lowers the cost.
        loop {
            iterations += 1;
            let mut s = EnvelopeMatrix::zeros(&first_row);
            let mut rhs = vec![0.0; 6 * free];
            for c in 0..free {
                let mut uc = u[c];
                for d in 0..6 {
                    uc[(d, d)] += lambda * uc[(d, d)].max(1e-9) + 1e-12;
                }
                for r in 0..6 {
                    for q in 0..=r {
                        s.add(6 * c + r, 6 * c + q, uc[(r, q)]);
                    }
                    rhs[6 * c + r] = -gc[c][r];
                }
            }
            let mut v_inv = vec![None; points.len()];
            for (j, obs) in by_point.iter().enumerate() {
                let mut vj = v[j];
                for d in 0..3 {
                    vj[(d, d)] += lambda * vj[(d, d)].max(1e-9) + 1e-12;
                }
                let Some(vi) = vj.try_inverse() else { continue };
                v_inv[j] = Some(vi);
                for &ka in obs {
                    let a = free_index[observations[ka].pose];
                    if a == usize::MAX {
                        continue;
                    }
                    let wa_vi = w[ka] * vi;
                    let r = wa_vi * gp[j];
                    for d in 0..6 {
                        rhs[6 * a + d] += r[d];
                    }
                    // Lower triangle only: blocks (a, b) with b < a, and the lower half of (a, a).
                    for &kb in obs {
                        let b = free_index[observations[kb].pose];
                        if b == usize::MAX || b > a {
                            continue;
                        }
                        let m = wa_vi * w[kb].transpose();
                        for row in 0..6 {
                            let cols = if a == b { row + 1 } else { 6 };
                            for col in 0..cols {
                                s.add(6 * a + row, 6 * b + col, -m[(row, col)]);
                            }
                        }
                    }
                }
            }
            let dc = if free > 0 {
                if s.factorise() {
                    s.solve(&rhs)
                } else {
                    lambda *= 10.0;
                    if lambda > 1e8 {
                        break 'outer;
                    }
                    continue;
                }
            } else {
                Vec::new()
            };
            let mut new_poses = poses.to_vec();
            for (i, p) in new_poses.iter_mut().enumerate() {
                let c = free_index[i];
                if c != usize::MAX {
                    *p = p.retract(&Vector6::from_column_slice(&dc[6 * c..6 * c + 6]));
                }
            }
            let mut new_points = points.to_vec();
            for (j, obs) in by_point.iter().enumerate() {
                let Some(vi) = v_inv[j] else { continue };
                let mut g = -gp[j];
                for &k in obs {
                    let c = free_index[observations[k].pose];
                    if c != usize::MAX {
                        let d = Vector6::from_column_slice(&dc[6 * c..6 * c + 6]);
                        g -= w[k].transpose() * d;
                    }
                }
                new_points[j] += vi * g;
            }
            let (new_cost, _) = evaluate(intrinsics, &new_poses, &new_points, observations, knee);
            if new_cost.is_finite() && new_cost < cost {
                let decrease = (cost - new_cost) / cost.max(1e-300);
                poses.copy_from_slice(&new_poses);
                points.copy_from_slice(&new_points);
                cost = new_cost;
                lambda = (lambda * 0.3).max(1e-9);
                if decrease < config.relative_tolerance {
                    converged = true;
                    break 'outer;
                }
                continue 'outer;
            }
            lambda *= 10.0;
            if lambda > 1e8 {
                converged = true;
                break 'outer;
            }
            if iterations >= config.max_iterations {
                break 'outer;
            }
        }
    }
    let (final_cost, final_rmse) = evaluate(intrinsics, poses, points, observations, knee);
    Ok(BaReport {
        iterations,
        converged,
        initial_cost,
        final_cost,
        initial_rmse_px: initial_rmse,
        final_rmse_px: final_rmse,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::residual::project;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    struct Scene {
        k: Intrinsics,
        poses: Vec<CameraFromWorld>,
        points: Vec<Point3<f64>>,
        observations: Vec<BaObservation>,
    }

    fn scene(seed: u64, outlier_every: usize) -> Scene {
        let k = Intrinsics {
            fx: 707.0,
            fy: 707.0,
            cx: 601.0,
            cy: 183.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let poses: Vec<CameraFromWorld> = (0..8)
            .map(|i| {
                crate::WorldFromCamera::from_parts(
                    crate::pose::rotation_about_y(0.02 * i as f64),
                    Vector3::new(0.1 * i as f64, 0.02 * i as f64, 1.2 * i as f64),
                )
                .inverse()
            })
            .collect();
        let mut points = Vec::new();
        let mut observations = Vec::new();
        while points.len() < 300 {
            let x = Point3::new(
                rng.random_range(-10.0..10.0),
                rng.random_range(-3.0..1.6),
                rng.random_range(12.0..40.0),
            );
            let seen: Vec<(usize, Point2<f64>)> = poses
                .iter()
                .enumerate()
                .filter_map(|(i, p)| project(&k, p, &x).map(|px| (i, px)))
                .filter(|(_, px)| px.x > 0.0 && px.x < 1226.0 && px.y > 0.0 && px.y < 370.0)
                .collect();
            if seen.len() < 4 {
                continue;
            }
            let j = points.len();
            points.push(x);
            for (i, px) in seen {
                let mut pixel =
                    px + nalgebra::Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
                if outlier_every > 0 && observations.len() % outlier_every == 0 {
                    pixel.x += rng.random_range(15.0..40.0);
                }
                observations.push(BaObservation {
                    pose: i,
                    point: j,
                    pixel,
                });
            }
        }
        Scene {
            k,
            poses,
            points,
            observations,
        }
    }

    fn centre_error(a: &CameraFromWorld, b: &CameraFromWorld) -> f64 {
        (a.inverse().translation() - b.inverse().translation()).norm()
    }

    #[test]
    fn ba_recovers_perturbed_poses_and_points_with_two_poses_fixed() {
        let s = scene(1, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut poses: Vec<CameraFromWorld> = s
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if i < 2 {
                    *p
                } else {
                    p.retract(&Vector6::from_fn(|r, _| {
                        rng.random_range(-1.0..1.0) * if r < 3 { 0.01 } else { 0.1 }
                    }))
                }
            })
            .collect();
        let mut points: Vec<Point3<f64>> = s
            .points
            .iter()
            .map(|p| p + Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3)))
            .collect();
        let fixed: Vec<bool> = (0..poses.len()).map(|i| i < 2).collect();
        let report = bundle_adjust(
            &s.k,
            &mut poses,
            &fixed,
            &mut points,
            &s.observations,
            &BaConfig::default(),
        )
        .unwrap();
        assert!(
            report.final_rmse_px < 0.25,
            "final RMSE {} px (noise is uniform ±0.3 px ≈ 0.24 px rms): {report:?}",
            report.final_rmse_px
        );
        let worst = poses
            .iter()
            .zip(&s.poses)
            .map(|(a, b)| centre_error(a, b))
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "worst camera centre error {worst} m");
    }

    #[test]
    fn ba_with_huber_loss_resists_injected_outliers() {
        let s = scene(2, 10);
        let mut poses = s.poses.clone();
        for p in poses.iter_mut().skip(2) {
            *p = p.retract(&Vector6::new(0.003, -0.004, 0.002, 0.05, -0.03, 0.08));
        }
        let mut points = s.points.clone();
        let fixed: Vec<bool> = (0..poses.len()).map(|i| i < 2).collect();
        bundle_adjust(
            &s.k,
            &mut poses,
            &fixed,
            &mut points,
            &s.observations,
            &BaConfig::default(),
        )
        .unwrap();
        let worst = poses
            .iter()
            .zip(&s.poses)
            .map(|(a, b)| centre_error(a, b))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.03,
            "worst camera centre error {worst} m with 10 % outliers"
        );
    }

    #[test]
    fn all_poses_fixed_refines_points_only() {
        let s = scene(3, 0);
        let mut poses = s.poses.clone();
        let mut points: Vec<Point3<f64>> = s
            .points
            .iter()
            .map(|p| p + Vector3::new(0.2, -0.1, 0.5))
            .collect();
        let fixed = vec![true; poses.len()];
        bundle_adjust(
            &s.k,
            &mut poses,
            &fixed,
            &mut points,
            &s.observations,
            &BaConfig::default(),
        )
        .unwrap();
        assert_eq!(poses, s.poses);
        let mut errs: Vec<f64> = points
            .iter()
            .zip(&s.points)
            .map(|(a, b)| (a - b).norm())
            .collect();
        errs.sort_by(f64::total_cmp);
        assert!(
            errs[errs.len() / 2] < 0.05,
            "median point error {}",
            errs[errs.len() / 2]
        );
    }

    #[test]
    fn an_observation_outside_the_problem_is_an_error() {
        let k = Intrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
        };
        let mut poses = vec![CameraFromWorld::identity()];
        let mut points = vec![Point3::new(0.0, 0.0, 1.0)];
        let obs = [BaObservation {
            pose: 1,
            point: 0,
            pixel: Point2::origin(),
        }];
        let r = bundle_adjust(&k, &mut poses, &[false], &mut points, &obs, &BaConfig::default());
        assert!(matches!(r, Err(GeometryError::Invalid { .. })));
    }
}
