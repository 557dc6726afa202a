//! Inputs and outputs of the object-centric BA.

use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Box3d, CameraFromObject, CameraFromWorld, Dimensions, WorldFromObject};

/// One frame of a 3D track: the ego pose and the box the detector and tracker gave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectFrame {
    /// Frame index in the video; times are `frame · frame_interval_s`. Must increase along the track.
    pub frame: u32,
    /// The ego pose of this frame (the world must be camera-style, y down).
    pub camera_from_world: CameraFromWorld,
    /// The initial box in this frame's camera frame (yaw may be off by π).
    pub initial_box: Box3d,
}

/// One keypoint observation of an object point: point `point_index` seen at `pixel` in frame `frame_index` (an
/// index into [`ObjectTrack::frames`]). Matching keypoints across the track's 2D boxes gives these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectObservation {
    /// Index into [`ObjectTrack::frames`].
    pub frame_index: usize,
    /// Which object point; points are numbered from 0.
    pub point_index: usize,
    /// Pixel in that frame's image.
    pub pixel: Point2<f64>,
}

/// One object's track: its frames and the keypoint observations in its 2D boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTrack {
    /// Frames in increasing frame order.
    pub frames: Vec<ObjectFrame>,
    /// Keypoint observations.
    pub observations: Vec<ObjectObservation>,
}

/// Where the final heading (modulo 2π) came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HeadingSource {
    /// The object moved enough: the heading points along its direction of motion (`flipped`: the adjusted yaw was
    /// turned by π to get there).
    Motion {
        /// Whether the yaw was turned by π.
        flipped: bool,
    },
    /// The object (nearly) stood still: the heading is the adjusted detector yaw, still ambiguous modulo π.
    Detections,
}

/// How the adjustment went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectBaReport {
    /// Whether it stopped on the cost tolerance (rather than on the iteration limit or a failed step).
    pub converged: bool,
    /// Levenberg–Marquardt iterations run.
    pub iterations: usize,
    /// Robust cost `½ Σ ρ(|r|²)` at the initial guess.
    pub initial_cost: f64,
    /// Robust cost at the solution.
    pub final_cost: f64,
    /// Observations whose final reprojection error is below the inlier threshold.
    pub inliers: usize,
    /// Observations of the points that took part (points seen in enough frames).
    pub observations: usize,
    /// Root-mean-square reprojection error of the inliers, pixels.
    pub inlier_rms_px: f64,
}

/// One refined frame of the track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RefinedObjectFrame {
    /// Frame index.
    pub frame: u32,
    /// The object's rigid pose in the camera.
    pub camera_from_object: CameraFromObject,
    /// The object's pose in the world.
    pub world_from_object: WorldFromObject,
    /// The refined box in the camera frame (shared size).
    pub box_in_camera: Box3d,
    /// The refined box in the world frame.
    pub box_in_world: Box3d,
    /// Bottom-centre velocity in the world, m/s (central difference; one-sided at the ends).
    pub velocity_in_world: Vector3<f64>,
}

/// The refined track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectBaResult {
    /// Solver report.
    pub report: ObjectBaReport,
    /// One entry per input frame.
    pub frames: Vec<RefinedObjectFrame>,
    /// The object points in the object frame; `None` for points seen in too few frames.
    pub points_in_object: Vec<Option<Point3<f64>>>,
    /// The size shared by every frame (component-wise median of the initial boxes).
    pub dimensions: Dimensions,
    /// Where the heading came from.
    pub heading: HeadingSource,
}
