//! Settings of DoubleClustering.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Settings of both clustering stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    /// Linking radius of the connected components for classes not in `radius_by_class`, metres.
    pub default_radius: f64,
    /// Linking radius per class (KITTI `type` string), metres.
    pub radius_by_class: BTreeMap<String, f64>,
    /// Stage 1: per box, per frame.
    pub local: LocalClusterConfig,
    /// Stage 2: across frames and tracks.
    pub global: GlobalClusterConfig,
}

impl ClusterConfig {
    /// The linking radius used for `class`, metres.
    pub fn radius(&self, class: &str) -> f64 {
        self.radius_by_class
            .get(class)
            .copied()
            .unwrap_or(self.default_radius)
    }
}

impl Default for ClusterConfig {
    /// Radius 0.6 m for cars, vans and trucks (the LiDAR-detector default, which also separates the sparse SfM
    /// surfaces of cars parked ≥ 0.8 m apart in the synthetic scenes), 0.4 m for pedestrians and cyclists.
    fn default() -> Self {
        let radius_by_class = [
            ("Car", 0.6),
            ("Van", 0.6),
            ("Truck", 0.8),
            ("Pedestrian", 0.4),
            ("Cyclist", 0.4),
        ]
        .into_iter()
        .map(|(c, r)| (c.to_string(), r))
        .collect();
        Self {
            default_radius: 0.6,
            radius_by_class,
            local: LocalClusterConfig::default(),
            global: GlobalClusterConfig::default(),
        }
    }
}

/// Stage 1: which component of the points seen in one box is the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalClusterConfig {
    /// Points less than this far above the ground plane are ground, metres.
    pub ground_margin: f64,
    /// A component needs at least this many points to be a candidate.
    pub min_points: usize,
    /// A candidate is "large" when it has at least this fraction of the largest component's points.
    pub large_fraction: f64,
    /// Fraction of the 2D box (area) the pixel extent of a component must cover for it to "fill" the box.
    pub min_fill: f64,
    /// Stage 1 links points under this multiple of the class radius: one frame sees only the points tracked
    /// through it, a sparser cloud than the whole sequence's (stage 2 links at the class radius itself).
    pub radius_factor: f64,
}

impl Default for LocalClusterConfig {
    /// Ground margin 0.2 m (σ ≈ 5–10 cm SfM noise, car sills sit ≥ 0.2 m above the road), candidates of ≥ 4
    /// points and ≥ 30 % of the largest, filling ≥ 25 % of the box, linked at 1.5 × the class radius: measured on
    /// the synthetic scenes of [`super::synthetic`], where the nearest such component is the object in the box.
    fn default() -> Self {
        Self {
            ground_margin: 0.2,
            min_points: 4,
            large_fraction: 0.3,
            min_fill: 0.25,
            radius_factor: 1.5,
        }
    }
}

/// Stage 2: merging the per-frame clusters into one cluster per object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GlobalClusterConfig {
    /// A point joins its track's cluster when it was chosen in at least this fraction of the track's boxes that
    /// saw it (votes against points of other objects seen through the box in a few frames).
    pub min_vote_ratio: f64,
    /// An object needs at least this many points.
    pub min_points: usize,
    /// Two tracks that never share a frame are one object when this fraction of the smaller cluster's points (or
    /// of its bird's-eye-view hull area) lies in the other.
    pub merge_overlap: f64,
    /// A cluster is implausible when its bird's-eye-view extent exceeds the class prior's maximum by this
    /// factor (two cars side by side, a wall).
    pub max_size_factor: f64,
    /// An object is moving when at least this fraction of the points seen in its boxes are dynamic.
    pub moving_fraction: f64,
}

impl Default for GlobalClusterConfig {
    /// Majority vote (0.5), ≥ 10 points, 30 % overlap to merge tracks, 1.2 × the prior maximum size, moving
    /// when half of its points are dynamic.
    fn default() -> Self {
        Self {
            min_vote_ratio: 0.5,
            min_points: 10,
            merge_overlap: 0.3,
            max_size_factor: 1.2,
            moving_fraction: 0.5,
        }
    }
}
