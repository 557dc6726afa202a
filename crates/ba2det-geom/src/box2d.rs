//! Axis-aligned image boxes.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// An axis-aligned box in pixel coordinates: left, top, right, bottom (`x1 ≤ x2`, `y1 ≤ y2`), the KITTI `bbox`
/// field layout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Box2d {
    /// Left edge, pixels.
    pub x1: f64,
    /// Top edge, pixels.
    pub y1: f64,
    /// Right edge, pixels.
    pub x2: f64,
    /// Bottom edge, pixels.
    pub y2: f64,
}

impl Box2d {
    /// A box from its edges.
    pub fn new(x1: f64, y1: f64, x2: f64, y2: f64) -> Self {
        Self { x1, y1, x2, y2 }
    }

    /// The smallest box holding all `points`, or `None` for an empty iterator.
    pub fn enclosing<'a>(points: impl IntoIterator<Item = &'a Point2<f64>>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?;
        let mut b = Self::new(first.x, first.y, first.x, first.y);
        for p in it {
            b.x1 = b.x1.min(p.x);
            b.y1 = b.y1.min(p.y);
            b.x2 = b.x2.max(p.x);
            b.y2 = b.y2.max(p.y);
        }
        Some(b)
    }

    /// Width, pixels (0 for an inverted box).
    pub fn width(&self) -> f64 {
        (self.x2 - self.x1).max(0.0)
    }

    /// Height, pixels (0 for an inverted box).
    pub fn height(&self) -> f64 {
        (self.y2 - self.y1).max(0.0)
    }

    /// Area, square pixels.
    pub fn area(&self) -> f64 {
        self.width() * self.height()
    }

    /// Centre point.
    pub fn center(&self) -> Point2<f64> {
        Point2::new(0.5 * (self.x1 + self.x2), 0.5 * (self.y1 + self.y2))
    }

    /// Whether `p` lies inside (edges included).
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        p.x >= self.x1 && p.x <= self.x2 && p.y >= self.y1 && p.y <= self.y2
    }

    /// The overlap of two boxes, or `None` when they do not overlap with positive area.
    pub fn intersection(&self, other: &Self) -> Option<Self> {
        let b = Self::new(
            self.x1.max(other.x1),
            self.y1.max(other.y1),
            self.x2.min(other.x2),
            self.y2.min(other.y2),
        );
        (b.x2 > b.x1 && b.y2 > b.y1).then_some(b)
    }

    /// Intersection over union, in `[0, 1]`; 0 when both boxes are empty.
    pub fn iou(&self, other: &Self) -> f64 {
        let inter = self.intersection(other).map_or(0.0, |b| b.area());
        let union = self.area() + other.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            (inter / union).clamp(0.0, 1.0)
        }
    }

    /// IoU with `other` after each edge of `self` within `tolerance_px` of `other`'s edge is moved onto it, and
    /// each farther edge moved `tolerance_px` towards it: edge errors up to the tolerance cost nothing, larger
    /// ones count only beyond it. `tolerance_px = 0` is [`Box2d::iou`]. Used to compare a projected 3D box with
    /// an annotated or detected 2D box, whose edges are a few pixels loose or noisy.
    pub fn iou_with_tolerance(&self, other: &Self, tolerance_px: f64) -> f64 {
        let tolerance = tolerance_px.max(0.0);
        let pull = |own: f64, target: f64| {
            let error = own - target;
            target + error.signum() * (error.abs() - tolerance).max(0.0)
        };
        let moved = Self::new(
            pull(self.x1, other.x1),
            pull(self.y1, other.y1),
            pull(self.x2, other.x2),
            pull(self.y2, other.y2),
        );
        moved.iou(other)
    }

    /// This box clipped to an image of the given size (pixel-centre convention: `[0, width − 1]`), or `None`
    /// when nothing of it is inside.
    pub fn clipped(&self, width: u32, height: u32) -> Option<Self> {
        let b = Self::new(
            self.x1.max(0.0),
            self.y1.max(0.0),
            self.x2.min(width as f64 - 1.0),
            self.y2.min(height as f64 - 1.0),
        );
        (b.x2 > b.x1 && b.y2 > b.y1).then_some(b)
    }

    /// Which edges (left, top, right, bottom) lie within `margin` pixels of the border of a `width` × `height`
    /// image: there the object may be cut off, so the edge only bounds it.
    pub fn edges_at_border(&self, width: f64, height: f64, margin: f64) -> [bool; 4] {
        [
            self.x1 <= margin,
            self.y1 <= margin,
            self.x2 >= width - margin,
            self.y2 >= height - margin,
        ]
    }

    /// Whether any edge lies within `margin` pixels of the image border ([`Self::edges_at_border`]).
    pub fn touches_border(&self, width: f64, height: f64, margin: f64) -> bool {
        self.edges_at_border(width, height, margin).contains(&true)
    }

    /// The box mirrored in an image `width` pixels wide (`u' = width − 1 − u`).
    pub fn flipped_horizontally(&self, width: u32) -> Self {
        let w = width as f64 - 1.0;
        Self::new(w - self.x2, self.y1, w - self.x1, self.y2)
    }

    /// The box scaled about the pixel-centre convention, matching [`crate::PinholeCamera::scaled`].
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        Self::new(
            (self.x1 + 0.5) * sx - 0.5,
            (self.y1 + 0.5) * sy - 0.5,
            (self.x2 + 0.5) * sx - 0.5,
            (self.y2 + 0.5) * sy - 0.5,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn box_strategy() -> impl Strategy<Value = Box2d> {
        (0.0..500.0f64, 0.0..300.0f64, 1.0..200.0f64, 1.0..200.0f64)
            .prop_map(|(x, y, w, h)| Box2d::new(x, y, x + w, y + h))
    }

    #[test]
    fn half_overlapping_boxes_have_iou_one_third() {
        let a = Box2d::new(0.0, 0.0, 2.0, 1.0);
        let b = Box2d::new(1.0, 0.0, 3.0, 1.0);
        assert_relative_eq!(a.iou(&b), 1.0 / 3.0, epsilon = 1e-12);
        assert_eq!(a.iou(&Box2d::new(5.0, 5.0, 6.0, 6.0)), 0.0);
    }

    #[test]
    fn edges_within_the_margin_of_the_image_border_are_flagged_one_by_one() {
        let (w, h, m) = (100.0, 50.0, 3.0);
        assert!(!Box2d::new(10.0, 10.0, 90.0, 40.0).touches_border(w, h, m));
        assert_eq!(
            Box2d::new(2.0, 10.0, 90.0, 48.0).edges_at_border(w, h, m),
            [true, false, false, true]
        );
        assert_eq!(
            Box2d::new(10.0, 3.0, 97.0, 40.0).edges_at_border(w, h, m),
            [false, true, true, false]
        );
        assert!(Box2d::new(10.0, 10.0, 97.5, 40.0).touches_border(w, h, m));
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_bounded_and_one_on_itself(a in box_strategy(), b in box_strategy()) {
            let ab = a.iou(&b);
            prop_assert!((ab - b.iou(&a)).abs() < 1e-12);
            prop_assert!((0.0..=1.0).contains(&ab));
            prop_assert!((a.iou(&a) - 1.0).abs() < 1e-12);
        }

        #[test]
        fn tolerant_iou_is_the_iou_at_zero_grows_with_the_tolerance_and_forgives_small_edge_errors(
            a in box_strategy(),
            b in box_strategy(),
            edges in proptest::array::uniform4(-5.0..5.0f64),
        ) {
            prop_assert!((a.iou_with_tolerance(&b, 0.0) - a.iou(&b)).abs() < 1e-12);
            let mut last = a.iou(&b);
            for tolerance in [1.0, 2.0, 5.0, 10.0, 50.0] {
                let v = a.iou_with_tolerance(&b, tolerance);
                prop_assert!((0.0..=1.0).contains(&v));
                prop_assert!(v >= last - 1e-12, "{v} < {last} at {tolerance} px");
                last = v;
            }
            // Every edge off by less than 5 px: a 5 px tolerance sees the same box.
            let loose = Box2d::new(a.x1 + edges[0], a.y1 + edges[1], a.x2 + 10.0 + edges[2], a.y2 + 10.0 + edges[3]);
            let noisy = Box2d::new(a.x1 + edges[0], a.y1 + edges[1], a.x2 + edges[2], a.y2 + edges[3]);
            if noisy.width() > 0.0 && noisy.height() > 0.0 {
                prop_assert!((noisy.iou_with_tolerance(&a, 5.0) - 1.0).abs() < 1e-12);
            }
            // Edges 10 ± 5 px off: a 5 px tolerance forgives half or more of each error, no tolerance none.
            prop_assert!(loose.iou_with_tolerance(&a, 5.0) > loose.iou(&a));
        }

        #[test]
        fn flip_twice_is_identity(a in box_strategy()) {
            let back = a.flipped_horizontally(1242).flipped_horizontally(1242);
            prop_assert!((back.x1 - a.x1).abs() < 1e-9 && (back.x2 - a.x2).abs() < 1e-9);
        }
    }
}
