//! Settings of the sequential reconstruction.

use serde::{Deserialize, Serialize};

use crate::GeometryError;
use crate::ba::BaConfig;
use crate::ground::PlaneRansacConfig;
use crate::sfm::tracker::KltConfig;
use crate::triangulation::TriangulationConfig;

/// Where the camera poses come from.
///
/// In TOML and JSON: `"given"` or `"estimate"` (snake_case, as every enum of the configs; the earlier
/// `"Given"` / `"Estimate"` are still read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PoseMode {
    /// Use the ego poses given with the frames, held fixed; points are triangulated metrically.
    #[serde(alias = "Given")]
    Given,
    /// Estimate the poses (monocular SfM); metric scale from the camera height over the road plane.
    #[default]
    #[serde(alias = "Estimate")]
    Estimate,
}

/// Whether the feature tracks that fall inside a 2D box (in any frame) take part in pose estimation.
///
/// In TOML and JSON: `"excluded"` or `"verified"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BoxTrackPolicy {
    /// Never: poses come from the tracks outside boxes only (box tracks are triangulated against the final poses).
    /// The default: on the first traffic-jam scenes the admitted box points (cars moving along the ego direction
    /// pass the static test) made the camera-height scale worse (seed 1: 10 % → 52 %).
    #[default]
    Excluded,
    /// After a static test: a box track is left out of the initial pair and becomes a point of pose estimation
    /// once it triangulates consistently over several frames in motion
    /// ([`SfmConfig::box_track_min_views`], [`SfmConfig::box_track_max_error_px`]), and never more of them in a
    /// frame than [`SfmConfig::box_track_max_ratio`] × the points from outside boxes; after the first global
    /// adjustment, box points reprojecting worse than [`SfmConfig::dynamic_rmse_px`] are dropped and the poses
    /// re-adjusted without them. Parked and queued cars then carry parallax; cars moving with the ego car have
    /// none and never pass. Rescues views that boxes mask for the most part (real KITTI frames with 60 % masked:
    /// 51 of 51 frames registered instead of 29).
    Verified,
}

/// Settings of [`crate::sfm::SequentialSfm`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SfmConfig {
    /// Poses given or estimated.
    pub pose_mode: PoseMode,
    /// KLT feature tracking (`[sfm.klt]`; `[sfm.tracker]`, its earlier name, is still read).
    #[serde(alias = "tracker")]
    pub klt: KltConfig,
    /// Acceptance of triangulated points.
    pub triangulation: TriangulationConfig,
    /// Windowed and global bundle adjustment.
    pub ba: BaConfig,
    /// Sampson threshold of the frame-to-frame essential-matrix check that prunes bad tracks, pixels.
    pub essential_threshold_px: f64,
    /// The frame-to-frame essential-matrix check runs only with at least this many tracks alive in both frames.
    pub essential_min_tracks: usize,
    /// The essential-matrix check runs only when the median track displacement reaches this, pixels: without
    /// motion the essential matrix is undefined and the tracker's forward–backward check has to suffice.
    pub essential_min_flow_px: f64,
    /// RANSAC iterations of the frame-to-frame essential-matrix check.
    pub essential_ransac_iterations: usize,
    /// Fewest inliers for the frame-to-frame essential matrix to be used.
    pub essential_min_inliers: usize,
    /// Cheap pre-check of a candidate initial pair: the median track displacement must reach this, pixels, before
    /// its essential matrix is estimated and its parallax measured ([`SfmConfig::init_min_parallax_px`]). Below
    /// that threshold, since a rotation can cancel part of the flow.
    pub init_min_flow_px: f64,
    /// The two initial views are the first pair whose median rotation-compensated parallax reaches this, pixels:
    /// the displacement `|x_b − H x_a|` left after removing the rotation-only homography `H = K R K⁻¹` of the
    /// pair's essential matrix, over its inlier tracks. A turn on the spot has flow but no parallax.
    pub init_min_parallax_px: f64,
    /// Where no pair reaches [`SfmConfig::init_min_parallax_px`] within [`SfmConfig::init_slow_gap_frames`], the
    /// first pair reaching this much parallax is taken, pixels (0: no such search). In dense traffic the near
    /// structure is boxed and the tracks outside boxes lie on the far background: 9–15 px of median parallax
    /// over 200–300 inliers where the ego car travels metres (measured on rendered jams).
    pub init_fallback_parallax_px: f64,
    /// A candidate initial pair is rejected when its median rotation-compensated parallax exceeds this multiple of
    /// its median flow: removing the rotation of a car's camera takes its turn out of the flow and leaves the
    /// translation's, of the same order; far more means the essential matrix's rotation is wrong (measured on a
    /// traffic jam: 7.2° over 6 frames, parallax 99 px on 25 px of flow, which broke the whole reconstruction).
    pub init_max_parallax_ratio: f64,
    /// Fewest essential-matrix inliers for the initial pair.
    pub init_min_inliers: usize,
    /// Most frames between the two views of the initial pair (the second is searched among the next this many).
    pub init_max_gap_frames: usize,
    /// Where no pair is found within [`SfmConfig::init_max_gap_frames`], the search is repeated with up to this
    /// many frames between the views (slow traffic: the ego car may need seconds for enough parallax). A larger
    /// first gap instead changes the pair of sequences that have one, not always for the better (measured: README,
    /// "How the defaults were chosen"). At most `init_max_gap_frames`: no second search.
    pub init_slow_gap_frames: usize,
    /// RANSAC iterations of the initial pair's essential matrix.
    pub init_ransac_iterations: usize,
    /// Whether and how tracks that fall inside a 2D box take part in pose estimation.
    pub box_tracks: BoxTrackPolicy,
    /// [`BoxTrackPolicy::Verified`]: a box track enters pose estimation only once it triangulates from at least
    /// this many registered frames in motion (stationary frames do not count).
    pub box_track_min_views: usize,
    /// [`BoxTrackPolicy::Verified`]: and only when every one of those views reprojects within this, pixels
    /// (a car moving along the ego direction fits two views at a wrong depth, rarely several under varying speed).
    pub box_track_max_error_px: f64,
    /// [`BoxTrackPolicy::Verified`]: in each frame, the points of admitted box tracks are kept to at most this
    /// multiple of the points from tracks outside boxes that the frame sees (a down-weighting by numbers: box
    /// points, which may belong to cars moving along the ego direction, never outvote the trusted ones when this
    /// is at most 1).
    pub box_track_max_ratio: f64,
    /// A frame whose static tracks moved less than this (median, pixels) since the last frame in motion counts
    /// as the ego car standing still: it keeps that frame's pose, triangulates nothing and is left out of the
    /// bundle adjustments (0 disables the test).
    pub stationary_max_flow_px: f64,
    /// The stationary test needs at least this many static tracks common to both frames; with fewer the frame
    /// is registered as any other.
    pub stationary_min_tracks: usize,
    /// Fewest inlier 2D–3D matches to register a frame (20; 30 before dense traffic lost frames with 28 inliers:
    /// README, "How the defaults were chosen").
    pub min_registration_inliers: usize,
    /// Inlier threshold of pose registration, pixels.
    pub registration_inlier_px: f64,
    /// Huber threshold of the pose refinement of registration, pixels.
    pub registration_huber_px: f64,
    /// Gauss–Newton iterations of the pose refinement of registration.
    pub registration_iterations: usize,
    /// RANSAC iterations of the PnP fallback of registration (used when the predicted pose fails).
    pub pnp_ransac_iterations: usize,
    /// Run a windowed bundle adjustment after every this many registered frames (0: never).
    pub window_ba_every: usize,
    /// Number of most recent frames freed in the windowed bundle adjustment.
    pub window_size: usize,
    /// Iterations of each windowed bundle adjustment (the global ones use [`SfmConfig::ba`]'s).
    pub window_ba_iterations: usize,
    /// After a windowed adjustment, observations worse than this multiple of [`SfmConfig::outlier_px`] are
    /// dropped (looser than after the global one: the window's poses are not final yet).
    pub window_outlier_factor: f64,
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
    /// A box whose bottom edge lies within this of the image's bottom border is taken for a truncated object
    /// and gets no ground contact, pixels.
    pub contact_bottom_margin_px: f64,
    /// A box's bottom edge counts as covered by another box (an occluder reaching lower) when their horizontal
    /// overlap exceeds this fraction of the box's width; a covered box gets no ground contact.
    pub contact_occluder_overlap: f64,
    /// Camera height above the road for the metric scale, metres (KITTI: 1.65).
    pub camera_height_m: f64,
    /// Road-plane fit in the camera frame that gives the metric scale (before scaling).
    pub ground_fit: GroundFitConfig,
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
            klt: KltConfig::default(),
            triangulation: TriangulationConfig::default(),
            ba: BaConfig::default(),
            essential_threshold_px: 1.0,
            essential_min_tracks: 30,
            essential_min_flow_px: 1.0,
            essential_ransac_iterations: 300,
            essential_min_inliers: 15,
            init_min_flow_px: 10.0,
            init_min_parallax_px: 20.0,
            init_fallback_parallax_px: 10.0,
            init_max_parallax_ratio: 2.0,
            init_min_inliers: 100,
            init_max_gap_frames: 14,
            init_slow_gap_frames: 30,
            init_ransac_iterations: 1000,
            box_tracks: BoxTrackPolicy::Excluded,
            box_track_min_views: 3,
            box_track_max_error_px: 1.0,
            box_track_max_ratio: 1.0,
            stationary_max_flow_px: 0.4,
            stationary_min_tracks: 30,
            min_registration_inliers: 20,
            registration_inlier_px: 2.0,
            registration_huber_px: 1.0,
            registration_iterations: 20,
            pnp_ransac_iterations: 500,
            window_ba_every: 5,
            window_size: 10,
            window_ba_iterations: 8,
            window_outlier_factor: 2.0,
            outlier_px: 2.5,
            dynamic_rmse_px: 1.5,
            below_ground_m: 0.3,
            contact_depth_ratio: 0.85,
            contact_depth_slack_m: 1.0,
            contact_max_depth_m: 35.0,
            contact_bottom_margin_px: 3.0,
            contact_occluder_overlap: 0.2,
            camera_height_m: 1.65,
            ground_fit: GroundFitConfig::default(),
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

impl SfmConfig {
    /// Checks the thresholds of the pose estimation: pixel thresholds finite and positive (non-negative where 0
    /// disables a test), counts at least their minimum.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] naming the first bad field (its TOML name under `[sfm]`) and its value.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let bad = |what: &'static str, value: String| Err(GeometryError::Invalid { what, value });
        for (what, v) in [
            ("sfm.essential_threshold_px (> 0)", self.essential_threshold_px),
            ("sfm.init_min_parallax_px (> 0)", self.init_min_parallax_px),
            ("sfm.init_max_parallax_ratio (> 0)", self.init_max_parallax_ratio),
            ("sfm.registration_inlier_px (> 0)", self.registration_inlier_px),
            ("sfm.registration_huber_px (> 0)", self.registration_huber_px),
            ("sfm.box_track_max_error_px (> 0)", self.box_track_max_error_px),
            ("sfm.outlier_px (> 0)", self.outlier_px),
            ("sfm.dynamic_rmse_px (> 0)", self.dynamic_rmse_px),
            ("sfm.camera_height_m (> 0)", self.camera_height_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(what, format!("{v}"));
            }
        }
        for (what, v) in [
            ("sfm.essential_min_flow_px (≥ 0)", self.essential_min_flow_px),
            ("sfm.init_min_flow_px (≥ 0)", self.init_min_flow_px),
            (
                "sfm.init_fallback_parallax_px (≥ 0)",
                self.init_fallback_parallax_px,
            ),
            ("sfm.stationary_max_flow_px (≥ 0)", self.stationary_max_flow_px),
            ("sfm.box_track_max_ratio (≥ 0)", self.box_track_max_ratio),
            ("sfm.window_outlier_factor (≥ 0)", self.window_outlier_factor),
            (
                "sfm.ground_fit.roll_sigma_deg (≥ 0)",
                self.ground_fit.roll_sigma_deg,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(what, format!("{v}"));
            }
        }
        for (what, v, least) in [
            ("sfm.init_min_inliers (≥ 5)", self.init_min_inliers, 5),
            ("sfm.init_max_gap_frames (≥ 1)", self.init_max_gap_frames, 1),
            ("sfm.init_ransac_iterations (≥ 1)", self.init_ransac_iterations, 1),
            (
                "sfm.min_registration_inliers (≥ 4)",
                self.min_registration_inliers,
                4,
            ),
            ("sfm.box_track_min_views (≥ 2)", self.box_track_min_views, 2),
            ("sfm.stationary_min_tracks (≥ 1)", self.stationary_min_tracks, 1),
        ] {
            if v < least {
                return bad(what, v.to_string());
            }
        }
        Ok(())
    }
}

/// The road-plane fit of [`crate::sfm::SequentialSfm`] in the camera frame, before the metric scale: the camera
/// height over this plane sets the scale in the estimate mode. Lengths in units of `h` are multiples of the
/// first pass's camera height (whatever the reconstruction's unit), fractions of `w` and `h` of the image's
/// width and height.
///
/// Road candidates are the static points seen in a window below the horizon in front of the car, each
/// expressed in the camera that sees it. A first RANSAC pass fits all of them; a second one keeps to the
/// corridor straight ahead, where the road is free of curbs and sidewalks. Where the candidates span too little
/// depth to fix the plane's pitch (dense traffic: the road is visible only in a patch in front of the bumper), the
/// road normal comes from the ego-motion instead and the points give only the height
/// ([`GroundFitConfig::min_depth_spread_h`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundFitConfig {
    /// Road candidates lie more than this fraction of the image height below the principal point.
    pub roi_below_centre_frac: f64,
    /// Road candidates lie less than this fraction of the image width left or right of the principal point.
    pub roi_half_width_frac: f64,
    /// Fewest road candidates (over all frames) to fit a plane.
    pub min_candidates: usize,
    /// Inlier band of the first pass, as a fraction of the candidates' median depth (a scale-free width).
    pub inlier_depth_frac: f64,
    /// RANSAC iterations of both passes.
    pub iterations: usize,
    /// Fewest inliers of the first pass.
    pub min_inliers: usize,
    /// Seed of both passes' sampler.
    pub seed: u64,
    /// Half-width of the corridor straight ahead, in units of the first pass's camera height `h`.
    pub corridor_half_width_h: f64,
    /// Depth of the corridor straight ahead, in units of `h`.
    pub corridor_depth_h: f64,
    /// Inlier band of the corridor pass, in units of `h`.
    pub corridor_inlier_h: f64,
    /// Fewest inliers of the corridor pass.
    pub corridor_min_inliers: usize,
    /// The corridor plane is kept only when its normal is within this of the first pass's, degrees: corridor
    /// points can lie close to one line (lane markings straight ahead), around which planes of any tilt fit.
    pub corridor_max_angle_deg: f64,
    /// The road normal points up (−y in the camera frame) within this, degrees; a plane tilted more is no road.
    pub max_tilt_deg: f64,
    /// A fitted road plane whose normal lies more than this from the normal that the ego-motion implies
    /// (see [`Self::min_depth_spread_h`]) is not the road the cameras travel on: the motion normal is used instead,
    /// as for a shallow road patch, degrees (0: never).
    pub max_motion_angle_deg: f64,
    /// Standard deviation of the road plane's roll (its tilt across the direction of travel) about the
    /// cameras' level, degrees: the world plane is refitted with this prior
    /// ([`crate::ground::refine_plane_with_roll_prior`]). A car-mounted camera sees the road only a few metres
    /// across, where a few centimetres of point noise tilt a free fit by 1–2° and move a car 5 m to the side by
    /// 10–20 cm in height, i.e. 5–10 % in ground-contact distance. 0: no prior (the RANSAC plane). Default 0.2°:
    /// on rendered 3 × 80-frame videos (seeds 501, 502) 0.5° left planes rolled by up to 1°, and 0.2° raised
    /// moving-car label recall from 0.65 / 0.61 to 0.82 / 0.77 (ba2det-train's `examples/gba_ablation`). A camera
    /// mounted with a known roll needs a larger value.
    pub roll_sigma_deg: f64,
    /// Smallest standard deviation of the fitted plane's inliers' depth (the corridor pass's, else the first
    /// pass's), in units of `h`, for its normal to be kept. Below it (or when the fitted plane is no road), the road normal is the one the
    /// ego-motion implies — the cameras' x axis crossed with their direction of travel, both in the road plane —
    /// and the height is the median distance along it of the first pass's inliers, refined over the candidates
    /// within `corridor_inlier_h`. A road patch a few metres deep (dense
    /// traffic) leaves the fitted plane's pitch free within the inlier band. Default 1.0 (measured: README, "How
    /// the defaults were chosen"); 0: always the fitted plane.
    pub min_depth_spread_h: f64,
    /// Where the normal comes from the ego-motion (see [`Self::min_depth_spread_h`]), the height is measured in
    /// the world frame when at least this many distinct road points lie on one plane there (within
    /// `corridor_inlier_h`, its normal within `corridor_max_angle_deg` of the motion normal): the median
    /// distance of the moving cameras' centres from that plane. The camera frame folds the video onto the few
    /// metres of road ahead, where an error of a few tenths of a degree in the cameras' pitch moves the points'
    /// height by several per cent; in the world frame the same points lie along the whole path. Fewer points: the
    /// camera-frame height. Default 10 (measured: README, "How the defaults were chosen"); a value above the
    /// number of road points keeps the camera-frame height.
    pub world_min_inliers: usize,
}

impl Default for GroundFitConfig {
    /// Tuned on KITTI odometry (camera 1.65 m over the road, 1226 × 370 pixels): the window starts 0.12·h below
    /// the principal point and spans ±0.3·w; the first band is 1 % of the median depth, the corridor about
    /// ±2 m wide and ~30 m deep (1.2·h, 18·h) with a band of ≈ 5 cm (0.03·h); 10° between the passes, 15° of tilt.
    fn default() -> Self {
        Self {
            roi_below_centre_frac: 0.12,
            roi_half_width_frac: 0.3,
            min_candidates: 30,
            inlier_depth_frac: 0.01,
            iterations: 300,
            min_inliers: 30,
            seed: 0,
            corridor_half_width_h: 1.2,
            corridor_depth_h: 18.0,
            corridor_inlier_h: 0.03,
            corridor_min_inliers: 20,
            corridor_max_angle_deg: 10.0,
            max_tilt_deg: 15.0,
            max_motion_angle_deg: 3.0,
            roll_sigma_deg: 0.2,
            min_depth_spread_h: 1.0,
            world_min_inliers: 10,
        }
    }
}
