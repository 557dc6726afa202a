//! `ba2det-cli detect`: runs a trained detector on an image, a folder of images or a KITTI tracking folder
//! (`ba2det_train::detect`, whose docs list the files written under `--out`, `detect.json` among them: weights,
//! decode settings, versions). A progress bar shows the frames done.
//!
//! Scores are the heatmap score times the depth confidence `exp(−a·σ − b·σ/z)` of `DecodeConfig::default()`
//! (`--depth-confidence-per-metre`, `--depth-confidence-relative`; 0 and 0 give the heatmap score), except
//! with `--video`, where they stay heatmap scores for the tracker's score filter unless the flags are given.
//! Plain images without `--calib` get a KITTI-like camera (f = 721.5 px scaled to the image width, principal
//! point at the centre) with a warning. `--video` tracks each sequence in 3D (and, with `--local-ba`, refines
//! the tracks by object-centric local BA) and writes the tracked boxes with their track ids.

use std::path::PathBuf;

use anyhow::Context;
use ba2det_model::DecodeConfig;
use ba2det_pipeline::lba::LbaConfig;
use ba2det_train::Predictor;
use ba2det_train::detect::{self, DecodeOverrides, DetectOptions, VideoOptions};

/// Arguments of `ba2det-cli detect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint folder (with model.safetensors and model.json), or a file inside it.
    #[arg(long)]
    pub weights: PathBuf,
    /// An image, a folder of images, or a KITTI tracking folder (image_02/, calib/).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// KITTI calibration file for image/folder input (P2 is used).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Lowest heatmap score written to the label files (compared before the depth confidence weights the
    /// score).
    #[arg(long, default_value_t = DecodeConfig::default().score_threshold)]
    pub score_threshold: f64,
    /// Lowest heatmap score drawn in the pictures (the labels drawn beside the boxes give the written score).
    #[arg(long, default_value_t = 0.3)]
    pub draw_threshold: f64,
    /// Weight `a` of the depth uncertainty σ (metres) in the score, `heatmap · exp(−a·σ − b·σ/z)`. Default:
    /// `DecodeConfig::default()`'s (0.3), or 0 with `--video`, whose tracker score filter is set on heatmap
    /// scores.
    #[arg(long)]
    pub depth_confidence_per_metre: Option<f64>,
    /// Weight `b` of the relative depth uncertainty σ/z in the score (see above). Default:
    /// `DecodeConfig::default()`'s (10), or 0 with `--video`.
    #[arg(long)]
    pub depth_confidence_relative: Option<f64>,
    /// Candidates decoded per image. Default: `DecodeConfig::default()`'s (100), or 50 with `--video`, whose
    /// tracker was set on 3×3 max-pool peaks (`DecodeConfig::max_pool_peaks_heatmap_scored`).
    #[arg(long)]
    pub top_k: Option<usize>,
    /// Side of the max-pool window that finds heatmap peaks (odd; 1: every cell is a candidate). Default: 1,
    /// or 3 with `--video`.
    #[arg(long)]
    pub peak_window: Option<usize>,
    /// Drop a detection whose bird's-eye-view IoU with a better-scored one exceeds this (1: no such
    /// suppression). Default: 0.1, or 1 with `--video`.
    #[arg(long)]
    pub bev_nms_iou: Option<f64>,
    /// Images per forward pass.
    #[arg(long, default_value_t = 4)]
    pub batch_size: usize,
    /// Write no overlay or BEV pictures (labels and JSON only).
    #[arg(long, default_value_t = false)]
    pub no_pictures: bool,
    /// Track the detections over each sequence of a KITTI tracking folder in 3D and write track ids.
    #[arg(long, default_value_t = false)]
    pub video: bool,
    /// With `--video`: refine every long-enough track by object-centric local BA (KLT keypoints in its boxes).
    #[arg(long, default_value_t = false, requires = "video")]
    pub local_ba: bool,
    /// With `--video`: tracker, local BA and score-filter settings, a TOML file of `LbaConfig` fields
    /// (`[tracker3d]`, `[object_ba]`, `[keypoints]`, `min_score`, ...); missing fields take their defaults.
    #[arg(long, requires = "video")]
    pub lba_config: Option<PathBuf>,
    /// Only this sequence of a KITTI tracking folder.
    #[arg(long)]
    pub sequence: Option<String>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = ba2det_train::default_device();
    let predictor = Predictor::load(&args.weights, &device)
        .with_context(|| format!("loading {}", args.weights.display()))?;
    let decode = DecodeOverrides {
        score_threshold: args.score_threshold,
        depth_confidence_per_metre: args.depth_confidence_per_metre,
        depth_confidence_relative: args.depth_confidence_relative,
        top_k: args.top_k,
        peak_window: args.peak_window,
        bev_nms_iou: args.bev_nms_iou,
    }
    .resolve(args.video);
    decode.validate().map_err(anyhow::Error::msg)?;
    // `--lba-config` requires `--video`.
    let lba: LbaConfig = match &args.lba_config {
        Some(path) => crate::read_toml(path)?,
        None => LbaConfig::default(),
    };
    let video = args.video.then_some(VideoOptions {
        lba,
        local_ba: args.local_ba,
    });
    let options = DetectOptions {
        weights: args.weights.clone(),
        data: args.data.clone(),
        out: args.out,
        calib: args.calib,
        sequence: args.sequence,
        decode,
        draw_threshold: args.draw_threshold,
        batch_size: args.batch_size,
        pictures: !args.no_pictures,
        video,
        progress: true,
    };
    let report =
        detect::run(&predictor, &options).with_context(|| format!("detecting in {}", args.data.display()))?;
    println!("{report}");
    Ok(())
}
