//! `ba2det-train`: runs one training stage.
//!
//! ```text
//! cargo run --release -p ba2det-train -- --stage supervised --config configs/detector_cpu_synth.toml \
//!     --data DIR --run RUN [--resume] [--skip-bad]
//! cargo run --release -p ba2det-train -- --stage gba|lba|retrain|all --config configs/ba2det_cpu_synth.toml \
//!     --data DIR --run RUN [--gt-fraction F] [--rounds R] [--fresh]
//! cargo run --release -p ba2det-train -- --stage gba --shard I/N …   (one of N jobs; then once without --shard)
//! cargo run --release -p ba2det-train -- --stage supervised … --devices 2   (each batch split over 2 devices)
//! ```
//! `--data` is a KITTI tracking-layout folder or a KITTI raw drive folder (`DATE/DATE_drive_NNNN_sync`).
//! The backend is a cargo feature: `flex` (CPU, default), `ndarray`, `wgpu`, `cuda` (NVIDIA GPU, device 0; with
//! several backends built in, `BURN_DEVICE=cuda|wgpu|flex|ndarray` picks one).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ba2det_train::demo::DemoRunConfig;
use ba2det_train::stages::{Shard, run_gba, run_gba_shard, run_lba, run_retrain, write_run_config};
use ba2det_train::{Stage, StageOptions, TrainOptions, TrainingConfig, train_supervised};
use clap::{Parser, ValueEnum};

/// Train a ba2det model.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Training stage.
    #[arg(long, value_enum, default_value_t = Stage::Supervised)]
    stage: Stage,
    /// Config (TOML; missing fields take their defaults): a detector training config for `supervised`, a
    /// whole-run config (`configs/ba2det_*.toml`, whose `[demo]` section is checked too, or a run folder's
    /// `RUN/config.toml`) for the other stages.
    #[arg(long)]
    config: PathBuf,
    /// Dataset root in the KITTI tracking layout, or a KITTI raw drive folder (DATE/DATE_drive_NNNN_sync, with
    /// the calibration files in DATE/).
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
    /// Split each detector training batch over N devices (burn's multi-device step; overrides the config's
    /// `devices`, `detector.devices` in a whole-run config): the first N GPUs of a GPU backend, or N workers on
    /// a CPU backend's one device.
    #[arg(long)]
    devices: Option<usize>,
    /// Semi-supervised mode: use the 3D ground truth of this fraction of the training videos (overrides the
    /// config's `gt_fraction`).
    #[arg(long)]
    gt_fraction: Option<f64>,
    /// Self-retraining rounds (overrides the config's `retrain.rounds`).
    #[arg(long)]
    rounds: Option<usize>,
    /// Recompute artefacts already in the run folder instead of reusing them.
    #[arg(long, default_value_t = false)]
    fresh: bool,
    /// With `--stage gba`: run only shard I of N of the per-sequence work (the reconstructions of the sequences
    /// at positions ≡ I mod N, 0-based) into the shared run folder; once every shard is done, run the stage
    /// without `--shard` to finish it (clustering, box fit, G_θ, labels).
    #[arg(long)]
    shard: Option<Shard>,
}

/// Runs the command; an error is printed as one line (`error: …`, its causes joined by `: `) and the exit code is
/// 1 (a panic, i.e. a bug, exits with 101; a usage error with clap's 2).
fn main() -> ExitCode {
    ba2det_train::memory::retain_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", ba2det_train::error_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The flags given that `cli.stage` does not use (each would be ignored silently otherwise).
fn unused_flags(cli: &Cli) -> Vec<&'static str> {
    let mut unused = Vec::new();
    let supervised = cli.stage == Stage::Supervised;
    if supervised && cli.fresh {
        unused.push("--fresh");
    }
    if supervised && cli.gt_fraction.is_some() {
        unused.push("--gt-fraction");
    }
    if matches!(cli.stage, Stage::Supervised | Stage::Gba | Stage::Lba) && cli.rounds.is_some() {
        unused.push("--rounds");
    }
    if !supervised && cli.resume {
        unused.push("--resume");
    }
    if cli.stage == Stage::Gba && cli.max_steps.is_some() {
        unused.push("--max-steps");
    }
    if cli.stage == Stage::Gba && cli.devices.is_some() {
        unused.push("--devices");
    }
    unused
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    let unused = unused_flags(cli);
    if !unused.is_empty() {
        let hint = if unused.contains(&"--resume") {
            " (the stages reuse finished artefacts by themselves; --fresh recomputes them)"
        } else {
            ""
        };
        anyhow::bail!(
            "--stage {} does not use {}{hint}",
            cli.stage
                .to_possible_value()
                .map_or_else(String::new, |v| v.get_name().to_string()),
            unused.join(", "),
        );
    }
    if cli.stage == Stage::Supervised {
        return supervised(cli);
    }
    let mut file = DemoRunConfig::from_toml_file(&cli.config)?;
    let config = &mut file.stages;
    if let Some(f) = cli.gt_fraction {
        config.gt_fraction = f;
    }
    if let Some(r) = cli.rounds {
        config.retrain.rounds = r;
    }
    if cli.max_steps.is_some() {
        config.detector.max_steps = cli.max_steps;
    }
    if let Some(n) = cli.devices {
        config.detector.devices = n;
    }
    file.validate()
        .map_err(|reason| anyhow::anyhow!("config {}: {reason}", cli.config.display()))?;
    let config = &file.stages;
    let options = StageOptions {
        fresh: cli.fresh,
        skip_bad: cli.skip_bad,
        progress: true,
    };
    let (run, data) = (&cli.run, &cli.data);
    if let Some(shard) = cli.shard {
        anyhow::ensure!(cli.stage == Stage::Gba, "--shard works with --stage gba only");
        let summary = run_gba_shard(run, data, config, &options, shard)
            .with_context(|| format!("stage gba, shard {shard}, into {}", run.display()))?;
        println!("{summary}");
        return Ok(());
    }
    let device = ba2det_train::default_device();
    if matches!(cli.stage, Stage::Lba | Stage::Retrain) {
        // `gba` writes RUN/config.toml itself; a later stage run alone records the config it ran with too.
        write_run_config(run, config)
            .with_context(|| format!("writing the config into {}", run.display()))?;
    }
    if matches!(cli.stage, Stage::Gba | Stage::All) {
        let summary = run_gba(run, data, config, &device, &options)
            .with_context(|| format!("stage gba into {}", run.display()))?;
        println!("{summary}");
    }
    if matches!(cli.stage, Stage::Lba | Stage::All) {
        let summary = run_lba(run, data, config, &device, &options)
            .with_context(|| format!("stage lba into {}", run.display()))?;
        println!("{summary}");
    }
    if matches!(cli.stage, Stage::Retrain | Stage::All) {
        let summary = run_retrain(run, data, config, &device, &options)
            .with_context(|| format!("stage retrain into {}", run.display()))?;
        println!("{summary}");
    }
    Ok(())
}

/// `--stage supervised`: trains the detector on the dataset's 3D ground truth.
fn supervised(cli: &Cli) -> anyhow::Result<()> {
    let mut config = TrainingConfig::from_toml_file(&cli.config)?;
    if cli.max_steps.is_some() {
        config.max_steps = cli.max_steps;
    }
    if let Some(n) = cli.devices {
        config.devices = n;
    }
    let options = TrainOptions {
        resume: cli.resume,
        skip_bad: cli.skip_bad,
        progress: true,
    };
    let device = ba2det_train::default_device();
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
    Ok(())
}
