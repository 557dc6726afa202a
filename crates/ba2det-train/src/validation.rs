//! Per-epoch validation: decode the held-out frames and score them with `ba2det-eval` (cars within the
//! configured distance: LET-AP@0.5 and 3D AP@0.5, Waymo-style, the figures the BA²-Det paper reports).

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_eval::{EvalConfig, EvalReport, FrameKey, Frames, GtObject, WaymoMatch, evaluate};
use ba2det_model::{DecodeConfig, Detection, Detector, DetectorConfig, decode};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::batcher::{DetectionBatcher, LoadedItem};
use crate::dataset::DetectionItem;

/// The validation figures of one epoch (fractions in [0, 1]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationMetrics {
    /// Waymo-style LET-AP at LET-IoU 0.5, the mean over the detector's classes.
    pub let_ap: f64,
    /// Waymo-style 3D AP at IoU 0.5, the mean over the detector's classes.
    pub ap3d_05: f64,
    /// Frames scored.
    pub frames: usize,
    /// Ground-truth cars scored.
    pub gt_objects: usize,
    /// Predictions scored.
    pub predictions: usize,
}

/// A detection as a KITTI object of the original image, with the heatmap score its `score` was made from
/// (the pictures' draw thresholds compare against it, as the decoder's score threshold does).
#[derive(Debug, Clone, PartialEq)]
pub struct ScoredObject {
    /// The detection; its `score` is the decoder's (the depth confidence included when asked for).
    pub object: KittiObject,
    /// The heatmap score alone.
    pub heatmap_score: f64,
}

/// Turns detections on the network input back into KITTI objects of the original image, each with its heatmap
/// score.
pub fn detections_to_scored(
    dets: &[Detection],
    model: &DetectorConfig,
    scale: (f64, f64),
) -> Vec<ScoredObject> {
    dets.iter()
        .filter_map(|d| {
            let class = ObjectClass::parse(&model.classes.get(d.class)?.name)?;
            let bbox = d.box2d.scaled(1.0 / scale.0, 1.0 / scale.1);
            let mut object = KittiObject::new_3d(class, bbox, &d.box3d);
            object.score = Some(d.score);
            Some(ScoredObject {
                object,
                heatmap_score: d.heatmap_score,
            })
        })
        .collect()
}

/// The classes of a detector config as [`ObjectClass`]es (names that are no class name are left out; the stage
/// configs refuse them).
pub fn detector_classes(model: &DetectorConfig) -> Vec<ObjectClass> {
    model
        .classes
        .iter()
        .filter_map(|c| ObjectClass::parse(&c.name))
        .collect()
}

/// Runs `model` on items (without augmentation) and returns each frame's KITTI-format detections.
///
/// # Errors
/// Image errors naming the file; model readback errors.
pub fn predict_items(
    model: &Detector,
    batcher: &DetectionBatcher,
    items: &[DetectionItem],
    decode_config: &DecodeConfig,
    batch_size: usize,
    device: &Device,
) -> Result<Vec<Vec<KittiObject>>, TrainError> {
    Ok(frame_objects(predict_items_scored(
        model,
        batcher,
        items,
        decode_config,
        batch_size,
        device,
    )?))
}

/// Each frame's objects, without their heatmap scores.
pub fn frame_objects(frames: Vec<Vec<ScoredObject>>) -> Vec<Vec<KittiObject>> {
    frames
        .into_iter()
        .map(|frame| frame.into_iter().map(|s| s.object).collect())
        .collect()
}

/// As [`predict_items`], keeping each detection's heatmap score.
///
/// # Errors
/// As [`predict_items`].
pub fn predict_items_scored(
    model: &Detector,
    batcher: &DetectionBatcher,
    items: &[DetectionItem],
    decode_config: &DecodeConfig,
    batch_size: usize,
    device: &Device,
) -> Result<Vec<Vec<ScoredObject>>, TrainError> {
    let mut out = Vec::with_capacity(items.len());
    for chunk in items.chunks(batch_size.max(1)) {
        let loaded: Vec<LoadedItem> = chunk
            .iter()
            .map(|i| batcher.load(i, None))
            .collect::<Result<_, _>>()?;
        let batch = batcher.batch(&loaded, device)?;
        let dets = decode(
            model.forward(batch.images, &batch.cameras),
            &batcher.model,
            &batch.cameras,
            decode_config,
        )?;
        for (d, l) in dets.iter().zip(&loaded) {
            out.push(detections_to_scored(d, &batcher.model, l.scale));
        }
    }
    Ok(out)
}

/// Scores predictions against the items' labels with every `ba2det-eval` metric: objects of `classes` within
/// `max_distance` metres.
pub fn evaluate_items(
    items: &[DetectionItem],
    predictions: &[Vec<KittiObject>],
    max_distance: f64,
    classes: &[ObjectClass],
) -> EvalReport {
    let mut gt: Frames<GtObject> = Frames::new();
    let mut pred: Frames<KittiObject> = Frames::new();
    for (item, p) in items.iter().zip(predictions) {
        let key = FrameKey::new(item.sequence.clone(), item.frame);
        gt.insert(
            key.clone(),
            item.objects.iter().cloned().map(GtObject::new).collect(),
        );
        pred.insert(key, p.clone());
    }
    let mut config = EvalConfig {
        max_distance: Some(max_distance),
        ..EvalConfig::default()
    };
    config.kitti.classes = classes.to_vec();
    config.waymo.classes = classes.to_vec();
    evaluate(&gt, &pred, &config)
}

/// Scores predictions against the items' labels: objects of `classes` (the detector's, [`detector_classes`])
/// within `max_distance` metres, each AP the mean over the classes.
pub fn score(
    items: &[DetectionItem],
    predictions: &[Vec<KittiObject>],
    max_distance: f64,
    classes: &[ObjectClass],
) -> ValidationMetrics {
    let report = evaluate_items(items, predictions, max_distance, classes);
    let find = |matching: WaymoMatch| {
        let per_class: Vec<f64> = classes
            .iter()
            .map(|class| {
                report
                    .waymo
                    .get(class, matching, 0.5, &ba2det_eval::Breakdown::All)
                    .map_or(0.0, |r| r.ap.max(0.0))
            })
            .collect();
        per_class.iter().sum::<f64>() / per_class.len().max(1) as f64
    };
    ValidationMetrics {
        let_ap: find(WaymoMatch::Let),
        ap3d_05: find(WaymoMatch::Iou3d),
        frames: report.summary.frames,
        gt_objects: report.summary.gt_objects,
        predictions: report.summary.predictions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::{Box2d, Box3d, Dimensions, PinholeCamera};
    use nalgebra::Point3;

    /// One frame with a car and a bus in view; `predict` says which of the two are detected (perfectly).
    fn frame_and_predictions(predict: [bool; 2]) -> (DetectionItem, Vec<KittiObject>) {
        let bus = ObjectClass::parse("Bus").unwrap();
        let objects: Vec<KittiObject> = [
            (
                ObjectClass::Car,
                Point3::new(-3.0, 1.65, 15.0),
                Dimensions::new(1.5, 1.6, 3.9),
            ),
            (bus, Point3::new(4.0, 1.65, 25.0), Dimensions::new(3.1, 2.5, 12.0)),
        ]
        .into_iter()
        .enumerate()
        .map(|(i, (class, bottom, size))| {
            let x = 300.0 + 400.0 * i as f64;
            KittiObject::new_3d(
                class,
                Box2d::new(x, 150.0, x + 120.0, 250.0),
                &Box3d::new(bottom, size, 0.3),
            )
        })
        .collect();
        let item = DetectionItem {
            sequence: "0000".into(),
            frame: 0,
            image_path: "0000/000000.png".into(),
            camera: PinholeCamera::kitti(),
            objects: objects.clone(),
            headings: Vec::new(),
        };
        let predictions = objects
            .into_iter()
            .zip(predict)
            .filter(|(_, p)| *p)
            .map(|(mut o, _)| {
                o.score = Some(0.9);
                o
            })
            .collect();
        (item, predictions)
    }

    #[test]
    fn validation_averages_the_ap_over_the_detector_classes_whatever_their_names() {
        let classes = [ObjectClass::Car, ObjectClass::parse("Bus").unwrap()];
        let (item, both) = frame_and_predictions([true, true]);
        let m = score(std::slice::from_ref(&item), &[both], 50.0, &classes);
        assert!(
            (m.let_ap - 1.0).abs() < 1e-9 && (m.ap3d_05 - 1.0).abs() < 1e-9,
            "{m:?}"
        );
        let (item, car_only) = frame_and_predictions([true, false]);
        let m = score(
            std::slice::from_ref(&item),
            std::slice::from_ref(&car_only),
            50.0,
            &classes,
        );
        assert!(
            (m.let_ap - 0.5).abs() < 1e-9 && (m.ap3d_05 - 0.5).abs() < 1e-9,
            "{m:?}"
        );
        // Scored on cars alone, the same predictions are perfect.
        let m = score(std::slice::from_ref(&item), &[car_only], 50.0, &classes[..1]);
        assert!((m.let_ap - 1.0).abs() < 1e-9, "{m:?}");
    }
}
