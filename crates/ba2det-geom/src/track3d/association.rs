//! Detection filtering (3D NMS) and track–detection assignment (Hungarian matching on a gated cost).

use crate::Box3d;
use crate::assignment::max_weight_assignment;
use crate::iou::{bev_intersection, iou_3d};
use crate::polygon::{area, convex_hull};

/// Costs are scaled to integers for the Hungarian solver with this factor (1e-6 resolution).
const COST_SCALE: f64 = 1e6;

/// Greedy 3D non-maximum suppression: indices of the kept boxes, highest score first.
///
/// A box is dropped when its 3D IoU with an already kept box exceeds `max_iou`.
pub fn nms_3d(boxes: &[Box3d], scores: &[f64], max_iou: f64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len().min(scores.len())).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept
            .iter()
            .all(|&k| !could_overlap(&boxes[i], &boxes[k]) || iou_3d(&boxes[i], &boxes[k]) <= max_iou)
        {
            kept.push(i);
        }
    }
    kept
}

/// Whether the footprints of two boxes can overlap at all (their circumscribed circles intersect).
pub fn could_overlap(a: &Box3d, b: &Box3d) -> bool {
    let radius = |x: &Box3d| 0.5 * x.dimensions.length.hypot(x.dimensions.width);
    let (ca, cb) = (a.bottom_center, b.bottom_center);
    (ca.x - cb.x).hypot(ca.z - cb.z) <= radius(a) + radius(b)
}

/// Generalised IoU of the bird's-eye-view footprints, in `[−1, 1]`.
pub fn bev_giou(a: &Box3d, b: &Box3d) -> f64 {
    let inter = bev_intersection(a, b);
    let union = a.dimensions.length * a.dimensions.width + b.dimensions.length * b.dimensions.width - inter;
    let mut corners: Vec<_> = a.bev_polygon().to_vec();
    corners.extend_from_slice(&b.bev_polygon());
    let hull = area(&convex_hull(&corners));
    if union <= 0.0 || hull <= 0.0 {
        return -1.0;
    }
    inter / union - (hull - union) / hull
}

/// Minimum-cost assignment of rows to columns where a pair is allowed when its cost is `Some(c)` with
/// `c <= max_cost`. Returns `(row, column)` pairs.
///
/// Solved exactly with the Hungarian algorithm ([`max_weight_assignment`]) on integer weights: an allowed pair
/// weighs `round((max_cost − c) · 1e6) + 1`, a forbidden one 0, so the solver maximises the number of allowed pairs
/// first only through their weights; pairs it assigns with weight 0 are dropped.
pub fn assign(costs: &[Vec<Option<f64>>], columns: usize, max_cost: f64) -> Vec<(usize, usize)> {
    let weight = |r: usize, c: usize| -> i64 {
        match costs[r].get(c).copied().flatten() {
            Some(cost) if cost.is_finite() && cost <= max_cost => {
                ((max_cost - cost) * COST_SCALE).round() as i64 + 1
            }
            _ => 0,
        }
    };
    max_weight_assignment(costs.len(), columns, weight)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dimensions;
    use nalgebra::Point3;

    fn car(x: f64, z: f64) -> Box3d {
        Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), 0.0)
    }

    #[test]
    fn assignment_minimises_total_cost_and_respects_the_gate() {
        // Greedy would take (0, 0) at 0.1 and leave row 1 with only the gated pair.
        let costs = vec![
            vec![Some(0.1), Some(0.2)],
            vec![Some(0.15), Some(0.95)],
            vec![None, None],
        ];
        let pairs = assign(&costs, 2, 0.9);
        assert_eq!(pairs.len(), 2, "{pairs:?}");
        assert!(pairs.contains(&(0, 1)) && pairs.contains(&(1, 0)), "{pairs:?}");
        let gated = assign(&[vec![Some(0.95)]], 1, 0.9);
        assert!(gated.is_empty(), "{gated:?}");
    }

    #[test]
    fn nms_drops_the_lower_scored_duplicate() {
        let boxes = [car(0.0, 10.0), car(0.2, 10.0), car(5.0, 10.0)];
        let kept = nms_3d(&boxes, &[0.6, 0.9, 0.7], 0.25);
        assert_eq!(kept, vec![1, 2]);
    }

    #[test]
    fn bev_giou_is_one_for_identical_and_negative_for_distant_boxes() {
        let a = car(0.0, 10.0);
        assert!((bev_giou(&a, &a) - 1.0).abs() < 1e-9);
        let far = bev_giou(&a, &car(10.0, 10.0));
        // Hull (10 + 3.9) × 1.6 = 22.24 m², union 12.48 m²: GIoU = −9.76 / 22.24.
        assert!((far + 9.76 / 22.24).abs() < 1e-9, "GIoU {far}");
    }
}
