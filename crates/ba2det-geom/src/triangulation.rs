//! Multi-view triangulation of one point from posed pixel observations: linear (DLT) start, then robust
//! Gauss–Newton on the reprojection error, then parallax, depth and reprojection checks.

use nalgebra::{Matrix3, Matrix4, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::ba::residual::{huber_weight, reprojection_terms};
use crate::{CameraFromWorld, GeometryError, Intrinsics};

/// One pixel measurement in a frame with a known pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosedPixel {
    /// The frame's pose.
    pub camera_from_world: CameraFromWorld,
    /// The measurement, pixels.
    pub pixel: Point2<f64>,
}

/// Acceptance tests for a triangulated point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TriangulationConfig {
    /// Smallest angle between the viewing rays of the two most separated observations, degrees.
    pub min_parallax_deg: f64,
    /// Largest reprojection error of any observation after refinement, pixels.
    pub max_reprojection_px: f64,
    /// Huber knee of the refinement, pixels.
    pub huber_px: f64,
    /// Gauss–Newton iterations of the refinement.
    pub iterations: usize,
}

impl Default for TriangulationConfig {
    /// Tuned for KITTI-like driving video at ~700 px focal length: 1° parallax (≈ 12 px of disparity),
    /// 2 px reprojection error.
    fn default() -> Self {
        Self {
            min_parallax_deg: 1.0,
            max_reprojection_px: 2.0,
            huber_px: 1.0,
            iterations: 6,
        }
    }
}

/// A triangulated point with its quality figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulatedPoint {
    /// The point in the world frame.
    pub position_in_world: Point3<f64>,
    /// Largest angle between two viewing rays, degrees.
    pub parallax_deg: f64,
    /// Root-mean-square reprojection error over the observations, pixels.
    pub rmse_px: f64,
    /// Largest reprojection error, pixels.
    pub max_error_px: f64,
}

/// Linear triangulation (DLT on normalised coordinates) from two or more observations.
///
/// # Errors
/// [`GeometryError::Degenerate`] with fewer than two observations or a singular system.
pub fn triangulate_linear(
    intrinsics: &Intrinsics,
    views: &[PosedPixel],
) -> Result<Point3<f64>, GeometryError> {
    if views.len() < 2 {
        return Err(GeometryError::Degenerate {
            reason: format!("{} observation(s), need 2", views.len()),
        });
    }
    let mut a = Matrix4::<f64>::zeros();
    for v in views {
        let x = (v.pixel.x - intrinsics.cx) / intrinsics.fx;
        let y = (v.pixel.y - intrinsics.cy) / intrinsics.fy;
        let p = v.camera_from_world.to_matrix3x4();
        let r0 = p.row(0);
        let r1 = p.row(1);
        let r2 = p.row(2);
        let e1 = (x * r2 - r0).transpose();
        let e2 = (y * r2 - r1).transpose();
        a += e1 * e1.transpose() + e2 * e2.transpose();
    }
    let eig = a.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| GeometryError::Degenerate {
            reason: "empty eigen decomposition".into(),
        })?;
    let h = eig.eigenvectors.column(i);
    if h[3].abs() < 1e-12 {
        return Err(GeometryError::Degenerate {
            reason: format!("point at infinity (w = {:e})", h[3]),
        });
    }
    Ok(Point3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]))
}

/// Refines a point by robust Gauss–Newton on its reprojection errors (poses fixed). Returns the point and the
/// number of iterations run.
pub fn refine_point(
    intrinsics: &Intrinsics,
    views: &[PosedPixel],
    initial: Point3<f64>,
    huber_px: f64,
    iterations: usize,
) -> (Point3<f64>, usize) {
    let mut x = initial;
    for it in 0..iterations {
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for v in views {
            if let Some(t) = reprojection_terms(intrinsics, &v.camera_from_world, &x, &v.pixel) {
                let w = huber_weight(t.residual.norm(), huber_px);
                h += w * t.d_point.transpose() * t.d_point;
                g += w * t.d_point.transpose() * t.residual;
            }
        }
        let Some(step) = (h + Matrix3::identity() * 1e-9 * h.trace().max(1e-12))
            .cholesky()
            .map(|c| c.solve(&-g))
        else {
            return (x, it);
        };
        x += step;
        if step.norm() < 1e-9 * (1.0 + x.coords.norm()) {
            return (x, it + 1);
        }
    }
    (x, iterations)
}

/// Reprojection errors of a point over its observations (`f64::INFINITY` where it is behind a camera).
pub fn reprojection_errors(intrinsics: &Intrinsics, views: &[PosedPixel], point: &Point3<f64>) -> Vec<f64> {
    views
        .iter()
        .map(|v| {
            reprojection_terms(intrinsics, &v.camera_from_world, point, &v.pixel)
                .map_or(f64::INFINITY, |t| t.residual.norm())
        })
        .collect()
}

/// Largest angle between the viewing rays from the camera centres to `point`, degrees.
pub fn parallax_deg(views: &[PosedPixel], point: &Point3<f64>) -> f64 {
    let rays: Vec<Vector3<f64>> = views
        .iter()
        .map(|v| {
            let centre = v.camera_from_world.inverse().translation();
            (point.coords - centre).normalize()
        })
        .collect();
    let mut min_cos = 1.0f64;
    // Angles from the first and the last ray cover the largest separation on a sequential track.
    for anchor in [rays.first(), rays.last()].into_iter().flatten() {
        for r in &rays {
            min_cos = min_cos.min(anchor.dot(r));
        }
    }
    min_cos.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Triangulates, refines and checks a point.
///
/// # Errors
/// [`GeometryError::Degenerate`] when the linear step fails, the parallax is below the threshold, the point is
/// behind a camera, or an observation reprojects worse than `config.max_reprojection_px` (the reason carries the
/// value).
pub fn triangulate(
    intrinsics: &Intrinsics,
    views: &[PosedPixel],
    config: &TriangulationConfig,
) -> Result<TriangulatedPoint, GeometryError> {
    let linear = triangulate_linear(intrinsics, views)?;
    let parallax = parallax_deg(views, &linear);
    if parallax < config.min_parallax_deg {
        return Err(GeometryError::Degenerate {
            reason: format!("parallax {parallax:.3}° < {:.3}°", config.min_parallax_deg),
        });
    }
    let (position, _) = refine_point(intrinsics, views, linear, config.huber_px, config.iterations);
    let errors = reprojection_errors(intrinsics, views, &position);
    let max_error = errors.iter().copied().fold(0.0, f64::max);
    if max_error > config.max_reprojection_px {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "reprojection error {max_error:.2} px > {:.2} px",
                config.max_reprojection_px
            ),
        });
    }
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    Ok(TriangulatedPoint {
        position_in_world: position,
        parallax_deg: parallax_deg(views, &position),
        rmse_px: rmse,
        max_error_px: max_error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::residual::project;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx: 707.0,
            fy: 707.0,
            cx: 601.0,
            cy: 183.0,
        }
    }

    /// Cameras driving forward along z, 1 m apart, slightly yawing.
    fn poses(n: usize) -> Vec<CameraFromWorld> {
        (0..n)
            .map(|i| {
                let world_from_camera = crate::WorldFromCamera::from_parts(
                    crate::pose::rotation_about_y(0.01 * i as f64),
                    Vector3::new(0.05 * i as f64, 0.0, i as f64),
                );
                world_from_camera.inverse()
            })
            .collect()
    }

    #[test]
    fn triangulation_recovers_random_points_under_half_pixel_noise() {
        let k = intrinsics();
        let cams = poses(6);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut errors = Vec::new();
        for _ in 0..200 {
            let x = Point3::new(
                rng.random_range(-8.0..8.0),
                rng.random_range(-2.0..1.6),
                rng.random_range(8.0..30.0),
            );
            let views: Vec<PosedPixel> = cams
                .iter()
                .map(|c| {
                    let p = project(&k, c, &x).unwrap();
                    PosedPixel {
                        camera_from_world: *c,
                        pixel: p + nalgebra::Vector2::new(
                            rng.random_range(-0.5..0.5),
                            rng.random_range(-0.5..0.5),
                        ),
                    }
                })
                .collect();
            if let Ok(t) = triangulate(&k, &views, &TriangulationConfig::default()) {
                errors.push((t.position_in_world - x).norm() / x.coords.norm());
            }
        }
        errors.sort_by(f64::total_cmp);
        assert!(errors.len() > 150, "only {} of 200 points accepted", errors.len());
        let median = errors[errors.len() / 2];
        assert!(median < 0.01, "median relative error {median}");
    }

    #[test]
    fn refinement_resists_one_gross_outlier_observation() {
        let k = intrinsics();
        let cams = poses(8);
        let x = Point3::new(2.0, -1.0, 20.0);
        let mut views: Vec<PosedPixel> = cams
            .iter()
            .map(|c| PosedPixel {
                camera_from_world: *c,
                pixel: project(&k, c, &x).unwrap(),
            })
            .collect();
        views[3].pixel.x += 40.0;
        let linear = triangulate_linear(&k, &views).unwrap();
        let (refined, _) = refine_point(&k, &views, linear, 1.0, 20);
        let (least_squares, _) = refine_point(&k, &views, linear, 1e9, 20);
        let err = (refined - x).norm();
        let err_l2 = (least_squares - x).norm();
        assert!(
            err < 0.15 && err < err_l2 / 3.0,
            "error {err} m with one 40 px outlier, {err_l2} m without the Huber loss"
        );
        let errors = reprojection_errors(&k, &views, &refined);
        assert!(
            errors[3] > 20.0 && errors[0] < 1.0,
            "outlier stands out: {errors:?}"
        );
    }

    #[test]
    fn points_without_parallax_are_refused() {
        let k = intrinsics();
        let c = CameraFromWorld::identity();
        let views = [
            PosedPixel {
                camera_from_world: c,
                pixel: Point2::new(700.0, 200.0),
            },
            PosedPixel {
                camera_from_world: c,
                pixel: Point2::new(700.0, 200.0),
            },
        ];
        assert!(triangulate(&k, &views, &TriangulationConfig::default()).is_err());
    }
}
