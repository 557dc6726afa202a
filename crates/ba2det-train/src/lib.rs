//! # ba2det-train
//!
//! Training stages of ba2det on top of `ba2det-model`: the dataset of frames from the KITTI tracking layout
//! (ground truth or a label set), the batcher (resize, flip and photometric augmentation, target encoding),
//! per-epoch validation with `ba2det-eval`, curves, the detector training run ([`train_detector`],
//! [`train_supervised`]), the BA²-Det stages over one run folder ([`stages`]: `gba`, `lba`, `retrain`),
//! relabelling ([`relabel`]) and the one-command demo with its report ([`demo`], [`report`]). The
//! `ba2det-train` binary selects the backend by feature (`flex` default, `ndarray`, `wgpu`, `cuda`); this library takes
//! a `Device`.
//!
//! [`detect`] runs a trained detector over images, folders or videos (what `ba2det-cli detect` calls).
//! [`fuzz`] mutates valid input files byte-wise and feeds them to every parser (`examples/fuzz.rs`).

#![deny(missing_docs)]

pub mod batcher;
pub mod config;
pub mod curves;
pub mod data_parallel;
pub mod dataset;
pub mod demo;
pub mod detect;
mod error;
pub mod fuzz;
pub mod inference;
pub mod memory;
pub mod relabel;
pub mod report;
pub mod stages;
pub mod training;
pub mod validation;

/// The device of the backend the binary was built with: the first enabled of cuda, wgpu, flex, ndarray (burn's
/// priority order; the `BURN_DEVICE` environment variable may pick another enabled one). The one place a
/// device is chosen; [`data_parallel::training_devices`] adds the others of its kind for `devices = N`.
pub fn default_device() -> burn::prelude::Device {
    burn::prelude::Device::default()
}

/// The one line both binaries print for a failed command: the error's causes joined by `: `, whitespace
/// collapsed, leaving out a cause that its outer error already quotes.
pub fn error_line(error: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in error.chain() {
        let text = cause.to_string().split_whitespace().collect::<Vec<_>>().join(" ");
        if !parts.last().is_some_and(|outer| outer.contains(&text)) {
            parts.push(text);
        }
    }
    parts.join(": ")
}

pub use config::{AugmentConfig, DataConfig, OptimizerConfig, Stage, TrainingConfig, ValidationConfig};
pub use dataset::{DetectionDataset, DetectionItem};
pub use error::TrainError;
pub use inference::Predictor;
pub use stages::{Ba2detConfig, RunLayout, StageOptions};
pub use training::{LabelSource, TrainOptions, TrainSummary, train_detector, train_supervised};
pub use validation::{ScoredObject, ValidationMetrics};

#[cfg(all(
    test,
    feature = "flex",
    any(feature = "ndarray", feature = "wgpu", feature = "cuda")
))]
mod backend_parity;
