//! The pairwise measures of a prediction against a GT: LET longitudinal tolerance and affinity, range alignment and
//! heading accuracy.

use ba2det_geom::Box3d;
use ba2det_geom::pose::angle_distance;

use super::config::LetConfig;

impl LetConfig {
    /// The longitudinal tolerance for a GT centre at `range` metres.
    pub fn tolerance(&self, range: f64) -> f64 {
        (self.longitudinal_tolerance_fraction * range).max(self.min_longitudinal_tolerance_m)
    }

    /// Longitudinal affinity of a prediction centre against a GT centre (both relative to the camera).
    pub fn longitudinal_affinity(
        &self,
        pred_center: &nalgebra::Point3<f64>,
        gt_center: &nalgebra::Point3<f64>,
    ) -> f64 {
        let g = gt_center.coords;
        let gt_range = g.norm().max(1e-6);
        let along = pred_center.coords.dot(&g) / gt_range;
        let error = (along - gt_range).abs() / self.tolerance(gt_range);
        (1.0 - error).clamp(0.0, 1.0)
    }
}

/// The prediction slid along its line of sight to the point closest to the GT centre (Waymo
/// `TYPE_RANGE_ALIGNED`).
pub fn range_aligned(pred: &Box3d, gt: &Box3d) -> Box3d {
    let p = pred.center().coords;
    let multiplier = p.dot(&gt.center().coords) / p.norm_squared().max(1e-6);
    Box3d::from_center(nalgebra::Point3::from(p * multiplier), pred.dimensions, pred.yaw)
}

/// Heading accuracy `1 − |wrap(Δyaw)| / π`, in `[0, 1]`.
pub fn heading_accuracy(pred_yaw: f64, gt_yaw: f64) -> f64 {
    (1.0 - angle_distance(pred_yaw, gt_yaw) / std::f64::consts::PI).clamp(0.0, 1.0)
}
