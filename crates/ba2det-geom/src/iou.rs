//! Overlap of 3D boxes: exact rotated bird's-eye-view IoU and 3D IoU.
//!
//! Footprints are intersected as convex polygons ([`crate::polygon`]), so any pair of yaws is exact, not
//! approximated by axis-aligned boxes. 3D IoU multiplies the footprint overlap by the vertical overlap, which is
//! exact for boxes that rotate only about the vertical axis (the KITTI convention).

use crate::Box3d;
use crate::polygon::intersection_area;

/// Area of the bird's-eye-view footprint overlap, square metres.
pub fn bev_intersection(a: &Box3d, b: &Box3d) -> f64 {
    intersection_area(&a.bev_polygon(), &b.bev_polygon())
}

/// Rotated bird's-eye-view IoU in `[0, 1]`.
pub fn bev_iou(a: &Box3d, b: &Box3d) -> f64 {
    let inter = bev_intersection(a, b);
    let area_a = a.dimensions.length * a.dimensions.width;
    let area_b = b.dimensions.length * b.dimensions.width;
    ratio(inter, area_a + area_b - inter)
}

/// Volume of the overlap of two boxes, cubic metres.
pub fn intersection_volume(a: &Box3d, b: &Box3d) -> f64 {
    let (a_top, a_bottom) = a.y_range();
    let (b_top, b_bottom) = b.y_range();
    let vertical = (a_bottom.min(b_bottom) - a_top.max(b_top)).max(0.0);
    if vertical == 0.0 {
        return 0.0;
    }
    bev_intersection(a, b) * vertical
}

/// 3D IoU in `[0, 1]`.
pub fn iou_3d(a: &Box3d, b: &Box3d) -> f64 {
    let inter = intersection_volume(a, b);
    ratio(inter, a.dimensions.volume() + b.dimensions.volume() - inter)
}

fn ratio(inter: f64, union: f64) -> f64 {
    if union <= 0.0 || !inter.is_finite() || !union.is_finite() {
        0.0
    } else {
        (inter / union).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dimensions;
    use approx::assert_relative_eq;
    use nalgebra::Point3;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_4};

    fn unit_cube(yaw: f64) -> Box3d {
        Box3d::new(Point3::new(0.0, 0.0, 10.0), Dimensions::new(1.0, 1.0, 1.0), yaw)
    }

    #[test]
    fn unit_squares_rotated_45_degrees_have_bev_iou_one_over_root_two() {
        assert_relative_eq!(
            bev_iou(&unit_cube(0.0), &unit_cube(FRAC_PI_4)),
            FRAC_1_SQRT_2,
            epsilon = 1e-12
        );
        // Same height and base: 3D IoU equals BEV IoU.
        assert_relative_eq!(
            iou_3d(&unit_cube(0.0), &unit_cube(FRAC_PI_4)),
            FRAC_1_SQRT_2,
            epsilon = 1e-12
        );
    }

    #[test]
    fn half_shifted_boxes_have_iou_one_third() {
        let a = unit_cube(0.0);
        let mut b = a;
        b.bottom_center.x += 0.5;
        assert_relative_eq!(bev_iou(&a, &b), 1.0 / 3.0, epsilon = 1e-12);
        let mut c = a;
        c.bottom_center.y -= 0.5; // half a height up
        assert_relative_eq!(bev_iou(&a, &c), 1.0, epsilon = 1e-12);
        assert_relative_eq!(iou_3d(&a, &c), 1.0 / 3.0, epsilon = 1e-12);
    }

    #[test]
    fn a_box_and_its_half_turn_coincide() {
        let b = Box3d::new(Point3::new(3.0, 1.6, 20.0), Dimensions::new(1.5, 1.6, 3.9), 0.4);
        let mut flipped = b;
        flipped.yaw += std::f64::consts::PI;
        assert_relative_eq!(iou_3d(&b, &flipped), 1.0, epsilon = 1e-9);
    }

    fn box_strategy() -> impl Strategy<Value = Box3d> {
        (
            -5.0..5.0f64,
            0.0..2.0f64,
            5.0..15.0f64,
            (0.5..3.0f64, 0.5..3.0f64, 0.5..6.0f64),
            -3.2..3.2f64,
        )
            .prop_map(|(x, y, z, (h, w, l), yaw)| {
                Box3d::new(Point3::new(x, y, z), Dimensions::new(h, w, l), yaw)
            })
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_bounded_and_one_on_itself(a in box_strategy(), b in box_strategy()) {
            let bev = bev_iou(&a, &b);
            let full = iou_3d(&a, &b);
            prop_assert!((bev - bev_iou(&b, &a)).abs() < 1e-9, "{bev} vs {}", bev_iou(&b, &a));
            prop_assert!((full - iou_3d(&b, &a)).abs() < 1e-9);
            prop_assert!((0.0..=1.0).contains(&bev) && (0.0..=1.0).contains(&full));
            prop_assert!((bev_iou(&a, &a) - 1.0).abs() < 1e-9);
            prop_assert!((iou_3d(&a, &a) - 1.0).abs() < 1e-9);
        }

        #[test]
        fn intersection_never_exceeds_the_smaller_box(a in box_strategy(), b in box_strategy()) {
            let v = intersection_volume(&a, &b);
            prop_assert!(v <= a.dimensions.volume().min(b.dimensions.volume()) + 1e-9);
        }
    }
}
