//! The GBA-Learner's loss: smooth-L1 on the centre and the log-size, an angle loss modulo π on the doubled
//! angle, and a binary cross-entropy teaching the confidence whether the box is right.

use ba2det_geom::iou::bev_iou;
use burn::prelude::*;
use burn::tensor::activation::log_sigmoid;

use super::{GbaLearner, GbaOutput, GbaPrediction, GbaTarget};

/// Names of the loss terms, in the order of [`GbaLoss::values`].
pub const GBA_LOSS_NAMES: [&str; 5] = ["total", "centre", "size", "angle", "confidence"];
/// Transition of the smooth-L1 (Huber) loss, in the units of each term (metres, log-ratio, unit vector).
pub const SMOOTH_L1_BETA: f64 = 0.1;
/// Weight of the confidence term in the total.
pub const CONFIDENCE_WEIGHT: f64 = 0.5;

/// The targets of a batch as tensors.
#[derive(Debug, Clone)]
pub struct GbaTargets {
    /// `[batch, 3]` bottom centre, metres.
    pub centre: Tensor<2>,
    /// `[batch, 3]` ln(size / prior).
    pub log_size: Tensor<2>,
    /// `[batch, 2]` (cos 2θ, sin 2θ).
    pub angle: Tensor<2>,
    /// `[batch]` 1 where the current prediction is right (BEV IoU ≥ the threshold), else 0.
    pub correct: Tensor<1>,
}

impl GbaTargets {
    /// Builds the targets; `predictions` (the current network's, decoded, in the same order) set the
    /// confidence target: 1 where a prediction overlaps its target at BEV IoU ≥ `iou_threshold`.
    pub fn new(
        targets: &[&GbaTarget],
        predictions: &[GbaPrediction],
        prior_hwl: [f64; 3],
        iou_threshold: f64,
        device: &Device,
    ) -> Self {
        let b = targets.len();
        let mut centre = Vec::with_capacity(3 * b);
        let mut log_size = Vec::with_capacity(3 * b);
        let mut angle = Vec::with_capacity(2 * b);
        let mut correct = Vec::with_capacity(b);
        for (i, t) in targets.iter().enumerate() {
            centre.extend(t.centre());
            log_size.extend(t.log_size(prior_hwl));
            angle.extend(t.angle());
            let right = predictions
                .get(i)
                .is_some_and(|p| bev_iou(&p.box_in_reference, &t.box_in_reference) >= iou_threshold);
            correct.push(if right { 1.0f32 } else { 0.0 });
        }
        Self {
            centre: Tensor::from_data(TensorData::new(centre, [b, 3]), device),
            log_size: Tensor::from_data(TensorData::new(log_size, [b, 3]), device),
            angle: Tensor::from_data(TensorData::new(angle, [b, 2]), device),
            correct: Tensor::from_data(TensorData::new(correct, [b]), device),
        }
    }
}

/// The loss terms (each a mean over the batch).
#[derive(Debug, Clone)]
pub struct GbaLoss {
    /// Sum of the terms, the confidence weighted by [`CONFIDENCE_WEIGHT`]; what is minimised.
    pub total: Tensor<1>,
    /// Smooth-L1 on the bottom centre (summed over x, y, z).
    pub centre: Tensor<1>,
    /// Smooth-L1 on the log-size (summed over h, w, l).
    pub size: Tensor<1>,
    /// Smooth-L1 between the predicted and the target (cos 2θ, sin 2θ): zero for θ and θ + π alike.
    pub angle: Tensor<1>,
    /// Binary cross-entropy of the confidence logit against [`GbaTargets::correct`].
    pub confidence: Tensor<1>,
}

impl GbaLoss {
    /// The terms as numbers, in the order of [`GBA_LOSS_NAMES`].
    pub fn values(&self) -> [f64; 5] {
        let v = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        [
            v(&self.total),
            v(&self.centre),
            v(&self.size),
            v(&self.angle),
            v(&self.confidence),
        ]
    }
}

/// Smooth-L1 `0.5 min(d, β)² / β + (d − min(d, β))` of `d = |pred − target|`, summed over the last axis and
/// averaged over the batch.
fn smooth_l1(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let d = (pred - target).abs();
    let small = d.clone().clamp_max(SMOOTH_L1_BETA);
    let huber = small.clone().powi_scalar(2) * (0.5 / SMOOTH_L1_BETA) + (d - small); // [batch, k]
    huber.sum_dim(1).mean() // [1]
}

/// The loss of `output` against `targets`.
pub fn gba_loss(output: &GbaOutput, targets: &GbaTargets) -> GbaLoss {
    let centre = smooth_l1(output.centre.clone(), targets.centre.clone());
    let size = smooth_l1(output.log_size.clone(), targets.log_size.clone());
    let angle = smooth_l1(output.angle.clone(), targets.angle.clone());
    let logit = output.confidence.clone();
    let t = targets.correct.clone();
    let confidence = (t.clone() * log_sigmoid(logit.clone()) + (t.neg() + 1.0) * log_sigmoid(logit.neg()))
        .mean()
        .neg();
    let total = centre.clone() + size.clone() + angle.clone() + confidence.clone() * CONFIDENCE_WEIGHT;
    GbaLoss {
        total,
        centre,
        size,
        angle,
        confidence,
    }
}

impl GbaLearner {
    /// Forward pass and loss on one batch.
    pub fn forward_loss(&self, batch: &super::GbaBatch, targets: &GbaTargets) -> (GbaOutput, GbaLoss) {
        let output = self.forward(batch.points.clone(), batch.mask.clone(), batch.context.clone());
        let loss = gba_loss(&output, targets);
        (output, loss)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gba_learner::{GbaBatch, GbaEvidence, GbaLearnerConfig};
    use ba2det_geom::{Box3d, Dimensions};
    use burn::optim::{AdamConfig, GradientsParams};
    use nalgebra::Point3;

    fn tensor2(v: Vec<f32>, k: usize, device: &Device) -> Tensor<2> {
        let b = v.len() / k;
        Tensor::from_data(TensorData::new(v, [b, k]), device)
    }

    #[test]
    fn the_angle_loss_is_the_same_for_a_yaw_and_its_flip() {
        let device = Device::default();
        let prior = [1.53, 1.63, 3.88];
        let target = GbaTarget {
            box_in_reference: Box3d::new(Point3::origin(), Dimensions::new(1.53, 1.63, 3.88), 0.4),
        };
        let loss_for = |yaw: f64| {
            let flipped = GbaTarget {
                box_in_reference: Box3d {
                    yaw,
                    ..target.box_in_reference
                },
            };
            let output = GbaOutput {
                centre: tensor2(vec![0.0; 3], 3, &device),
                log_size: tensor2(vec![0.0; 3], 3, &device),
                angle: tensor2(flipped.angle().to_vec(), 2, &device),
                confidence: Tensor::<1>::zeros([1], &device),
            };
            let t = GbaTargets::new(&[&target], &[], prior, 0.5, &device);
            gba_loss(&output, &t).values()[3]
        };
        let same = loss_for(0.4);
        let flip = loss_for(0.4 + std::f64::consts::PI);
        let off = loss_for(0.4 + 0.5);
        assert!(same < 1e-6 && flip < 1e-6, "same {same}, flipped {flip}");
        assert!(off > 0.1, "a 0.5 rad error costs only {off}");
    }

    #[test]
    fn the_learner_overfits_a_few_objects() {
        let device = Device::default().autodiff();
        let config = GbaLearnerConfig {
            point_features: 3,
            context_features: 2,
            max_points: 8,
            ..GbaLearnerConfig::default()
        };
        let prior = config.prior_hwl;
        // Four objects whose box is a simple function of their evidence.
        let mut evidence = Vec::new();
        let mut targets = Vec::new();
        for k in 0..4 {
            let s = k as f64 * 0.5 - 0.75;
            let points: Vec<f32> = (0..6)
                .flat_map(|j| [s as f32 + 0.1 * j as f32, -0.5, 0.2 * j as f32])
                .collect();
            evidence.push(GbaEvidence {
                points,
                context: vec![s as f32, 1.0],
            });
            targets.push(GbaTarget {
                box_in_reference: Box3d::new(
                    Point3::new(s, 0.0, 1.0 - s),
                    Dimensions::new(1.5, 1.6 + 0.1 * s, 3.9 + 0.4 * s),
                    0.3 * s,
                ),
            });
        }
        let ev: Vec<&GbaEvidence> = evidence.iter().collect();
        let tg: Vec<&GbaTarget> = targets.iter().collect();
        let batch = GbaBatch::new(&ev, &config, &device).unwrap();
        let mut model = config.init(&device);
        let mut optim = AdamConfig::new().init();
        let mut first = None;
        let mut last = f64::NAN;
        for _ in 0..300 {
            let output = model.forward(batch.points.clone(), batch.mask.clone(), batch.context.clone());
            let decoded = GbaPrediction::decode(&output, prior).unwrap();
            let t = GbaTargets::new(&tg, &decoded, prior, 0.5, &device);
            let loss = gba_loss(&output, &t);
            let regression = loss.values()[1] + loss.values()[2] + loss.values()[3];
            first.get_or_insert(regression);
            last = regression;
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        let first = first.unwrap();
        assert!(last < 0.05 * first, "regression loss {first:.4} → {last:.4}");
        let output = model.forward(batch.points, batch.mask, batch.context);
        for (p, t) in GbaPrediction::decode(&output, prior)
            .unwrap()
            .iter()
            .zip(&targets)
        {
            let iou = bev_iou(&p.box_in_reference, &t.box_in_reference);
            assert!(
                iou > 0.8,
                "BEV IoU {iou:.3}: {:?} vs {:?}",
                p.box_in_reference,
                t.box_in_reference
            );
        }
    }
}
