//! Motion-only refinement: one camera pose against fixed 3D points, robust Gauss–Newton (Huber) in `f64`.

use nalgebra::{Matrix6, Point2, Point3, Vector6};

use crate::CameraFromWorld;
use crate::Intrinsics;
use crate::ba::residual::{huber_weight, reprojection_terms};

/// A 2D–3D correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// The point in the world frame.
    pub point_in_world: Point3<f64>,
    /// Where it is seen, pixels.
    pub pixel: Point2<f64>,
}

/// The result of [`refine_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRefinement {
    /// The refined pose.
    pub camera_from_world: CameraFromWorld,
    /// Per correspondence: error below `inlier_px` at the refined pose.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// RMSE over the inliers, pixels.
    pub inlier_rmse_px: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the last step was below tolerance.
    pub converged: bool,
}

/// Refines `initial` by iteratively reweighted Gauss–Newton with a Huber loss (knee `huber_px`), then classifies
/// correspondences with error ≤ `inlier_px` as inliers.
pub fn refine_pose(
    intrinsics: &Intrinsics,
    initial: CameraFromWorld,
    correspondences: &[Correspondence],
    huber_px: f64,
    inlier_px: f64,
    max_iterations: usize,
) -> PoseRefinement {
    let mut pose = initial;
    let mut converged = false;
    let mut iterations = 0;
    for _ in 0..max_iterations {
        iterations += 1;
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for c in correspondences {
            if let Some(t) = reprojection_terms(intrinsics, &pose, &c.point_in_world, &c.pixel) {
                let norm = t.residual.norm();
                // Far outliers get no vote at all (redescending beyond 10 knees).
                if norm > 10.0 * huber_px.max(inlier_px) {
                    continue;
                }
                let w = huber_weight(norm, huber_px);
                h += w * t.d_pose.transpose() * t.d_pose;
                g += w * t.d_pose.transpose() * t.residual;
            }
        }
        let damped = h + Matrix6::from_diagonal(&h.diagonal()) * 1e-6 + Matrix6::identity() * 1e-12;
        let Some(step) = damped.cholesky().map(|c| c.solve(&-g)) else {
            break;
        };
        pose = pose.retract(&step);
        if step.norm() < 1e-10 {
            converged = true;
            break;
        }
    }
    let errors: Vec<f64> = correspondences
        .iter()
        .map(|c| {
            reprojection_terms(intrinsics, &pose, &c.point_in_world, &c.pixel)
                .map_or(f64::INFINITY, |t| t.residual.norm())
        })
        .collect();
    let inliers: Vec<bool> = errors.iter().map(|&e| e <= inlier_px).collect();
    let inlier_count = inliers.iter().filter(|&&b| b).count();
    let sq: f64 = errors.iter().filter(|&&e| e <= inlier_px).map(|e| e * e).sum();
    let inlier_rmse_px = if inlier_count > 0 {
        (sq / inlier_count as f64).sqrt()
    } else {
        f64::INFINITY
    };
    PoseRefinement {
        camera_from_world: pose,
        inliers,
        inlier_count,
        inlier_rmse_px,
        iterations,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::residual::project;
    use nalgebra::{Rotation3, Vector2, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn pose_is_recovered_from_a_perturbed_start_despite_twenty_percent_outliers() {
        let k = Intrinsics {
            fx: 700.0,
            fy: 700.0,
            cx: 600.0,
            cy: 180.0,
        };
        let truth = CameraFromWorld::from_parts(
            Rotation3::from_scaled_axis(Vector3::new(0.02, 0.3, -0.01)),
            Vector3::new(0.4, 0.1, -5.0),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut corr = Vec::new();
        while corr.len() < 300 {
            let x = Point3::new(
                rng.random_range(-15.0..15.0),
                rng.random_range(-3.0..2.0),
                rng.random_range(5.0..50.0),
            );
            let Some(p) = project(&k, &truth, &x) else {
                continue;
            };
            let noise = Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
            let outlier = if corr.len() % 5 == 0 {
                Vector2::new(rng.random_range(-60.0..60.0), 25.0)
            } else {
                Vector2::zeros()
            };
            corr.push(Correspondence {
                point_in_world: x,
                pixel: p + noise + outlier,
            });
        }
        let start = truth.retract(&Vector6::new(0.01, -0.02, 0.01, 0.2, -0.1, 0.3));
        let r = refine_pose(&k, start, &corr, 1.0, 2.0, 30);
        let err = (r.camera_from_world.inverse().translation() - truth.inverse().translation()).norm();
        let rot = (r.camera_from_world.rotation().inverse() * truth.rotation())
            .angle()
            .to_degrees();
        assert!(
            err < 0.02 && rot < 0.05,
            "centre error {err} m, rotation error {rot}°"
        );
        assert!(
            (230..=250).contains(&r.inlier_count),
            "{} inliers of 300 (240 true)",
            r.inlier_count
        );
    }
}
