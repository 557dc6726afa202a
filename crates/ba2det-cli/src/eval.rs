//! `ba2det-cli eval`: scores predicted KITTI labels against ground truth and prints one table.
//!
//! ```text
//! ba2det-cli eval --gt data/label_02 --pred runs/x/label_02 [--layout tracking|object] [--class Car]
//!                 [--max-range 50] [--json OUT.json] [--config eval.toml]
//! ```
//!
//! Rules (see `ba2det_eval::load`): a prediction sequence or frame the ground truth lacks is an error naming
//! the file; a GT sequence without a prediction file is scored as no detections, with a warning.

use std::path::PathBuf;

use anyhow::Context;
use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_eval::{EvalConfig, Frames, Layout, check_alignment, evaluate, load_labels};

/// Folder layout of the label sets.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default)]
pub enum LayoutArg {
    /// KITTI tracking: `label_02/SSSS.txt` (or a dataset root holding `label_02/`).
    #[default]
    Tracking,
    /// KITTI object: a folder of `NNNNNN.txt`, one per image.
    Object,
}

/// Arguments of `ba2det-cli eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Ground-truth label folder.
    #[arg(long)]
    pub gt: PathBuf,
    /// Predicted label folder (same layout; a 16th column holds the score, 1 when absent).
    #[arg(long)]
    pub pred: PathBuf,
    /// Folder layout of both label sets.
    #[arg(long, value_enum, default_value_t = LayoutArg::Tracking)]
    pub layout: LayoutArg,
    /// Score only this class (KITTI spelling: Car, Pedestrian, Cyclist, …, or an open-set name such as Object or
    /// Bus; IoU threshold 0.7 for vehicles, 0.5 otherwise); default: Car, Pedestrian and
    /// Cyclist for KITTI, Car for the Waymo-style metrics.
    #[arg(long)]
    pub class: Option<String>,
    /// Drop objects whose box centre is deeper than this many metres (z, camera frame), on both sides.
    #[arg(long)]
    pub max_range: Option<f64>,
    /// Write every number to this JSON file (atomically).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Metric settings (TOML `ba2det_eval::EvalConfig`; missing keys take their defaults); the flags above
    /// override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let layout = match args.layout {
        LayoutArg::Tracking => Layout::Tracking,
        LayoutArg::Object => Layout::Object,
    };
    let mut cfg: EvalConfig = match &args.config {
        Some(path) => crate::read_toml(path)?,
        None => EvalConfig::default(),
    };
    if let Some(name) = &args.class {
        let class = ObjectClass::parse(name).with_context(|| {
            format!(
                "--class: {}",
                ObjectClass::name_error(name).unwrap_or_else(|| format!("{name:?} is no class name"))
            )
        })?;
        anyhow::ensure!(
            class != ObjectClass::DontCare,
            "DontCare regions cannot be scored as a class"
        );
        cfg = cfg.for_class(class);
    }
    if let Some(m) = args.max_range {
        anyhow::ensure!(
            m.is_finite() && m > 0.0,
            "--max-range must be a positive number of metres, got {m}"
        );
        cfg.max_distance = Some(m);
    }
    let gt = load_labels(&args.gt, layout).with_context(|| format!("reading ground truth {:?}", args.gt))?;
    let pred =
        load_labels(&args.pred, layout).with_context(|| format!("reading predictions {:?}", args.pred))?;
    let mut warnings = check_alignment(&gt, &pred)?;
    let unscored = pred
        .frames
        .values()
        .flatten()
        .filter(|o| o.object.score.is_none())
        .count();
    if unscored > 0 {
        warnings.push(format!(
            "{unscored} prediction(s) have no score column and count as score 1"
        ));
    }
    for w in &warnings {
        tracing::warn!("{w}");
    }
    let predictions: Frames<KittiObject> = pred
        .frames
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|o| o.object).collect()))
        .collect();
    let mut report = evaluate(&gt.frames, &predictions, &cfg);
    report.warnings = warnings;
    print!("{report}");
    if let Some(path) = &args.json {
        #[derive(serde::Serialize)]
        struct Output<'a> {
            gt: &'a std::path::Path,
            pred: &'a std::path::Path,
            config: &'a EvalConfig,
            report: &'a ba2det_eval::EvalReport,
        }
        let output = Output {
            gt: &args.gt,
            pred: &args.pred,
            config: &cfg,
            report: &report,
        };
        ba2det_data::io::write_json_atomic(path, &output).with_context(|| format!("writing {path:?}"))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
