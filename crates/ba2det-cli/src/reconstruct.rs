//! `ba2det-cli reconstruct`: structure-from-motion with global bundle adjustment for every sequence of a KITTI
//! tracking dataset (or one KITTI odometry folder); outputs under `RUN/reconstruct/SEQ/`.

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Context;
use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{SequenceInput, SequenceReport, open_sequences, reconstruct_sequence};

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
    /// A KITTI tracking-layout dataset folder (image_02/, calib/, label_02/, …) or a KITTI odometry folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Only this sequence (e.g. 0001); all sequences when absent.
    #[arg(long)]
    pub seq: Option<String>,
    /// Run folder; outputs go to RUN/reconstruct/SEQ/.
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
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => SfmConfig::default(),
    };
    config.pose_mode = match args.poses {
        Poses::Given => PoseMode::Given,
        Poses::Estimate => PoseMode::Estimate,
    };
    config.camera_height_m = args.camera_height;
    let inputs = open_sequences(&args.data, args.seq.as_deref())
        .with_context(|| format!("opening the sequences of {}", args.data.display()))?;
    let root = args.out.join("reconstruct");
    std::fs::create_dir_all(&root).with_context(|| format!("creating {}", root.display()))?;
    let resolved = toml::to_string_pretty(&config).context("serialising the resolved config")?;
    ba2det_data::io::write_atomic(&root.join("config.toml"), resolved.as_bytes())
        .with_context(|| format!("writing the resolved config into {}", root.display()))?;

    let bars = indicatif::MultiProgress::new();
    let style =
        indicatif::ProgressStyle::with_template("{prefix:>6} [{bar:40}] {pos}/{len} frames {per_sec} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
    let queue = Mutex::new(inputs.iter().collect::<Vec<&SequenceInput>>());
    let results: Mutex<Vec<anyhow::Result<SequenceReport>>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.clamp(1, inputs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let next = queue.lock().ok().and_then(|mut q| q.pop());
                    let Some(input) = next else { break };
                    let bar = bars.add(indicatif::ProgressBar::new(input.image_paths.len() as u64));
                    bar.set_style(style.clone());
                    bar.set_prefix(input.name.clone());
                    let dir = root.join(&input.name);
                    let result = std::fs::create_dir_all(&dir)
                        .with_context(|| format!("creating {}", dir.display()))
                        .and_then(|()| {
                            reconstruct_sequence(input, &config, &dir, &|done, _| {
                                bar.set_position(done as u64)
                            })
                            .with_context(|| format!("reconstructing sequence {}", input.name))
                        });
                    bar.finish_with_message(match &result {
                        Ok(r) if r.skipped.is_some() => "skipped".to_string(),
                        Ok(r) => format!("done, {:.1} frames/s", r.frames_per_second),
                        Err(_) => "failed".to_string(),
                    });
                    if let Ok(mut r) = results.lock() {
                        r.push(result);
                    }
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_default();
    results.sort_by_key(|r| r.as_ref().map(|r| r.sequence.clone()).unwrap_or_default());
    let mut failed = 0;
    for r in results {
        match r {
            Ok(report) => print_summary(&report),
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    if failed > 0 {
        anyhow::bail!("{failed} sequence(s) failed");
    }
    println!("outputs in {}", root.display());
    Ok(())
}

fn print_summary(r: &SequenceReport) {
    if let Some(reason) = &r.skipped {
        println!("sequence {}: skipped ({reason})", r.sequence);
        return;
    }
    let Some(s) = &r.stats else { return };
    let mut line = format!(
        "sequence {}: {}/{} frames registered, {} points ({} ground, {} dynamic), RMSE {:.2} px, {:.1} frames/s",
        r.sequence,
        s.registered,
        s.frames,
        s.points,
        s.ground_points,
        s.dynamic_points,
        s.reprojection_rmse_px,
        r.frames_per_second
    );
    if let Some(t) = &r.trajectory {
        line.push_str(&format!(
            ", ATE {:.3} m ({:.3} % of {:.0} m), scale error {:.1} %",
            t.ate_sim3_m, t.ate_sim3_percent, t.path_length_m, t.scale_error_percent
        ));
    }
    println!("{line}");
}
