//! The training configuration: `configs/*.toml` parse into [`TrainingConfig`], and every run writes the
//! resolved config into its run folder (`RUN/config.toml`) before step 0.

use std::path::Path;

use ba2det_model::{DecodeConfig, DetectorConfig};
use serde::{Deserialize, Serialize};

use crate::TrainError;

/// Which training stage to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Train the detector on 3D ground truth (the fully supervised baseline); `--config` is a
    /// [`TrainingConfig`].
    Supervised,
    /// Reconstruction, DoubleClustering, box fitting and the GBA-Learner → `RUN/pseudo`; `--config` is a
    /// [`crate::Ba2detConfig`] (as for every stage below).
    Gba,
    /// The detector trained on `RUN/pseudo`, 3D tracking and local BA → `RUN/pseudo-lba`.
    Lba,
    /// Self-retraining rounds → `RUN/round-N`.
    Retrain,
    /// `gba`, then `lba`, then `retrain`.
    All,
}

/// AdamW with linear warm-up and cosine decay.
///
/// `Default`: MonoFlex's AdamW 3e-4, weight decay 1e-5; 200 warm-up steps; decay to 1 % of the peak; gradient
/// norm clipped at 10.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Peak learning rate.
    pub learning_rate: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps from 0 to the peak.
    pub warmup_steps: usize,
    /// Final learning rate as a fraction of the peak (cosine decay over the whole run).
    pub final_fraction: f64,
    /// Clip the gradient's global L2 norm to this (`None`: no clipping).
    pub clip_grad_norm: Option<f64>,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            learning_rate: 3e-4,
            weight_decay: 1e-5,
            warmup_steps: 200,
            final_fraction: 0.01,
            clip_grad_norm: Some(10.0),
        }
    }
}

impl OptimizerConfig {
    /// The learning rate at `step` of `total_steps`.
    pub fn learning_rate_at(&self, step: usize, total_steps: usize) -> f64 {
        let peak = self.learning_rate;
        if step < self.warmup_steps {
            return peak * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = total_steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let t = ((step - self.warmup_steps) as f64 / span).clamp(0.0, 1.0);
        let floor = peak * self.final_fraction;
        floor + 0.5 * (peak - floor) * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

/// Training-time augmentation.
///
/// `Default`: horizontal flip with probability 0.5; brightness, contrast and saturation jitter of ±20 %.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Probability of a horizontal flip (image, boxes and intrinsics flipped together).
    pub flip_probability: f64,
    /// Brightness factor drawn from `1 ± brightness`.
    pub brightness: f64,
    /// Contrast factor drawn from `1 ± contrast`.
    pub contrast: f64,
    /// Saturation factor drawn from `1 ± saturation`.
    pub saturation: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            flip_probability: 0.5,
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
        }
    }
}

/// Which sequences to train and validate on.
///
/// `Default`: the last sequence of the dataset is held out for validation, all others train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// Training sequences; empty: every sequence not in `val_sequences`.
    pub train_sequences: Vec<String>,
    /// Validation sequences; empty: the last sequence (when there are at least two).
    pub val_sequences: Vec<String>,
    /// Use every n-th frame of the training sequences (1: all).
    pub train_frame_step: usize,
    /// Use every n-th frame of the validation sequences.
    pub val_frame_step: usize,
    /// Objects farther than this (camera z of the box, metres) are trained as 2D-only objects.
    pub max_depth: f64,
    /// Images per batch.
    pub batch_size: usize,
    /// Augmentation.
    pub augment: AugmentConfig,
    /// Decoded, resized training images kept in memory between epochs, MiB (0: decode every time).
    pub image_cache_mib: usize,
    /// Training batches a background thread decodes, augments and encodes ahead of the optimiser step
    /// (0: each batch is loaded, on the rayon pool, when the step needs it).
    pub prefetch_batches: usize,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            train_sequences: Vec::new(),
            val_sequences: Vec::new(),
            train_frame_step: 1,
            val_frame_step: 1,
            max_depth: 75.0,
            batch_size: 8,
            augment: AugmentConfig::default(),
            image_cache_mib: 2048,
            prefetch_batches: 2,
        }
    }
}

/// Per-epoch validation.
///
/// `Default`: cars within 50 m, the decoder's defaults, every epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationConfig {
    /// Validate every n epochs (and after the last); 0: never.
    pub every_epochs: usize,
    /// Objects beyond this distance (camera z) are left out on both sides, metres.
    pub max_distance: f64,
    /// Decoding of the predictions.
    pub decode: DecodeConfig,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        Self {
            every_epochs: 1,
            max_distance: 50.0,
            decode: DecodeConfig::default(),
        }
    }
}

/// Everything a training run needs besides the data folder.
///
/// `Default`: the CPU benchmark model, 10 epochs, seed 7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingConfig {
    /// The detector.
    pub model: DetectorConfig,
    /// Optimiser and schedule.
    pub optimizer: OptimizerConfig,
    /// Data selection and augmentation.
    pub data: DataConfig,
    /// Validation.
    pub validation: ValidationConfig,
    /// Passes over the training frames.
    pub epochs: usize,
    /// Seed of shuffling and augmentation.
    pub seed: u64,
    /// Stop after this many optimiser steps in total (`None`: run every epoch); for smoke tests.
    pub max_steps: Option<usize>,
    /// Devices each batch is split over (data-parallel, [`crate::data_parallel`]): 1 trains on the one device;
    /// N > 1 runs burn's multi-device step on the first N GPUs of the backend, or N workers on a CPU backend's
    /// one device. Batch norm sees each device's shard, so N changes the result slightly.
    pub devices: usize,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            model: DetectorConfig::default(),
            optimizer: OptimizerConfig::default(),
            data: DataConfig::default(),
            validation: ValidationConfig::default(),
            epochs: 10,
            seed: 7,
            max_steps: None,
            devices: 1,
        }
    }
}

/// A TOML parse or deserialisation error of `text` as one line: `line L, column C: message` (the parser's own
/// message spans several lines with a source excerpt; a CLI prints one line per error).
pub fn toml_error_line(error: &toml::de::Error, text: &str) -> String {
    let message = error.message().split_whitespace().collect::<Vec<_>>().join(" ");
    match error.span() {
        Some(span) => {
            let before = &text.as_bytes()[..span.start.min(text.len())];
            let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
            let column = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

impl TrainingConfig {
    /// Reads a TOML config; missing fields take their defaults.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the file for unreadable or malformed TOML or an invalid value.
    pub fn from_toml_file(path: &Path) -> Result<Self, TrainError> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::Config {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let config: Self = toml::from_str(&text).map_err(|e| TrainError::Config {
            path: path.to_path_buf(),
            reason: toml_error_line(&e, &text),
        })?;
        config.validate().map_err(|reason| TrainError::Config {
            path: path.to_path_buf(),
            reason,
        })?;
        Ok(config)
    }

    /// Checks the values.
    ///
    /// # Errors
    /// A message naming the bad field and value.
    pub fn validate(&self) -> Result<(), String> {
        self.model.validate().map_err(|e| e.to_string())?;
        self.validation.decode.validate()?;
        if self.data.batch_size == 0 || self.data.train_frame_step == 0 || self.data.val_frame_step == 0 {
            return Err(format!(
                "data.batch_size/train_frame_step/val_frame_step must be positive, got {}/{}/{}",
                self.data.batch_size, self.data.train_frame_step, self.data.val_frame_step
            ));
        }
        if !(self.optimizer.learning_rate.is_finite() && self.optimizer.learning_rate > 0.0) {
            return Err(format!(
                "optimizer.learning_rate must be positive, got {}",
                self.optimizer.learning_rate
            ));
        }
        if self.epochs == 0 {
            return Err("epochs must be positive".into());
        }
        if self.devices == 0 {
            return Err("devices must be positive, got 0".into());
        }
        let o = &self.optimizer;
        let a = &self.data.augment;
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let checks: [(&str, f64, bool, &str); 9] = [
            (
                "optimizer.weight_decay",
                o.weight_decay,
                o.weight_decay.is_finite() && o.weight_decay >= 0.0,
                "≥ 0",
            ),
            (
                "optimizer.final_fraction",
                o.final_fraction,
                unit(o.final_fraction),
                "in [0, 1]",
            ),
            (
                "optimizer.clip_grad_norm",
                o.clip_grad_norm.unwrap_or(1.0),
                o.clip_grad_norm.is_none_or(|c| c.is_finite() && c > 0.0),
                "> 0",
            ),
            (
                "data.max_depth",
                self.data.max_depth,
                self.data.max_depth > 0.0,
                "> 0",
            ),
            (
                "data.augment.flip_probability",
                a.flip_probability,
                unit(a.flip_probability),
                "in [0, 1]",
            ),
            (
                "data.augment.brightness",
                a.brightness,
                unit(a.brightness),
                "in [0, 1]",
            ),
            ("data.augment.contrast", a.contrast, unit(a.contrast), "in [0, 1]"),
            (
                "data.augment.saturation",
                a.saturation,
                unit(a.saturation),
                "in [0, 1]",
            ),
            (
                "validation.max_distance",
                self.validation.max_distance,
                self.validation.max_distance.is_finite() && self.validation.max_distance > 0.0,
                "> 0",
            ),
        ];
        if let Some((name, value, _, range)) = checks.iter().find(|c| !c.2) {
            return Err(format!("{name} must be {range}, got {value}"));
        }
        Ok(())
    }

    /// The config as TOML (what the run folder keeps).
    ///
    /// # Errors
    /// A message when serialisation fails.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string_pretty(self).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_in_configs_parses_and_validates() {
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
        let mut parsed = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("detector_") && name.ends_with(".toml") {
                TrainingConfig::from_toml_file(&path).unwrap_or_else(|e| panic!("{e}"));
                parsed += 1;
            }
        }
        assert!(
            parsed >= 2,
            "expected the detector configs in {dir:?}, parsed {parsed}"
        );
    }

    #[test]
    fn the_resolved_config_round_trips_through_toml() {
        let c = TrainingConfig::default();
        let back: TrainingConfig = toml::from_str(&c.to_toml().unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn the_schedule_warms_up_then_decays_to_the_floor() {
        let o = OptimizerConfig {
            warmup_steps: 10,
            ..OptimizerConfig::default()
        };
        assert!((o.learning_rate_at(9, 100) - 3e-4).abs() < 1e-12);
        assert!(o.learning_rate_at(0, 100) < 0.2 * 3e-4);
        assert!((o.learning_rate_at(100, 100) - 3e-6).abs() < 1e-12);
        assert!(o.learning_rate_at(50, 100) < o.learning_rate_at(20, 100));
    }

    #[test]
    fn an_unknown_field_is_rejected() {
        let err = toml::from_str::<TrainingConfig>("epoch = 3").unwrap_err();
        assert!(err.to_string().contains("epoch"), "{err}");
    }
}
