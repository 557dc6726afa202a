//! Training with `devices = 2` (burn's multi-device step, two workers on the CPU device) lowers the loss, and a
//! run stopped after 3 epochs and resumed ends with the weights of an uninterrupted one, bit for bit.
//!
//! Its own test binary: the two runs are compared byte for byte, and each starts from a seeded draw of the
//! backend's RNG, which is global to the process; tests running beside it in one binary would draw from it too.

// Helpers outside `#[test]` functions are test code too: a failed step should fail the test loudly.
#![allow(clippy::unwrap_used)]

use ba2det_data::synth::render_and_open;
use ba2det_model::DetectorConfig;
use ba2det_train::{
    DataConfig, OptimizerConfig, TrainOptions, TrainingConfig, ValidationConfig, train_supervised,
};
use burn::prelude::*;

#[test]
fn data_parallel_training_lowers_the_loss_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    render_and_open(&data, 1, 2, 3, 0.25).unwrap();
    // 3 training frames in batches of 2: each epoch has a batch of 2 (one frame per device) and one of 1 (one
    // device only). The learning rate is constant after the warm-up (`final_fraction` 1), so that a run of 3
    // epochs steps as the first 3 epochs of a run of 8 (the cosine schedule spans the whole run).
    let config = TrainingConfig {
        model: DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        },
        data: DataConfig {
            batch_size: 2,
            ..DataConfig::default()
        },
        optimizer: OptimizerConfig {
            learning_rate: 3e-3,
            warmup_steps: 1,
            final_fraction: 1.0,
            ..OptimizerConfig::default()
        },
        validation: ValidationConfig {
            every_epochs: 0,
            ..ValidationConfig::default()
        },
        epochs: 8,
        devices: 2,
        ..TrainingConfig::default()
    };
    let run = dir.path().join("run");
    let summary =
        train_supervised(&run, &data, &config, &Device::default(), &TrainOptions::default()).unwrap();
    assert_eq!(summary.steps, 16, "{summary:?}");
    let log = std::fs::read_to_string(run.join("train_log.csv")).unwrap();
    let heatmap: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|r| r.split(',').nth(4).unwrap().parse().unwrap())
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (first, last) = (mean(&heatmap[..4]), mean(&heatmap[heatmap.len() - 4..]));
    assert!(
        last < 0.7 * first,
        "heatmap loss of the first 4 steps {first:.3}, of the last 4 {last:.3}: {heatmap:?}"
    );

    // Stopped after 3 epochs and resumed: the same weights, bit for bit.
    let split = dir.path().join("split");
    let short = TrainingConfig {
        epochs: 3,
        ..config.clone()
    };
    train_supervised(
        &split,
        &data,
        &short,
        &Device::default(),
        &TrainOptions::default(),
    )
    .unwrap();
    let resume = TrainOptions {
        resume: true,
        ..TrainOptions::default()
    };
    train_supervised(&split, &data, &config, &Device::default(), &resume).unwrap();
    let bytes = |run: &std::path::Path| std::fs::read(run.join("model/model.safetensors")).unwrap();
    assert!(bytes(&split) == bytes(&run), "the resumed run's weights differ");
}
