//! Residuals of the object-centric BA and their analytic Jacobians.
//!
//! Per frame `k` the object's pose in the world is upright, `world_from_object_k = [R_y(θ_k) | p_k]`, with the
//! four parameters `q_k = (p_k, θ_k)`: `p_k` is the box's bottom centre in the world and `θ_k` its yaw about the
//! world's vertical (y, down). An object point `X` (object frame) is seen in frame `k` at
//!
//! ```text
//!   c = R_cw (R_y(θ_k) X + p_k) + t_cw          (camera frame, camera_from_world_k = [R_cw | t_cw])
//!   u = fx (c + o)_x / (c + o)_z + cx,  v = fy (c + o)_y / (c + o)_z + cy    (o: the camera's offset)
//! ```

use nalgebra::{Matrix2x3, Matrix2x4, Matrix3, Point2, Point3, Vector2, Vector3, Vector4};

use crate::camera::MIN_PROJECTION_DEPTH;
use crate::pose::{rotation_about_y, wrap_angle, wrap_angle_half};
use crate::{CameraFromWorld, PinholeCamera};

/// One frame's pose parameters `(x, y, z, θ)`: bottom centre in the world, metres, and yaw, radians.
pub type PoseParams = Vector4<f64>;

/// `dR_y(θ)/dθ`.
fn rotation_about_y_derivative(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(-s, 0.0, c, 0.0, 0.0, 0.0, -c, 0.0, -s)
}

/// A reprojection residual `(projected − observed) / σ` with its Jacobians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reprojection {
    /// Whitened residual.
    pub residual: Vector2<f64>,
    /// `∂r/∂q_k`.
    pub d_pose: Matrix2x4<f64>,
    /// `∂r/∂X`.
    pub d_point: Matrix2x3<f64>,
}

/// The whitened reprojection residual of `point_in_object` in a frame, or `None` when the point is behind (or
/// within [`MIN_PROJECTION_DEPTH`] of) the camera.
pub fn reprojection(
    camera: &PinholeCamera,
    camera_from_world: &CameraFromWorld,
    pose: &PoseParams,
    point_in_object: &Point3<f64>,
    observed: &Point2<f64>,
    pixel_std: f64,
) -> Option<Reprojection> {
    let r_cw = camera_from_world.rotation().into_inner();
    let r_wo = rotation_about_y(pose[3]).into_inner();
    let p = Vector3::new(pose[0], pose[1], pose[2]);
    let x = point_in_object.coords;
    let in_world = r_wo * x + p;
    let c = r_cw * in_world + camera_from_world.translation() + camera.offset;
    if c.z < MIN_PROJECTION_DEPTH {
        return None;
    }
    let k = &camera.intrinsics;
    let inv_z = 1.0 / c.z;
    let u = k.fx * c.x * inv_z + k.cx;
    let v = k.fy * c.y * inv_z + k.cy;
    let w = 1.0 / pixel_std;
    let residual = Vector2::new(u - observed.x, v - observed.y) * w;
    let d_proj = Matrix2x3::new(
        k.fx * inv_z,
        0.0,
        -k.fx * c.x * inv_z * inv_z,
        0.0,
        k.fy * inv_z,
        -k.fy * c.y * inv_z * inv_z,
    ) * w;
    let d_c_d_p = r_cw;
    let d_c_d_yaw = r_cw * rotation_about_y_derivative(pose[3]) * x;
    let d_c_d_x = r_cw * r_wo;
    let mut d_pose = Matrix2x4::zeros();
    d_pose.fixed_view_mut::<2, 3>(0, 0).copy_from(&(d_proj * d_c_d_p));
    d_pose.set_column(3, &(d_proj * d_c_d_yaw));
    Some(Reprojection {
        residual,
        d_pose,
        d_point: d_proj * d_c_d_x,
    })
}

/// The box prior of one frame: `((p − p_det) / σ_p, wrap_half(θ − θ_det) / σ_θ)`, the yaw compared modulo π.
/// Its Jacobian with respect to `q_k` is `diag(1/σ_p, 1/σ_p, 1/σ_p, 1/σ_θ)`.
pub fn box_prior(
    pose: &PoseParams,
    prior: &PoseParams,
    position_std: f64,
    yaw_std: f64,
) -> (Vector3<f64>, f64) {
    let dp = Vector3::new(pose[0] - prior[0], pose[1] - prior[1], pose[2] - prior[2]) / position_std;
    (dp, wrap_angle_half(pose[3] - prior[3]) / yaw_std)
}

/// The constant-velocity prior on three consecutive frames `(k−1, k, k+1)` at time steps `dt_prev` and `dt_next`:
/// the change of velocity over the step, divided by its standard deviation `σ_a · (dt_prev + dt_next) / 2`, for the
/// position (3) and the yaw (1).
///
/// It is linear (up to the yaw wrap): returns the residual and the three scalar coefficients `a` with
/// `∂r/∂q_{k−1+i} = a_i · diag(1/σ_a, 1/σ_a, 1/σ_a, 1/σ_α)`.
pub fn motion_prior(
    poses: [&PoseParams; 3],
    dt_prev: f64,
    dt_next: f64,
    acceleration_std: f64,
    yaw_acceleration_std: f64,
) -> (Vector4<f64>, [f64; 3]) {
    let mid = 0.5 * (dt_prev + dt_next);
    let coeffs = [
        1.0 / (dt_prev * mid),
        -(1.0 / dt_next + 1.0 / dt_prev) / mid,
        1.0 / (dt_next * mid),
    ];
    let [a, b, c] = poses;
    let mut r = Vector4::zeros();
    for i in 0..3 {
        r[i] = (coeffs[0] * a[i] + coeffs[1] * b[i] + coeffs[2] * c[i]) / acceleration_std;
    }
    let yaw_prev = wrap_angle(b[3] - a[3]) / dt_prev;
    let yaw_next = wrap_angle(c[3] - b[3]) / dt_next;
    r[3] = (yaw_next - yaw_prev) / mid / yaw_acceleration_std;
    (r, coeffs)
}

/// The lateral-velocity (non-holonomic) prior of frame `k`: a car moves along its heading, so the ground-plane
/// velocity `v = (p_next − p_prev) / dt` has no component along the box's sideways axis `n = (sin θ, 0, cos θ)`:
/// `r = n · v / σ`. It is zero for a parked car and symmetric under θ → θ + π, like the box prior.
///
/// Returns `r` and its derivatives with respect to `p_prev`, `θ_k` and `p_next`.
pub fn lateral_velocity(
    prev: &PoseParams,
    this: &PoseParams,
    next: &PoseParams,
    dt: f64,
    std: f64,
) -> (f64, Vector3<f64>, f64, Vector3<f64>) {
    let (s, c) = this[3].sin_cos();
    let v = Vector3::new(next[0] - prev[0], next[1] - prev[1], next[2] - prev[2]) / dt;
    let n = Vector3::new(s, 0.0, c);
    let heading = Vector3::new(c, 0.0, -s);
    let d_next = n / (dt * std);
    (n.dot(&v) / std, -d_next, heading.dot(&v) / std, d_next)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Rotation3};

    fn camera() -> PinholeCamera {
        let mut c = PinholeCamera::kitti();
        c.offset = Vector3::new(0.06, -0.001, 0.002);
        c
    }

    /// Central differences of `f` (R^n → R^m) at `x` with step `h`.
    fn numeric_jacobian(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64], h: f64) -> DMatrix<f64> {
        let m = f(x).len();
        let mut j = DMatrix::zeros(m, x.len());
        for i in 0..x.len() {
            let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
            xp[i] += h;
            xm[i] -= h;
            let (fp, fm) = (f(&xp), f(&xm));
            for r in 0..m {
                j[(r, i)] = (fp[r] - fm[r]) / (2.0 * h);
            }
        }
        j
    }

    fn check_reprojection(camera_from_world: CameraFromWorld, pose: PoseParams, point: Point3<f64>) {
        let cam = camera();
        let observed = Point2::new(600.0, 180.0);
        let eval = |v: &[f64]| {
            let q = PoseParams::new(v[0], v[1], v[2], v[3]);
            let x = Point3::new(v[4], v[5], v[6]);
            reprojection(&cam, &camera_from_world, &q, &x, &observed, 0.7).unwrap()
        };
        let x0 = [pose[0], pose[1], pose[2], pose[3], point.x, point.y, point.z];
        let analytic = eval(&x0);
        let numeric = numeric_jacobian(&|v| eval(v).residual.as_slice().to_vec(), &x0, 1e-6);
        let mut a = DMatrix::zeros(2, 7);
        a.view_mut((0, 0), (2, 4)).copy_from(&analytic.d_pose);
        a.view_mut((0, 4), (2, 3)).copy_from(&analytic.d_point);
        let err = (&a - &numeric).abs().max();
        let scale = numeric.abs().max().max(1.0);
        assert!(
            err < 1e-6 * scale,
            "Jacobian error {err:.3e} (scale {scale:.3e})\nanalytic {a}\nnumeric {numeric}"
        );
    }

    #[test]
    fn reprojection_jacobians_match_central_differences_in_a_plain_pose() {
        check_reprojection(
            CameraFromWorld::identity(),
            PoseParams::new(0.0, 1.6, 15.0, 0.0),
            Point3::new(1.2, -0.8, 0.5),
        );
    }

    #[test]
    fn reprojection_jacobians_match_central_differences_in_a_rotated_pose() {
        let camera_from_world = CameraFromWorld::from_parts(
            Rotation3::from_scaled_axis(Vector3::new(0.05, 0.6, -0.03)),
            Vector3::new(2.0, 0.3, -4.0),
        );
        // The object sits 15 m in front of that camera.
        let target = camera_from_world
            .inverse()
            .transform_point(&Point3::new(1.0, 1.5, 15.0));
        check_reprojection(
            camera_from_world,
            PoseParams::new(target.x, target.y, target.z, 2.3),
            Point3::new(-1.5, -1.1, 0.7),
        );
    }

    #[test]
    fn prior_jacobians_match_central_differences() {
        let prior = PoseParams::new(1.0, 1.6, 20.0, 3.0);
        let eval = |v: &[f64]| {
            let (p, y) = box_prior(&PoseParams::new(v[0], v[1], v[2], v[3]), &prior, 0.8, 0.25);
            vec![p.x, p.y, p.z, y]
        };
        // θ − θ_det = 0.1 − 3.0 wraps (mod π) to 0.24: away from the ±π/2 seam.
        let x0 = [1.3, 1.5, 19.0, 0.1];
        let numeric = numeric_jacobian(&eval, &x0, 1e-6);
        let analytic = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            1.0 / 0.8,
            1.0 / 0.8,
            1.0 / 0.8,
            4.0,
        ]));
        assert!((&numeric - &analytic).abs().max() < 1e-6, "numeric {numeric}");

        let (dt0, dt1, sa, sy) = (0.1, 0.2, 2.0, 0.5);
        let motion = |v: &[f64]| {
            let q: Vec<PoseParams> = (0..3)
                .map(|i| PoseParams::new(v[4 * i], v[4 * i + 1], v[4 * i + 2], v[4 * i + 3]))
                .collect();
            motion_prior([&q[0], &q[1], &q[2]], dt0, dt1, sa, sy)
                .0
                .as_slice()
                .to_vec()
        };
        // Yaws straddle ±π so the wrap is exercised.
        let x0 = [0.0, 1.6, 10.0, 3.1, 0.1, 1.6, 10.9, -3.13, 0.3, 1.61, 12.8, -3.05];
        let numeric = numeric_jacobian(&motion, &x0, 1e-6);
        let q: Vec<PoseParams> = (0..3)
            .map(|i| PoseParams::from_column_slice(&x0[4 * i..4 * i + 4]))
            .collect();
        let (_, coeffs) = motion_prior([&q[0], &q[1], &q[2]], dt0, dt1, sa, sy);
        let mut analytic = DMatrix::zeros(4, 12);
        for (i, c) in coeffs.iter().enumerate() {
            for r in 0..4 {
                analytic[(r, 4 * i + r)] = c / if r < 3 { sa } else { sy };
            }
        }
        let err = (&numeric - &analytic).abs().max();
        assert!(
            err < 1e-4 * numeric.abs().max(),
            "motion Jacobian error {err:.3e}\nnumeric {numeric}\nanalytic {analytic}"
        );
    }

    #[test]
    fn lateral_velocity_jacobians_match_central_differences_plain_and_rotated() {
        for yaw in [0.0, 2.4] {
            let eval = |v: &[f64]| {
                let prev = PoseParams::new(v[0], v[1], v[2], 0.3);
                let this = PoseParams::new(1.0, 1.6, 11.0, v[3]);
                let next = PoseParams::new(v[4], v[5], v[6], 0.1);
                vec![lateral_velocity(&prev, &this, &next, 0.2, 0.5).0]
            };
            let x0 = [0.2, 1.6, 10.0, yaw, 1.9, 1.62, 12.1];
            let numeric = numeric_jacobian(&eval, &x0, 1e-6);
            let prev = PoseParams::new(x0[0], x0[1], x0[2], 0.3);
            let this = PoseParams::new(1.0, 1.6, 11.0, yaw);
            let next = PoseParams::new(x0[4], x0[5], x0[6], 0.1);
            let (_, dp, dy, dn) = lateral_velocity(&prev, &this, &next, 0.2, 0.5);
            let analytic = [dp.x, dp.y, dp.z, dy, dn.x, dn.y, dn.z];
            for (i, a) in analytic.iter().enumerate() {
                assert!(
                    (numeric[(0, i)] - a).abs() < 1e-6,
                    "yaw {yaw}: d{i} numeric {} analytic {a}",
                    numeric[(0, i)]
                );
            }
        }
    }
}
