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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::cluster::synthetic::kitti_like_camera;
    use crate::reconstruction::{PointObservation, ReconstructedFrame, ScaleSource, ScenePoint};
    use crate::{CameraFromWorld, Plane};
    use nalgebra::{Unit, Vector3};
    use rand::{Rng, SeedableRng};

    /// Points filling the faces of a `length` (along z) × `width` (along x) × 1.5 m block at `(x, z)`, on the
    /// road at y = 1.65.
    pub(crate) fn block(
        x: f64,
        z: f64,
        width: f64,
        length: f64,
        count: usize,
        seed: u64,
    ) -> Vec<Point3<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|k| {
                let (a, b): (f64, f64) = (rng.random_range(-0.5..0.5), rng.random_range(0.25..1.5)); // body above the sills
                match k % 2 {
                    0 => Point3::new(x - 0.5 * width, 1.65 - b, z + a * length), // the side facing the camera
                    _ => Point3::new(x + a * width, 1.65 - b, z - 0.5 * length), // the rear
                }
            })
            .collect()
    }

    /// A one-frame reconstruction (camera at the origin) whose points are all observed in box 0.
    pub(crate) fn one_frame(points: &[Point3<f64>]) -> Reconstruction {
        let camera = kitti_like_camera();
        let points = points
            .iter()
            .map(|p| ScenePoint {
                position_in_world: *p,
                observations: vec![PointObservation {
                    frame: 0,
                    pixel: camera.project(p).unwrap_or(nalgebra::Point2::origin()),
                    box_index: Some(0),
                }],
                status: PointStatus::Static,
                reprojection_rmse: 0.5,
                intensity: 0,
            })
            .collect();
        Reconstruction {
            camera,
            frames: vec![ReconstructedFrame {
                index: 0,
                camera_from_world: Some(CameraFromWorld::identity()),
            }],
            points,
            ground_plane: Some(Plane {
                normal: Unit::new_normalize(-Vector3::y()),
                offset: 1.65,
            }),
            scale_source: ScaleSource::GivenPoses,
        }
    }

    #[test]
    fn the_nearest_filling_component_wins_over_a_car_seen_through_the_box() {
        // A car at 12 m, a bigger one behind it at 20 m (its points seen through the box), road points.
        let near = block(3.0, 12.0, 1.7, 4.0, 60, 1);
        let far = block(3.2, 20.0, 1.7, 4.0, 120, 2);
        let road: Vec<Point3<f64>> = (0..40)
            .map(|k| Point3::new(2.0 + 0.05 * k as f64, 1.7, 10.0 + 0.3 * k as f64))
            .collect();
        let all: Vec<Point3<f64>> = near.iter().chain(&far).chain(&road).copied().collect();
        let reconstruction = one_frame(&all);
        let camera = &reconstruction.camera;
        let bbox = Box2d::enclosing(
            near.iter()
                .filter_map(|p| camera.project(p))
                .collect::<Vec<_>>()
                .iter(),
        )
        .unwrap();
        let index = BoxPointIndex::new(&reconstruction);
        let local = cluster_box(
            &reconstruction,
            &index,
            BoxRef {
                frame: 0,
                box_index: 0,
            },
            &bbox,
            0.9,
            &LocalClusterConfig::default(),
        );
        assert!(
            local.candidates.len() <= near.len() + far.len(),
            "road points removed: {}",
            local.candidates.len()
        );
        let from_near = local.points.iter().filter(|&&i| i < near.len()).count();
        assert_eq!(
            from_near,
            local.points.len(),
            "{} of {} chosen points are on the near car",
            from_near,
            local.points.len()
        );
        assert!(
            from_near as f64 >= 0.9 * near.len() as f64,
            "kept {from_near} of {} near points",
            near.len()
        );
        assert!(
            (local.median_depth - 12.0).abs() < 2.5,
            "median depth {}",
            local.median_depth
        );
    }
}
