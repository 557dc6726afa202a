//! The evaluation inputs: objects grouped by frame, keyed by (sequence, frame).

use std::collections::BTreeMap;

use ba2det_data::kitti::{KittiObject, ObjectClass};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// One frame of one sequence. The object layout (one file per image) uses the file stem as the sequence and
/// frame 0.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct FrameKey {
    /// Sequence name (`0001` for `label_02/0001.txt`; the file stem in the object layout).
    pub sequence: String,
    /// Frame index within the sequence.
    pub frame: u32,
}

impl FrameKey {
    /// A key from its parts.
    pub fn new(sequence: impl Into<String>, frame: u32) -> Self {
        Self {
            sequence: sequence.into(),
            frame,
        }
    }
}

impl std::fmt::Display for FrameKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{:06}", self.sequence, self.frame)
    }
}

/// Objects of many frames, keyed and ordered by [`FrameKey`]; within a frame, the label-file order is kept (the
/// KITTI devkit's greedy assignment depends on it).
pub type Frames<T> = BTreeMap<FrameKey, Vec<T>>;

/// A ground-truth object with the facts the label line has no column for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtObject {
    /// The label record.
    pub object: KittiObject,
    /// Track id (tracking layout), `None` in the object layout.
    pub track_id: Option<i64>,
    /// Whether the object moves (from `meta/SSSS.json`), `None` when unknown.
    pub moving: Option<bool>,
}

impl GtObject {
    /// A ground-truth object with no track id and no motion flag.
    pub fn new(object: KittiObject) -> Self {
        Self {
            object,
            track_id: None,
            moving: None,
        }
    }
}

/// How far an object is, for range filters and distance bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DistanceMeasure {
    /// Depth: the z coordinate (camera forward axis) of the box centre, metres. KITTI monocular papers bin by
    /// this.
    #[default]
    Depth,
    /// Range: Euclidean distance of the box centre from the camera centre, metres (Waymo's range).
    Range,
}

impl DistanceMeasure {
    /// The distance of a box centre given in the camera frame.
    pub fn of_center(&self, center: &Point3<f64>) -> f64 {
        match self {
            Self::Depth => center.z,
            Self::Range => center.coords.norm(),
        }
    }

    /// The distance of an object: from its 3D box when it has one, `None` otherwise.
    pub fn of_object(&self, object: &KittiObject) -> Option<f64> {
        object.box3d().map(|b| self.of_center(&b.center()))
    }
}

/// The detection score of a prediction; a missing score (a label file without the 16th column, e.g. ground
/// truth scored against itself or pseudo labels) counts as 1.
pub fn score_of(object: &KittiObject) -> f64 {
    object.score.unwrap_or(1.0)
}

/// Whether `object` belongs to `class` for the 3D metrics (exact class match; neighbouring classes are the KITTI
/// metric's business).
pub(crate) fn is_class(object: &KittiObject, class: &ObjectClass) -> bool {
    &object.class == class
}

/// The frame keys of either input, merged and ordered.
pub(crate) fn all_keys<'a, A, B>(a: &'a Frames<A>, b: &'a Frames<B>) -> Vec<&'a FrameKey> {
    let mut keys: Vec<&FrameKey> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys
}
