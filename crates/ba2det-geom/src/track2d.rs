//! Linking the per-frame 2D boxes of a video into tracks.
//!
//! When the labels carry track ids (KITTI tracking labels, or a 2D tracker run upstream), a track is simply all
//! boxes with the same id. Boxes without an id are linked frame by frame with an appearance-free tracker: the
//! last box of each live track is moved into the new frame with the reconstruction's camera motion (its corners
//! unprojected at the object's depth, transformed by the relative pose and projected again), and tracks and boxes
//! of the same class are matched greedily by 2D IoU (the larger of the IoU with the moved box and with the box
//! where it was, so objects moving with the camera stay linked too). The depth of a box is where the ray through
//! its bottom centre meets the ground plane, or, when its bottom is cut by the image border, the lower quartile
//! of the depths of the static points observed in it.
//!
//! ```text
//!   frame f: box b ──unproject at depth d──▶ 3D quad ──camera_g_from_camera_f──▶ project ──▶ predicted box in g
//! ```

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::reconstruction::PointStatus;
use crate::{Box2d, Reconstruction};

/// One 2D box of one frame, as given to the reconstruction and to DoubleClustering.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelledBox {
    /// The box, pixels.
    pub bbox: Box2d,
    /// Object class, as the KITTI `type` string (`"Car"`, `"Pedestrian"`, …); keys the per-class configs.
    pub class: String,
    /// Track id from the labels, when they have one.
    pub track_id: Option<i64>,
}

/// One box of a track: which frame, and which entry of that frame's box list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BoxRef {
    /// Frame index.
    pub frame: usize,
    /// Index into that frame's box list.
    pub box_index: usize,
}

/// A 2D track: the boxes of one object over time, in frame order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Track2d {
    /// Index of the track in the returned list.
    pub id: usize,
    /// Class of its boxes.
    pub class: String,
    /// The labels' track id, when the track comes from one.
    pub label_track_id: Option<i64>,
    /// Its boxes, in frame order (at most one per frame).
    pub boxes: Vec<BoxRef>,
}

impl Track2d {
    /// Whether the track has a box in `frame`.
    pub fn in_frame(&self, frame: usize) -> bool {
        self.boxes.binary_search_by(|b| b.frame.cmp(&frame)).is_ok()
    }
}

/// How the tracker predicts where a box moves to in the next frame.
///
/// In TOML: `"none"` or `"camera_motion"` (snake_case; the earlier `"None"` / `"CameraMotion"` are still read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionPrediction {
    /// The box stays where it was in the image.
    #[serde(alias = "None")]
    None,
    /// The box is moved by the reconstructed camera motion, as a static object at its estimated depth.
    #[serde(alias = "CameraMotion")]
    CameraMotion,
}

/// Settings of the IoU tracker used for boxes without track ids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Track2dConfig {
    /// Minimum IoU between a predicted and a new box to link them.
    pub min_iou: f64,
    /// A track with no box for more than this many frames is closed.
    pub max_gap_frames: usize,
    /// How boxes are moved between frames (the unmoved box is always tried as well).
    pub prediction: MotionPrediction,
}

impl Default for Track2dConfig {
    /// IoU ≥ 0.3 after camera-motion prediction, gaps up to 3 frames: KITTI-rate video (10 Hz, ~1 m per frame),
    /// where a parked car's box moves by up to tens of pixels per frame near the image border.
    fn default() -> Self {
        Self {
            min_iou: 0.3,
            max_gap_frames: 3,
            prediction: MotionPrediction::CameraMotion,
        }
    }
}

/// Links the boxes of every frame (`boxes_per_frame[frame]`, frames as indexed by the reconstruction) into tracks.
///
/// Boxes with a `track_id` are grouped by `(class, id)`; the others are tracked (see the module docs). Returns the
/// tracks ordered by their first box.
pub fn link_tracks(
    boxes_per_frame: &[Vec<LabelledBox>],
    reconstruction: &Reconstruction,
    config: &Track2dConfig,
) -> Vec<Track2d> {
    let mut tracks: Vec<Track2d> = Vec::new();
    let mut by_label: std::collections::BTreeMap<(String, i64), usize> = std::collections::BTreeMap::new();
    for (frame, boxes) in boxes_per_frame.iter().enumerate() {
        for (box_index, b) in boxes.iter().enumerate() {
            if let Some(id) = b.track_id {
                let slot = *by_label.entry((b.class.clone(), id)).or_insert_with(|| {
                    tracks.push(Track2d {
                        id: 0,
                        class: b.class.clone(),
                        label_track_id: Some(id),
                        boxes: Vec::new(),
                    });
                    tracks.len() - 1
                });
                // One box per frame and track: a duplicated id in one frame starts nothing new, keep the first.
                if tracks[slot].boxes.last().is_none_or(|last| last.frame != frame) {
                    tracks[slot].boxes.push(BoxRef { frame, box_index });
                }
            }
        }
    }
    tracks.extend(track_unlabelled(boxes_per_frame, reconstruction, config));
    tracks.sort_by_key(|t| t.boxes.first().copied());
    for (id, t) in tracks.iter_mut().enumerate() {
        t.id = id;
    }
    tracks
}

fn track_unlabelled(
    boxes_per_frame: &[Vec<LabelledBox>],
    reconstruction: &Reconstruction,
    config: &Track2dConfig,
) -> Vec<Track2d> {
    let mut tracks: Vec<Track2d> = Vec::new();
    let mut open: Vec<usize> = Vec::new();
    for (frame, boxes) in boxes_per_frame.iter().enumerate() {
        open.retain(|&t| {
            tracks[t]
                .boxes
                .last()
                .is_some_and(|b| frame - b.frame <= config.max_gap_frames + 1)
        });
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        for &t in &open {
            let Some(last) = tracks[t].boxes.last().copied() else {
                continue;
            };
            let last_box = &boxes_per_frame[last.frame][last.box_index];
            let predicted = match config.prediction {
                MotionPrediction::None => None,
                MotionPrediction::CameraMotion => predict_box(reconstruction, last, &last_box.bbox, frame),
            };
            for (i, b) in boxes.iter().enumerate() {
                if b.track_id.is_none() && b.class == last_box.class {
                    // The better of "static object moved by the camera" and "box stays": the latter keeps
                    // objects moving along with the camera (a leading car) linked.
                    let iou = predicted
                        .map_or(0.0, |p| p.iou(&b.bbox))
                        .max(last_box.bbox.iou(&b.bbox));
                    if iou >= config.min_iou {
                        candidates.push((iou, t, i));
                    }
                }
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut box_taken = vec![false; boxes.len()];
        let mut track_taken: Vec<usize> = Vec::new();
        for (_, t, i) in candidates {
            if !box_taken[i] && !track_taken.contains(&t) {
                box_taken[i] = true;
                track_taken.push(t);
                tracks[t].boxes.push(BoxRef { frame, box_index: i });
            }
        }
        for (i, b) in boxes.iter().enumerate() {
            if b.track_id.is_none() && !box_taken[i] {
                tracks.push(Track2d {
                    id: 0,
                    class: b.class.clone(),
                    label_track_id: None,
                    boxes: vec![BoxRef { frame, box_index: i }],
                });
                open.push(tracks.len() - 1);
            }
        }
    }
    tracks
}

/// The depth (camera z, metres) of the object in box `at`: where the ray through the box's bottom centre meets
/// the ground plane when the box's bottom edge is inside the image, else the lower quartile of the depths of the
/// static points observed in the box (the object is in front of what is seen through it); `None` without a pose
/// or either cue.
pub fn box_depth(reconstruction: &Reconstruction, at: BoxRef, bbox: &Box2d) -> Option<f64> {
    let camera_from_world = reconstruction.camera_from_world(at.frame)?;
    let camera = &reconstruction.camera;
    let bottom_inside = bbox.y2 < f64::from(camera.height) - 2.0;
    if let (Some(plane), true) = (reconstruction.ground_plane, bottom_inside) {
        let ray_in_camera = camera.ray(&Point2::new(0.5 * (bbox.x1 + bbox.x2), bbox.y2));
        let world_from_camera = camera_from_world.inverse();
        let origin = world_from_camera.transform_point(&nalgebra::Point3::origin());
        let direction = world_from_camera.transform_vector(&ray_in_camera);
        let denominator = plane.normal.dot(&direction);
        if denominator.abs() > 1e-9 {
            let t = -plane.signed_distance(&origin) / denominator;
            if t > 0.0 {
                return Some((ray_in_camera * t).z);
            }
        }
    }
    let mut depths: Vec<f64> = reconstruction
        .points
        .iter()
        .filter(|p| p.status == PointStatus::Static)
        .filter(|p| {
            p.observations
                .iter()
                .any(|o| o.frame == at.frame && o.box_index == Some(at.box_index))
        })
        .map(|p| camera_from_world.transform_point(&p.position_in_world).z)
        .filter(|z| *z > 0.0)
        .collect();
    depths.sort_by(f64::total_cmp);
    depths.get(depths.len() / 4).copied()
}

/// Where the box `bbox` seen at `from` lies in frame `to_frame` if its object is static at [`box_depth`].
pub fn predict_box(
    reconstruction: &Reconstruction,
    from: BoxRef,
    bbox: &Box2d,
    to_frame: usize,
) -> Option<Box2d> {
    let depth = box_depth(reconstruction, from, bbox)?;
    let camera = &reconstruction.camera;
    let to_from_world = reconstruction.camera_from_world(to_frame)?;
    let from_from_world = reconstruction.camera_from_world(from.frame)?;
    let to_from_from = to_from_world * from_from_world.inverse();
    let corners = [
        (bbox.x1, bbox.y1),
        (bbox.x2, bbox.y1),
        (bbox.x2, bbox.y2),
        (bbox.x1, bbox.y2),
    ];
    let projected: Option<Vec<Point2<f64>>> = corners
        .iter()
        .map(|&(u, v)| {
            let point = camera.unproject(&Point2::new(u, v), depth);
            camera.project(&to_from_from.transform_point(&point))
        })
        .collect();
    Box2d::enclosing(projected?.iter())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::synthetic::{SceneConfig, SyntheticScene};

    /// The scene's boxes with only every `stride`-th frame kept (faster apparent motion), with or without ids.
    fn boxes(scene: &SyntheticScene, stride: usize, ids: bool) -> Vec<Vec<LabelledBox>> {
        scene
            .boxes_per_frame
            .iter()
            .enumerate()
            .map(|(f, boxes)| {
                if f % stride != 0 {
                    return Vec::new();
                }
                boxes
                    .iter()
                    .map(|b| LabelledBox {
                        track_id: b.track_id.filter(|_| ids),
                        ..b.clone()
                    })
                    .collect()
            })
            .collect()
    }

    /// Fraction of consecutive box pairs of every GT track (`truth`: the boxes with ids) that `tracks` link.
    fn link_accuracy(truth: &[Vec<LabelledBox>], scene: &SyntheticScene, tracks: &[Track2d]) -> f64 {
        let mut owner = std::collections::HashMap::new();
        for t in tracks {
            for b in &t.boxes {
                owner.insert(*b, t.id);
            }
        }
        let (mut right, mut total) = (0usize, 0usize);
        for track in link_tracks(truth, &scene.reconstruction, &Track2dConfig::default()) {
            for pair in track.boxes.windows(2) {
                total += 1;
                right += usize::from(owner.get(&pair[0]) == owner.get(&pair[1]));
            }
        }
        right as f64 / total.max(1) as f64
    }

    #[test]
    fn label_ids_group_boxes_exactly() {
        let scene = SyntheticScene::generate(&SceneConfig::default()).unwrap();
        let tracks = link_tracks(
            &scene.boxes_per_frame,
            &scene.reconstruction,
            &Track2dConfig::default(),
        );
        let mut ids: Vec<i64> = tracks.iter().filter_map(|t| t.label_track_id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), tracks.len(), "one track per label id");
        for t in &tracks {
            for b in &t.boxes {
                assert_eq!(
                    scene.boxes_per_frame[b.frame][b.box_index].track_id,
                    t.label_track_id
                );
            }
        }
    }

    #[test]
    fn camera_motion_prediction_links_boxes_without_ids() {
        let scene = SyntheticScene::generate(&SceneConfig::default()).unwrap();
        let static_config = Track2dConfig {
            prediction: MotionPrediction::None,
            ..Track2dConfig::default()
        };
        // Every frame (1 m of travel), and every third frame (3 m: boxes near the border jump).
        for (stride, floor) in [(1, 0.98), (3, 0.9)] {
            let truth = boxes(&scene, stride, true);
            let unlabelled = boxes(&scene, stride, false);
            let predicted = link_tracks(&unlabelled, &scene.reconstruction, &Track2dConfig::default());
            let accuracy = link_accuracy(&truth, &scene, &predicted);
            let plain = link_tracks(&unlabelled, &scene.reconstruction, &static_config);
            let plain_accuracy = link_accuracy(&truth, &scene, &plain);
            println!(
                "stride {stride}: linked pairs with camera motion {accuracy:.4}, without {plain_accuracy:.4}"
            );
            assert!(
                accuracy >= floor,
                "stride {stride}: camera-motion tracker links {accuracy:.3} of consecutive pairs"
            );
            assert!(
                accuracy >= plain_accuracy,
                "stride {stride}: prediction {accuracy:.3} should not be worse than none {plain_accuracy:.3}"
            );
        }
    }

    #[test]
    fn predicted_box_follows_a_static_object() {
        let scene = SyntheticScene::generate(&SceneConfig::default()).unwrap();
        let tracks = link_tracks(
            &scene.boxes_per_frame,
            &scene.reconstruction,
            &Track2dConfig::default(),
        );
        let mut ious = Vec::new();
        for t in tracks.iter().filter(|t| !scene.is_moving(t.label_track_id)) {
            for pair in t.boxes.windows(2).filter(|p| p[1].frame == p[0].frame + 1) {
                let from = &scene.boxes_per_frame[pair[0].frame][pair[0].box_index].bbox;
                let to = &scene.boxes_per_frame[pair[1].frame][pair[1].box_index].bbox;
                if let Some(p) = predict_box(&scene.reconstruction, pair[0], from, pair[1].frame) {
                    ious.push(p.iou(to));
                }
            }
        }
        ious.sort_by(f64::total_cmp);
        let median = ious[ious.len() / 2];
        assert!(
            ious.len() > 50 && median > 0.8,
            "median IoU of predicted boxes {median:.3} over {}",
            ious.len()
        );
    }
}
