//! Settings of tracking, keypoints, local BA and gating.

use ba2det_geom::object_ba::ObjectBaConfig;
use ba2det_geom::sfm::KltConfig;
use ba2det_geom::track3d::{FallbackAssociation, Tracker3dConfig};
use serde::{Deserialize, Serialize};

/// Settings of [`crate::lba::refine_sequence`].
///
/// The defaults suit a monocular car detector on 10 Hz KITTI-like video (depth good to ~5 %, yaw to ~10°): the
/// tracker gets the BEV-GIoU fallback that measured best on noisy KITTI boxes, detections are cut at 75 m (the
/// detector's depth range, its last metre dropped because depths saturate there), and a 2D label takes the 3D box
/// of the track whose 2D box overlaps it at IoU ≥ 0.5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbaConfig {
    /// The 3D tracker. Default: [`Tracker3dConfig::default`] with `min_score` 0 (scores are filtered by
    /// [`LbaConfig::min_score`] first) and the BEV-GIoU fallback at cost 1.5.
    ///
    /// `[lba.refine.tracker3d]`; `[lba.refine.tracker]`, its earlier name, is still read.
    #[serde(alias = "tracker")]
    pub tracker3d: Tracker3dConfig,
    /// The object-centric local BA. Default [`ObjectBaConfig::default`].
    pub object_ba: ObjectBaConfig,
    /// Keypoints inside the tracks' 2D boxes.
    pub keypoints: KeypointConfig,
    /// Detections below this score are dropped. Default 0.5.
    pub min_score: f64,
    /// A 2D label takes a track's 3D box when their 2D boxes overlap at least this much (IoU). Default 0.5.
    pub gate_iou: f64,
    /// Edge errors up to this many pixels between a candidate's 2D box and the label's cost nothing in the gate's
    /// IoU ([`ba2det_geom::Box2d::iou_with_tolerance`]): annotated or detected 2D boxes are looser and noisier
    /// than projections. Default 0 (the plain IoU).
    pub gate_edge_tolerance_px: f64,
    /// Tracks with fewer matched frames are not refined by local BA (their detector boxes are still gated,
    /// heading modulo π). Default 3.
    pub min_track_frames: usize,
    /// Largest depth (camera z of the bottom centre) of a kept detection, metres. Default 75.
    pub max_depth: f64,
    /// Detections with depth in `(max_depth − drop_last_m, max_depth]` are dropped too (a detector's depths pile
    /// up at the end of its range), metres. Default 1.
    pub drop_last_m: f64,
}

impl Default for LbaConfig {
    fn default() -> Self {
        Self {
            tracker3d: Tracker3dConfig {
                min_score: 0.0,
                fallback: FallbackAssociation::BevGiou { max_cost: 1.5 },
                ..Tracker3dConfig::default()
            },
            object_ba: ObjectBaConfig::default(),
            keypoints: KeypointConfig::default(),
            min_score: 0.5,
            gate_iou: 0.5,
            gate_edge_tolerance_px: 0.0,
            min_track_frames: 3,
            max_depth: 75.0,
            drop_last_m: 1.0,
        }
    }
}

impl LbaConfig {
    /// Whether a detection at `depth` metres passes the depth cap: `0 ≤ depth ≤ max_depth − drop_last_m`.
    pub fn depth_kept(&self, depth: f64) -> bool {
        depth.is_finite() && depth >= 0.0 && depth <= self.max_depth - self.drop_last_m
    }
}

/// How keypoints are found and assigned to a track.
///
/// Features are tracked through the whole video by the SfM tracker (FAST corners + pyramidal KLT with a
/// forward–backward check); a feature belongs to a 3D track in the frames where it lies inside the track's 2D box
/// shrunk by `box_margin`, and is kept when it does so in at least two frames and its position relative to the box
/// (as a fraction of the box's width and height) stays within `max_relative_drift`: points on the object move with
/// the box, background points seen through or beside it drift across it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeypointConfig {
    /// The KLT tracker. Default: the SfM tracker's defaults with 12 px cells (denser corners on small boxes).
    pub klt: KltConfig,
    /// Fraction of the box's width and height trimmed on each side before testing whether a feature is inside.
    /// Default 0.1.
    pub box_margin: f64,
    /// Largest spread (max − min) of a feature's position relative to its box, in box widths/heights, over the
    /// frames it is assigned. Default 0.15.
    pub max_relative_drift: f64,
    /// At most this many keypoints per track (the longest-lived are kept). Default 150.
    pub max_points_per_track: usize,
    /// When fewer of a track's keypoint observations than this fraction end as inliers of local BA, the keypoints
    /// disagree with a rigid object (background, an occluder, bad matches) and the track is refined again from its
    /// boxes alone. Default 0.6.
    pub min_inlier_fraction: f64,
}

impl Default for KeypointConfig {
    fn default() -> Self {
        Self {
            klt: KltConfig {
                cell_size: 12,
                ..KltConfig::default()
            },
            box_margin: 0.1,
            max_relative_drift: 0.15,
            min_inlier_fraction: 0.6,
            max_points_per_track: 150,
        }
    }
}
