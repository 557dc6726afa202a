//! Video mode: each sequence of a KITTI tracking folder detected, tracked in 3D and, optionally, refined by
//! object-centric local BA.

use std::time::Instant;

use ba2det_data::kitti::{TrackingDataset, write_tracking_labels};
use ba2det_data::viz::ShownObject;
use ba2det_geom::WorldFromCamera;

use super::{
    DetectOptions, DetectReport, Outputs, TrackedSequence, VideoOptions, VideoReport, is_tracking_folder,
    sequence_names,
};
use crate::TrainError;
use crate::batcher::load_rgb;
use crate::inference::Predictor;
use crate::relabel::{detect_sequence, track_sequence};

/// Detects every frame of each sequence of the KITTI tracking folder `options.data` (or of
/// `options.sequence`), tracks the detections in the world frame of the dataset's ego poses (of the camera,
/// with a warning, when a sequence lacks them) and, with `video.local_ba`, refines the tracks
/// ([`track_sequence`]). Writes the tracked boxes to `label_02/SSSS.txt`, each frame's raw detections to
/// `json/` and, with `options.pictures`, pictures of the frame's tracked boxes.
///
/// # Errors
/// [`TrainError::Selection`] when `options.data` is no KITTI tracking folder or has no such sequence;
/// [`TrainError::Dataset`] for an unreadable sequence or an output that cannot be written; as
/// [`detect_sequence`] and [`track_sequence`].
pub fn video(
    predictor: &Predictor,
    options: &DetectOptions,
    video: &VideoOptions,
) -> Result<DetectReport, TrainError> {
    if !is_tracking_folder(&options.data) {
        return Err(TrainError::Selection(format!(
            "--video needs a KITTI tracking folder (image_02/, calib/); {} is none",
            options.data.display()
        )));
    }
    let dataset = TrackingDataset::open(&options.data)?;
    let outputs = Outputs { out: &options.out };
    let started = Instant::now();
    let (mut frames, mut model_seconds, mut track_seconds) = (0usize, 0.0, 0.0);
    let mut written = 0;
    let mut sequences = Vec::new();
    for name in sequence_names(&dataset, options.sequence.as_deref())? {
        let seq = dataset.load_sequence(&name)?;
        let t0 = Instant::now();
        let detections = detect_sequence(
            predictor,
            &seq,
            &options.decode,
            options.batch_size,
            options.progress,
        )?;
        model_seconds += t0.elapsed().as_secs_f64();
        frames += seq.frames.len();
        written += detections.iter().map(Vec::len).sum::<usize>();
        let poses: Vec<WorldFromCamera> = match seq
            .frames
            .iter()
            .map(|f| seq.pose(f.index).copied())
            .collect::<Option<Vec<_>>>()
        {
            Some(p) => p,
            None => {
                tracing::warn!(
                    "sequence {name}: the dataset has no ego poses for every frame; tracking in the camera \
                     frame (ego motion appears as object motion)"
                );
                vec![WorldFromCamera::identity(); seq.frames.len()]
            }
        };
        let t1 = Instant::now();
        let (lines, refined) = track_sequence(
            &seq,
            &poses,
            &detections,
            &video.lba,
            video.local_ba,
            options.progress,
        )?;
        track_seconds += t1.elapsed().as_secs_f64();
        write_tracking_labels(&outputs.tracking_labels(&name), &lines)?;
        for (frame, objects) in seq.frames.iter().zip(&detections) {
            let file = format!("{:06}", frame.index);
            ba2det_data::io::write_json_atomic(&outputs.json(&name, &file), objects)?;
            if options.pictures {
                let shown: Vec<ShownObject> = lines
                    .iter()
                    .filter(|l| l.frame == frame.index)
                    .map(ShownObject::tracked)
                    .collect();
                let image = load_rgb(&frame.image_path)?;
                outputs.write_pictures(&name, &file, &image, &seq.camera, &shown)?;
            }
        }
        sequences.push(TrackedSequence {
            name: name.clone(),
            frames: seq.frames.len(),
            kept_detections: refined.kept_detections,
            tracks: refined.tracks.len(),
            refined_tracks: refined.tracks.iter().filter(|t| t.refined).count(),
            moving_tracks: refined.tracks.iter().filter(|t| t.refined && t.moving).count(),
            tracked_boxes: lines.len(),
        });
    }
    let cfg = predictor.config();
    Ok(DetectReport {
        frames,
        detections: written,
        model_seconds,
        total_seconds: started.elapsed().as_secs_f64(),
        input_size: (cfg.input_width, cfg.input_height),
        out: options.out.clone(),
        video: Some(VideoReport {
            sequences,
            track_seconds,
            local_ba: video.local_ba,
        }),
    })
}
