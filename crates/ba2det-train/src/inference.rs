//! Inference with a checkpoint: full-size image + its camera in, KITTI objects of the full-size image out.

use std::path::Path;

use ba2det_data::kitti::KittiObject;
use ba2det_geom::PinholeCamera;
use ba2det_model::input::{batch_tensor, normalized_chw};
use ba2det_model::{DecodeConfig, Detector, DetectorConfig, decode, load_checkpoint};
use burn::prelude::*;
use image::RgbImage;

use crate::TrainError;
use crate::batcher::prepare_image;
use crate::validation::{ScoredObject, detections_to_scored, frame_objects};

/// A loaded detector ready to run.
#[derive(Debug)]
pub struct Predictor {
    model: Detector,
    config: DetectorConfig,
    device: Device,
}

impl Predictor {
    /// Loads the checkpoint at `weights` (its folder, or a file in it) onto `device`.
    ///
    /// # Errors
    /// [`TrainError::Model`] naming the missing or invalid file.
    pub fn load(weights: &Path, device: &Device) -> Result<Self, TrainError> {
        let (model, config) = load_checkpoint(weights, device)?;
        Ok(Self {
            // Batch norms folded into the convolutions: the same outputs in fewer passes.
            model: model.valid().fused(),
            config,
            device: device.clone(),
        })
    }

    /// The detector's config.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The device the model runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Detects objects in a batch of full-size images, each with its own camera; boxes are in each image's
    /// pixels and camera frame, best first.
    ///
    /// # Errors
    /// [`TrainError::Model`] on readback failures.
    pub fn detect(
        &self,
        images: &[(&RgbImage, PinholeCamera)],
        decode_config: &DecodeConfig,
    ) -> Result<Vec<Vec<KittiObject>>, TrainError> {
        Ok(frame_objects(self.detect_scored(images, decode_config)?))
    }

    /// As [`Predictor::detect`], keeping each detection's heatmap score beside its (possibly
    /// depth-confidence-weighted) score.
    ///
    /// # Errors
    /// [`TrainError::Model`] on readback failures.
    pub fn detect_scored(
        &self,
        images: &[(&RgbImage, PinholeCamera)],
        decode_config: &DecodeConfig,
    ) -> Result<Vec<Vec<ScoredObject>>, TrainError> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        let prepared: Vec<_> = images
            .iter()
            .map(|(img, cam)| prepare_image(img, cam, &self.config))
            .collect();
        let values: Vec<Vec<f32>> = prepared
            .iter()
            .map(|p| {
                normalized_chw(
                    p.image.as_raw(),
                    p.image.width() as usize,
                    p.image.height() as usize,
                )
            })
            .collect::<Result<_, _>>()?;
        let batch = batch_tensor(
            &values,
            self.config.input_width,
            self.config.input_height,
            &self.device,
        )?;
        let cameras: Vec<PinholeCamera> = prepared.iter().map(|p| p.camera).collect();
        let dets = decode(
            self.model.forward(batch, &cameras),
            &self.config,
            &cameras,
            decode_config,
        )?;
        Ok(dets
            .iter()
            .zip(&prepared)
            .map(|(d, p)| detections_to_scored(d, &self.config, p.scale))
            .collect())
    }
}
