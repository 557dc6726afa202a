//! The pinhole camera of a rectified KITTI image.
//!
//! KITTI gives each camera a 3×4 projection matrix `P = K [I | t]` that maps a point in the rectified *reference*
//! camera frame (the frame of the labels, camera 0) straight to pixels; `t` is the small offset from the reference
//! camera to this one (≈ 6 cm along x for the left colour camera, P2). [`PinholeCamera`] keeps `K` and `t` apart
//! so that points can be projected, pixels unprojected, and the image resized or flipped consistently.
//!
//! ```text
//!         z (forward)
//!        ╱
//!       ●──── x (right)        pixel u = fx · x_c / z_c + cx,   x_c = x + t.x
//!       │                      pixel v = fy · y_c / z_c + cy,   y_c = y + t.y,  z_c = z + t.z
//!       y (down)
//! ```
//!
//! Pixel coordinates are continuous with the centre of pixel `(i, j)` at `(i, j)`, so an image `width` pixels wide
//! spans `u ∈ [−0.5, width − 0.5]`.

use nalgebra::{Matrix3, Matrix3x4, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// Minimum depth in front of the camera (metres) for a point to project.
pub const MIN_PROJECTION_DEPTH: f64 = 1e-3;

/// The intrinsics of KITTI's left colour camera (P2 of the tracking benchmark's calibration, e.g. sequence 0000)
/// at its full 1242 × 375 size, pixels: the one definition of the KITTI camera for the synthetic generator, the
/// default camera of uncalibrated images, and the tests.
pub const KITTI_INTRINSICS: Intrinsics = Intrinsics {
    fx: 721.5377,
    fy: 721.5377,
    cx: 609.5593,
    cy: 172.854,
};

/// KITTI's full image width, pixels.
pub const KITTI_WIDTH: u32 = 1242;

/// KITTI's full image height, pixels.
pub const KITTI_HEIGHT: u32 = 375;

/// Focal lengths and principal point, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// The calibration matrix `K`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A rectified pinhole camera: intrinsics, the offset from the reference camera, and the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Calibration.
    pub intrinsics: Intrinsics,
    /// `t` in `P = K [I | t]`: this camera's coordinates are `point_in_reference + offset`, metres.
    pub offset: Vector3<f64>,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl PinholeCamera {
    /// KITTI's left colour camera ([`KITTI_INTRINSICS`], 1242 × 375) without its offset from the reference
    /// camera: the camera of the synthetic generator and of the tests.
    pub fn kitti() -> Self {
        Self::new(KITTI_INTRINSICS, KITTI_WIDTH, KITTI_HEIGHT)
    }

    /// A camera with no offset from the reference frame.
    pub fn new(intrinsics: Intrinsics, width: u32, height: u32) -> Self {
        Self {
            intrinsics,
            offset: Vector3::zeros(),
            width,
            height,
        }
    }

    /// Decomposes a KITTI projection matrix `P = K [I | t]` (for example `P2`).
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when `P` is not of that form: non-positive focal lengths, a non-zero skew or
    /// `P[1][0]`, `P[2][0..3] ≠ (0, 0, 1)`, or non-finite entries.
    pub fn from_projection_matrix(
        p: &Matrix3x4<f64>,
        width: u32,
        height: u32,
    ) -> Result<Self, GeometryError> {
        let invalid = |why: &str| GeometryError::Invalid {
            what: "KITTI projection matrix",
            value: format!("{why}: P = {:?}", p.as_slice()),
        };
        if p.iter().any(|v| !v.is_finite()) {
            return Err(invalid("non-finite entry"));
        }
        let (fx, fy, cx, cy) = (p[(0, 0)], p[(1, 1)], p[(0, 2)], p[(1, 2)]);
        if fx <= 0.0 || fy <= 0.0 {
            return Err(invalid("non-positive focal length"));
        }
        let tol = 1e-6 * fx.max(1.0);
        if p[(0, 1)].abs() > tol || p[(1, 0)].abs() > tol {
            return Err(invalid("skew is not zero"));
        }
        if p[(2, 0)].abs() > 1e-9 || p[(2, 1)].abs() > 1e-9 || (p[(2, 2)] - 1.0).abs() > 1e-9 {
            return Err(invalid("third row is not (0, 0, 1, tz)"));
        }
        let intrinsics = Intrinsics { fx, fy, cx, cy };
        let k_inv = Matrix3::new(1.0 / fx, 0.0, -cx / fx, 0.0, 1.0 / fy, -cy / fy, 0.0, 0.0, 1.0);
        let offset = k_inv * Vector3::new(p[(0, 3)], p[(1, 3)], p[(2, 3)]);
        Ok(Self {
            intrinsics,
            offset,
            width,
            height,
        })
    }

    /// The projection matrix `P = K [I | t]`.
    pub fn projection_matrix(&self) -> Matrix3x4<f64> {
        let k = self.intrinsics.matrix();
        let mut p = Matrix3x4::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&k);
        p.set_column(3, &(k * self.offset));
        p
    }

    /// Projects a point given in the reference camera frame to pixels, or `None` when it is less than
    /// [`MIN_PROJECTION_DEPTH`] in front of this camera.
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        let p = point_in_camera.coords + self.offset;
        if p.z < MIN_PROJECTION_DEPTH {
            return None;
        }
        let k = &self.intrinsics;
        Some(Point2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
    }

    /// Projects without the depth check (the caller guarantees `z > 0`); returns `(u, v, z_in_this_camera)`.
    pub fn project_unchecked(&self, point_in_camera: &Point3<f64>) -> (f64, f64, f64) {
        let p = point_in_camera.coords + self.offset;
        let k = &self.intrinsics;
        (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z)
    }

    /// The point in the reference camera frame that projects to `pixel` at depth `depth` (its z coordinate in the
    /// reference frame). Inverse of [`PinholeCamera::project`].
    pub fn unproject(&self, pixel: &Point2<f64>, depth: f64) -> Point3<f64> {
        let z_c = depth + self.offset.z;
        let k = &self.intrinsics;
        let p_c = Vector3::new((pixel.x - k.cx) / k.fx * z_c, (pixel.y - k.cy) / k.fy * z_c, z_c);
        Point3::from(p_c - self.offset)
    }

    /// The unit viewing ray through `pixel`, in this camera's frame (ignoring the small offset).
    pub fn ray(&self, pixel: &Point2<f64>) -> Vector3<f64> {
        let k = &self.intrinsics;
        Vector3::new((pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy, 1.0).normalize()
    }

    /// Whether a pixel lies inside the image.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= self.width as f64 - 0.5
            && pixel.y <= self.height as f64 - 0.5
    }

    /// The same camera for the image resized by `scale` (new size rounded; intrinsics scaled about the pixel-centre
    /// convention so the same points land on the same image content).
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when `scale` is not positive and finite, or the new image would be empty.
    pub fn scaled(&self, scale: f64) -> Result<Self, GeometryError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(GeometryError::Invalid {
                what: "image scale",
                value: format!("{scale}"),
            });
        }
        let width = (self.width as f64 * scale).round() as u32;
        let height = (self.height as f64 * scale).round() as u32;
        if width == 0 || height == 0 {
            return Err(GeometryError::Invalid {
                what: "image scale",
                value: format!(
                    "{scale} turns {}x{} into {width}x{height}",
                    self.width, self.height
                ),
            });
        }
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let k = &self.intrinsics;
        let intrinsics = Intrinsics {
            fx: k.fx * sx,
            fy: k.fy * sy,
            cx: (k.cx + 0.5) * sx - 0.5,
            cy: (k.cy + 0.5) * sy - 0.5,
        };
        Ok(Self {
            intrinsics,
            offset: self.offset,
            width,
            height,
        })
    }

    /// The camera of the horizontally mirrored image (`u' = width − 1 − u`), for a scene mirrored by `x' = −x`.
    ///
    /// With both mirrored, `flipped.project(mirror(p)) = mirror_pixel(self.project(p))`.
    pub fn flipped_horizontally(&self) -> Self {
        let k = &self.intrinsics;
        let intrinsics = Intrinsics {
            cx: self.width as f64 - 1.0 - k.cx,
            ..*k
        };
        let offset = Vector3::new(-self.offset.x, self.offset.y, self.offset.z);
        Self {
            intrinsics,
            offset,
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    /// P2 of KITTI tracking sequence 0000.
    fn kitti_p2() -> Matrix3x4<f64> {
        Matrix3x4::new(
            7.215377e+02,
            0.0,
            6.095593e+02,
            4.485728e+01,
            0.0,
            7.215377e+02,
            1.728540e+02,
            2.163791e-01,
            0.0,
            0.0,
            1.0,
            2.745884e-03,
        )
    }

    #[test]
    fn kitti_p2_decomposes_into_intrinsics_and_baseline() {
        let cam = PinholeCamera::from_projection_matrix(&kitti_p2(), 1242, 375).unwrap();
        assert_relative_eq!(cam.intrinsics.fx, 721.5377, epsilon = 1e-9);
        // t.x = (p03 − cx·tz) / fx ≈ 0.06 m: the left colour camera sits 6 cm right of camera 0.
        assert_relative_eq!(
            cam.offset.x,
            (44.85728 - 609.5593 * 2.745884e-3) / 721.5377,
            epsilon = 1e-12
        );
        assert_relative_eq!(cam.projection_matrix(), kitti_p2(), epsilon = 1e-9);
    }

    #[test]
    fn projection_matches_the_raw_matrix_product() {
        let p = kitti_p2();
        let cam = PinholeCamera::from_projection_matrix(&p, 1242, 375).unwrap();
        let x = Point3::new(-3.2, 1.6, 18.0);
        let h = p * x.to_homogeneous();
        let expected = Point2::new(h.x / h.z, h.y / h.z);
        assert_relative_eq!(cam.project(&x).unwrap(), expected, epsilon = 1e-9);
    }

    #[test]
    fn malformed_projection_matrix_is_rejected() {
        let mut p = kitti_p2();
        p[(2, 0)] = 0.3;
        assert!(PinholeCamera::from_projection_matrix(&p, 1242, 375).is_err());
        let mut p = kitti_p2();
        p[(0, 0)] = -1.0;
        assert!(PinholeCamera::from_projection_matrix(&p, 1242, 375).is_err());
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let cam = PinholeCamera::from_projection_matrix(&kitti_p2(), 1242, 375).unwrap();
        assert!(cam.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    proptest! {
        #[test]
        fn project_unproject_round_trip(u in 0.0..1242.0f64, v in 0.0..375.0f64, depth in 0.5..120.0f64) {
            let cam = PinholeCamera::from_projection_matrix(&kitti_p2(), 1242, 375).unwrap();
            let pixel = Point2::new(u, v);
            let point = cam.unproject(&pixel, depth);
            prop_assert!((point.z - depth).abs() < 1e-9);
            let back = cam.project(&point).unwrap();
            prop_assert!((back - pixel).norm() < 1e-8, "{back} vs {pixel}");
        }

        #[test]
        fn flipped_camera_projects_the_mirrored_scene_to_the_mirrored_pixel(
            x in -20.0..20.0f64, y in -3.0..3.0f64, z in 1.0..80.0f64
        ) {
            let cam = PinholeCamera::from_projection_matrix(&kitti_p2(), 1242, 375).unwrap();
            let flipped = cam.flipped_horizontally();
            let p = cam.project(&Point3::new(x, y, z)).unwrap();
            let q = flipped.project(&Point3::new(-x, y, z)).unwrap();
            prop_assert!((q.x - (1241.0 - p.x)).abs() < 1e-9 && (q.y - p.y).abs() < 1e-9, "{p} {q}");
        }

        #[test]
        fn scaled_camera_keeps_content_aligned(x in -20.0..20.0f64, y in -3.0..3.0f64, z in 1.0..80.0f64) {
            let cam = PinholeCamera::from_projection_matrix(&kitti_p2(), 1242, 375).unwrap();
            let half = cam.scaled(0.5).unwrap();
            let p = cam.project(&Point3::new(x, y, z)).unwrap();
            let q = half.project(&Point3::new(x, y, z)).unwrap();
            let sx = half.width as f64 / 1242.0;
            let sy = half.height as f64 / 375.0;
            prop_assert!(((p.x + 0.5) * sx - 0.5 - q.x).abs() < 1e-9);
            prop_assert!(((p.y + 0.5) * sy - 0.5 - q.y).abs() < 1e-9);
        }
    }
}
