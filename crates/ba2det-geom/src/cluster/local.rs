//! Stage 1 of DoubleClustering: the points of one 2D box in one frame.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::LocalClusterConfig;
use super::components::radius_components;
use crate::reconstruction::PointStatus;
use crate::track2d::BoxRef;
use crate::{Box2d, Reconstruction};

/// The points of one box in one frame that stage 1 kept as the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalCluster {
    /// Which box.
    pub at: BoxRef,
    /// Candidate points: static, off the ground, observed inside the box (indices into the reconstruction).
    pub candidates: Vec<usize>,
    /// The chosen component (indices into the reconstruction, sorted); empty when no component qualified.
    pub points: Vec<usize>,
    /// Median depth of the chosen points in the frame's camera, metres (0 when empty).
    pub median_depth: f64,
    /// Fraction of the box area covered by the pixel extent of the chosen points.
    pub fill: f64,
}

/// Index from (frame, box) to the points observed in that box; built once per reconstruction.
#[derive(Debug, Clone, Default)]
pub struct BoxPointIndex {
    by_box: std::collections::HashMap<BoxRef, Vec<usize>>,
}

impl BoxPointIndex {
    /// Indexes every observation that carries a box index.
    pub fn new(reconstruction: &Reconstruction) -> Self {
        let mut by_box: std::collections::HashMap<BoxRef, Vec<usize>> = std::collections::HashMap::new();
        for (i, p) in reconstruction.points.iter().enumerate() {
            for o in &p.observations {
                if let Some(box_index) = o.box_index {
                    let list = by_box
                        .entry(BoxRef {
                            frame: o.frame,
                            box_index,
                        })
                        .or_default();
                    if list.last() != Some(&i) {
                        list.push(i);
                    }
                }
            }
        }
        Self { by_box }
    }

    /// Points observed in box `at` (indices into the reconstruction, ascending).
    pub fn points_in(&self, at: BoxRef) -> &[usize] {
        self.by_box.get(&at).map_or(&[], Vec::as_slice)
    }
}

/// Whether point `p` is a stage-1 candidate: static and more than the ground margin above the plane.
pub fn is_candidate(reconstruction: &Reconstruction, point: usize, ground_margin: f64) -> bool {
    let p = &reconstruction.points[point];
    p.status == PointStatus::Static
        && reconstruction
            .ground_plane
            .is_none_or(|g| g.signed_distance(&p.position_in_world) > ground_margin)
}

/// Stage 1 for box `at` (its pixels `bbox`): candidates, their components under `radius`, and the component
/// that explains the box.
///
/// Among the components with at least `min_points` points and `large_fraction` of the largest, the nearest to the
/// camera (median depth) whose pixel extent fills at least `min_fill` of the box is the object; when none fills
/// the box, the one filling most. Points of objects behind, seen through the box, form farther components and are
/// dropped. An unregistered frame gives an empty cluster.
pub fn cluster_box(
    reconstruction: &Reconstruction,
    index: &BoxPointIndex,
    at: BoxRef,
    bbox: &Box2d,
    radius: f64,
    config: &LocalClusterConfig,
) -> LocalCluster {
    let candidates: Vec<usize> = index
        .points_in(at)
        .iter()
        .copied()
        .filter(|&i| is_candidate(reconstruction, i, config.ground_margin))
        .collect();
    let empty = LocalCluster {
        at,
        candidates: candidates.clone(),
        points: Vec::new(),
        median_depth: 0.0,
        fill: 0.0,
    };
    let Some(camera_from_world) = reconstruction.camera_from_world(at.frame) else {
        return empty;
    };
    let positions: Vec<Point3<f64>> = candidates
        .iter()
        .map(|&i| reconstruction.points[i].position_in_world)
        .collect();
    let components = radius_components(&positions, radius);
    let largest = components.first().map_or(0, Vec::len);
    let min_size = config
        .min_points
        .max((config.large_fraction * largest as f64).ceil() as usize);
    let box_area = bbox.area().max(1.0);
    let mut scored: Vec<(f64, f64, Vec<usize>)> = components
        .into_iter()
        .filter(|c| c.len() >= min_size)
        .map(|c| {
            let members: Vec<usize> = c.iter().map(|&k| candidates[k]).collect();
            let mut depths: Vec<f64> = members
                .iter()
                .map(|&i| {
                    camera_from_world
                        .transform_point(&reconstruction.points[i].position_in_world)
                        .z
                })
                .collect();
            depths.sort_by(f64::total_cmp);
            let pixels = members.iter().filter_map(|&i| {
                reconstruction.points[i]
                    .observations
                    .iter()
                    .find(|o| o.frame == at.frame)
                    .map(|o| o.pixel)
            });
            let pixels: Vec<_> = pixels.collect();
            let fill = Box2d::enclosing(pixels.iter())
                .and_then(|e| e.intersection(bbox))
                .map_or(0.0, |e| e.area() / box_area);
            (depths[depths.len() / 2], fill, members)
        })
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let chosen = scored
        .iter()
        .position(|(_, fill, _)| *fill >= config.min_fill)
        .or_else(|| (0..scored.len()).max_by(|&a, &b| scored[a].1.total_cmp(&scored[b].1)));
    match chosen {
        Some(k) => {
            let (median_depth, fill, mut points) = scored.swap_remove(k);
            points.sort_unstable();
            LocalCluster {
                at,
                candidates,
                points,
                median_depth,
                fill,
            }
        }
        None => empty,
    }
}
