//! Backend parity: one real training step on each enabled backend gives the loss flex gives.
//!
//! Compiled only with a second backend: `cargo test --release -p ba2det-train --features ndarray backend`
//! (or `--features wgpu`, through Mesa's lavapipe on a machine without a GPU; `--features cuda` on an NVIDIA
//! GPU).

// Helpers outside `#[test]` functions are test code too: a failed step should fail the test loudly.
#![allow(clippy::unwrap_used)]

use ba2det_model::checkpoint::load_weights;
use ba2det_model::{DetectorConfig, save_checkpoint};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;

use crate::batcher::{DetectionBatcher, LoadedItem};
use crate::dataset::DetectionDataset;

/// Loss before and after one AdamW step, with the weights saved on flex loaded onto `device`.
fn one_step(
    device: &Device,
    weights: &std::path::Path,
    config: &DetectorConfig,
    items: &[LoadedItem],
) -> (f64, f64) {
    let device = device.clone().autodiff();
    let mut model = config.init(&device);
    load_weights(&mut model, weights).unwrap();
    let batcher = DetectionBatcher::new(config.clone(), crate::DataConfig::default());
    let batch = batcher.batch(items, &device).unwrap();
    let loss = model.forward_loss(batch.images.clone(), &batch.cameras, &batch.targets, config);
    let before = loss.values()[0];
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let model = AdamWConfig::new().init().step(1e-3, model, grads);
    let after = model
        .forward_loss(batch.images, &batch.cameras, &batch.targets, config)
        .values()[0];
    (before, after)
}

#[test]
fn a_training_step_gives_the_same_loss_on_every_backend() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let dataset = ba2det_data::synth::render_and_open(&data, 1, 1, 2, 0.25).unwrap();
    let frames = DetectionDataset::from_tracking(&dataset, &dataset.sequence_names(), 1, false).unwrap();
    let config = DetectorConfig {
        input_width: 128,
        input_height: 64,
        neck_channels: 16,
        head_channels: 16,
        ..DetectorConfig::default()
    };
    let batcher = DetectionBatcher::new(config.clone(), crate::DataConfig::default());
    let items: Vec<LoadedItem> = frames
        .items()
        .iter()
        .map(|i| batcher.load(i, None).unwrap())
        .collect();
    let ckpt = dir.path().join("ckpt");
    save_checkpoint(&ckpt, &config.init(&Device::flex()), &config).unwrap();
    let weights = ckpt.join(ba2det_model::checkpoint::WEIGHTS_FILE);
    let reference = one_step(&Device::flex(), &weights, &config, &items);
    let mut others: Vec<(&str, Device)> = Vec::new();
    #[cfg(feature = "ndarray")]
    #[allow(deprecated)]
    others.push(("ndarray", Device::ndarray()));
    #[cfg(feature = "wgpu")]
    others.push(("wgpu", Device::wgpu(Default::default())));
    #[cfg(feature = "cuda")]
    others.push(("cuda", Device::cuda(0)));
    for (name, device) in others {
        let got = one_step(&device, &weights, &config, &items);
        for (r, g) in [(reference.0, got.0), (reference.1, got.1)] {
            assert!(
                (r - g).abs() <= 1e-3 * r.abs().max(1.0),
                "{name}: loss {g} vs flex {r} (before, after step: {got:?} vs {reference:?})"
            );
        }
        eprintln!("{name}: losses {got:?}, flex {reference:?}");
    }
}
