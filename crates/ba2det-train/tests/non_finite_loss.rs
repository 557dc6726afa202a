//! A training run whose loss turns NaN/inf stops with [`TrainError::NonFiniteLoss`] naming the step and the last
//! good checkpoint, and leaves that checkpoint and `latest.json` as they were.
//!
//! The divergence is real, not injected: a first run trains one epoch and checkpoints it; the run is then resumed
//! with an absurd learning rate (1e30, no warm-up). The first resumed step still sees the checkpoint's weights
//! (finite loss), its AdamW update moves every weight by ~1e30, and the next step's loss overflows.

// Helpers outside `#[test]` functions are test code too: a failed step should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use ba2det_data::synth::render_and_open;
use ba2det_model::{DetectorConfig, load_checkpoint};
use ba2det_train::{
    DataConfig, OptimizerConfig, TrainError, TrainOptions, TrainingConfig, ValidationConfig, train_supervised,
};
use burn::prelude::*;

/// Two sequences of 3 frames: sequence 0000 trains (3 steps per epoch at batch size 1), 0001 is held out.
fn tiny_dataset(root: &Path) {
    render_and_open(root, 1, 2, 3, 0.25).unwrap();
}

fn tiny_config() -> TrainingConfig {
    TrainingConfig {
        model: DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        },
        data: DataConfig {
            batch_size: 1,
            ..DataConfig::default()
        },
        validation: ValidationConfig {
            every_epochs: 0,
            ..ValidationConfig::default()
        },
        epochs: 1,
        ..TrainingConfig::default()
    }
}

#[test]
fn a_diverging_run_stops_naming_the_step_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    tiny_dataset(&data);
    let device = Device::default();

    let config = tiny_config();
    let first = train_supervised(&run, &data, &config, &device, &TrainOptions::default()).unwrap();
    assert_eq!(first.steps, 3, "{first:?}");
    let good = run.join("checkpoints/epoch-001");
    let weights = good.join(ba2det_model::checkpoint::WEIGHTS_FILE);
    let latest = run.join("checkpoints/latest.json");
    let (weights_before, latest_before) = (std::fs::read(&weights).unwrap(), std::fs::read(&latest).unwrap());

    let diverging = TrainingConfig {
        optimizer: OptimizerConfig {
            learning_rate: 1e30,
            warmup_steps: 0,
            ..OptimizerConfig::default()
        },
        epochs: 2,
        ..config
    };
    let options = TrainOptions {
        resume: true,
        ..TrainOptions::default()
    };
    let err = train_supervised(&run, &data, &diverging, &device, &options).unwrap_err();
    let message = err.to_string();
    match &err {
        TrainError::NonFiniteLoss {
            step,
            epoch,
            value,
            last_checkpoint,
        } => {
            // Step 3 (the first resumed one) starts from the checkpoint and is finite; its update diverges.
            assert_eq!(*step, 4, "{message}");
            assert_eq!(*epoch, 1, "{message}");
            assert!(!value.is_finite(), "{message}");
            assert_eq!(last_checkpoint.as_deref(), Some(good.as_path()), "{message}");
        }
        other => panic!("expected NonFiniteLoss, got {other:?}"),
    }
    assert!(
        message.contains("step 4") && message.contains(&good.display().to_string()),
        "the message must name the step and the checkpoint: {message}"
    );

    // The checkpoint and the resume pointer are untouched, no later checkpoint was written, and
    // the checkpoint still loads and gives finite outputs.
    assert_eq!(
        std::fs::read(&weights).unwrap(),
        weights_before,
        "checkpoint weights changed"
    );
    assert_eq!(
        std::fs::read(&latest).unwrap(),
        latest_before,
        "latest.json changed"
    );
    assert!(!run.join("checkpoints/epoch-002").exists());
    let (model, saved) = load_checkpoint(&good, &device).unwrap();
    assert_eq!(saved, diverging.model);
    let camera = ba2det_geom::PinholeCamera::new(
        ba2det_geom::Intrinsics {
            fx: 70.0,
            fy: 70.0,
            cx: 63.5,
            cy: 31.5,
        },
        128,
        64,
    );
    let out = model.forward(Tensor::zeros([1, 3, 64, 128], &device), &[camera]);
    let heat: Vec<f32> = out.heatmap.into_data().try_into_vec_as::<f32>().unwrap();
    assert!(
        heat.iter().all(|v| v.is_finite()),
        "the last good checkpoint gives non-finite heatmap logits"
    );
}
