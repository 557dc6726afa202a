//! Detections → world-frame 3D tracks → keypoints in their 2D boxes → object-centric local BA per track.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use ba2det_data::kitti::dataset::Sequence;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::object_ba::{
    HeadingSource, ObjectFrame, ObjectObservation, ObjectTrack, refine_object_track,
};
use ba2det_geom::sfm::tracker::{GrayImage, KltTracker, Track};
use ba2det_geom::track3d::{Detection3d, Tracker3d};
use ba2det_geom::{Box2d, Box3d, PinholeCamera, WorldFromCamera};
use serde::{Deserialize, Serialize};

use super::config::{KeypointConfig, LbaConfig};
use super::gate::{GateCandidate, gate_labels};
use crate::PipelineError;

/// One frame of a refined track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackFrame {
    /// The frame's index in the label file ([`ba2det_data::kitti::dataset::Frame::index`]).
    pub frame: u32,
    /// Its position in `sequence.frames` (and in the detection and pose lists).
    pub position: usize,
    /// Index of the matched detection in `detections[position]`.
    pub detection_index: usize,
    /// The detector's box in this frame's camera frame.
    pub detected_box: Box3d,
    /// The detector's 2D box.
    pub detected_bbox: Box2d,
    /// The detector's score.
    pub score: f64,
    /// The track's final box in the camera frame: refined by local BA when [`RefinedTrack::refined`], else the
    /// detector's box.
    pub box_in_camera: Box3d,
}

/// One 3D track of a sequence and what local BA made of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefinedTrack {
    /// Track id, unique in the sequence (trackers run per class; ids are renumbered in order of birth per class).
    pub id: u64,
    /// Class of its detections.
    pub class: ObjectClass,
    /// The frames where a detection was matched to the track, in frame order.
    pub frames: Vec<TrackFrame>,
    /// Whether local BA took the heading from the direction of motion (the object moved far and fast enough).
    pub moving: bool,
    /// Whether local BA ran and its boxes are the track's boxes.
    pub refined: bool,
    /// Whether the heading of the boxes is known only modulo π (every track but the moving refined ones).
    pub heading_modulo_pi: bool,
    /// Keypoints given to local BA (features assigned to the track in at least two frames).
    pub keypoints: usize,
    /// Their observations.
    pub observations: usize,
    /// Fraction of the keypoint observations that ended as inliers of the first local BA (below
    /// [`KeypointConfig::min_inlier_fraction`] the track was refined again without keypoints, and `keypoints`
    /// and `observations` are 0).
    pub inlier_fraction: Option<f64>,
    /// Root-mean-square reprojection error of the inlier observations after local BA, pixels.
    pub rmse_px: Option<f64>,
    /// Why local BA did not run or failed, when it did not refine the track.
    pub skipped: Option<String>,
}

/// Everything [`refine_sequence`] computed for one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefinedSequence {
    /// One line per line of `sequence.labels`, in its order: the given 2D box, class, truncation, occlusion and
    /// track id, with the 3D box of the refined track gated to it (2D-only when none matched; DontCare 2D-only).
    pub labels: Vec<TrackedObject>,
    /// Label track ids whose 3D boxes have their heading known only modulo π.
    pub modulo_pi_tracks: BTreeSet<i64>,
    /// The 3D tracks.
    pub tracks: Vec<RefinedTrack>,
    /// Detections left after the score filter and the depth cap.
    pub kept_detections: usize,
}

/// Detections that pass the score filter, the depth cap and carry a 3D box: `(frame position, index)` pairs.
pub fn kept_detections(detections: &[Vec<KittiObject>], config: &LbaConfig) -> Vec<Vec<usize>> {
    detections
        .iter()
        .map(|frame| {
            frame
                .iter()
                .enumerate()
                .filter(|(_, d)| {
                    d.class != ObjectClass::DontCare
                        && d.score.unwrap_or(1.0) >= config.min_score
                        && d.has_3d()
                        && config.depth_kept(d.location.z)
                })
                .map(|(i, _)| i)
                .collect()
        })
        .collect()
}

/// Tracks the kept detections in the world frame, refines every long-enough track by object-centric local BA on
/// KLT keypoints inside its 2D boxes, and gates the tracks' 3D boxes onto the sequence's 2D labels.
///
/// `detections[i]` are the detector's boxes (camera frame, with `score` and image `bbox`) of `sequence.frames[i]`,
/// `world_from_camera[i]` that frame's ego pose (a camera-style world, y down). Images are read only when some
/// track is long enough to refine.
///
/// # Errors
/// [`PipelineError::Invalid`] when the lists' lengths disagree with the frames; [`PipelineError::Image`] for an
/// image that does not decode; [`PipelineError::Geometry`] when the tracker refuses a config or a detection.
pub fn refine_sequence(
    sequence: &Sequence,
    world_from_camera: &[WorldFromCamera],
    detections: &[Vec<KittiObject>],
    config: &LbaConfig,
    progress: bool,
) -> Result<RefinedSequence, PipelineError> {
    let refinable = track_detections(sequence, world_from_camera, detections, config)?
        .iter()
        .any(|t| t.frames.len() >= config.min_track_frames.max(2));
    let features = if refinable {
        Some(track_features(sequence, &config.keypoints, progress)?)
    } else {
        None
    };
    refine_with_features(
        sequence,
        world_from_camera,
        detections,
        features.as_deref(),
        config,
    )
}

/// [`refine_sequence`] with the feature tracks given (`first_frame` and pixels indexed by position in
/// `sequence.frames`) instead of tracked from the images; `None` refines the tracks from their boxes alone.
///
/// # Errors
/// As [`refine_sequence`], without the image errors.
pub fn refine_with_features(
    sequence: &Sequence,
    world_from_camera: &[WorldFromCamera],
    detections: &[Vec<KittiObject>],
    features: Option<&[Track]>,
    config: &LbaConfig,
) -> Result<RefinedSequence, PipelineError> {
    let mut tracks = track_detections(sequence, world_from_camera, detections, config)?;
    for track in &mut tracks {
        refine_track(
            track,
            &sequence.camera,
            world_from_camera,
            features.unwrap_or(&[]),
            config,
        );
    }
    let candidates = track_candidates(&tracks, sequence.frames.len(), &sequence.camera);
    let (labels, modulo_pi_tracks) = gate_labels(
        sequence,
        &candidates,
        config.gate_iou,
        config.gate_edge_tolerance_px,
    );
    Ok(RefinedSequence {
        labels,
        modulo_pi_tracks,
        tracks,
        kept_detections: kept_detections(detections, config).iter().map(Vec::len).sum(),
    })
}

/// One tracker per class over the kept detections; the tracks with their matched frames (unrefined yet).
fn track_detections(
    sequence: &Sequence,
    world_from_camera: &[WorldFromCamera],
    detections: &[Vec<KittiObject>],
    config: &LbaConfig,
) -> Result<Vec<RefinedTrack>, PipelineError> {
    let n = sequence.frames.len();
    if detections.len() != n || world_from_camera.len() != n {
        return Err(PipelineError::Invalid {
            path: PathBuf::from(&sequence.name),
            reason: format!(
                "{n} frames but {} detection lists and {} poses",
                detections.len(),
                world_from_camera.len()
            ),
        });
    }
    let kept = &kept_detections(detections, config);
    let classes: BTreeSet<ObjectClass> = kept
        .iter()
        .zip(detections)
        .flat_map(|(k, d)| k.iter().map(|&i| d[i].class.clone()))
        .collect();
    let mut tracks = Vec::new();
    for class in classes {
        let mut tracker = Tracker3d::new(config.tracker3d.clone())?;
        let mut by_id: BTreeMap<u64, usize> = BTreeMap::new();
        for (position, frame) in sequence.frames.iter().enumerate() {
            let indices: Vec<usize> = kept[position]
                .iter()
                .copied()
                .filter(|&i| detections[position][i].class == class)
                .collect();
            let input: Vec<Detection3d> = indices
                .iter()
                .filter_map(|&i| {
                    let d = &detections[position][i];
                    d.box3d().map(|b| Detection3d {
                        box_in_camera: b,
                        score: d.score.unwrap_or(1.0),
                    })
                })
                .collect();
            let camera_from_world = world_from_camera[position].inverse();
            for out in tracker.update(frame.index, &camera_from_world, &input)? {
                let Some(local) = out.detection_index else {
                    continue;
                };
                let index = indices[local];
                let d = &detections[position][index];
                let Some(detected_box) = d.box3d() else {
                    continue;
                };
                let slot = *by_id.entry(out.track_id).or_insert_with(|| {
                    tracks.push(RefinedTrack {
                        id: 0,
                        class: class.clone(),
                        frames: Vec::new(),
                        moving: false,
                        refined: false,
                        heading_modulo_pi: true,
                        keypoints: 0,
                        observations: 0,
                        inlier_fraction: None,
                        rmse_px: None,
                        skipped: None,
                    });
                    tracks.len() - 1
                });
                tracks[slot].frames.push(TrackFrame {
                    frame: frame.index,
                    position,
                    detection_index: index,
                    detected_box,
                    detected_bbox: d.bbox,
                    score: d.score.unwrap_or(1.0),
                    box_in_camera: detected_box,
                });
            }
        }
    }
    for (id, t) in tracks.iter_mut().enumerate() {
        t.id = id as u64;
    }
    Ok(tracks)
}

/// KLT feature tracks through every frame of the sequence (`first_frame` is a frame position).
fn track_features(
    sequence: &Sequence,
    config: &KeypointConfig,
    progress: bool,
) -> Result<Vec<Track>, PipelineError> {
    let bar = progress.then(|| {
        let bar = indicatif::ProgressBar::new(sequence.frames.len() as u64);
        bar.set_message(format!("{}: keypoints", sequence.name));
        bar
    });
    let mut klt = KltTracker::new(config.klt.clone());
    for frame in &sequence.frames {
        let image = image::open(&frame.image_path)
            .map_err(|source| PipelineError::Image {
                path: frame.image_path.clone(),
                source,
            })?
            .to_luma8();
        let (width, height) = image.dimensions();
        let gray = GrayImage::new(width, height, image.as_raw()).map_err(|e| PipelineError::Invalid {
            path: frame.image_path.clone(),
            reason: e.to_string(),
        })?;
        klt.push(gray).map_err(|e| PipelineError::Invalid {
            path: frame.image_path.clone(),
            reason: format!("feature tracking: {e}"),
        })?;
        if let Some(bar) = &bar {
            bar.inc(1);
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(klt.finish())
}

/// The keypoint observations of one track: features inside its shrunk 2D boxes in at least two of its frames,
/// never outside its box while both exist, and with a stable position relative to the box.
pub fn track_observations(
    boxes: &[(usize, Box2d)],
    features: &[Track],
    config: &KeypointConfig,
) -> Vec<ObjectObservation> {
    let (Some(first), Some(last)) = (boxes.first(), boxes.last()) else {
        return Vec::new();
    };
    let (first, last) = (first.0, last.0);
    let m = config.box_margin;
    let mut candidates: Vec<Vec<(usize, nalgebra::Point2<f64>)>> = Vec::new();
    for feature in features {
        if feature.last_frame() < first || feature.first_frame > last {
            continue;
        }
        let mut inside = Vec::new();
        let mut rejected = false;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (k, &(position, b)) in boxes.iter().enumerate() {
            let Some(pixel) = feature.pixel(position) else {
                continue;
            };
            let (w, h) = (b.width().max(1.0), b.height().max(1.0));
            let rel = [(pixel.x - b.x1) / w, (pixel.y - b.y1) / h];
            if !(0.0..=1.0).contains(&rel[0]) || !(0.0..=1.0).contains(&rel[1]) {
                rejected = true;
                break;
            }
            if rel[0] < m || rel[0] > 1.0 - m || rel[1] < m || rel[1] > 1.0 - m {
                continue;
            }
            for a in 0..2 {
                lo[a] = lo[a].min(rel[a]);
                hi[a] = hi[a].max(rel[a]);
            }
            inside.push((k, pixel));
        }
        let drift = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        if !rejected && inside.len() >= 2 && drift <= config.max_relative_drift {
            candidates.push(inside);
        }
    }
    candidates.sort_by_key(|c| std::cmp::Reverse(c.len()));
    candidates.truncate(config.max_points_per_track);
    candidates
        .iter()
        .enumerate()
        .flat_map(|(point_index, obs)| {
            obs.iter().map(move |&(frame_index, pixel)| ObjectObservation {
                frame_index,
                point_index,
                pixel,
            })
        })
        .collect()
}

/// Runs local BA on one track when it is long enough; leaves the detector boxes on failure.
fn refine_track(
    track: &mut RefinedTrack,
    camera: &PinholeCamera,
    world_from_camera: &[WorldFromCamera],
    features: &[Track],
    config: &LbaConfig,
) {
    if track.frames.len() < config.min_track_frames.max(2) {
        track.skipped = Some(format!(
            "{} frames < min_track_frames {}",
            track.frames.len(),
            config.min_track_frames
        ));
        return;
    }
    let boxes: Vec<(usize, Box2d)> = track
        .frames
        .iter()
        .map(|f| (f.position, f.detected_bbox))
        .collect();
    let observations = track_observations(&boxes, features, &config.keypoints);
    let mut object_track = ObjectTrack {
        frames: track
            .frames
            .iter()
            .map(|f| ObjectFrame {
                frame: f.frame,
                camera_from_world: world_from_camera[f.position].inverse(),
                initial_box: f.detected_box,
            })
            .collect(),
        observations,
    };
    track.keypoints = object_track
        .observations
        .iter()
        .map(|o| o.point_index + 1)
        .max()
        .unwrap_or(0);
    track.observations = object_track.observations.len();
    let mut result = refine_object_track(camera, &object_track, &config.object_ba);
    if let Ok(r) = &result {
        let fraction = r.report.inliers as f64 / r.report.observations.max(1) as f64;
        track.inlier_fraction = (r.report.observations > 0).then_some(fraction);
        if r.report.observations > 0 && fraction < config.keypoints.min_inlier_fraction {
            // The keypoints disagree with a rigid object: refine from the boxes and the motion prior alone.
            object_track.observations.clear();
            track.keypoints = 0;
            track.observations = 0;
            result = refine_object_track(camera, &object_track, &config.object_ba);
        }
    }
    match result {
        Ok(result) => {
            for (f, r) in track.frames.iter_mut().zip(&result.frames) {
                f.box_in_camera = r.box_in_camera;
            }
            track.refined = true;
            track.moving = matches!(result.heading, HeadingSource::Motion { .. });
            track.heading_modulo_pi = !track.moving;
            track.rmse_px = (result.report.inliers > 0).then_some(result.report.inlier_rms_px);
        }
        Err(e) => {
            tracing::debug!("track {}: local BA failed: {e}", track.id);
            track.skipped = Some(format!("local BA failed: {e}"));
        }
    }
}

/// The gating candidates of every frame: each track's box with its detected and projected 2D boxes.
fn track_candidates(
    tracks: &[RefinedTrack],
    frames: usize,
    camera: &PinholeCamera,
) -> Vec<Vec<GateCandidate>> {
    let mut candidates: Vec<Vec<GateCandidate>> = vec![Vec::new(); frames];
    for track in tracks {
        for f in &track.frames {
            candidates[f.position].push(GateCandidate {
                class: track.class.clone(),
                bbox: f.detected_bbox,
                projected: f.box_in_camera.project_to_image(camera),
                box_in_camera: f.box_in_camera,
                modulo_pi: track.heading_modulo_pi,
            });
        }
    }
    candidates
}

/// The "before" baseline: the kept raw detections of every frame gated onto the 2D labels directly (no tracking,
/// no local BA; every heading modulo π).
pub fn gate_detections(
    sequence: &Sequence,
    detections: &[Vec<KittiObject>],
    config: &LbaConfig,
) -> (Vec<TrackedObject>, BTreeSet<i64>) {
    let kept = kept_detections(detections, config);
    let candidates: Vec<Vec<GateCandidate>> = kept
        .iter()
        .zip(detections)
        .map(|(k, d)| {
            k.iter()
                .filter_map(|&i| {
                    let det = &d[i];
                    det.box3d().map(|b| GateCandidate {
                        class: det.class.clone(),
                        bbox: det.bbox,
                        projected: b.project_to_image(&sequence.camera),
                        box_in_camera: b,
                        modulo_pi: true,
                    })
                })
                .collect()
        })
        .collect();
    gate_labels(
        sequence,
        &candidates,
        config.gate_iou,
        config.gate_edge_tolerance_px,
    )
}
