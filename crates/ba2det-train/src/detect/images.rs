//! Frame by frame: the detector over every frame found, in batches, each frame's detections written.

use std::collections::BTreeMap;
use std::time::Instant;

use ba2det_data::kitti::{KittiObject, TrackedObject, write_object_labels, write_tracking_labels};
use ba2det_data::viz::ShownObject;
use ba2det_geom::PinholeCamera;
use image::RgbImage;

use super::{DetectOptions, DetectReport, Outputs, default_camera, find_jobs};
use crate::TrainError;
use crate::batcher::load_rgb;
use crate::inference::Predictor;

/// Runs `predictor` over every frame of `options.data` ([`find_jobs`]), `options.batch_size` images per
/// forward pass, and writes each frame's detections (JSON, labels) and, with `options.pictures`, its pictures
/// with the detections of heatmap score ≥ `options.draw_threshold`. Warns when plain images have no
/// calibration ([`default_camera`] is used).
///
/// # Errors
/// As [`find_jobs`]; [`TrainError::Selection`] when no image is found; [`TrainError::Image`] naming an
/// unreadable image; [`TrainError::Model`] on readback failures; [`TrainError::Dataset`] or
/// [`TrainError::Picture`] when an output cannot be written or drawn.
pub fn images(predictor: &Predictor, options: &DetectOptions) -> Result<DetectReport, TrainError> {
    let found = find_jobs(
        &options.data,
        options.calib.as_deref(),
        options.sequence.as_deref(),
    )?;
    let (jobs, tracking) = (found.jobs, found.tracking);
    if jobs.is_empty() {
        return Err(TrainError::Selection(format!(
            "no images found in {}",
            options.data.display()
        )));
    }
    if !tracking && options.calib.is_none() {
        tracing::warn!(
            "no --calib given: assuming a KITTI-like camera (f = 721.5 px at 1242 px width, centred)"
        );
    }
    let outputs = Outputs { out: &options.out };
    let mut tracks: BTreeMap<String, Vec<TrackedObject>> = BTreeMap::new();
    let started = Instant::now();
    let (mut model_seconds, mut written) = (0.0, 0);
    let bar = ba2det_pipeline::progress::bar(options.progress, jobs.len() as u64, "detect", "images", true);
    for chunk in jobs.chunks(options.batch_size.max(1)) {
        let images: Vec<RgbImage> = chunk
            .iter()
            .map(|j| load_rgb(&j.path))
            .collect::<Result<_, _>>()?;
        let cameras: Vec<PinholeCamera> = chunk
            .iter()
            .zip(&images)
            .map(|(j, img)| {
                j.camera
                    .unwrap_or_else(|| default_camera(img.width(), img.height()))
            })
            .collect();
        let pairs: Vec<(&RgbImage, PinholeCamera)> = images.iter().zip(cameras.iter().copied()).collect();
        let t0 = Instant::now();
        let detections = predictor.detect_scored(&pairs, &options.decode)?;
        model_seconds += t0.elapsed().as_secs_f64();
        for ((job, (image, camera)), scored) in chunk.iter().zip(&pairs).zip(&detections) {
            let objects: Vec<KittiObject> = scored.iter().map(|s| s.object.clone()).collect();
            written += objects.len();
            ba2det_data::io::write_json_atomic(&outputs.json(&job.sequence, &job.name), &objects)?;
            if tracking {
                let seq = tracks.entry(job.sequence.clone()).or_default();
                seq.extend(objects.iter().map(|o| TrackedObject {
                    frame: job.frame,
                    track_id: -1,
                    object: o.clone(),
                }));
            } else {
                write_object_labels(&outputs.object_labels(&job.name), &objects)?;
            }
            if options.pictures {
                let shown: Vec<ShownObject> = scored
                    .iter()
                    .filter(|s| s.heatmap_score >= options.draw_threshold)
                    .map(|s| ShownObject::detection(&s.object))
                    .collect();
                outputs.write_pictures(&job.sequence, &job.name, image, camera, &shown)?;
            }
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    for (seq, objects) in &tracks {
        write_tracking_labels(&outputs.tracking_labels(seq), objects)?;
    }
    let cfg = predictor.config();
    Ok(DetectReport {
        frames: jobs.len(),
        detections: written,
        model_seconds,
        total_seconds: started.elapsed().as_secs_f64(),
        input_size: (cfg.input_width, cfg.input_height),
        out: options.out.clone(),
        video: None,
    })
}
