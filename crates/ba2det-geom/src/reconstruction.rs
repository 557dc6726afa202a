//! The result of reconstructing one video: camera poses and a sparse point cloud whose points remember where
//! they were seen.
//!
//! Produced by structure-from-motion ([`crate`]'s `sfm` module) and consumed by DoubleClustering. Points live in
//! the [`crate::World`] frame; every observation names the frame, the pixel and the 2D box of that frame it falls
//! in (an index into the per-frame box list that was given to the reconstruction), so the clustering stage can
//! gather the points of each box without re-projecting anything.

use nalgebra::{Point2, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::{CameraFromWorld, PinholeCamera};

/// One sighting of a 3D point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointObservation {
    /// Index of the frame in the sequence.
    pub frame: usize,
    /// Where the point was measured, pixels.
    pub pixel: Point2<f64>,
    /// Index into that frame's list of 2D boxes when the pixel lies inside one (the innermost / nearest-bottom box
    /// when boxes overlap), `None` otherwise.
    pub box_index: Option<usize>,
}

/// Why a point is, or is not, part of the static scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PointStatus {
    /// Consistent with the static-scene model after bundle adjustment.
    Static,
    /// On the fitted ground plane (still static).
    Ground,
    /// Violates the static-scene model (large reprojection error or inconsistent motion): most likely on a moving
    /// object. Kept, flagged, and excluded from pose estimation.
    Dynamic,
}

/// A reconstructed 3D point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenePoint {
    /// Position in the world frame, metres.
    pub position_in_world: Point3<f64>,
    /// Every frame it was measured in.
    pub observations: Vec<PointObservation>,
    /// Static, ground, or dynamic.
    pub status: PointStatus,
    /// Root-mean-square reprojection error over its observations, pixels.
    pub reprojection_rmse: f64,
    /// Grey value of the point in its first observation, 0–255 (for pictures and PLY output).
    pub intensity: u8,
}

/// A plane `normal · x + offset = 0` in the world frame; `normal` points from the ground up to the camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// Unit normal.
    pub normal: Unit<Vector3<f64>>,
    /// Offset, metres.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of a point to the plane (positive on the normal's side).
    pub fn signed_distance(&self, point: &Point3<f64>) -> f64 {
        self.normal.dot(&point.coords) + self.offset
    }
}

/// Where the metric scale of a reconstruction comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ScaleSource {
    /// Ego poses from the dataset (metric by construction).
    GivenPoses,
    /// Scaled so that the camera sits `height` metres above the fitted ground plane.
    CameraHeight {
        /// The assumed camera height, metres.
        height: f64,
    },
    /// No metric scale could be established (up to an unknown factor).
    Unknown,
}

/// One frame of the reconstruction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReconstructedFrame {
    /// Index of the frame in the sequence.
    pub index: usize,
    /// The frame's pose, `None` when it could not be registered.
    pub camera_from_world: Option<CameraFromWorld>,
}

/// Camera poses and sparse structure of one video.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    /// The (shared) camera of the video.
    pub camera: PinholeCamera,
    /// One entry per input frame, in order.
    pub frames: Vec<ReconstructedFrame>,
    /// The points.
    pub points: Vec<ScenePoint>,
    /// The ground plane in the world frame, when one was fitted.
    pub ground_plane: Option<Plane>,
    /// Where the scale comes from.
    pub scale_source: ScaleSource,
}

impl Reconstruction {
    /// The pose of frame `index`, if registered.
    pub fn camera_from_world(&self, index: usize) -> Option<CameraFromWorld> {
        self.frames.get(index).and_then(|f| f.camera_from_world)
    }

    /// Number of registered frames.
    pub fn registered_frames(&self) -> usize {
        self.frames
            .iter()
            .filter(|f| f.camera_from_world.is_some())
            .count()
    }
}
