//! `ba2det-cli`: the ba2det command line.
//!
//! Each subcommand parses its arguments, loads its config and calls one library function; no pipeline logic
//! lives here.

mod demo;
mod detect;
mod eval;
mod import;
mod reconstruct;
mod synth;

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

/// ba2det: monocular 3D object detection learned from videos with 2D boxes only.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The whole method on the embedded synthetic dataset, ending in a report (start here).
    Demo(demo::Args),
    /// Generate a synthetic driving-video dataset in the KITTI tracking layout.
    Synth(synth::Args),
    /// Turn a folder of frames plus MOT or COCO 2D boxes into a dataset every stage reads.
    Import(import::Args),
    /// Score predicted labels against ground truth (KITTI and Waymo-style metrics).
    Eval(eval::Args),
    /// Reconstruct videos with structure-from-motion and global bundle adjustment.
    Reconstruct(reconstruct::Args),
    /// Run a trained detector on images, folders or KITTI sequences.
    Detect(detect::Args),
}

/// Reads the TOML file `path` into a `T` (a config; missing fields take their defaults where `T` says so).
fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "config {}: {}",
            path.display(),
            ba2det_train::config::toml_error_line(&e, &text)
        )
    })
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
    let result = match cli.cmd {
        Command::Demo(args) => demo::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Import(args) => import::run(args),
        Command::Reconstruct(args) => reconstruct::run(args),
        Command::Detect(args) => detect::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", ba2det_train::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
