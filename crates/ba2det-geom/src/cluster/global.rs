//! Stage 2 of DoubleClustering: one point cluster per object, across frames and tracks.

use std::collections::{BTreeSet, HashMap};

use nalgebra::Point2;
use petgraph::unionfind::UnionFind;
use serde::{Deserialize, Serialize};

use super::ClusterConfig;
use super::components::radius_components;
use super::local::{BoxPointIndex, LocalCluster, cluster_box, is_candidate};
use crate::boxfit::{ClassPriors, RectangleCriterion, fit_rectangle};
use crate::reconstruction::PointStatus;
use crate::track2d::{BoxRef, LabelledBox, Track2d};
use crate::{Reconstruction, polygon};

/// What stage 2 concluded about an object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ClusterOutcome {
    /// A plausible static object with enough points: ready for box fitting.
    Object,
    /// Most of the points seen in its boxes are dynamic: no static cluster (2D-only for now).
    Moving,
    /// Fewer than the minimum number of points survived (2D-only).
    TooFewPoints,
    /// Larger in bird's-eye view than any object of its class (two objects merged, a wall): rejected.
    Implausible {
        /// Longer side of the minimum-area rectangle, metres.
        length: f64,
        /// Shorter side, metres.
        width: f64,
    },
}

/// One object: the tracks that show it, their boxes, and its point cluster in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectCluster {
    /// Index in the returned list.
    pub id: usize,
    /// Class of its tracks.
    pub class: String,
    /// The [`Track2d::id`]s merged into this object.
    pub tracks: Vec<usize>,
    /// Every box of those tracks, sorted.
    pub boxes: Vec<BoxRef>,
    /// Its points (indices into the reconstruction, sorted); empty unless [`ClusterOutcome::Object`] or
    /// [`ClusterOutcome::Implausible`].
    pub points: Vec<usize>,
    /// Fraction of the off-ground points seen in its boxes that are dynamic.
    pub dynamic_fraction: f64,
    /// The verdict.
    pub outcome: ClusterOutcome,
}

/// Both stages: stage 1 on every box of every track, then stage 2 (see the module docs of [`super`]).
///
/// `boxes_per_frame[frame]` is the box list the reconstruction's `box_index` refers to; `tracks` come from
/// [`crate::track2d::link_tracks`]. Every track ends in exactly one returned object.
pub fn double_cluster(
    reconstruction: &Reconstruction,
    boxes_per_frame: &[Vec<LabelledBox>],
    tracks: &[Track2d],
    config: &ClusterConfig,
    priors: &ClassPriors,
) -> Vec<ObjectCluster> {
    let index = BoxPointIndex::new(reconstruction);
    let per_track: Vec<TrackCluster> = tracks
        .iter()
        .map(|t| cluster_track(reconstruction, &index, boxes_per_frame, t, config))
        .collect();
    let merged = merge_tracks(reconstruction, tracks, &per_track, config);
    let mut objects: Vec<ObjectCluster> = merged
        .into_iter()
        .map(|members| {
            let class = tracks[members[0]].class.clone();
            let mut boxes: Vec<BoxRef> = members
                .iter()
                .flat_map(|&t| tracks[t].boxes.iter().copied())
                .collect();
            boxes.sort_unstable();
            let points: BTreeSet<usize> = members
                .iter()
                .flat_map(|&t| per_track[t].points.iter().copied())
                .collect();
            let (dynamic, seen) = members.iter().fold((0usize, 0usize), |(d, s), &t| {
                (d + per_track[t].dynamic_seen, s + per_track[t].off_ground_seen)
            });
            let dynamic_fraction = if seen == 0 {
                0.0
            } else {
                dynamic as f64 / seen as f64
            };
            let mut points: Vec<usize> = points.into_iter().collect();
            let outcome = if seen > 0 && dynamic_fraction >= config.global.moving_fraction {
                points.clear();
                ClusterOutcome::Moving
            } else if points.len() < config.global.min_points {
                points.clear();
                ClusterOutcome::TooFewPoints
            } else {
                plausibility(reconstruction, &points, &class, config, priors)
            };
            ObjectCluster {
                id: 0,
                class,
                tracks: members,
                boxes,
                points,
                dynamic_fraction,
                outcome,
            }
        })
        .collect();
    objects.sort_by_key(|o| o.boxes.first().copied());
    for (id, o) in objects.iter_mut().enumerate() {
        o.id = id;
    }
    objects
}

/// The per-track result of stage 2's first half.
#[derive(Debug, Clone, Default)]
struct TrackCluster {
    points: Vec<usize>,
    frames: BTreeSet<usize>,
    dynamic_seen: usize,
    off_ground_seen: usize,
}

fn cluster_track(
    reconstruction: &Reconstruction,
    index: &BoxPointIndex,
    boxes_per_frame: &[Vec<LabelledBox>],
    track: &Track2d,
    config: &ClusterConfig,
) -> TrackCluster {
    let radius = config.radius(&track.class);
    let locals: Vec<LocalCluster> = track
        .boxes
        .iter()
        .filter_map(|&at| {
            let b = boxes_per_frame.get(at.frame)?.get(at.box_index)?;
            Some(cluster_box(
                reconstruction,
                index,
                at,
                &b.bbox,
                radius * config.local.radius_factor,
                &config.local,
            ))
        })
        .collect();
    let mut seen: HashMap<usize, usize> = HashMap::new();
    let mut chosen: HashMap<usize, usize> = HashMap::new();
    for local in &locals {
        for &p in &local.candidates {
            *seen.entry(p).or_default() += 1;
        }
        for &p in &local.points {
            *chosen.entry(p).or_default() += 1;
        }
    }
    let (mut dynamic_seen, mut off_ground_seen) = (0, 0);
    for &at in &track.boxes {
        for &p in index.points_in(at) {
            match reconstruction.points[p].status {
                PointStatus::Dynamic => {
                    dynamic_seen += 1;
                    off_ground_seen += 1;
                }
                PointStatus::Static if is_candidate(reconstruction, p, config.local.ground_margin) => {
                    off_ground_seen += 1;
                }
                _ => {}
            }
        }
    }
    let mut kept: Vec<usize> = chosen
        .iter()
        .filter(|(p, votes)| **votes as f64 >= config.global.min_vote_ratio * seen[*p] as f64)
        .map(|(p, _)| *p)
        .collect();
    kept.sort_unstable();
    let positions: Vec<_> = kept
        .iter()
        .map(|&p| reconstruction.points[p].position_in_world)
        .collect();
    // The one object of the track: the component with the most votes.
    let best = radius_components(&positions, radius)
        .into_iter()
        .max_by_key(|c| c.iter().map(|&k| chosen[&kept[k]]).sum::<usize>());
    let mut points: Vec<usize> = best.unwrap_or_default().into_iter().map(|k| kept[k]).collect();
    points.sort_unstable();
    let frames = track.boxes.iter().map(|b| b.frame).collect();
    TrackCluster {
        points,
        frames,
        dynamic_seen,
        off_ground_seen,
    }
}

/// Groups of track ids that are one object: same class, never in the same frame, overlapping clusters.
fn merge_tracks(
    reconstruction: &Reconstruction,
    tracks: &[Track2d],
    per_track: &[TrackCluster],
    config: &ClusterConfig,
) -> Vec<Vec<usize>> {
    let hulls: Vec<Vec<Point2<f64>>> = per_track
        .iter()
        .map(|t| {
            let bev: Vec<Point2<f64>> = t
                .points
                .iter()
                .map(|&p| {
                    let q = reconstruction.points[p].position_in_world;
                    Point2::new(q.x, q.z)
                })
                .collect();
            polygon::convex_hull(&bev)
        })
        .collect();
    let mut union_find = UnionFind::<usize>::new(tracks.len());
    let min_points = config.global.min_points;
    for a in 0..tracks.len() {
        for b in a + 1..tracks.len() {
            let (ta, tb) = (&per_track[a], &per_track[b]);
            if tracks[a].class != tracks[b].class
                || ta.points.len() < min_points
                || tb.points.len() < min_points
                || !ta.frames.is_disjoint(&tb.frames)
            {
                continue;
            }
            let shared = ta
                .points
                .iter()
                .filter(|p| tb.points.binary_search(p).is_ok())
                .count();
            let point_overlap = shared as f64 / ta.points.len().min(tb.points.len()) as f64;
            let hull_overlap = if hulls[a].len() >= 3 && hulls[b].len() >= 3 {
                let smaller = polygon::area(&hulls[a]).min(polygon::area(&hulls[b])).max(1e-6);
                polygon::intersection_area(&hulls[a], &hulls[b]) / smaller
            } else {
                0.0
            };
            if point_overlap.max(hull_overlap) >= config.global.merge_overlap {
                union_find.union(a, b);
            }
        }
    }
    let mut groups: HashMap<usize, Vec<usize>> = HashMap::new();
    for (t, root) in union_find.into_labeling().into_iter().enumerate() {
        groups.entry(root).or_default().push(t);
    }
    let mut groups: Vec<Vec<usize>> = groups.into_values().collect();
    groups.sort();
    groups
}

fn plausibility(
    reconstruction: &Reconstruction,
    points: &[usize],
    class: &str,
    config: &ClusterConfig,
    priors: &ClassPriors,
) -> ClusterOutcome {
    let bev: Vec<Point2<f64>> = points
        .iter()
        .map(|&p| {
            let q = reconstruction.points[p].position_in_world;
            Point2::new(q.x, q.z)
        })
        .collect();
    let (Some(prior), Some(rectangle)) = (
        priors.get(class).and_then(crate::boxfit::PriorSetting::sizes),
        fit_rectangle(&bev, RectangleCriterion::MinArea, 1.0, 0.0, 0.0),
    ) else {
        return ClusterOutcome::Object;
    };
    let length = rectangle.extent[0].max(rectangle.extent[1]);
    let width = rectangle.extent[0].min(rectangle.extent[1]);
    let factor = config.global.max_size_factor;
    if length > factor * prior.max.length || width > factor * prior.max.width {
        ClusterOutcome::Implausible { length, width }
    } else {
        ClusterOutcome::Object
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Box2d;
    use crate::boxfit::BoxFitConfig;
    use crate::cluster::local::tests::{block, one_frame};

    fn one_track(reconstruction: &Reconstruction) -> (Vec<Vec<LabelledBox>>, Vec<Track2d>) {
        let camera = &reconstruction.camera;
        let pixels: Vec<_> = reconstruction
            .points
            .iter()
            .filter_map(|p| camera.project(&p.position_in_world))
            .collect();
        let bbox = Box2d::enclosing(pixels.iter()).unwrap();
        let boxes = vec![vec![LabelledBox {
            bbox,
            class: "Car".into(),
            track_id: Some(7),
        }]];
        let tracks = vec![Track2d {
            id: 0,
            class: "Car".into(),
            label_track_id: Some(7),
            boxes: vec![BoxRef {
                frame: 0,
                box_index: 0,
            }],
        }];
        (boxes, tracks)
    }

    #[test]
    fn two_touching_cars_in_one_box_are_rejected_as_implausible() {
        // Two cars parked side by side along x, 0.3 m apart: one component, 3.7 m wide.
        let mut points = block(3.0, 14.0, 1.7, 4.2, 150, 3);
        points.extend(block(5.0, 14.0, 1.7, 4.2, 150, 4));
        // The second car's side faces the camera too: fill it so the gap is bridged.
        points.extend((0..30).map(|k| nalgebra::Point3::new(4.0, 1.0, 12.0 + 0.14 * k as f64)));
        let reconstruction = one_frame(&points);
        let (boxes, tracks) = one_track(&reconstruction);
        let priors = BoxFitConfig::default().priors;
        let objects = double_cluster(
            &reconstruction,
            &boxes,
            &tracks,
            &ClusterConfig::default(),
            &priors,
        );
        assert_eq!(objects.len(), 1);
        match objects[0].outcome {
            ClusterOutcome::Implausible { length, width } => {
                assert!(width > 2.4 && length > 3.5, "{length} × {width}")
            }
            other => panic!(
                "expected an implausible cluster, got {other:?} with {} points",
                objects[0].points.len()
            ),
        }
    }

    #[test]
    fn one_car_is_a_plausible_object() {
        let reconstruction = one_frame(&block(3.0, 14.0, 1.7, 4.2, 150, 5));
        let (boxes, tracks) = one_track(&reconstruction);
        let priors = BoxFitConfig::default().priors;
        let objects = double_cluster(
            &reconstruction,
            &boxes,
            &tracks,
            &ClusterConfig::default(),
            &priors,
        );
        assert_eq!(objects[0].outcome, ClusterOutcome::Object);
        assert!(
            objects[0].points.len() >= 140,
            "{} points",
            objects[0].points.len()
        );
    }
}
