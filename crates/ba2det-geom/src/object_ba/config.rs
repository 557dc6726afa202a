//! Configuration of the object-centric local bundle adjustment.

use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// A robust loss `ρ(s)` on the squared norm `s = |r|²` of a whitened residual block.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RobustLoss {
    /// Plain least squares, `ρ(s) = s`.
    Trivial,
    /// Huber: quadratic up to `scale` (in standard deviations), linear beyond.
    Huber {
        /// Where the loss turns linear, in units of the residual's standard deviation.
        scale: f64,
    },
    /// Cauchy: `ρ(s) = c² ln(1 + s / c²)`; outliers far beyond `scale` have almost no pull.
    Cauchy {
        /// The scale `c`, in units of the residual's standard deviation.
        scale: f64,
    },
}

impl RobustLoss {
    /// `ρ(s)` for a squared whitened norm `s`.
    pub fn cost(&self, s: f64) -> f64 {
        match *self {
            Self::Trivial => s,
            Self::Huber { scale } => {
                if s <= scale * scale {
                    s
                } else {
                    2.0 * scale * s.sqrt() - scale * scale
                }
            }
            Self::Cauchy { scale } => scale * scale * (s / (scale * scale)).ln_1p(),
        }
    }

    /// `ρ'(s)`: the iteratively-reweighted-least-squares weight of a block with squared norm `s`.
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Self::Trivial => 1.0,
            Self::Huber { scale } => {
                if s <= scale * scale {
                    1.0
                } else {
                    scale / s.sqrt()
                }
            }
            Self::Cauchy { scale } => 1.0 / (1.0 + s / (scale * scale)),
        }
    }

    /// The same loss with its scale multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        match *self {
            Self::Trivial => Self::Trivial,
            Self::Huber { scale } => Self::Huber {
                scale: scale * factor,
            },
            Self::Cauchy { scale } => Self::Cauchy {
                scale: scale * factor,
            },
        }
    }

    fn scale(&self) -> Option<f64> {
        match *self {
            Self::Trivial => None,
            Self::Huber { scale } | Self::Cauchy { scale } => Some(scale),
        }
    }
}

/// Settings of [`crate::object_ba::refine_object_track`].
///
/// The defaults suit cars in 10 Hz driving videos with detector boxes good to about a metre and 10–20°, and
/// keypoints good to about a pixel: the keypoints fix the object's motion relative to the camera up to scale, the
/// box priors fix its absolute placement (and the scale) on average over the track, and the motion prior keeps
/// the trajectory smooth where keypoints are few.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectBaConfig {
    /// Levenberg–Marquardt iterations at most, over all stages. Default 200.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction. Default 1e-9.
    pub relative_cost_tolerance: f64,
    /// Standard deviation of a keypoint, pixels. Default 1.0.
    pub pixel_std: f64,
    /// Robust loss on the reprojection residuals. Default Cauchy with scale 2 (σ units).
    pub reprojection_loss: RobustLoss,
    /// An observation is an inlier when its final reprojection error is below this, pixels. Default 3.0.
    pub inlier_threshold_px: f64,
    /// Points seen in fewer frames are left out. Default 2.
    pub min_observations_per_point: usize,
    /// Standard deviation of a detector box's bottom-centre position, metres. Default 1.0.
    pub box_position_std_m: f64,
    /// Standard deviation of a detector box's yaw (taken modulo π), radians. Default 0.3.
    pub box_yaw_std_rad: f64,
    /// Robust loss on the box priors (a detector has gross errors too). Default Huber with scale 2.
    pub box_prior_loss: RobustLoss,
    /// Motion prior: standard deviation of the object's acceleration in the world frame, m/s². Default 2.0.
    pub acceleration_std: f64,
    /// Motion prior: standard deviation of the yaw acceleration, rad/s². Default 1.0.
    pub yaw_acceleration_std: f64,
    /// Non-holonomic prior: standard deviation of the velocity across the box's heading (sideslip), m/s; `None`
    /// turns it off (for objects that may move sideways). Default 0.5: a car moves along its heading, which also
    /// pins the yaws of a moving object where keypoints seen from one side leave them loose.
    pub lateral_velocity_std_mps: Option<f64>,
    /// Time between consecutive frame indices, seconds. Default 0.1 (10 Hz).
    pub frame_interval_s: f64,
    /// The heading is taken from the direction of motion when the object moved at least this far (ground
    /// plane, first to last frame), metres. Default 2.0.
    pub min_heading_displacement_m: f64,
    /// … and at least this fast on average, m/s. Default 1.0.
    pub min_heading_speed_mps: f64,
}

impl Default for ObjectBaConfig {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            relative_cost_tolerance: 1e-9,
            pixel_std: 1.0,
            reprojection_loss: RobustLoss::Cauchy { scale: 2.0 },
            inlier_threshold_px: 3.0,
            min_observations_per_point: 2,
            box_position_std_m: 1.0,
            box_yaw_std_rad: 0.3,
            box_prior_loss: RobustLoss::Huber { scale: 2.0 },
            acceleration_std: 2.0,
            yaw_acceleration_std: 1.0,
            lateral_velocity_std_mps: Some(0.5),
            frame_interval_s: 0.1,
            min_heading_displacement_m: 2.0,
            min_heading_speed_mps: 1.0,
        }
    }
}

impl ObjectBaConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let positive = [
            ("object BA pixel_std (> 0)", self.pixel_std),
            ("object BA inlier_threshold_px (> 0)", self.inlier_threshold_px),
            ("object BA box_position_std_m (> 0)", self.box_position_std_m),
            ("object BA box_yaw_std_rad (> 0)", self.box_yaw_std_rad),
            ("object BA acceleration_std (> 0)", self.acceleration_std),
            ("object BA yaw_acceleration_std (> 0)", self.yaw_acceleration_std),
            ("object BA frame_interval_s (> 0)", self.frame_interval_s),
            (
                "object BA relative_cost_tolerance (> 0)",
                self.relative_cost_tolerance,
            ),
            (
                "object BA lateral_velocity_std_mps (> 0)",
                self.lateral_velocity_std_mps.unwrap_or(1.0),
            ),
        ];
        for (what, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(GeometryError::Invalid {
                    what,
                    value: format!("{v}"),
                });
            }
        }
        for (what, v) in [
            (
                "object BA min_heading_displacement_m (≥ 0)",
                self.min_heading_displacement_m,
            ),
            (
                "object BA min_heading_speed_mps (≥ 0)",
                self.min_heading_speed_mps,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(GeometryError::Invalid {
                    what,
                    value: format!("{v}"),
                });
            }
        }
        for (what, loss) in [
            ("object BA reprojection_loss scale (> 0)", self.reprojection_loss),
            ("object BA box_prior_loss scale (> 0)", self.box_prior_loss),
        ] {
            if let Some(s) = loss.scale()
                && !(s.is_finite() && s > 0.0)
            {
                return Err(GeometryError::Invalid {
                    what,
                    value: format!("{s}"),
                });
            }
        }
        if self.min_observations_per_point < 2 {
            return Err(GeometryError::Invalid {
                what: "object BA min_observations_per_point (≥ 2)",
                value: format!("{}", self.min_observations_per_point),
            });
        }
        Ok(())
    }
}
