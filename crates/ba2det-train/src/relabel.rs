//! Relabelling a video with a trained detector: the detector over every frame of a sequence, in frame order.
//!
//! The `lba` stage feeds these detections to the 3D tracker and object-centric local BA, the `retrain` stage
//! turns them into the next round's labels, and `ba2det-cli detect --video` tracks them ([`track_sequence`]).

use ba2det_data::kitti::{KittiObject, Sequence, TrackedObject};
use ba2det_geom::WorldFromCamera;
use ba2det_model::DecodeConfig;
use ba2det_pipeline::lba::{LbaConfig, RefinedSequence, refine_sequence};
use ba2det_pipeline::progress;
use image::RgbImage;
use rayon::prelude::*;

use crate::TrainError;
use crate::batcher::load_rgb;
use crate::inference::Predictor;

/// Runs `predictor` over every frame of `sequence`, `batch` images per forward pass: one list of detections per
/// entry of `sequence.frames` (same order), each a KITTI object with its 2D box in the full-size image, its 3D
/// box in that frame's camera frame and its score, best first.
///
/// # Errors
/// [`TrainError::Image`] naming a frame whose image cannot be read; model readback errors.
pub fn detect_sequence(
    predictor: &Predictor,
    sequence: &Sequence,
    decode: &DecodeConfig,
    batch: usize,
    progress: bool,
) -> Result<Vec<Vec<KittiObject>>, TrainError> {
    let bar = progress::bar(progress, sequence.frames.len() as u64, "", "frames", true);
    bar.set_message(format!("detecting in {}", sequence.name));
    let mut out = Vec::with_capacity(sequence.frames.len());
    for chunk in sequence.frames.chunks(batch.max(1)) {
        let images: Vec<RgbImage> = chunk
            .par_iter()
            .map(|f| load_rgb(&f.image_path))
            .collect::<Result<_, _>>()?;
        let pairs: Vec<(&RgbImage, _)> = images.iter().map(|i| (i, sequence.camera)).collect();
        out.extend(predictor.detect(&pairs, decode)?);
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Tracks a sequence's detections in 3D (one ImmortalTracker-style tracker per class in the world frame of
/// `world_from_camera`, one pose per entry of `sequence.frames`) and, with `local_ba`, refines every long-enough
/// track by object-centric local BA (`ba2det_pipeline::lba::refine_sequence`). Returns one tracking label line
/// per frame a track was matched in (track ids unique in the sequence; the detector's 2D box and score, the
/// track's camera-frame 3D box: local BA's where it refined the track, else the detector's), in frame order, and
/// the refinement's full result.
///
/// # Errors
/// [`TrainError::Refine`] naming the sequence when the lists' lengths disagree, an image does not decode (local
/// BA reads them) or the tracker refuses its config or a detection.
pub fn track_sequence(
    sequence: &Sequence,
    world_from_camera: &[WorldFromCamera],
    detections: &[Vec<KittiObject>],
    config: &LbaConfig,
    local_ba: bool,
    progress: bool,
) -> Result<(Vec<TrackedObject>, RefinedSequence), TrainError> {
    let mut config = config.clone();
    if !local_ba {
        // No track is long enough to refine: tracking only, no image is read.
        config.min_track_frames = usize::MAX;
    }
    let refined =
        refine_sequence(sequence, world_from_camera, detections, &config, progress).map_err(|source| {
            TrainError::Refine {
                sequence: sequence.name.clone(),
                source: Box::new(source),
            }
        })?;
    let mut lines: Vec<TrackedObject> = refined
        .tracks
        .iter()
        .flat_map(|t| {
            t.frames.iter().map(|f| {
                let mut object = KittiObject::new_3d(t.class.clone(), f.detected_bbox, &f.box_in_camera);
                object.score = Some(f.score);
                TrackedObject {
                    frame: f.frame,
                    track_id: t.id as i64,
                    object,
                }
            })
        })
        .collect();
    lines.sort_by_key(|l| (l.frame, l.track_id));
    Ok((lines, refined))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_data::synth::render_and_open;
    use ba2det_model::{DetectorConfig, save_checkpoint};
    use burn::prelude::Device;

    #[test]
    fn every_frame_gets_its_detections_in_frame_order_and_a_bad_image_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let dataset = render_and_open(&data, 1, 1, 5, 0.25).unwrap();
        let config = DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        };
        let device = Device::default();
        let weights = dir.path().join("model");
        save_checkpoint(&weights, &config.init(&device), &config).unwrap();
        let predictor = Predictor::load(&weights, &device).unwrap();
        let mut sequence = dataset.load_sequence(&dataset.sequence_names()[0]).unwrap();
        // A threshold of 0 and no box NMS keep every one of the top-k peaks, so each frame has exactly top_k
        // detections.
        let decode = DecodeConfig {
            top_k: 3,
            score_threshold: 0.0,
            ..DecodeConfig::max_pool_peaks()
        };
        let dets = detect_sequence(&predictor, &sequence, &decode, 2, false).unwrap();
        assert_eq!(dets.len(), 5);
        assert!(
            dets.iter().all(|d| d.len() == 3),
            "{:?}",
            dets.iter().map(Vec::len).collect::<Vec<_>>()
        );
        // Frame order: running on the reversed frame list reverses the output.
        let single = detect_sequence(&predictor, &sequence, &decode, 1, false).unwrap();
        sequence.frames.reverse();
        let reversed = detect_sequence(&predictor, &sequence, &decode, 2, false).unwrap();
        for (a, b) in single.iter().zip(reversed.iter().rev()) {
            let (sa, sb) = (a[0].score.unwrap(), b[0].score.unwrap());
            assert!((sa - sb).abs() < 1e-5, "{sa} vs {sb}");
        }
        std::fs::write(&sequence.frames[1].image_path, b"not a png").unwrap();
        let err = detect_sequence(&predictor, &sequence, &decode, 2, false).unwrap_err();
        let bad = sequence.frames[1].image_path.display().to_string();
        assert!(err.to_string().contains(&bad), "{err}");
    }

    #[test]
    fn tracking_ground_truth_boxes_gives_one_track_id_per_object() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let dataset = render_and_open(&data, 1, 1, 6, 0.25).unwrap();
        let sequence = dataset.load_sequence(&dataset.sequence_names()[0]).unwrap();
        let poses: Vec<WorldFromCamera> = sequence
            .frames
            .iter()
            .map(|f| *sequence.pose(f.index).unwrap())
            .collect();
        // Perfect detections: the GT cars within 40 m, score 1.
        let gt_cars = |frame: u32| -> Vec<TrackedObject> {
            sequence
                .labels_in_frame(frame)
                .into_iter()
                .filter(|l| {
                    l.object.class == ba2det_data::kitti::ObjectClass::Car
                        && l.object.box3d().is_some_and(|b| b.center().z < 40.0)
                })
                .cloned()
                .collect()
        };
        let detections: Vec<Vec<KittiObject>> = sequence
            .frames
            .iter()
            .map(|f| {
                gt_cars(f.index)
                    .into_iter()
                    .map(|l| {
                        let mut o = l.object;
                        o.score = Some(1.0);
                        o
                    })
                    .collect()
            })
            .collect();
        let total: usize = detections.iter().map(Vec::len).sum();
        assert!(total >= 10, "too few cars to track: {total}");
        let (lines, refined) = track_sequence(
            &sequence,
            &poses,
            &detections,
            &LbaConfig::default(),
            false,
            false,
        )
        .unwrap();
        assert!(refined.tracks.iter().all(|t| !t.refined));
        // Each output line is a GT box (same 2D box); every GT track keeps a single tracker id.
        let mut ids: std::collections::BTreeMap<i64, std::collections::BTreeSet<i64>> = Default::default();
        for l in &lines {
            let gt = gt_cars(l.frame)
                .into_iter()
                .find(|g| g.object.bbox == l.object.bbox)
                .expect("an output line whose 2D box is no detection's");
            ids.entry(gt.track_id).or_default().insert(l.track_id);
        }
        assert!(
            lines.len() * 10 >= total * 9,
            "{} of {total} detections tracked",
            lines.len()
        );
        let split: Vec<_> = ids.iter().filter(|(_, v)| v.len() > 1).collect();
        assert!(split.is_empty(), "GT tracks split over tracker ids: {split:?}");
    }
}
