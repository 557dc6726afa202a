//! The tracker: per-frame filtering, association, Kalman updates, track birth and output.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::track3d::association::{assign, bev_giou, could_overlap, nms_3d};
use crate::track3d::config::{FallbackAssociation, Tracker3dConfig};
use crate::track3d::kalman::BoxKalman;
use crate::{Box3d, CameraFromCamera, CameraFromWorld, GeometryError};

/// One 3D detection of one frame, in that frame's camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection3d {
    /// The box in the camera frame of its image (KITTI convention).
    pub box_in_camera: Box3d,
    /// Detector confidence; compared with [`Tracker3dConfig::min_score`].
    pub score: f64,
}

/// One track as the tracker holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct Track3d {
    /// Unique id, in birth order from 0.
    pub id: u64,
    /// Kalman state (world frame).
    pub filter: BoxKalman,
    /// Number of frames a detection was matched to this track (its first detection included).
    pub hits: u32,
    /// Frames since the last match (0 when matched in the latest frame).
    pub frames_since_match: u32,
    /// Frame of the first detection.
    pub first_frame: u32,
    /// Frame of the latest match.
    pub last_matched_frame: u32,
}

/// One reported track in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackedBox {
    /// Track id.
    pub track_id: u64,
    /// Filtered box in the world frame.
    pub box_in_world: Box3d,
    /// The same box in this frame's camera frame.
    pub box_in_camera: Box3d,
    /// Centre velocity in the world frame, m/s.
    pub velocity_in_world: Vector3<f64>,
    /// Whether a detection was matched to the track in this frame.
    pub matched: bool,
    /// Index of the matched detection in the slice given to [`Tracker3d::update`].
    pub detection_index: Option<usize>,
    /// Score of the matched detection.
    pub score: Option<f64>,
    /// Whether the matched detection's yaw was flipped by π to agree with the track.
    pub yaw_flipped: bool,
    /// Matches so far.
    pub hits: u32,
}

/// ImmortalTracker-style 3D multi-object tracker for one object class.
///
/// Feed the frames in increasing order with [`Tracker3d::update`]. Run one tracker per class.
#[derive(Debug, Clone)]
pub struct Tracker3d {
    config: Tracker3dConfig,
    tracks: Vec<Track3d>,
    next_id: u64,
    last_frame: Option<u32>,
}

impl Tracker3d {
    /// A tracker with no tracks.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when the config does not validate ([`Tracker3dConfig::validate`]).
    pub fn new(config: Tracker3dConfig) -> Result<Self, GeometryError> {
        config.validate()?;
        Ok(Self {
            config,
            tracks: Vec::new(),
            next_id: 0,
            last_frame: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Tracker3dConfig {
        &self.config
    }

    /// Every track held, reported or not.
    pub fn tracks(&self) -> &[Track3d] {
        &self.tracks
    }

    /// Processes one frame: predicts every track to `frame`, filters the detections (score, 3D NMS), associates
    /// them (3D IoU, then the optional fallback), updates the matched tracks, starts tracks for the unmatched
    /// detections and returns the tracks the output policy reports, sorted by id.
    ///
    /// `camera_from_world` is this frame's ego pose; the world frame must be a camera-style frame with y down
    /// (KITTI camera 0 of the first image), so that yaw stays a rotation about the vertical. Without ego poses pass
    /// the identity: the tracking then happens in the camera frame and ego motion appears as object motion.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when `frame` does not increase, or a detection has a non-finite field or a
    /// non-positive size.
    pub fn update(
        &mut self,
        frame: u32,
        camera_from_world: &CameraFromWorld,
        detections: &[Detection3d],
    ) -> Result<Vec<TrackedBox>, GeometryError> {
        if let Some(last) = self.last_frame
            && frame <= last
        {
            return Err(GeometryError::Invalid {
                what: "tracker frame (must increase)",
                value: format!("{frame} after {last}"),
            });
        }
        for (i, d) in detections.iter().enumerate() {
            let b = &d.box_in_camera;
            let dims = b.dimensions;
            let finite = d.score.is_finite()
                && b.bottom_center.iter().all(|v| v.is_finite())
                && b.yaw.is_finite()
                && [dims.height, dims.width, dims.length]
                    .iter()
                    .all(|v| v.is_finite() && *v > 0.0);
            if !finite {
                return Err(GeometryError::Invalid {
                    what: "tracker detection",
                    value: format!("frame {frame} detection {i}: {d:?}"),
                });
            }
        }
        let dt = self
            .last_frame
            .map_or(0.0, |last| f64::from(frame - last) * self.config.frame_interval_s);
        self.last_frame = Some(frame);

        // The world frame is a camera-style frame, so boxes move between the two with `Box3d::transformed`.
        let world_from_camera: CameraFromCamera = camera_from_world.inverse().relabel();
        let camera_from_world_boxes: CameraFromCamera = camera_from_world.relabel();

        // Detections: score filter then 3D NMS, kept in their input indices.
        let candidates: Vec<usize> = (0..detections.len())
            .filter(|&i| detections[i].score >= self.config.min_score)
            .collect();
        let boxes: Vec<Box3d> = candidates
            .iter()
            .map(|&i| detections[i].box_in_camera.transformed(&world_from_camera))
            .collect();
        let scores: Vec<f64> = candidates.iter().map(|&i| detections[i].score).collect();
        let kept = nms_3d(&boxes, &scores, self.config.nms_iou);
        let det_boxes: Vec<Box3d> = kept.iter().map(|&k| boxes[k]).collect();
        let det_index: Vec<usize> = kept.iter().map(|&k| candidates[k]).collect();

        // Predict.
        let noise = self.config.noise;
        for track in &mut self.tracks {
            if dt > 0.0 {
                track.filter.predict(dt, &noise);
            }
        }
        let predicted: Vec<Box3d> = self.tracks.iter().map(|t| t.filter.box_in_world()).collect();

        // Stage 1: 1 − 3D IoU.
        let iou_costs: Vec<Vec<Option<f64>>> = predicted
            .iter()
            .map(|p| {
                det_boxes
                    .iter()
                    .map(|d| could_overlap(p, d).then(|| 1.0 - crate::iou::iou_3d(p, d)))
                    .collect()
            })
            .collect();
        let mut pairs = assign(&iou_costs, det_boxes.len(), self.config.max_iou_cost);

        // Stage 2: the fallback on what is left.
        if self.config.fallback != FallbackAssociation::None {
            let free_tracks: Vec<usize> = (0..predicted.len())
                .filter(|t| !pairs.iter().any(|&(pt, _)| pt == *t))
                .collect();
            let free_dets: Vec<usize> = (0..det_boxes.len())
                .filter(|d| !pairs.iter().any(|&(_, pd)| pd == *d))
                .collect();
            let (costs, max_cost): (Vec<Vec<Option<f64>>>, f64) = match self.config.fallback {
                FallbackAssociation::None => (Vec::new(), 0.0),
                FallbackAssociation::BevGiou { max_cost } => (
                    free_tracks
                        .iter()
                        .map(|&t| {
                            free_dets
                                .iter()
                                .map(|&d| {
                                    let (p, b) = (&predicted[t], &det_boxes[d]);
                                    let close = (p.center() - b.center()).norm()
                                        < 2.0 * (p.dimensions.length + b.dimensions.length);
                                    close.then(|| 1.0 - bev_giou(p, b))
                                })
                                .collect()
                        })
                        .collect(),
                    max_cost,
                ),
                FallbackAssociation::CenterDistance { max_distance_m } => (
                    free_tracks
                        .iter()
                        .map(|&t| {
                            free_dets
                                .iter()
                                .map(|&d| Some((predicted[t].center() - det_boxes[d].center()).norm()))
                                .collect()
                        })
                        .collect(),
                    max_distance_m,
                ),
            };
            for (ft, fd) in assign(&costs, free_dets.len(), max_cost) {
                pairs.push((free_tracks[ft], free_dets[fd]));
            }
        }

        // Update the matched tracks, age the others.
        let mut matched_detection: Vec<Option<(usize, bool)>> = vec![None; self.tracks.len()];
        for &(t, d) in &pairs {
            let flipped = self.tracks[t].filter.update(&det_boxes[d], &noise);
            matched_detection[t] = Some((d, flipped));
        }
        for (track, matched) in self.tracks.iter_mut().zip(&matched_detection) {
            if matched.is_some() {
                track.hits += 1;
                track.frames_since_match = 0;
                track.last_matched_frame = frame;
            } else {
                track.frames_since_match = track.frames_since_match.saturating_add(1);
            }
        }

        // Births.
        for (d, det_box) in det_boxes.iter().enumerate() {
            if pairs.iter().any(|&(_, pd)| pd == d) {
                continue;
            }
            self.tracks.push(Track3d {
                id: self.next_id,
                filter: BoxKalman::new(det_box, &noise),
                hits: 1,
                frames_since_match: 0,
                first_frame: frame,
                last_matched_frame: frame,
            });
            matched_detection.push(Some((d, false)));
            self.next_id += 1;
        }

        // Output.
        let policy = self.config.output;
        let mut out = Vec::new();
        for (track, matched) in self.tracks.iter().zip(&matched_detection) {
            if track.hits < policy.min_hits || track.frames_since_match > policy.max_frames_since_match {
                continue;
            }
            let box_in_world = track.filter.box_in_world();
            let det = matched.map(|(d, _)| det_index[d]);
            out.push(TrackedBox {
                track_id: track.id,
                box_in_world,
                box_in_camera: box_in_world.transformed(&camera_from_world_boxes),
                velocity_in_world: track.filter.velocity(),
                matched: matched.is_some(),
                detection_index: det,
                score: det.map(|i| detections[i].score),
                yaw_flipped: matched.is_some_and(|(_, f)| f),
                hits: track.hits,
            });
        }

        // Forget tracks only when asked to (ImmortalTracker keeps them all).
        if let Some(max) = self.config.max_unmatched_frames {
            self.tracks.retain(|t| t.frames_since_match <= max);
        }
        out.sort_by_key(|t| t.track_id);
        Ok(out)
    }
}
