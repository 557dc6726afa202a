//! The reprojection residual of a pinhole camera and its analytic Jacobians.
//!
//! `r = π(K, R·X + t) − pixel`, with the pose perturbed on the left as in [`crate::Pose::retract`]:
//! `T ← exp([ω; v]) · T`, so `∂p_c/∂ω = −[p_c]×` and `∂p_c/∂v = I` at the linearisation point.

use nalgebra::{Matrix2x3, Matrix2x6, Point2, Point3, Vector2};

use crate::{CameraFromWorld, Intrinsics};

/// Smallest depth (in the camera, metres or map units) a point may have to produce a residual.
pub const MIN_DEPTH: f64 = 1e-6;

/// Residual and Jacobians of one observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReprojectionTerms {
    /// Predicted minus measured pixel.
    pub residual: Vector2<f64>,
    /// `∂r/∂X`, X the point in the world frame.
    pub d_point: Matrix2x3<f64>,
    /// `∂r/∂δ`, δ = [ω; v] the left perturbation of `camera_from_world`.
    pub d_pose: Matrix2x6<f64>,
    /// Depth of the point in the camera.
    pub depth: f64,
}

/// Projects a world point through `camera_from_world` and `intrinsics`; `None` when the point is not in front
/// of the camera.
pub fn project(
    intrinsics: &Intrinsics,
    camera_from_world: &CameraFromWorld,
    point_in_world: &Point3<f64>,
) -> Option<Point2<f64>> {
    let p = camera_from_world.transform_point(point_in_world);
    (p.z > MIN_DEPTH).then(|| {
        Point2::new(
            intrinsics.fx * p.x / p.z + intrinsics.cx,
            intrinsics.fy * p.y / p.z + intrinsics.cy,
        )
    })
}

/// The residual of one observation with its Jacobians; `None` when the point is not in front of the camera.
pub fn reprojection_terms(
    intrinsics: &Intrinsics,
    camera_from_world: &CameraFromWorld,
    point_in_world: &Point3<f64>,
    pixel: &Point2<f64>,
) -> Option<ReprojectionTerms> {
    let p = camera_from_world.transform_point(point_in_world);
    if p.z <= MIN_DEPTH {
        return None;
    }
    let (fx, fy) = (intrinsics.fx, intrinsics.fy);
    let inv_z = 1.0 / p.z;
    let residual = Vector2::new(
        fx * p.x * inv_z + intrinsics.cx - pixel.x,
        fy * p.y * inv_z + intrinsics.cy - pixel.y,
    );
    // ∂π/∂p_c
    let d_proj = Matrix2x3::new(
        fx * inv_z,
        0.0,
        -fx * p.x * inv_z * inv_z,
        0.0,
        fy * inv_z,
        -fy * p.y * inv_z * inv_z,
    );
    let d_point = d_proj * camera_from_world.rotation().matrix();
    // ∂p_c/∂ω = −[p_c]×
    let skew = nalgebra::Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0);
    let d_rot = -(d_proj * skew);
    let mut d_pose = Matrix2x6::zeros();
    d_pose.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_rot);
    d_pose.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_proj);
    Some(ReprojectionTerms {
        residual,
        d_point,
        d_pose,
        depth: p.z,
    })
}

/// Huber weight for a residual of norm `norm` with knee `knee` (both pixels): 1 inside, `knee / norm` outside.
pub fn huber_weight(norm: f64, knee: f64) -> f64 {
    if norm <= knee { 1.0 } else { knee / norm }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::rotation_about_y;
    use nalgebra::{Rotation3, Vector3, Vector6};

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx: 707.0,
            fy: 705.0,
            cx: 601.0,
            cy: 183.0,
        }
    }

    fn check_jacobians(pose: CameraFromWorld) {
        let k = intrinsics();
        let x = Point3::new(1.3, -0.7, 12.0);
        let pixel = Point2::new(640.0, 150.0);
        let terms = reprojection_terms(&k, &pose, &x, &pixel).unwrap();
        let h = 1e-6;
        for j in 0..3 {
            let mut dx = Vector3::zeros();
            dx[j] = h;
            let plus = reprojection_terms(&k, &pose, &(x + dx), &pixel).unwrap().residual;
            let minus = reprojection_terms(&k, &pose, &(x - dx), &pixel).unwrap().residual;
            let numeric = (plus - minus) / (2.0 * h);
            let analytic = terms.d_point.column(j);
            assert!(
                (numeric - analytic).norm() < 1e-4 * (1.0 + analytic.norm()),
                "d_point col {j}: {numeric} vs {analytic}"
            );
        }
        for j in 0..6 {
            let mut d = Vector6::zeros();
            d[j] = h;
            let plus = reprojection_terms(&k, &pose.retract(&d), &x, &pixel)
                .unwrap()
                .residual;
            let minus = reprojection_terms(&k, &pose.retract(&-d), &x, &pixel)
                .unwrap()
                .residual;
            let numeric = (plus - minus) / (2.0 * h);
            let analytic = terms.d_pose.column(j);
            assert!(
                (numeric - analytic).norm() < 1e-4 * (1.0 + analytic.norm()),
                "d_pose col {j}: {numeric} vs {analytic}"
            );
        }
    }

    #[test]
    fn jacobians_match_central_differences_at_the_identity_pose() {
        check_jacobians(CameraFromWorld::identity());
    }

    #[test]
    fn jacobians_match_central_differences_at_a_rotated_pose() {
        let r = Rotation3::from_scaled_axis(Vector3::new(0.1, -0.3, 0.05)) * rotation_about_y(0.4);
        check_jacobians(CameraFromWorld::from_parts(r, Vector3::new(0.5, -0.2, 3.0)));
    }

    #[test]
    fn a_point_behind_the_camera_has_no_residual() {
        let k = intrinsics();
        let terms = reprojection_terms(
            &k,
            &CameraFromWorld::identity(),
            &Point3::new(0.0, 0.0, -5.0),
            &Point2::origin(),
        );
        assert!(terms.is_none());
    }
}
