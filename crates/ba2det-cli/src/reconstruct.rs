//! `ba2det-cli reconstruct`: structure-from-motion with global bundle adjustment for every sequence of a KITTI
//! tracking dataset (or one KITTI odometry folder); outputs under `RUN/reconstruction/SEQ/`
//! (`ba2det_pipeline::reconstruct::reconstruct_sequences`).

use std::path::PathBuf;

use anyhow::Context;
use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{open_sequences, reconstruct_sequences};
use ba2det_pipeline::{RunLayout, Shard};

/// Where the camera poses come from.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Poses {
    /// The dataset's ego poses (`poses/SSSS.txt`, oxts, or the odometry `poses.txt`), held fixed.
    Given,
    /// Estimated by monocular SfM; metric scale from the camera height over the road.
    Estimate,
}

/// Arguments of `ba2det-cli reconstruct`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A KITTI tracking-layout dataset folder (image_02/, calib/, label_02/, …), a KITTI raw drive folder
    /// (DATE/DATE_drive_NNNN_sync, calibration in DATE/) or a KITTI odometry folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Only this sequence (e.g. 0001); all sequences when absent.
    #[arg(long, conflicts_with = "shard")]
    pub seq: Option<String>,
    /// Only shard I of N (0-based): the sequences at positions ≡ I mod N of the dataset's sorted list, for N
    /// independent jobs writing into one shared RUN (a Slurm job array, a Kubernetes indexed Job).
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Run folder; outputs go to RUN/reconstruction/SEQ/ (where the stages read them; earlier versions wrote
    /// RUN/reconstruct/SEQ/), the resolved config to RUN/reconstruction/config.toml.
    #[arg(long)]
    pub out: PathBuf,
    /// Use the dataset's poses or estimate them.
    #[arg(long, value_enum, default_value_t = Poses::Estimate)]
    pub poses: Poses,
    /// TOML file with an `SfmConfig` (every field optional); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Camera height above the road for the metric scale in the estimate mode, metres.
    #[arg(long, default_value_t = SfmConfig::default().camera_height_m)]
    pub camera_height: f64,
    /// Sequences reconstructed at the same time.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config: SfmConfig = match &args.config {
        Some(path) => crate::read_toml(path)?,
        None => SfmConfig::default(),
    };
    config.pose_mode = match args.poses {
        Poses::Given => PoseMode::Given,
        Poses::Estimate => PoseMode::Estimate,
    };
    config.camera_height_m = args.camera_height;
    // Before any work: a bad value is named with its file, not found after the sequences are loaded.
    config.validate().map_err(|e| match &args.config {
        Some(path) => anyhow::anyhow!("config {}: {e}", path.display()),
        None => anyhow::anyhow!("--camera-height: {e}"),
    })?;
    let mut inputs = open_sequences(&args.data, args.seq.as_deref())
        .with_context(|| format!("opening the sequences of {}", args.data.display()))?;
    // Before anything is written: a sequence of fewer than 2 frames cannot be reconstructed.
    if let Some(input) = inputs.iter().find(|i| i.image_paths.len() < 2) {
        let folder = input
            .image_paths
            .first()
            .and_then(|p| p.parent())
            .unwrap_or(&args.data);
        anyhow::bail!(
            "{}: sequence {} has {} frame(s); a reconstruction needs at least 2",
            folder.display(),
            input.name,
            input.image_paths.len()
        );
    }
    if let Some(shard) = args.shard {
        inputs = shard.select(&inputs);
        let names: Vec<&str> = inputs.iter().map(|i| i.name.as_str()).collect();
        println!("shard {shard}: sequences {names:?}");
    }
    let layout = RunLayout::new(&args.out);
    // What a killed run left half-written (another shard's live temporary files are kept).
    ba2det_data::io::remove_stale_temp_files(&layout.reconstruction_root())?;
    let config_file = layout.reconstruction_config_file();
    let resolved = toml::to_string_pretty(&config).context("serialising the resolved config")?;
    ba2det_data::io::write_atomic(&config_file, resolved.as_bytes())
        .with_context(|| format!("writing the resolved config {}", config_file.display()))?;
    let results = reconstruct_sequences(&inputs, &config, &layout, args.jobs, true)?;
    let mut failures = Vec::new();
    for (input, result) in inputs.iter().zip(results) {
        match result {
            Ok(report) => report.summary().into_iter().for_each(|line| println!("{line}")),
            Err(e) => failures.push(format!("reconstructing sequence {}: {e:#}", input.name)),
        }
    }
    // One failure is the error's one line; several are listed first, then counted.
    match failures.len() {
        0 => {}
        1 => anyhow::bail!("{}", failures[0]),
        n => {
            for failure in &failures {
                eprintln!("error: {failure}");
            }
            anyhow::bail!("{n} sequences failed");
        }
    }
    println!("outputs in {}", layout.reconstruction_root().display());
    Ok(())
}
