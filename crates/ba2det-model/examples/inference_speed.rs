//! Inference speed of the detector on the CPU (flex): forward + decode, images/s, at the CPU benchmark size
//! (384×128) and at KITTI's full size (1242×375, run as 1248×384, the nearest multiple of the backbone stride).
//!
//! ```text
//! cargo run --release -p ba2det-model --example inference_speed [-- CONFIG_JSON]
//! ```
//! The default model is the CPU benchmark detector (`configs/detector_cpu_synth.toml`'s `[model]`); pass a
//! checkpoint's `model.json` to time another. Weights are random: speed does not depend on them. It only prints,
//! one line per input size, so it takes no output folder.

use std::path::PathBuf;
use std::time::Instant;

use ba2det_geom::{Intrinsics, PinholeCamera};
use ba2det_model::{DecodeConfig, DetectorConfig, decode};
use burn::prelude::*;
use clap::Parser;

/// Times forward + decode of the detector on the CPU.
#[derive(Parser)]
struct Args {
    /// A checkpoint's `model.json` (default: the CPU benchmark detector).
    config: Option<PathBuf>,
}

fn main() {
    let base: DetectorConfig = match Args::parse().config {
        Some(path) => {
            let name = path.display();
            serde_json::from_slice(&std::fs::read(&path).unwrap_or_else(|e| panic!("{name}: {e}")))
                .unwrap_or_else(|e| panic!("{name}: {e}"))
        }
        None => DetectorConfig {
            head_channels: 32,
            ..DetectorConfig::default()
        },
    };
    let device = Device::default();
    for (w, h, batch) in [(384usize, 128usize, 1usize), (384, 128, 8), (1248, 384, 1)] {
        let config = DetectorConfig {
            input_width: w,
            input_height: h,
            ..base.clone()
        };
        let unfused = config.init(&device);
        let parameters = unfused.num_params();
        // Batch norms folded into the convolutions, as `ba2det-cli detect` and validation run the network.
        let model = unfused.fused();
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 721.5 * w as f64 / 1242.0,
                fy: 721.5 * w as f64 / 1242.0,
                cx: w as f64 / 2.0,
                cy: h as f64 / 2.0,
            },
            w as u32,
            h as u32,
        );
        let cams = vec![camera; batch];
        let input = Tensor::<4>::random(
            [batch, 3, h, w],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let run = || {
            decode(
                model.forward(input.clone(), &cams),
                &config,
                &cams,
                &DecodeConfig::default(),
            )
            .map(|d| d.len())
        };
        run().unwrap_or_else(|e| panic!("{e}")); // warm-up
        let iterations = if w > 500 { 5 } else { 20 };
        let start = Instant::now();
        for _ in 0..iterations {
            run().unwrap_or_else(|e| panic!("{e}"));
        }
        let seconds = start.elapsed().as_secs_f64();
        println!(
            "{w}x{h} batch {batch}: {:.1} images/s ({:.1} ms per image, forward + decode, {} parameters)",
            (iterations * batch) as f64 / seconds,
            1000.0 * seconds / (iterations * batch) as f64,
            parameters
        );
    }
}
