//! `ba2det-cli synth`: generate the synthetic driving-video dataset and its overview picture.
//!
//! ```text
//! ba2det-cli synth --out data/synth                              # urban street, 8–15 m/s (the default)
//! ba2det-cli synth --out data/jam --scene traffic-jam --seed 2   # stop-and-go queues, boxes cover ≥ 40 %
//! ```

use std::path::PathBuf;

use anyhow::Context;
use ba2det_data::synth::{self, SceneKind, SequenceGenerator, SynthConfig};

/// The street scene to generate.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SceneArg {
    /// A curving urban street driven at 8–15 m/s: parked cars on both kerbs, oncoming and overtaking traffic,
    /// sometimes a leader ahead.
    #[default]
    Urban,
    /// Stop-and-go traffic: bumper-to-bumper queues in all four lanes, vans and trucks beside and ahead (the 2D
    /// boxes cover about half of each frame), the same-direction queues within ±2 m/s of the ego car, the
    /// oncoming ones crawling (≤ 3 m/s), some parked cars, and the ego car stopping and going at 0–8 m/s with
    /// at least one standstill.
    TrafficJam,
}

impl From<SceneArg> for SceneKind {
    fn from(scene: SceneArg) -> Self {
        match scene {
            SceneArg::Urban => SceneKind::Urban,
            SceneArg::TrafficJam => SceneKind::TrafficJam,
        }
    }
}

/// Arguments of `ba2det-cli synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (created; an earlier synthetic dataset there is replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of every random choice; the same seed gives byte-identical files.
    #[arg(long, default_value_t = SynthConfig::default().seed)]
    pub seed: u64,
    /// The street scene.
    #[arg(long, value_enum, default_value_t = SceneArg::Urban)]
    pub scene: SceneArg,
    /// Number of ordinary driving sequences.
    #[arg(long, default_value_t = SynthConfig::default().sequences)]
    pub sequences: usize,
    /// Frames per sequence (10 fps).
    #[arg(long, default_value_t = SynthConfig::default().frames)]
    pub frames: usize,
    /// Image scale: 1.0 is 1242×375 with f ≈ 721 px; intrinsics scale with the image.
    #[arg(long, default_value_t = SynthConfig::default().scale)]
    pub scale: f64,
    /// Add one more sequence in which the ego car stops for about a third of the frames (no ego-motion; in the
    /// traffic jam, one more stop-and-go sequence).
    #[arg(long, default_value_t = false)]
    pub stop_sequence: bool,
    /// Do not write `overview.png`.
    #[arg(long, default_value_t = false)]
    pub no_overview: bool,
    /// Also write the middle frame of sequence 0 with its labels drawn to this PNG (empty: don't).
    #[arg(long, default_value_t = String::new())]
    pub frame_picture: String,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = SynthConfig {
        seed: args.seed,
        scene: args.scene.into(),
        sequences: args.sequences,
        frames: args.frames,
        scale: args.scale,
        stop_sequence: args.stop_sequence,
        ..SynthConfig::default()
    };
    config.validate()?;
    let total = (config.total_sequences() * config.frames) as u64;
    let bar = ba2det_pipeline::progress::bar(true, total, "synth", "frames", true);
    let summary = synth::generate_dataset(&config, &args.out, &mut |p| {
        bar.set_position(p.frames_done as u64)
    })
    .with_context(|| format!("generating the synthetic dataset in {}", args.out.display()))?;
    bar.finish_and_clear();
    for s in &summary.sequences {
        println!(
            "sequence {}: {} frames, {} labels, {} tracks ({} moving), 2D boxes cover {:.1} % of a frame{}",
            s.name,
            s.frames,
            s.labels,
            s.tracks,
            s.moving_tracks,
            100.0 * s.box_coverage,
            if s.stop { ", ego stops" } else { "" }
        );
    }
    println!(
        "wrote {} frames at {}x{} to {} in {:.1} s: {:.1} frames/s (render + PNG + write)",
        summary.frames,
        (synth::KITTI_WIDTH as f64 * config.scale).round(),
        (synth::KITTI_HEIGHT as f64 * config.scale).round(),
        args.out.display(),
        summary.seconds,
        summary.frames_per_second()
    );
    if !args.no_overview {
        let generator = SequenceGenerator::new(&config, 0)?;
        let n = generator.frames();
        let picks: Vec<usize> = if n >= 3 {
            vec![0, n / 2, n - 1]
        } else {
            (0..n).collect()
        };
        let overview = synth::overview_image(&generator, &picks)?;
        let path = args.out.join("overview.png");
        ba2det_data::io::write_png_atomic(&path, &overview)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("overview: {}", path.display());
    }
    if !args.frame_picture.is_empty() {
        let generator = SequenceGenerator::new(&config, 0)?;
        let picture = synth::annotated_frame(&generator, generator.frames() / 2)?;
        let path = PathBuf::from(&args.frame_picture);
        ba2det_data::io::write_png_atomic(&path, &picture)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("frame picture: {}", path.display());
    }
    Ok(())
}
