//! Settings of the sequential reconstruction.

use serde::{Deserialize, Serialize};

use crate::ba::BaConfig;
use crate::ground::PlaneRansacConfig;
use crate::sfm::tracker::TrackerConfig;
use crate::triangulation::TriangulationConfig;

/// Where the camera poses come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum PoseMode {
    /// Use the ego poses given with the frames, held fixed; points are triangulated metrically.
    Given,
    /// Estimate the poses (monocular SfM); metric scale from the camera height over the road plane.
    #[default]
    Estimate,
}

/// Settings of [`crate::sfm::SequentialSfm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SfmConfig {
    /// Poses given or estimated.
    pub pose_mode: PoseMode,
    /// Feature tracking.
    pub tracker: TrackerConfig,
    /// Acceptance of triangulated points.
    pub triangulation: TriangulationConfig,
    /// Windowed and global bundle adjustment.
    pub ba: BaConfig,
    /// Sampson threshold of the frame-to-frame essential-matrix check that prunes bad tracks, pixels.
    pub essential_threshold_px: f64,
    /// The two initial views are the first pair whose median track displacement reaches this, pixels.
    pub init_min_flow_px: f64,
    /// Fewest essential-matrix inliers for the initial pair.
    pub init_min_inliers: usize,
    /// Fewest inlier 2D–3D matches to register a frame.
    pub min_registration_inliers: usize,
    /// Inlier threshold of pose registration, pixels.
    pub registration_inlier_px: f64,
    /// Run a windowed bundle adjustment after every this many registered frames (0: never).
    pub window_ba_every: usize,
    /// Number of most recent frames freed in the windowed bundle adjustment.
    pub window_size: usize,
    /// Observations worse than this after the global adjustment are dropped, pixels.
    pub outlier_px: f64,
    /// Points whose reprojection RMSE stays above this after adjustment are flagged dynamic, pixels.
    pub dynamic_rmse_px: f64,
    /// Points seen in boxes that lie more than this below the road plane are flagged dynamic, metres.
    pub below_ground_m: f64,
    /// Ground-contact test of points seen in boxes: a point nearer to the camera than `contact_depth_ratio` × the
    /// depth where its box's bottom edge meets the road, minus [`SfmConfig::contact_depth_slack_m`], cannot lie on
    /// that (static) object; such points are flagged dynamic (an oncoming car triangulates too near). 0 disables.
    pub contact_depth_ratio: f64,
    /// Slack of the ground-contact test for overhangs (bumpers in front of the wheels), metres.
    pub contact_depth_slack_m: f64,
    /// The ground-contact test applies only where the contact lies nearer than this, metres: farther, a pixel of
    /// the box's bottom edge spans metres of road and small tilts of the fitted plane shift the contact a lot.
    pub contact_max_depth_m: f64,
    /// Camera height above the road for the metric scale, metres (KITTI: 1.65).
    pub camera_height_m: f64,
    /// Ground plane RANSAC (its `inlier_distance` is metric, applied after scaling).
    pub ground: PlaneRansacConfig,
    /// Fewest frames a sequence must have.
    pub min_frames: usize,
    /// Fewest live tracks in a frame before the sequence is declared featureless.
    pub min_tracks: usize,
    /// Least ego-motion over the sequence for the given-poses mode, metres.
    pub min_path_m: f64,
}

impl Default for SfmConfig {
    /// Tuned on KITTI odometry (1226 × 370, ~1.2 m per frame, forward motion).
    fn default() -> Self {
        Self {
            pose_mode: PoseMode::Estimate,
            tracker: TrackerConfig::default(),
            triangulation: TriangulationConfig::default(),
            ba: BaConfig::default(),
            essential_threshold_px: 1.0,
            init_min_flow_px: 20.0,
            init_min_inliers: 100,
            min_registration_inliers: 30,
            registration_inlier_px: 2.0,
            window_ba_every: 5,
            window_size: 10,
            outlier_px: 2.5,
            dynamic_rmse_px: 1.5,
            below_ground_m: 0.3,
            contact_depth_ratio: 0.85,
            contact_depth_slack_m: 1.0,
            contact_max_depth_m: 35.0,
            camera_height_m: 1.65,
            ground: PlaneRansacConfig {
                inlier_distance: 0.08,
                iterations: 300,
                min_inliers: 30,
                seed: 0,
            },
            min_frames: 3,
            min_tracks: 40,
            min_path_m: 0.5,
        }
    }
}
