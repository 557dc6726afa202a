//! `ba2det-train`: runs one training stage.
//!
//! ```text
//! cargo run --release -p ba2det-train -- --stage supervised --config configs/detector_cpu_synth.toml \
//!     --data DIR --run RUN [--resume] [--skip-bad]
//! ```
//! The backend is a cargo feature: `flex` (CPU, default), `ndarray`, `wgpu`.

use std::path::PathBuf;

use anyhow::Context;
use ba2det_train::{Stage, TrainOptions, TrainingConfig, train_supervised};
use clap::Parser;

/// Train a ba2det model.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Training stage.
    #[arg(long, value_enum, default_value_t = Stage::Supervised)]
    stage: Stage,
    /// Training config (TOML); missing fields take their defaults.
    #[arg(long)]
    config: PathBuf,
    /// Dataset root in the KITTI tracking layout.
    #[arg(long)]
    data: PathBuf,
    /// Run folder (checkpoints, logs, curves, resolved config).
    #[arg(long)]
    run: PathBuf,
    /// Continue from the run folder's latest checkpoint.
    #[arg(long, default_value_t = false)]
    resume: bool,
    /// Skip unreadable sequences and images with a warning instead of stopping.
    #[arg(long, default_value_t = false)]
    skip_bad: bool,
    /// Override the config's number of optimiser steps (smoke tests).
    #[arg(long)]
    max_steps: Option<usize>,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let mut config = TrainingConfig::from_toml_file(&cli.config)?;
    if cli.max_steps.is_some() {
        config.max_steps = cli.max_steps;
    }
    let options = TrainOptions {
        resume: cli.resume,
        skip_bad: cli.skip_bad,
        progress: true,
    };
    let device = ba2det_train::default_device();
    match cli.stage {
        Stage::Supervised => {
            let summary = train_supervised(&cli.run, &cli.data, &config, &device, &options)
                .with_context(|| format!("supervised training into {}", cli.run.display()))?;
            println!(
                "trained {} epochs / {} steps ({:.2} steps/s, {:.0} s); final checkpoint {}",
                summary.epochs,
                summary.steps,
                summary.steps_per_second,
                summary.seconds,
                summary.checkpoint.display()
            );
            for (epoch, m) in &summary.validation {
                println!(
                    "epoch {epoch}: LET-AP@0.5 {:.4}  3D AP@0.5 {:.4}  ({} frames, {} GT cars, {} predictions)",
                    m.let_ap, m.ap3d_05, m.frames, m.gt_objects, m.predictions
                );
            }
        }
    }
    Ok(())
}
