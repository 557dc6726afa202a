//! Configuration of the 3D tracker.

use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// Settings of [`crate::track3d::Tracker3d`].
///
/// The defaults are ImmortalTracker's numbers where it has them (detection score ≥ 0.5 after 3D NMS at IoU 0.25,
/// Hungarian matching on 1 − 3D IoU rejected above 0.9, tracks never die, a track is reported in the frames where
/// it is matched) and, for the Kalman noise, values that suit cars in 10 Hz driving videos (KITTI, Waymo):
/// detections good to about half a metre, accelerations of a few m/s².
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tracker3dConfig {
    /// Detections below this score are dropped before anything else. Default 0.5.
    pub min_score: f64,
    /// 3D NMS: a detection whose 3D IoU with a higher-scored kept one exceeds this is dropped. Default 0.25.
    pub nms_iou: f64,
    /// First association stage: Hungarian matching on `1 − IoU₃D`, pairs with a cost above this are rejected
    /// (0.9 ⇔ IoU < 0.1). Default 0.9.
    pub max_iou_cost: f64,
    /// Second association stage for the tracks and detections the first left over. Default
    /// [`FallbackAssociation::None`] (ImmortalTracker has none).
    pub fallback: FallbackAssociation,
    /// Time between consecutive frames, seconds; velocities are in metres per second. Default 0.1 (10 Hz).
    pub frame_interval_s: f64,
    /// Kalman filter noise.
    pub noise: KalmanNoise,
    /// Which tracks are reported in a frame.
    pub output: OutputPolicy,
    /// Drop a track after this many consecutive unmatched frames; `None` keeps every track forever (the
    /// ImmortalTracker rule, the default). A finite value only bounds the work on very long videos.
    pub max_unmatched_frames: Option<u32>,
}

impl Default for Tracker3dConfig {
    fn default() -> Self {
        Self {
            min_score: 0.5,
            nms_iou: 0.25,
            max_iou_cost: 0.9,
            fallback: FallbackAssociation::None,
            frame_interval_s: 0.1,
            noise: KalmanNoise::default(),
            output: OutputPolicy::default(),
            max_unmatched_frames: None,
        }
    }
}

impl Tracker3dConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let check = |what: &'static str, value: f64, ok: bool| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(GeometryError::Invalid {
                    what,
                    value: format!("{value}"),
                })
            }
        };
        check("tracker min_score", self.min_score, true)?;
        check(
            "tracker nms_iou (in (0, 1])",
            self.nms_iou,
            self.nms_iou > 0.0 && self.nms_iou <= 1.0,
        )?;
        check(
            "tracker max_iou_cost (in [0, 1])",
            self.max_iou_cost,
            (0.0..=1.0).contains(&self.max_iou_cost),
        )?;
        check(
            "tracker frame_interval_s (> 0)",
            self.frame_interval_s,
            self.frame_interval_s > 0.0,
        )?;
        match self.fallback {
            FallbackAssociation::None => {}
            FallbackAssociation::BevGiou { max_cost } => check(
                "tracker fallback BEV-GIoU max_cost (in [0, 2])",
                max_cost,
                (0.0..=2.0).contains(&max_cost),
            )?,
            FallbackAssociation::CenterDistance { max_distance_m } => check(
                "tracker fallback max_distance_m (> 0)",
                max_distance_m,
                max_distance_m > 0.0,
            )?,
        }
        let n = &self.noise;
        for (what, v) in [
            ("tracker noise position_std_m (> 0)", n.position_std_m),
            ("tracker noise yaw_std_rad (> 0)", n.yaw_std_rad),
            ("tracker noise size_std_m (> 0)", n.size_std_m),
            ("tracker noise acceleration_std (> 0)", n.acceleration_std),
            ("tracker noise yaw_rate_std (> 0)", n.yaw_rate_std),
            ("tracker noise size_drift_std (> 0)", n.size_drift_std),
            ("tracker noise initial_velocity_std (> 0)", n.initial_velocity_std),
        ] {
            check(what, v, v > 0.0)?;
        }
        Ok(())
    }
}

/// A second, looser association stage for what the 3D-IoU stage left unmatched.
///
/// Small or distant objects with noisy depth, and young tracks whose velocity is still unknown, often have no 3D
/// overlap with their prediction at all; a looser cost re-links them instead of starting a new track. Measured on
/// the noisy KITTI tracking Car labels in the camera frame (`tests/tests/tracker_kitti.rs`): ID switches
/// 3365 → 263 with `BevGiou { max_cost: 1.5 }` (→ 1003 with `CenterDistance { max_distance_m: 3.0 }`), MOTA
/// 0.719 → 0.833.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FallbackAssociation {
    /// No second stage.
    None,
    /// Hungarian matching on `1 − GIoU` of the bird's-eye-view footprints (in `[0, 2]`), rejected above
    /// `max_cost`.
    BevGiou {
        /// Largest accepted `1 − GIoU_BEV`.
        max_cost: f64,
    },
    /// Hungarian matching on the distance between box centres, rejected above `max_distance_m` metres.
    CenterDistance {
        /// Largest accepted centre distance, metres.
        max_distance_m: f64,
    },
}

/// Standard deviations of the constant-velocity Kalman filter on `[x, y, z, yaw, l, w, h, vx, vy, vz]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KalmanNoise {
    /// Measurement noise of the box centre, metres (per axis). Default 0.5.
    pub position_std_m: f64,
    /// Measurement noise of the yaw, radians. Default 0.3.
    pub yaw_std_rad: f64,
    /// Measurement noise of each box dimension, metres. Default 0.3.
    pub size_std_m: f64,
    /// Process noise: white acceleration, m/s² (per axis). Default 3.0.
    pub acceleration_std: f64,
    /// Process noise: yaw random walk, rad/s. Default 0.5.
    pub yaw_rate_std: f64,
    /// Process noise: size random walk, m/√s. Default 0.05.
    pub size_drift_std: f64,
    /// Prior on the velocity of a new track, m/s (per axis). Default 10.
    pub initial_velocity_std: f64,
}

impl Default for KalmanNoise {
    fn default() -> Self {
        Self {
            position_std_m: 0.5,
            yaw_std_rad: 0.3,
            size_std_m: 0.3,
            acceleration_std: 3.0,
            yaw_rate_std: 0.5,
            size_drift_std: 0.05,
            initial_velocity_std: 10.0,
        }
    }
}

/// Which tracks [`crate::track3d::Tracker3d::update`] reports in a frame.
///
/// A track is reported when it has been matched at least `min_hits` times in all and at most
/// `max_frames_since_match` frames ago. The default (1, 0) is ImmortalTracker's: every track in the frames where a
/// detection was matched to it, never a pure prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputPolicy {
    /// Matches needed before a track is reported. Default 1.
    pub min_hits: u32,
    /// Largest number of frames since the last match for a track to be reported. Default 0.
    pub max_frames_since_match: u32,
}

impl Default for OutputPolicy {
    fn default() -> Self {
        Self {
            min_hits: 1,
            max_frames_since_match: 0,
        }
    }
}
