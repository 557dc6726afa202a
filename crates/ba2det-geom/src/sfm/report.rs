//! What a reconstruction returns: the model, or a typed reason why there is none; and its statistics.

use serde::{Deserialize, Serialize};

use crate::Reconstruction;

/// Why a sequence was not reconstructed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub enum SkipReason {
    /// Fewer frames than the minimum.
    #[error("{frames} frame(s), need at least {need}")]
    TooFewFrames {
        /// Frames given.
        frames: usize,
        /// Minimum.
        need: usize,
    },
    /// Too few trackable features.
    #[error("frame {frame} has {tracks} live track(s), need {need}")]
    TooFewFeatures {
        /// The frame where tracking fell below the minimum.
        frame: usize,
        /// Live tracks there.
        tracks: usize,
        /// Minimum.
        need: usize,
    },
    /// The camera does not move (enough): no pair of frames has the parallax to initialise, or the given poses
    /// travel less than the minimum.
    #[error("no ego-motion: {detail}")]
    NoEgoMotion {
        /// The measured motion, in words and numbers.
        detail: String,
    },
    /// The given-poses mode was asked for but a frame has no pose.
    #[error("pose mode `given` but frame {frame} has no ego pose")]
    MissingPoses {
        /// First frame without a pose.
        frame: usize,
    },
    /// The image sequence could not be processed (wrong sizes, …).
    #[error("invalid input: {detail}")]
    InvalidInput {
        /// What was wrong.
        detail: String,
    },
}

/// Where tracking was lost; going forward from the initial pair the frames from `frame` on are left unregistered,
/// going backward the frames up to and including it (in that segment; the sequence is split there, see
/// [`SplitReason::LostTrack`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LostTrack {
    /// First frame that could not be registered.
    pub frame: usize,
    /// Its inlier 2D–3D matches.
    pub inliers: usize,
    /// Its 2D–3D candidates.
    pub candidates: usize,
}

/// Why a segment of a sequence ends before the sequence does (the sequence was split there).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SplitReason {
    /// The frames `first..=last` that follow have too few live tracks (blank, dark or textureless images): they
    /// form a skipped segment of their own and tracks do not cross them.
    Featureless {
        /// First featureless frame.
        first: usize,
        /// Last featureless frame.
        last: usize,
        /// Fewest live tracks among them.
        tracks: usize,
        /// The minimum ([`crate::sfm::SfmConfig::min_tracks`]).
        need: usize,
    },
    /// Registration failed at `LostTrack::frame` (a hard cut, a jerk, too few points left to register an earlier
    /// frame by): a new reconstruction starts there, or, lost going backward, ends there.
    LostTrack(LostTrack),
}

/// One segment of a sequence: a run of frames reconstructed on its own (its own world frame and scale), or
/// skipped. The segments of a sequence cover every frame once, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentReport {
    /// First frame of the segment.
    pub first_frame: usize,
    /// One past its last frame.
    pub end_frame: usize,
    /// Frames registered in it (0 when skipped).
    pub registered: usize,
    /// Why it has no reconstruction, when it has none.
    pub skipped: Option<SkipReason>,
    /// Why it ends before the sequence does, when it does.
    pub ended_by: Option<SplitReason>,
    /// Whether its reconstruction is [`SfmResult::reconstruction`] (the segment with most registered frames);
    /// the others are in [`SfmResult::other_segments`].
    pub main: bool,
}

/// Wall-clock time per stage, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StageTimes {
    /// KLT tracking and the frame-to-frame essential check.
    pub tracking_s: f64,
    /// Two-view initialisation.
    pub initialisation_s: f64,
    /// Incremental registration, triangulation and windowed BA.
    pub registration_s: f64,
    /// Global bundle adjustment (both passes).
    pub global_ba_s: f64,
    /// Triangulation of box tracks and the dynamic test.
    pub dynamics_s: f64,
    /// Ground plane and metric scale.
    pub ground_s: f64,
    /// Of `registration_s`: triangulation of new tracks (not added again by [`StageTimes::total_s`]).
    pub triangulation_s: f64,
    /// Of `registration_s`: the windowed bundle adjustments (not added again by [`StageTimes::total_s`]).
    pub window_ba_s: f64,
}

impl StageTimes {
    /// Sum of the stages.
    pub fn total_s(&self) -> f64 {
        self.tracking_s
            + self.initialisation_s
            + self.registration_s
            + self.global_ba_s
            + self.dynamics_s
            + self.ground_s
    }
}

/// Figures of one reconstruction.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SfmStats {
    /// Frames given.
    pub frames: usize,
    /// Frames with a pose.
    pub registered: usize,
    /// Tracks with at least two pixels.
    pub tracks: usize,
    /// Points in the output.
    pub points: usize,
    /// Of which static (not ground).
    pub static_points: usize,
    /// Of which on the ground plane.
    pub ground_points: usize,
    /// Of which flagged dynamic.
    pub dynamic_points: usize,
    /// Observations of the output points.
    pub observations: usize,
    /// Reprojection RMSE over the observations of static and ground points, pixels.
    pub reprojection_rmse_px: f64,
    /// Iterations of the global bundle adjustments.
    pub global_ba_iterations: usize,
    /// Windowed bundle adjustments run.
    pub window_ba_runs: usize,
    /// The initial pair (estimate mode).
    pub initial_pair: Option<(usize, usize)>,
    /// Where tracking was lost, if it was.
    pub lost: Option<LostTrack>,
    /// Registered frames in which the ego car stood still: they keep the pose of the last frame in motion
    /// ([`crate::sfm::SfmConfig::stationary_max_flow_px`]).
    #[serde(default)]
    pub stationary_frames: usize,
    /// Scale applied from the camera height (estimate mode): metres per reconstruction unit.
    pub scale_factor: Option<f64>,
    /// Frames that contributed road candidates to the ground fit.
    pub ground_fits: usize,
    /// Camera height over the road fitted in the camera frame (all frames pooled), in reconstruction units
    /// before scaling.
    pub frame_height_median: Option<f64>,
    /// Camera height over the fitted global plane after scaling, metres (median over registered frames).
    pub camera_height_m: Option<f64>,
    /// Time per stage.
    pub times: StageTimes,
    /// What became of the tracks inside 2D boxes.
    #[serde(default)]
    pub box_tracks: BoxTrackStats,
    /// How the sequence was split (one entry when it was not); filled in the stats of the main reconstruction,
    /// whose other figures are those of its own segment (but `frames` and `times` are the whole sequence's).
    #[serde(default)]
    pub segments: Vec<SegmentReport>,
}

/// What became of the feature tracks that fall inside a 2D box in some frame (the object points).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BoxTrackStats {
    /// Tracks with at least two pixels in registered frames.
    pub tracks: usize,
    /// Of which triangulated.
    pub triangulated: usize,
    /// Not triangulated: parallax below the minimum.
    pub low_parallax: usize,
    /// Flagged dynamic: reprojection RMSE above the threshold.
    pub dynamic_rmse: usize,
    /// Flagged dynamic: under the road plane.
    pub dynamic_below_ground: usize,
    /// Flagged dynamic: nearer than their box's ground contact.
    pub dynamic_contact: usize,
    /// Admitted to pose estimation by the static test ([`crate::sfm::BoxTrackPolicy::Verified`]).
    #[serde(default)]
    pub pose_points: usize,
    /// Of those, dropped again after the first global adjustment for reprojecting badly.
    #[serde(default)]
    pub demoted: usize,
}

/// A reconstruction and its figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SfmResult {
    /// The model.
    pub reconstruction: Reconstruction,
    /// Its figures.
    pub stats: SfmStats,
    /// When the sequence was split: the reconstructions of the other segments, in frame order, each with every
    /// frame of the sequence (`camera_from_world` `None` outside the segment) in its own world frame.
    #[serde(default)]
    pub other_segments: Vec<SfmResult>,
}

/// The answer for one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SfmOutcome {
    /// Reconstructed (possibly with frames left unregistered, see [`SfmStats::lost`], or split into segments,
    /// see [`SfmStats::segments`]).
    Reconstructed(Box<SfmResult>),
    /// Not reconstructed, and why.
    Skipped(SkipReason),
}
