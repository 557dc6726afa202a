//! `ba2det-cli demo`: the whole method on the embedded synthetic dataset in one command, ending in a report.
//!
//! ```text
//! ba2det-cli demo [--config configs/ba2det_demo.toml] [--out runs/demo] [--quick] [--fresh]
//! ```
//!
//! Generates the synthetic dataset, runs gba → lba → retrain at each of the config's 3D ground-truth fractions
//! (the built-in demo and the benchmark: 0 % and 100 %), scores
//! every detector on held-out sequences and every stage's pseudo labels against the hidden ground truth, and
//! writes `OUT/report.md`, `OUT/metrics.json` and pictures (see `ba2det_train::demo`). Without `--config` the
//! demo config built into the binary is used (`configs/ba2det_demo.toml`; with `--quick`,
//! `configs/ba2det_quick.toml`), so the command works from any folder.

use std::path::PathBuf;

use anyhow::Context;
use ba2det_train::StageOptions;
use ba2det_train::demo::DemoRunConfig;

/// `configs/ba2det_demo.toml`, built in.
const DEMO_CONFIG: &str = include_str!("../../../configs/ba2det_demo.toml");
/// `configs/ba2det_quick.toml`, built in.
const QUICK_CONFIG: &str = include_str!("../../../configs/ba2det_quick.toml");

/// Arguments of `ba2det-cli demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Whole-run config (`configs/ba2det_*.toml`); default: the built-in `configs/ba2det_demo.toml`.
    #[arg(long, conflicts_with = "quick")]
    pub config: Option<PathBuf>,
    /// Output folder (dataset, run folders, report).
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// The ~2-minute smoke run (the built-in `configs/ba2det_quick.toml`).
    #[arg(long, default_value_t = false)]
    pub quick: bool,
    /// Recompute everything instead of reusing what is already in the output folder.
    #[arg(long, default_value_t = false)]
    pub fresh: bool,
}

/// Parses and validates a built-in config.
fn builtin(text: &str, name: &str) -> anyhow::Result<DemoRunConfig> {
    let config = DemoRunConfig::from_toml_str(text)
        .map_err(|reason| anyhow::anyhow!("parsing the built-in {name}: {reason}"))?;
    config
        .validate()
        .map_err(|reason| anyhow::anyhow!("the built-in {name}: {reason}"))?;
    Ok(config)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = match (&args.config, args.quick) {
        (Some(path), _) => DemoRunConfig::from_toml_file(path)?,
        (None, true) => builtin(QUICK_CONFIG, "configs/ba2det_quick.toml")?,
        (None, false) => builtin(DEMO_CONFIG, "configs/ba2det_demo.toml")?,
    };
    let command = format!(
        "ba2det-cli {}",
        std::env::args().skip(1).collect::<Vec<_>>().join(" ")
    );
    let options = StageOptions {
        fresh: args.fresh,
        skip_bad: false,
        progress: true,
    };
    let device = ba2det_train::default_device();
    let report = ba2det_train::demo::run_demo(&args.out, &config, &command, &device, &options)
        .with_context(|| format!("demo into {}", args.out.display()))?;
    println!(
        "demo finished in {:.0} s; report: {}",
        report.total_seconds,
        args.out.join("report.md").display()
    );
    for d in report.final_detectors() {
        match &d.metrics {
            Some(m) => {
                let ratio = match report.ratio_to_full(d) {
                    _ if (d.gt_fraction - 1.0).abs() < 1e-12 => String::new(),
                    Some((l, a)) => format!(
                        "  = {l:.2} of the 100 % GT LET-AP, {} of its 3D AP@0.5",
                        a.map_or("–".into(), |a| format!("{a:.2}"))
                    ),
                    None => "  (ratio to 100 % GT: noise)".into(),
                };
                println!(
                    "{:>5.0} % 3D GT ({}): 3D AP@0.5 {:.1}  LET-AP {:.1}  LET-APL {:.1}  LET-APH {:.1}{ratio}",
                    100.0 * d.gt_fraction,
                    d.detector,
                    100.0 * m.ap3d_05,
                    100.0 * m.let_ap,
                    100.0 * m.let_apl,
                    100.0 * m.let_aph
                )
            }
            None => println!(
                "{:>5.0} % 3D GT ({}): missing: {}",
                100.0 * d.gt_fraction,
                d.detector,
                d.missing.as_deref().unwrap_or("not trained")
            ),
        }
    }
    Ok(())
}
