//! 3D boxes in the KITTI camera convention.
//!
//! ```text
//!   camera frame: x right, y down, z forward          box (top view, yaw = 0)
//!
//!            4 ──────── 0                              z
//!           ╱│         ╱│   top: y = bottom − h        ▲   3 ────── 0
//!          5 ──────── 1 │                              │   │    ● ──┼─▶ heading (x)
//!          │ 7 ───────│ 3   bottom: y = bottom         │   2 ────── 1
//!          │╱         │╱                               └──────────▶ x
//!          6 ──────── 2        length l along x, width w along z, height h up (−y)
//! ```
//!
//! The location is the centre of the bottom face; `yaw` (`ry`) rotates the box about the camera y axis, with yaw 0
//! pointing the heading along +x. The observation angle `alpha = ry − atan2(x, z)` is what a monocular network
//! can see. Corner order is the KITTI devkit's.

use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::{CameraFromCamera, rotation_about_y, wrap_angle};
use crate::{Box2d, PinholeCamera};

/// Box size in metres, KITTI field order (height, width, length).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dimensions {
    /// Extent along the box's y axis (vertical), metres.
    pub height: f64,
    /// Extent along the box's z axis (sideways), metres.
    pub width: f64,
    /// Extent along the box's x axis (heading), metres.
    pub length: f64,
}

impl Dimensions {
    /// Dimensions from height, width, length.
    pub fn new(height: f64, width: f64, length: f64) -> Self {
        Self {
            height,
            width,
            length,
        }
    }

    /// Volume, cubic metres.
    pub fn volume(&self) -> f64 {
        self.height * self.width * self.length
    }
}

/// The upper part of a vehicle's silhouette ([`Box3d::outline_points`]): where its body ends and how its cabin
/// (the glasshouse) sits on it. The default is the box: the body reaches the top, and the roof is as long and as
/// wide as the box.
///
/// The synthetic renderer's cars ([`Cabin::RENDERED_CAR`]): the body goes up to 55 % of the height, 2 cm inside
/// the box's sides (the tyres reach them), and the roof ends a third of the length in from either end, 9 cm
/// inside the sides. (The renderer's roof ends 37–40 % behind the front and 23–25 % before the rear; a static
/// box's heading is known only modulo π, and an asymmetric roof would put a box turned the other way 0.15 × its
/// length too near or too far.) Real cars are of this kind too (roofs about half their length).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Cabin {
    /// Height of the body's top (the belt line), fraction of the box's height.
    pub belt: f64,
    /// How far the roof's front end lies behind the box's front, fraction of the length.
    pub front: f64,
    /// How far the roof's rear end lies in front of the box's rear, fraction of the length.
    pub rear: f64,
    /// How far the body's sides lie inside the box's, metres.
    pub body_side_inset_m: f64,
    /// How far the roof's sides lie inside the box's, metres.
    pub roof_side_inset_m: f64,
}

impl Default for Cabin {
    /// The box.
    fn default() -> Self {
        Self {
            belt: 1.0,
            front: 0.0,
            rear: 0.0,
            body_side_inset_m: 0.0,
            roof_side_inset_m: 0.0,
        }
    }
}

impl Cabin {
    /// The synthetic renderer's cars (see the type's docs).
    pub const RENDERED_CAR: Cabin = Cabin {
        belt: 0.55,
        front: 0.33,
        rear: 0.33,
        body_side_inset_m: 0.02,
        roof_side_inset_m: 0.09,
    };

    /// Whether this is the box itself (the default).
    pub fn is_box(&self) -> bool {
        self.belt >= 1.0
            && self.front <= 0.0
            && self.rear <= 0.0
            && self.body_side_inset_m <= 0.0
            && self.roof_side_inset_m <= 0.0
    }
}

/// A 3D box in a camera frame (KITTI label convention, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Box3d {
    /// Centre of the bottom face, in the camera frame, metres.
    pub bottom_center: Point3<f64>,
    /// Size.
    pub dimensions: Dimensions,
    /// Rotation about the camera y axis, radians (`ry`).
    pub yaw: f64,
}

impl Box3d {
    /// The 12 edges as pairs of indices into [`Box3d::corners`]: bottom face, top face, then the verticals.
    pub const EDGES: [(usize, usize); 12] = [
        (0, 1),
        (1, 2),
        (2, 3),
        (3, 0),
        (4, 5),
        (5, 6),
        (6, 7),
        (7, 4),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];

    /// A box from its bottom centre, size and yaw.
    pub fn new(bottom_center: Point3<f64>, dimensions: Dimensions, yaw: f64) -> Self {
        Self {
            bottom_center,
            dimensions,
            yaw,
        }
    }

    /// A box from its geometric centre (the middle of the box, half a height above the bottom).
    pub fn from_center(center: Point3<f64>, dimensions: Dimensions, yaw: f64) -> Self {
        let bottom_center = center + Vector3::new(0.0, 0.5 * dimensions.height, 0.0);
        Self {
            bottom_center,
            dimensions,
            yaw,
        }
    }

    /// The geometric centre.
    pub fn center(&self) -> Point3<f64> {
        self.bottom_center - Vector3::new(0.0, 0.5 * self.dimensions.height, 0.0)
    }

    /// The observation angle `alpha = ry − atan2(x, z)`, wrapped to `(−π, π]`.
    pub fn alpha(&self) -> f64 {
        alpha_from_yaw(self.yaw, &self.bottom_center)
    }

    /// The heading direction (the box's x axis) in the camera frame.
    pub fn heading(&self) -> Vector3<f64> {
        Vector3::new(self.yaw.cos(), 0.0, -self.yaw.sin())
    }

    /// The 8 corners in the camera frame, KITTI devkit order (0–3 bottom, 4–7 top).
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let Dimensions {
            height: h,
            width: w,
            length: l,
        } = self.dimensions;
        let xs = [l, l, -l, -l, l, l, -l, -l].map(|v| 0.5 * v);
        let ys = [0.0, 0.0, 0.0, 0.0, -h, -h, -h, -h];
        let zs = [w, -w, -w, w, w, -w, -w, w].map(|v| 0.5 * v);
        let r = rotation_about_y(self.yaw);
        std::array::from_fn(|i| self.bottom_center + r * Vector3::new(xs[i], ys[i], zs[i]))
    }

    /// The bird's-eye-view footprint as `(x, z)` points, counter-clockwise in the x–z plane.
    pub fn bev_polygon(&self) -> [Point2<f64>; 4] {
        let c = self.corners();
        // Bottom corners 0..4; in (x, z) with the y-down camera frame these run clockwise, so reverse.
        [3, 2, 1, 0].map(|i| Point2::new(c[i].x, c[i].z))
    }

    /// Vertical extent `(top_y, bottom_y)` with `top_y < bottom_y` (y points down).
    pub fn y_range(&self) -> (f64, f64) {
        (
            self.bottom_center.y - self.dimensions.height,
            self.bottom_center.y,
        )
    }

    /// Whether a point (camera frame) is inside the box, with `margin` metres of slack on every side.
    pub fn contains(&self, point: &Point3<f64>, margin: f64) -> bool {
        let local = rotation_about_y(self.yaw).inverse() * (point - self.bottom_center);
        let Dimensions {
            height,
            width,
            length,
        } = self.dimensions;
        local.x.abs() <= 0.5 * length + margin
            && local.z.abs() <= 0.5 * width + margin
            && local.y <= margin
            && local.y >= -height - margin
    }

    /// The points that bound a vehicle's silhouette, camera frame: the 4 tyre contacts on the road, set in from
    /// the front and the back by `wheel_inset` × the length, on the box's sides; the 4 bottom corners of the body,
    /// raised by `clearance_m` (the body ends above the road); the body's 4 top corners at the belt line; and the
    /// 4 corners of the roof ([`Cabin`]). Seen end-on, the lowest point of a car in the image is where its front
    /// or rear tyres touch the road, not the corner of its box; a 2D box's bottom edge is there. `(0, 0)` and the
    /// default cabin give the 8 corners of the box (the tyre points coincide with the bottom ones, the belt's with
    /// the roof's).
    pub fn outline_points(&self, clearance_m: f64, wheel_inset: f64, cabin: &Cabin) -> [Point3<f64>; 16] {
        let Dimensions {
            height: h,
            width: w,
            length: l,
        } = self.dimensions;
        let clearance = clearance_m.clamp(0.0, 0.5 * h);
        let wheel = 0.5 * l - wheel_inset.clamp(0.0, 0.5) * l;
        let belt = cabin.belt.clamp(0.0, 1.0).max(clearance / h.max(1e-9)) * h;
        let body = (0.5 * w - cabin.body_side_inset_m).max(0.0);
        let roof_side = (0.5 * w - cabin.roof_side_inset_m).max(0.0);
        // The roof's ends: the front (+x) one set back by `front`, the rear one by `rear`; insets that overlap are
        // cut back equally (a roof of no length, never one turned inside out).
        let (front, rear) = (cabin.front.clamp(0.0, 1.0), cabin.rear.clamp(0.0, 1.0));
        let spare = (1.0 - front - rear).min(0.0) * 0.5;
        let roof = [0.5 * l - (front + spare) * l, -(0.5 * l - (rear + spare) * l)];
        let r = rotation_about_y(self.yaw);
        let local = |x: f64, y: f64, z: f64| self.bottom_center + r * Vector3::new(x, y, z);
        let ends = [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)];
        std::array::from_fn(|i| {
            let (sx, sz) = ends[i % 4];
            match i / 4 {
                0 => local(sx * wheel, 0.0, 0.5 * sz * w),
                1 => local(0.5 * sx * l, -clearance, sz * body),
                2 => local(0.5 * sx * l, -belt, sz * body),
                _ => local(if sx > 0.0 { roof[0] } else { roof[1] }, -h, sz * roof_side),
            }
        })
    }

    /// [`Self::project_to_image`] of the vehicle outline ([`Self::outline_points`]); the plain box when the
    /// outline is `(0, 0)` with the default cabin, or reaches behind the near plane (a camera that close sees a
    /// truncated object).
    pub fn project_outline_to_image(
        &self,
        camera: &PinholeCamera,
        clearance_m: f64,
        wheel_inset: f64,
        cabin: &Cabin,
    ) -> Option<Box2d> {
        if clearance_m <= 0.0 && wheel_inset <= 0.0 && cabin.is_box() {
            return self.project_to_image(camera);
        }
        let near = crate::camera::MIN_PROJECTION_DEPTH * 10.0 - camera.offset.z;
        let points = self.outline_points(clearance_m, wheel_inset, cabin);
        if points.iter().any(|p| p.z < near) {
            return self.project_to_image(camera);
        }
        let pixels: Option<Vec<Point2<f64>>> = points.iter().map(|p| camera.project(p)).collect();
        Box2d::enclosing(pixels?.iter())?.clipped(camera.width, camera.height)
    }

    /// Projects the box into an image: the 2D box around the projected corners, clipped to the image.
    ///
    /// Corners behind the camera are handled by clipping the box's edges at the near plane, so boxes that the
    /// camera is partly inside still give the right 2D extent. `None` when nothing of the box is in front of the
    /// camera or inside the image.
    pub fn project_to_image(&self, camera: &PinholeCamera) -> Option<Box2d> {
        let pixels = self.projected_outline(camera);
        Box2d::enclosing(pixels.iter())?.clipped(camera.width, camera.height)
    }

    /// Pixels of the corners in front of the near plane plus the points where the box's 12 edges cross it.
    pub fn projected_outline(&self, camera: &PinholeCamera) -> Vec<Point2<f64>> {
        let near = crate::camera::MIN_PROJECTION_DEPTH * 10.0 - camera.offset.z;
        let corners = self.corners();
        let mut pixels: Vec<Point2<f64>> = corners
            .iter()
            .filter_map(|c| (c.z >= near).then(|| camera.project(c)).flatten())
            .collect();
        for (a, b) in Self::EDGES {
            let (pa, pb) = (corners[a], corners[b]);
            if (pa.z - near) * (pb.z - near) < 0.0 {
                let t = (near - pa.z) / (pb.z - pa.z);
                let crossing = pa + (pb - pa) * t;
                if let Some(p) = camera.project(&crossing) {
                    pixels.push(p);
                }
            }
        }
        pixels
    }

    /// The same physical box seen from another camera: `other_from_this` maps this camera frame to the other.
    ///
    /// The yaw is recomputed from the transformed heading projected onto the x–z plane, which is exact for
    /// rotations about y and a close approximation for the small pitch and roll of driving videos.
    pub fn transformed(&self, other_from_this: &CameraFromCamera) -> Self {
        let bottom_center = other_from_this.transform_point(&self.bottom_center);
        let heading = other_from_this.transform_vector(&self.heading());
        let yaw = (-heading.z).atan2(heading.x);
        Self {
            bottom_center,
            dimensions: self.dimensions,
            yaw,
        }
    }

    /// The box mirrored by `x' = −x` (for horizontal-flip augmentation): yaw becomes `π − yaw`.
    pub fn flipped_horizontally(&self) -> Self {
        let c = self.bottom_center;
        Self {
            bottom_center: Point3::new(-c.x, c.y, c.z),
            dimensions: self.dimensions,
            yaw: wrap_angle(std::f64::consts::PI - self.yaw),
        }
    }
}

/// `alpha = ry − atan2(x, z)` for a box at `location`, wrapped to `(−π, π]`.
pub fn alpha_from_yaw(yaw: f64, location: &Point3<f64>) -> f64 {
    wrap_angle(yaw - location.x.atan2(location.z))
}

/// `ry = alpha + atan2(x, z)` for a box at `location`, wrapped to `(−π, π]`.
pub fn yaw_from_alpha(alpha: f64, location: &Point3<f64>) -> f64 {
    wrap_angle(alpha + location.x.atan2(location.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::CameraFromCamera;
    use approx::assert_relative_eq;
    use nalgebra::Matrix3x4;
    use proptest::prelude::*;

    #[test]
    fn the_vehicle_outline_is_the_box_at_zero_and_ends_at_the_tyres_otherwise() {
        let b = car();
        let box_points = b.corners();
        let plain = b.outline_points(0.0, 0.0, &Cabin::default());
        for p in plain {
            assert!(
                box_points.iter().any(|c| (c - p).norm() < 1e-12),
                "{p:?} is no corner"
            );
        }
        let outline = b.outline_points(0.17, 0.19, &Cabin::default());
        let local = |p: &Point3<f64>| rotation_about_y(b.yaw).inverse() * (p - b.bottom_center);
        let (h, l) = (b.dimensions.height, b.dimensions.length);
        // Tyre contacts on the road, set in; raised body corners at the ends; the top as the box's.
        for p in &outline[..4] {
            let q = local(p);
            assert_relative_eq!(q.y, 0.0, epsilon = 1e-12);
            assert_relative_eq!(q.x.abs(), 0.5 * l - 0.19 * l, epsilon = 1e-12);
        }
        for p in &outline[4..8] {
            let q = local(p);
            assert_relative_eq!(q.y, -0.17, epsilon = 1e-12);
            assert_relative_eq!(q.x.abs(), 0.5 * l, epsilon = 1e-12);
        }
        for p in &outline[8..] {
            assert_relative_eq!(local(p).y, -h, epsilon = 1e-12);
        }
        // Seen end-on (this car stands along the optical axis), the outline's 2D box ends higher than the box's
        // and keeps its top and sides.
        let camera = PinholeCamera::kitti();
        let a = b.project_to_image(&camera).unwrap();
        let o = b
            .project_outline_to_image(&camera, 0.17, 0.19, &Cabin::default())
            .unwrap();
        assert!(o.y2 < a.y2 - 0.3, "outline bottom {} vs box {}", o.y2, a.y2);
        assert_relative_eq!(o.y1, a.y1, epsilon = 1e-9);
        assert_eq!(
            b.project_outline_to_image(&camera, 0.0, 0.0, &Cabin::default()),
            Some(a)
        );
    }

    #[test]
    fn the_cabin_sets_the_roof_back_and_in_and_the_body_ends_at_the_belt() {
        let b = car();
        let cabin = Cabin::RENDERED_CAR;
        let outline = b.outline_points(0.17, 0.19, &cabin);
        let local = |p: &Point3<f64>| rotation_about_y(b.yaw).inverse() * (p - b.bottom_center);
        let Dimensions {
            height: h,
            width: w,
            length: l,
        } = b.dimensions;
        // Tyres on the box's sides; the body 2 cm inside them, up to the belt; the roof set back and in.
        for p in &outline[..4] {
            assert_relative_eq!(local(p).z.abs(), 0.5 * w, epsilon = 1e-12);
        }
        for p in &outline[4..12] {
            assert_relative_eq!(local(p).z.abs(), 0.5 * w - 0.02, epsilon = 1e-12);
            assert_relative_eq!(local(p).x.abs(), 0.5 * l, epsilon = 1e-12);
        }
        for p in &outline[8..12] {
            assert_relative_eq!(local(p).y, -0.55 * h, epsilon = 1e-12);
        }
        let roof: Vec<Vector3<f64>> = outline[12..].iter().map(local).collect();
        for q in &roof {
            assert_relative_eq!(q.y, -h, epsilon = 1e-12);
            assert_relative_eq!(q.z.abs(), 0.5 * w - 0.09, epsilon = 1e-12);
        }
        let front = roof.iter().map(|q| q.x).fold(f64::NEG_INFINITY, f64::max);
        let rear = roof.iter().map(|q| q.x).fold(f64::INFINITY, f64::min);
        assert_relative_eq!(front, 0.5 * l - 0.33 * l, epsilon = 1e-12);
        assert_relative_eq!(rear, -0.5 * l + 0.33 * l, epsilon = 1e-12);
        // Seen from behind and above (the camera is higher than the car), the far end of the roof is the top of
        // the image: a shorter roof ends lower; the bottom is the tyres', as without the cabin.
        let camera = PinholeCamera::kitti();
        let ahead = Box3d::new(
            Point3::new(0.5, 1.65, 12.0),
            Dimensions::new(1.45, 1.7, 4.2),
            -std::f64::consts::FRAC_PI_2,
        );
        let a = ahead
            .project_outline_to_image(&camera, 0.17, 0.19, &Cabin::default())
            .unwrap();
        let c = ahead
            .project_outline_to_image(&camera, 0.17, 0.19, &cabin)
            .unwrap();
        assert!(c.y1 > a.y1 + 0.5, "roof top {} vs box top {}", c.y1, a.y1);
        assert_relative_eq!(c.y2, a.y2, epsilon = 1e-9);
        // The body's 2 cm inset shows at 12 m as up to 1.5 px at the sides.
        assert!(c.x1 >= a.x1 && c.x1 < a.x1 + 2.0, "{} vs {}", c.x1, a.x1);
        assert!(c.x2 <= a.x2 && c.x2 > a.x2 - 2.0, "{} vs {}", c.x2, a.x2);
        // Roof insets that overlap leave a roof of no length, never one turned inside out.
        let squeezed = Cabin {
            front: 0.7,
            rear: 0.6,
            ..cabin
        };
        let xs: Vec<f64> = b.outline_points(0.17, 0.19, &squeezed)[12..]
            .iter()
            .map(|p| local(p).x)
            .collect();
        assert!(xs.iter().all(|x| (x - xs[0]).abs() < 1e-9), "{xs:?}");
        assert!(Cabin::default().is_box() && !cabin.is_box());
    }

    fn car() -> Box3d {
        Box3d::new(
            Point3::new(-0.65, 1.71, 46.70),
            Dimensions::new(1.65, 1.67, 3.64),
            -1.59,
        )
    }

    #[test]
    fn alpha_matches_a_real_kitti_label_line() {
        // "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59" (KITTI object)
        assert!((car().alpha() - -1.58).abs() < 0.01, "alpha = {}", car().alpha());
        assert_relative_eq!(
            yaw_from_alpha(car().alpha(), &car().bottom_center),
            -1.59,
            epsilon = 1e-12
        );
    }

    #[test]
    fn projection_matches_the_label_bbox() {
        // P2 of KITTI object 000000-style calibration; the label bbox above was made with the real one, so allow
        // a few pixels.
        let p2 = Matrix3x4::new(
            721.5377,
            0.0,
            609.5593,
            44.85728,
            0.0,
            721.5377,
            172.854,
            0.2163791,
            0.0,
            0.0,
            1.0,
            0.002745884,
        );
        let cam = PinholeCamera::from_projection_matrix(&p2, 1242, 375).unwrap();
        let b = car().project_to_image(&cam).unwrap();
        let expected = Box2d::new(587.01, 173.33, 614.12, 200.12);
        assert!(b.iou(&expected) > 0.85, "projected {b:?}, label {expected:?}");
    }

    #[test]
    fn corners_follow_the_devkit_layout() {
        let b = Box3d::new(Point3::new(0.0, 0.0, 10.0), Dimensions::new(1.5, 2.0, 4.0), 0.0);
        let c = b.corners();
        assert_relative_eq!(c[0], Point3::new(2.0, 0.0, 11.0), epsilon = 1e-12);
        assert_relative_eq!(c[6], Point3::new(-2.0, -1.5, 9.0), epsilon = 1e-12);
        assert_relative_eq!(b.center(), Point3::new(0.0, -0.75, 10.0), epsilon = 1e-12);
        assert!(crate::polygon::signed_area(&b.bev_polygon()) > 0.0);
    }

    #[test]
    fn a_box_around_the_camera_still_projects_to_the_whole_image() {
        let cam = PinholeCamera::new(
            crate::Intrinsics {
                fx: 700.0,
                fy: 700.0,
                cx: 620.0,
                cy: 187.0,
            },
            1242,
            375,
        );
        let b = Box3d::new(Point3::new(0.0, 1.0, 0.5), Dimensions::new(3.0, 3.0, 5.0), 0.0);
        let p = b.project_to_image(&cam).unwrap();
        assert_relative_eq!(p.x1, 0.0);
        assert_relative_eq!(p.x2, 1241.0);
    }

    proptest! {
        #[test]
        fn transform_round_trip_keeps_the_box(
            yaw in -3.1..3.1f64, x in -20.0..20.0f64, z in 2.0..60.0f64, turn in -1.0..1.0f64, tx in -5.0..5.0f64
        ) {
            let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), yaw);
            let other_from_this = CameraFromCamera::from_parts(rotation_about_y(turn), Vector3::new(tx, 0.0, -3.0));
            let back = b.transformed(&other_from_this).transformed(&other_from_this.inverse());
            prop_assert!((back.bottom_center - b.bottom_center).norm() < 1e-9);
            prop_assert!(crate::pose::angle_distance(back.yaw, b.yaw) < 1e-9);
            // Corners move rigidly with the transform.
            let moved = b.transformed(&other_from_this);
            for (c, m) in b.corners().iter().zip(moved.corners().iter()) {
                prop_assert!((other_from_this.transform_point(c) - m).norm() < 1e-9);
            }
        }

        #[test]
        fn flip_mirrors_every_corner(yaw in -3.1..3.1f64, x in -20.0..20.0f64, z in 2.0..60.0f64) {
            let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), yaw);
            let f = b.flipped_horizontally();
            let mirrored: Vec<Point3<f64>> = b.corners().iter().map(|c| Point3::new(-c.x, c.y, c.z)).collect();
            for c in f.corners() {
                let nearest = mirrored.iter().map(|m| (m - c).norm()).fold(f64::INFINITY, f64::min);
                prop_assert!(nearest < 1e-9);
            }
        }

        #[test]
        fn alpha_and_yaw_convert_both_ways(yaw in -3.1..3.1f64, x in -20.0..20.0f64, z in 0.5..60.0f64) {
            let loc = Point3::new(x, 1.6, z);
            let back = yaw_from_alpha(alpha_from_yaw(yaw, &loc), &loc);
            prop_assert!(crate::pose::angle_distance(back, yaw) < 1e-9);
        }
    }
}
