//! Real training steps on wgpu (through the public training loop) give flex's losses step by step.
//!
//! Weights are initialised by each backend's own random stream, so both runs resume from one checkpoint trained
//! on flex: a first epoch (2 steps) on flex, then the run folder is copied and each copy resumes for a second
//! epoch (2 more AdamW steps) on its backend.
//!
//! Compiled only with the `wgpu` feature; on a machine without a GPU it runs on Mesa's lavapipe
//! (`apt-get install mesa-vulkan-drivers libvulkan1`):
//! `cargo test --release -p ba2det-train --features wgpu --test wgpu_training -- --nocapture`.
#![cfg(feature = "wgpu")]
// Helpers outside `#[test]` functions are test code too: a failed step should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::time::Instant;

use ba2det_data::synth::render_and_open;
use ba2det_model::DetectorConfig;
use ba2det_train::{DataConfig, TrainOptions, TrainingConfig, ValidationConfig, train_supervised};
use burn::prelude::*;

/// Total loss of every logged step of a run (`train_log.csv`, column 3).
fn logged_losses(run: &Path) -> Vec<f64> {
    std::fs::read_to_string(run.join("train_log.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn training_steps_on_wgpu_give_the_flex_losses() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // Sequence 0000 trains: 4 frames, 2 steps per epoch at batch size 2.
    render_and_open(&data, 1, 2, 4, 0.25).unwrap();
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
        validation: ValidationConfig {
            every_epochs: 0,
            ..ValidationConfig::default()
        },
        epochs: 1,
        ..TrainingConfig::default()
    };
    let start_run = dir.path().join("start");
    let first = train_supervised(
        &start_run,
        &data,
        &config,
        &Device::flex(),
        &TrainOptions::default(),
    )
    .unwrap();
    assert_eq!(first.steps, 2, "{first:?}");

    let resumed = TrainingConfig { epochs: 2, ..config };
    let options = TrainOptions {
        resume: true,
        ..TrainOptions::default()
    };
    let mut losses = Vec::new();
    for (name, device) in [
        ("flex", Device::flex()),
        ("wgpu", Device::wgpu(Default::default())),
    ] {
        let run = dir.path().join(name);
        copy_dir(&start_run, &run);
        let start = Instant::now();
        let summary = train_supervised(&run, &data, &resumed, &device, &options).unwrap();
        assert_eq!(summary.steps, 4, "{name}: {summary:?}");
        let l = logged_losses(&run);
        eprintln!(
            "{name} ({device:?}): losses of steps 0-3 {l:?}; steps 2-3 in {:.1} s",
            start.elapsed().as_secs_f64()
        );
        losses.push(l);
    }
    let (flex, wgpu) = (&losses[0], &losses[1]);
    assert_eq!((flex.len(), wgpu.len()), (4, 4), "{flex:?} / {wgpu:?}");
    for step in 2..4 {
        let (f, g) = (flex[step], wgpu[step]);
        assert!(
            f.is_finite() && (f - g).abs() <= 1e-3 * f.abs().max(1.0),
            "step {step}: wgpu loss {g} vs flex {f} (all: {wgpu:?} vs {flex:?})"
        );
    }
}
