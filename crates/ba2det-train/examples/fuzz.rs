//! Fuzzes every parser a user's files reach (labels, calibration, poses, OXTS, sequence folders, the manifest,
//! the configs, checkpoints) with byte-wise mutations of valid files, for a given time ([`ba2det_train::fuzz`]).
//!
//! ```text
//! cargo build --release --workspace --all-targets --locked
//! target/release/examples/fuzz --minutes 2 [--seed 1] [--findings DIR]
//! ```
//! Prints the cases per minute of each target and every finding (a panic or a case slower than
//! [`ba2det_train::fuzz::SLOW_CASE`]); each finding's input is written to `DIR/TARGET-CASE.bin`. Exits with 1
//! when there are findings.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;

/// Byte-wise fuzzing of ba2det's parsers.
#[derive(Parser)]
struct Args {
    /// How long to run, minutes.
    #[arg(long, default_value_t = 1.0)]
    minutes: f64,
    /// Seed of the mutations (a run is reproducible from it).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the inputs of findings.
    #[arg(long, default_value = "fuzz-findings")]
    findings: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let work = match tempfile::tempdir() {
        Ok(dir) => dir,
        Err(e) => {
            eprintln!("error: scratch folder: {e}");
            return ExitCode::FAILURE;
        }
    };
    let duration = Duration::from_secs_f64(args.minutes.max(0.0) * 60.0);
    let device = ba2det_train::default_device();
    let report = match ba2det_train::fuzz::fuzz(duration, args.seed, work.path(), &device) {
        Ok(report) => report,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    print!("{report}");
    if report.findings.is_empty() {
        return ExitCode::SUCCESS;
    }
    for finding in &report.findings {
        let name = finding.target.name().replace(' ', "-");
        let path = args.findings.join(format!("{name}-{}.bin", finding.case));
        if let Err(e) = ba2det_data::io::write_atomic(&path, &finding.input) {
            eprintln!("error: {e}");
        }
    }
    println!("inputs of the findings in {}", args.findings.display());
    ExitCode::FAILURE
}
