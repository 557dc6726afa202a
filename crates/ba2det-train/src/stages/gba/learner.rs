//! Training the GBA-Learner on degraded complete objects, and completing incomplete ones with it.

use std::time::Instant;

use ba2det_geom::boxfit::{BoxFitConfig, ClassPrior, fit_box};
use ba2det_geom::{Box3d, PinholeCamera, Plane};
use ba2det_model::gba_learner::loss::gba_loss;
use ba2det_model::{
    GbaBatch, GbaEvidence, GbaLearner, GbaLearnerConfig, GbaPrediction, GbaTarget, GbaTargets,
};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::GbaConfig;
use super::evidence::{
    ObjectEvidence, POINT_FEATURES, box_in_reference, box_in_world, encode, reference_from_world,
};
use super::occlusion::degrade;
use crate::TrainError;

/// A completely seen object: its evidence and its fitted box, the target.
#[derive(Debug, Clone)]
pub struct CompleteObject {
    /// The evidence.
    pub evidence: ObjectEvidence,
    /// The box fitted to the complete cluster, world frame.
    pub target_in_world: Box3d,
    /// The ground plane of its reconstruction.
    pub ground: Option<Plane>,
    /// The camera of its video.
    pub camera: PinholeCamera,
}

/// One class's trained G_θ.
pub struct ClassLearner {
    /// The class it completes.
    pub class: String,
    /// The network.
    pub model: GbaLearner,
    /// Its config (feature counts, the class prior's mean size).
    pub config: GbaLearnerConfig,
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Complete objects trained on.
    pub objects: usize,
    /// Samples drawn per epoch (degraded copies plus the originals).
    pub samples_per_epoch: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Mean loss terms ([`ba2det_model::gba_learner::GBA_LOSS_NAMES`]) of the first epoch.
    pub first_epoch_loss: [f64; 5],
    /// Mean loss terms of the last epoch.
    pub last_epoch_loss: [f64; 5],
    /// Fraction of the last epoch's predictions within BEV IoU `correct_iou` of their target.
    pub last_epoch_correct: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// The model config the stage uses: the stage's feature counts and the class prior's mean size.
pub fn learner_config(config: &GbaConfig, prior: &ClassPrior) -> GbaLearnerConfig {
    GbaLearnerConfig {
        point_features: POINT_FEATURES,
        context_features: super::evidence::CONTEXT_FEATURES,
        prior_hwl: [prior.mean.height, prior.mean.width, prior.mean.length],
        ..config.model.clone()
    }
}

/// Encodes evidence for the network: the reference frame, the box fitted to the evidence itself, the features
/// (points in random order, so the batcher's subsample is random). `None` without points or views.
pub fn encode_evidence(
    evidence: &ObjectEvidence,
    ground: Option<&Plane>,
    camera: &PinholeCamera,
    prior: &ClassPrior,
    boxfit: &BoxFitConfig,
    rng: &mut impl Rng,
) -> Option<(GbaEvidence, ba2det_geom::CameraFromCamera)> {
    let fit = fit_box(
        &evidence.points_in_world,
        &evidence.viewers_in_world(),
        ground,
        prior,
        boxfit,
    )
    .ok();
    let reference = reference_from_world(evidence, ground, fit.as_ref().map(|f| &f.box_in_world))?;
    let prior_hwl = [prior.mean.height, prior.mean.width, prior.mean.length];
    let mut encoded = encode(evidence, &reference, camera, fit.as_ref(), prior_hwl);
    let mut rows: Vec<[f32; POINT_FEATURES]> = encoded
        .points
        .chunks_exact(POINT_FEATURES)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    rows.shuffle(rng);
    encoded.points = rows.into_iter().flatten().collect();
    Some((encoded, reference))
}

fn samples_for_epoch(
    objects: &[CompleteObject],
    config: &GbaConfig,
    prior: &ClassPrior,
    boxfit: &BoxFitConfig,
    epoch: usize,
) -> Vec<(GbaEvidence, GbaTarget)> {
    let mut samples = Vec::new();
    for (i, object) in objects.iter().enumerate() {
        let seed = config
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add((epoch as u64) << 32)
            .wrapping_add(i as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for k in 0..=config.samples_per_object {
            let degraded = if k == 0 {
                Some(object.evidence.clone())
            } else {
                degrade(&object.evidence, &object.camera, &config.occlusion, &mut rng)
            };
            let Some(evidence) = degraded else { continue };
            let Some((encoded, reference)) = encode_evidence(
                &evidence,
                object.ground.as_ref(),
                &object.camera,
                prior,
                boxfit,
                &mut rng,
            ) else {
                continue;
            };
            let target = GbaTarget {
                box_in_reference: box_in_reference(&object.target_in_world, &reference),
            };
            samples.push((encoded, target));
        }
    }
    samples
}

/// Trains a fresh GBA-Learner on `objects` (see the module docs of [`super::occlusion`] for the samples).
///
/// # Errors
/// [`TrainError::NonFiniteLoss`] when the loss diverges; [`TrainError::Model`] for batching or readback
/// failures.
pub fn train_learner(
    objects: &[CompleteObject],
    config: &GbaConfig,
    prior: &ClassPrior,
    boxfit: &BoxFitConfig,
    device: &Device,
    progress: bool,
) -> Result<(GbaLearner, GbaLearnerConfig, TrainReport), TrainError> {
    let start = Instant::now();
    let model_config = learner_config(config, prior);
    let train_device = device.clone().autodiff();
    // Seeded so that two runs (a killed one run again included) start from the same weights: the backend's
    // initialiser draws from its own, otherwise unseeded, generator.
    train_device.seed(config.seed);
    let mut model = model_config.init(&train_device);
    let mut optim = AdamWConfig::new()
        .with_weight_decay(config.weight_decay as f32)
        .init();
    let batch_size = config.batch_size.max(1);
    let per_epoch = objects.len() * (config.samples_per_object + 1);
    let mut total_steps = config.epochs * per_epoch.div_ceil(batch_size);
    if let Some(max) = config.max_steps {
        total_steps = total_steps.min(max);
    }
    let bar = ba2det_pipeline::progress::bar(progress, total_steps as u64, "gba learner", "steps", false);
    let mut step = 0usize;
    let mut epoch = 0usize;
    let mut first_epoch_loss = [0.0; 5];
    let mut last_epoch_loss = [0.0; 5];
    let mut last_epoch_correct = 0.0;
    let mut samples_per_epoch = 0;
    while epoch < config.epochs && step < total_steps {
        let mut samples = samples_for_epoch(objects, config, prior, boxfit, epoch);
        samples_per_epoch = samples.len();
        samples.shuffle(&mut ChaCha8Rng::seed_from_u64(
            config.seed.wrapping_add(epoch as u64),
        ));
        let mut sums = [0.0; 5];
        let (mut batches, mut correct, mut seen) = (0usize, 0.0, 0usize);
        for chunk in samples.chunks(batch_size) {
            if step >= total_steps {
                break;
            }
            let evidence: Vec<&GbaEvidence> = chunk.iter().map(|(e, _)| e).collect();
            let targets: Vec<&GbaTarget> = chunk.iter().map(|(_, t)| t).collect();
            let batch = GbaBatch::new(&evidence, &model_config, &train_device)?;
            let output = model.forward(batch.points, batch.mask, batch.context);
            let decoded = GbaPrediction::decode(&output, model_config.prior_hwl)?;
            let t = GbaTargets::new(
                &targets,
                &decoded,
                model_config.prior_hwl,
                config.correct_iou,
                &train_device,
            );
            let loss = gba_loss(&output, &t);
            let values = loss.values();
            if values.iter().any(|v| !v.is_finite()) {
                return Err(TrainError::NonFiniteLoss {
                    step,
                    epoch,
                    value: values[0],
                    last_checkpoint: None,
                });
            }
            let right: f32 = t.correct.into_data().iter::<f32>().sum();
            correct += right as f64;
            seen += chunk.len();
            for (s, v) in sums.iter_mut().zip(values) {
                *s += v;
            }
            batches += 1;
            // Linear decay to a tenth of the learning rate.
            let lr = config.learning_rate * (1.0 - 0.9 * step as f64 / total_steps.max(1) as f64);
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optim.step(lr, model, grads);
            step += 1;
            bar.inc(1);
            bar.set_message(format!("epoch {} loss {:.3}", epoch + 1, values[0]));
        }
        let mean = sums.map(|s| s / batches.max(1) as f64);
        if epoch == 0 {
            first_epoch_loss = mean;
        }
        last_epoch_loss = mean;
        last_epoch_correct = correct / seen.max(1) as f64;
        epoch += 1;
    }
    bar.finish_and_clear();
    let report = TrainReport {
        objects: objects.len(),
        samples_per_epoch,
        epochs: epoch,
        steps: step,
        first_epoch_loss,
        last_epoch_loss,
        last_epoch_correct,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((model.valid(), model_config, report))
}

/// Where a completed object's box comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum CompletionSource {
    /// G_θ's prediction (possibly with its faces refined against the 2D boxes).
    #[default]
    Learner,
    /// The object's own prior-completed box fit, which agreed better with the 2D boxes than G_θ's box.
    BoxFit,
    /// The object's static ground-contact candidate ([`ba2det_geom::contact`]), which agreed best.
    Contact,
}

/// A completed object's box: world frame, with G_θ's confidence and its agreement with the 2D boxes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnedBox {
    /// The box, world frame (yaw known modulo π).
    pub box_in_world: Box3d,
    /// The network's confidence, 0–1.
    pub confidence: f64,
    /// Trimmed mean 2D IoU of the box's projections with the object's 2D boxes, when it was scored.
    #[serde(default)]
    pub agreement: Option<f64>,
    /// G_θ's box or the box fit.
    #[serde(default)]
    pub source: CompletionSource,
}

/// Predicts the boxes of `objects` (evidence with its ground plane and camera); `None` where the evidence has
/// no points or views.
///
/// # Errors
/// [`TrainError::Model`] for batching or readback failures.
#[allow(clippy::too_many_arguments)]
pub fn predict_boxes(
    model: &GbaLearner,
    model_config: &GbaLearnerConfig,
    objects: &[(&ObjectEvidence, Option<&Plane>)],
    camera: &PinholeCamera,
    prior: &ClassPrior,
    boxfit: &BoxFitConfig,
    seed: u64,
    device: &Device,
) -> Result<Vec<Option<LearnedBox>>, TrainError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let encoded: Vec<Option<(GbaEvidence, ba2det_geom::CameraFromCamera)>> = objects
        .iter()
        .map(|(e, ground)| encode_evidence(e, *ground, camera, prior, boxfit, &mut rng))
        .collect();
    let ready: Vec<&(GbaEvidence, ba2det_geom::CameraFromCamera)> = encoded.iter().flatten().collect();
    let mut out = vec![None; objects.len()];
    if ready.is_empty() {
        return Ok(out);
    }
    let evidence: Vec<&GbaEvidence> = ready.iter().map(|(e, _)| e).collect();
    let batch = GbaBatch::new(&evidence, model_config, device)?;
    let output = model.forward(batch.points, batch.mask, batch.context);
    let predictions = GbaPrediction::decode(&output, model_config.prior_hwl)?;
    let mut next = predictions.iter().zip(&ready);
    for (slot, e) in out.iter_mut().zip(&encoded) {
        if e.is_some()
            && let Some((p, (_, reference))) = next.next()
        {
            *slot = Some(LearnedBox {
                box_in_world: box_in_world(&p.box_in_reference, reference),
                confidence: p.confidence,
                agreement: None,
                source: CompletionSource::Learner,
            });
        }
    }
    Ok(out)
}
