//! The `gba` stage's own section of the config (`[gba]`): whether and how the GBA-Learner G_θ is trained and
//! which of its boxes are written.

use ba2det_model::GbaLearnerConfig;
use serde::{Deserialize, Serialize};

use super::occlusion::OcclusionConfig;

/// Whether the GBA-Learner completes the incomplete objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GbaMode {
    /// Train G_θ and add its confident boxes.
    Learner,
    /// Box-fit labels only (the ablation baseline).
    BoxFitOnly,
}

/// Settings of the GBA-Learner and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GbaConfig {
    /// Learner or box fit only.
    pub mode: GbaMode,
    /// The classes G_θ completes, one network per class trained on that class's complete objects (its box-fit
    /// prior is the size reference); the other classes keep their box-fit labels and ground-contact candidates.
    /// In the config a list or one name: `classes = ["Car", "Van"]`, `class = "Car"`.
    #[serde(alias = "class", deserialize_with = "one_or_many")]
    pub classes: Vec<String>,
    /// Network sizes (its feature counts and prior are set by the stage).
    pub model: GbaLearnerConfig,
    /// How complete objects are degraded into training samples.
    pub occlusion: OcclusionConfig,
    /// Degraded copies of each complete object per epoch (plus the object itself).
    pub samples_per_object: usize,
    /// Training epochs (fresh degraded copies every epoch).
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch_size: usize,
    /// AdamW learning rate (decayed linearly to a tenth).
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Stop after this many optimiser steps (`None`: every epoch).
    pub max_steps: Option<usize>,
    /// Fewest complete objects to train G_θ on; with fewer the stage falls back to box-fit labels.
    pub min_complete_objects: usize,
    /// Fewest cluster points an incomplete object needs to be completed.
    pub min_points: usize,
    /// G_θ boxes with a lower confidence are not written (the object stays as box fit left it).
    pub min_confidence: f64,
    /// G_θ boxes whose projections agree less than this with the object's 2D boxes (trimmed mean 2D IoU,
    /// [`ba2det_geom::boxfit::box_agreement`]) are not written either; 0 switches the check off. The network's
    /// confidence is learned on degraded copies of the training objects themselves and passes nearly every
    /// box; the 2D boxes are independent evidence. Default 0.7, chosen with `examples/gba_ablation
    /// --rendered-only --sequences 12` (precision against recall; the measurements are in the README, "How the
    /// defaults were chosen").
    pub min_agreement: f64,
    /// G_θ's box has its side faces refined against the 2D boxes, as box fitting refines its own
    /// ([`ba2det_geom::boxfit::refine_to_boxes`]).
    pub refine_learned: bool,
    /// An incomplete object's fitted box (prior-completed, refined) competes with G_θ's on the agreement with
    /// the 2D boxes; the better one is written.
    pub select_by_agreement: bool,
    /// A prediction counts as right, for the confidence target, at this BEV IoU with its target.
    pub correct_iou: f64,
    /// Seed of the sample generation.
    pub seed: u64,
}

impl Default for GbaConfig {
    /// Learner on, cars only, 12 degraded copies per complete object, 40 epochs of batches of 32 at AdamW 2e-3
    /// (≈ 1 min on 2 cores for ~40 complete objects), at least 5 complete objects and 8 points, confidence
    /// ≥ 0.5, "right" at BEV IoU ≥ 0.5.
    fn default() -> Self {
        Self {
            mode: GbaMode::Learner,
            classes: vec!["Car".into()],
            model: GbaLearnerConfig::default(),
            occlusion: OcclusionConfig::default(),
            samples_per_object: 12,
            epochs: 40,
            batch_size: 32,
            learning_rate: 2e-3,
            weight_decay: 1e-4,
            max_steps: None,
            min_complete_objects: 5,
            min_points: 8,
            min_confidence: 0.5,
            min_agreement: 0.7,
            refine_learned: true,
            select_by_agreement: true,
            correct_iou: 0.5,
            seed: 7,
        }
    }
}

/// A list of class names, or one name for a list of one (`class = "Car"` as written before G_θ learned several).
fn one_or_many<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<Vec<String>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(String),
        Many(Vec<String>),
    }
    Ok(match OneOrMany::deserialize(deserializer)? {
        OneOrMany::One(name) => vec![name],
        OneOrMany::Many(names) => names,
    })
}
