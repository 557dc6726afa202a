//! Structure-from-motion for driving video: KLT feature tracks ([`tracker`]), a sequential reconstruction with
//! windowed and global bundle adjustment ([`sequential`]), its settings ([`config`]) and results ([`report`]).
//!
//! Assumptions: one pinhole camera per sequence (undistorted, rectified images), frames in time order, and
//! (for the metric scale in the estimate mode) a camera at a known height over a locally planar road.

pub mod config;
pub mod report;
pub mod sequential;
pub mod tracker;

pub use config::{BoxTrackPolicy, GroundFitConfig, PoseMode, SfmConfig};
pub use report::{
    BoxTrackStats, LostTrack, SegmentReport, SfmOutcome, SfmResult, SfmStats, SkipReason, SplitReason,
    StageTimes,
};
pub use sequential::{SequentialSfm, box_index_of};
pub use tracker::{GrayImage, KltConfig, KltTracker, Track};
