//! Rigid transforms between named frames.
//!
//! A transform that maps coordinates in frame `A` to coordinates in frame `B` is a [`Pose<B, A>`] and is named
//! `b_from_a`: `camera_from_world.transform_point(&point_in_world)` gives `point_in_camera`. The frame markers
//! make composition type-checked: `Pose<C, B> * Pose<B, A> = Pose<C, A>`.
//!
//! Frames used across ba2det (all right-handed, metres):
//! - [`Camera`]: the rectified KITTI reference camera of one frame: x right, y down, z forward (the optical axis).
//!   KITTI labels live in this frame.
//! - [`World`]: the frame a sequence is reconstructed in; for KITTI odometry-style poses it is the [`Camera`]
//!   frame of the first image, so y points down (gravity) as well.
//! - [`Object`]: a frame attached to one 3D box: origin at the bottom centre, x along the length (heading), y down,
//!   z along the width — the KITTI box convention at yaw 0.

use std::fmt;
use std::marker::PhantomData;
use std::ops::Mul;

use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// Marker for the world frame of a sequence (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct World;
/// Marker for the rectified reference camera frame of one image (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Camera;
/// Marker for a frame attached to an object (origin at its bottom centre, x along its heading, y down).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Object;

/// A rigid transform mapping coordinates in frame `From` to coordinates in frame `To`.
///
/// Serialised as a row-major 3×4 matrix `[R | t]` (12 numbers), the KITTI poses-file layout.
pub struct Pose<To, From> {
    iso: Isometry3<f64>,
    _frames: PhantomData<fn(From) -> To>,
}

/// Maps world coordinates to camera coordinates (the "extrinsics" of an image).
pub type CameraFromWorld = Pose<Camera, World>;
/// Maps camera coordinates to world coordinates (the camera's pose in the world; KITTI `poses.txt` rows).
pub type WorldFromCamera = Pose<World, Camera>;
/// Maps object coordinates to camera coordinates.
pub type CameraFromObject = Pose<Camera, Object>;
/// Maps object coordinates to world coordinates.
pub type WorldFromObject = Pose<World, Object>;
/// Maps the camera of frame *i* to the camera of frame *j* (relative motion between two images).
pub type CameraFromCamera = Pose<Camera, Camera>;

impl<To, From> Pose<To, From> {
    /// The identity transform.
    pub fn identity() -> Self {
        Self::from_isometry(Isometry3::identity())
    }

    /// Wraps an isometry that maps `From` coordinates to `To` coordinates.
    ///
    /// The rotation quaternion is re-normalised: products and inverses of quaternions a rounding error off unit
    /// length, or `from_rotation_matrix` of a slightly non-orthonormal matrix, let the norm drift, and chained
    /// compositions (the SfM's constant-velocity prediction over 1000 frames) compound that drift exponentially
    /// into visibly non-rigid "rotations".
    pub fn from_isometry(iso: Isometry3<f64>) -> Self {
        let mut iso = iso;
        iso.rotation = UnitQuaternion::new_normalize(iso.rotation.into_inner());
        Self {
            iso,
            _frames: PhantomData,
        }
    }

    /// Builds the transform `p_to = rotation · p_from + translation`.
    pub fn from_parts(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self::from_isometry(Isometry3::from_parts(
            Translation3::from(translation),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ))
    }

    /// Builds the transform from a 3×4 matrix `[R | t]`.
    ///
    /// # Errors
    /// [`GeometryError::Degenerate`] when the left 3×3 block is not a rotation (orthonormality or determinant off
    /// by more than 1e-3; it is re-orthonormalised when within that tolerance).
    pub fn from_matrix3x4(m: &Matrix3x4<f64>) -> Result<Self, GeometryError> {
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orthonormal_error = (r.transpose() * r - Matrix3::identity()).abs().max();
        let det = r.determinant();
        if !orthonormal_error.is_finite() || orthonormal_error > 1e-3 || (det - 1.0).abs() > 1e-3 {
            return Err(GeometryError::Degenerate {
                reason: format!(
                    "3x4 pose matrix has no rotation block: |RᵀR − I|max = {orthonormal_error:.3e}, det = {det:.6}"
                ),
            });
        }
        let near = Rotation3::from_matrix_unchecked(r);
        let rotation = if orthonormal_error < 1e-12 {
            near
        } else {
            Rotation3::from_matrix_eps(&r, 1e-15, 100, near)
        };
        let translation = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        Ok(Self::from_parts(rotation, translation))
    }

    /// The transform as a 3×4 matrix `[R | t]`.
    pub fn to_matrix3x4(&self) -> Matrix3x4<f64> {
        let h = self.iso.to_homogeneous();
        h.fixed_view::<3, 4>(0, 0).into_owned()
    }

    /// The transform as a 4×4 homogeneous matrix.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        self.iso.to_homogeneous()
    }

    /// The underlying isometry.
    pub fn isometry(&self) -> &Isometry3<f64> {
        &self.iso
    }

    /// The rotation part.
    pub fn rotation(&self) -> Rotation3<f64> {
        self.iso.rotation.to_rotation_matrix()
    }

    /// The translation part: the origin of `From` expressed in `To`.
    pub fn translation(&self) -> Vector3<f64> {
        self.iso.translation.vector
    }

    /// The inverse transform, mapping `To` back to `From`.
    pub fn inverse(&self) -> Pose<From, To> {
        Pose::from_isometry(self.iso.inverse())
    }

    /// Maps a point given in `From` to `To`.
    pub fn transform_point(&self, point: &Point3<f64>) -> Point3<f64> {
        self.iso.transform_point(point)
    }

    /// Rotates a direction given in `From` into `To` (no translation).
    pub fn transform_vector(&self, vector: &Vector3<f64>) -> Vector3<f64> {
        self.iso.transform_vector(vector)
    }

    /// Left-multiplies by `exp(delta)`, with `delta = [ω; v]` (rotation vector then translation, in `To`).
    ///
    /// This is the perturbation bundle adjustment linearises around.
    pub fn retract(&self, delta: &Vector6<f64>) -> Self {
        let omega = Vector3::new(delta[0], delta[1], delta[2]);
        let v = Vector3::new(delta[3], delta[4], delta[5]);
        let update = Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(omega));
        Self::from_isometry(update * self.iso)
    }

    /// Reinterprets the frames. Use only where two frames coincide by construction (say so at the call site).
    pub fn relabel<To2, From2>(&self) -> Pose<To2, From2> {
        Pose::from_isometry(self.iso)
    }

    /// Linear interpolation of translation and spherical interpolation of rotation, `t` in `[0, 1]`.
    pub fn interpolate(&self, other: &Self, t: f64) -> Self {
        Self::from_isometry(self.iso.lerp_slerp(&other.iso, t))
    }
}

impl<To, From> Clone for Pose<To, From> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<To, From> Copy for Pose<To, From> {}

impl<To, From> PartialEq for Pose<To, From> {
    fn eq(&self, other: &Self) -> bool {
        self.iso == other.iso
    }
}

impl<To, From> fmt::Debug for Pose<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.translation();
        let r = self.iso.rotation.scaled_axis();
        write!(
            f,
            "Pose<{}, {}> {{ t: [{:.4}, {:.4}, {:.4}], rotvec: [{:.5}, {:.5}, {:.5}] }}",
            short_type_name::<To>(),
            short_type_name::<From>(),
            t.x,
            t.y,
            t.z,
            r.x,
            r.y,
            r.z
        )
    }
}

fn short_type_name<T>() -> &'static str {
    let full = std::any::type_name::<T>();
    full.rsplit("::").next().unwrap_or(full)
}

impl<A, B, C> Mul<Pose<B, C>> for Pose<A, B> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry(self.iso * rhs.iso)
    }
}

impl<A, B, C> Mul<&Pose<B, C>> for &Pose<A, B> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: &Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry(self.iso * rhs.iso)
    }
}

impl<To, From> Serialize for Pose<To, From> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let m = self.to_matrix3x4();
        let rows: [f64; 12] = std::array::from_fn(|i| m[(i / 4, i % 4)]);
        rows.serialize(serializer)
    }
}

impl<'de, To, From> Deserialize<'de> for Pose<To, From> {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let rows = <[f64; 12]>::deserialize(deserializer)?;
        let m = Matrix3x4::from_row_slice(&rows);
        Self::from_matrix3x4(&m).map_err(serde::de::Error::custom)
    }
}

/// The rotation about the camera's y axis (down) by `yaw` radians: the KITTI `ry` rotation.
///
/// `R_y(yaw) = [[cos, 0, sin], [0, 1, 0], [−sin, 0, cos]]`; it maps the object's x axis (its heading) to
/// `(cos yaw, 0, −sin yaw)`.
pub fn rotation_about_y(yaw: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), yaw)
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut a = angle.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

/// Wraps an angle to `[−π/2, π/2)`: the representative of a heading known only modulo π.
pub fn wrap_angle_half(angle: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    (angle + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2
}

/// The absolute difference of two angles, wrapped to `[0, π]`.
pub fn angle_distance(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// The absolute difference of two headings known modulo π, in `[0, π/2]`.
pub fn angle_distance_mod_pi(a: f64, b: f64) -> f64 {
    let d = angle_distance(a, b);
    d.min(std::f64::consts::PI - d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn pose_strategy() -> impl Strategy<Value = CameraFromWorld> {
        (
            prop::array::uniform3(-3.0..3.0f64),
            prop::array::uniform3(-50.0..50.0f64),
        )
            .prop_map(|(w, t)| {
                CameraFromWorld::from_parts(Rotation3::from_scaled_axis(Vector3::from(w)), Vector3::from(t))
            })
    }

    proptest! {
        #[test]
        fn inverse_composed_with_pose_is_identity(pose in pose_strategy(), p in prop::array::uniform3(-100.0..100.0f64)) {
            let point_in_world = Point3::from(p);
            let round_trip = (pose.inverse() * pose).transform_point(&point_in_world);
            prop_assert!((round_trip - point_in_world).norm() < 1e-9, "{round_trip} vs {point_in_world}");
        }

        #[test]
        fn matrix3x4_round_trip(pose in pose_strategy()) {
            let back = CameraFromWorld::from_matrix3x4(&pose.to_matrix3x4()).unwrap();
            prop_assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        }

        #[test]
        fn serde_round_trip(pose in pose_strategy()) {
            let json = serde_json::to_string(&pose).unwrap();
            let back: CameraFromWorld = serde_json::from_str(&json).unwrap();
            prop_assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        }

        #[test]
        fn wrapped_angles_stay_in_range(a in -100.0..100.0f64) {
            let w = wrap_angle(a);
            prop_assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI + 1e-12);
            prop_assert!((w - a).rem_euclid(std::f64::consts::TAU).min(std::f64::consts::TAU - (w - a).rem_euclid(std::f64::consts::TAU)) < 1e-9);
            let h = wrap_angle_half(a);
            prop_assert!((-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2).contains(&h));
            prop_assert!(angle_distance_mod_pi(h, a) < 1e-9);
        }
    }

    #[test]
    fn composition_chains_frames() {
        let world_from_camera =
            WorldFromCamera::from_parts(rotation_about_y(0.3), Vector3::new(1.0, 0.0, 5.0));
        let camera_from_object =
            CameraFromObject::from_parts(rotation_about_y(-0.2), Vector3::new(2.0, 1.5, 10.0));
        let world_from_object: WorldFromObject = world_from_camera * camera_from_object;
        let p = Point3::new(0.5, -0.2, 0.1);
        let direct = world_from_object.transform_point(&p);
        let stepwise = world_from_camera.transform_point(&camera_from_object.transform_point(&p));
        assert_relative_eq!(direct, stepwise, epsilon = 1e-12);
    }

    #[test]
    fn rotation_about_y_maps_heading_as_documented() {
        let yaw = 0.7f64;
        let heading = rotation_about_y(yaw) * Vector3::x();
        assert_relative_eq!(heading, Vector3::new(yaw.cos(), 0.0, -yaw.sin()), epsilon = 1e-12);
    }

    #[test]
    fn non_rotation_matrix_is_rejected() {
        let mut m = Matrix3x4::zeros();
        m[(0, 0)] = 2.0;
        m[(1, 1)] = 1.0;
        m[(2, 2)] = 1.0;
        let err = CameraFromWorld::from_matrix3x4(&m).unwrap_err();
        assert!(matches!(err, GeometryError::Degenerate { .. }), "{err}");
    }

    #[test]
    fn retract_with_zero_is_identity_and_small_step_moves() {
        let pose = CameraFromWorld::from_parts(rotation_about_y(0.4), Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(
            pose.retract(&Vector6::zeros()).to_homogeneous(),
            pose.to_homogeneous()
        );
        let moved = pose.retract(&Vector6::new(0.0, 0.0, 0.0, 0.1, 0.0, 0.0));
        assert_relative_eq!(
            moved.translation() - pose.translation(),
            Vector3::new(0.1, 0.0, 0.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn a_thousand_chained_constant_velocity_predictions_stay_rigid() {
        // The SfM predicts frame f as (f−1 from f−2) · (f−1); a quaternion a little off unit length used to grow
        // exponentially along such a chain.
        let off_unit = nalgebra::Quaternion::new(1.0 + 1e-9, 0.01, 0.02, 0.003);
        let mut previous = CameraFromWorld::identity();
        let mut current = CameraFromWorld::from_isometry(Isometry3::from_parts(
            Translation3::new(0.0, 0.0, -1.0),
            UnitQuaternion::new_unchecked(off_unit),
        ));
        for _ in 0..1000 {
            let delta: Pose<crate::pose::Camera, crate::pose::Camera> = current * previous.inverse();
            previous = current;
            current = delta * current;
        }
        let r = current.rotation().into_inner();
        let err = (r * r.transpose() - Matrix3::identity()).amax();
        assert!(
            err < 1e-9,
            "rotation off orthonormal by {err:e} after 1000 predictions"
        );
    }
}
