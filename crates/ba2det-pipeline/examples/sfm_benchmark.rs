//! Speed (and memory) benchmark of the reconstruction: renders one synthetic 1242 × 375 sequence, reconstructs
//! it with the poses given and with the poses estimated (metric scale from the camera height), and prints the
//! frames/s of every stage and end to end — always next to the accuracy (reprojection RMSE, ATE) — and the
//! process's peak resident memory. With the default 100 frames it also times `../shared/data/kitti-odometry-seq1`
//! (51 real frames, poses estimated) when that folder exists.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example sfm_benchmark -- [--seed 1] [--frames 100]
//!     [--modes given,estimate] [--data DIR] [--render-only] [--out DIR] [--no-kitti] [--dense-probe N]
//! ```
//!
//! - `--data DIR`: render into DIR (kept), or reuse the dataset already there if its `synth.json` has the same
//!   seed and frame count; without it a temporary folder is used.
//! - `--dense-probe N`: only time one dense `N × N` Cholesky (nalgebra), the per-step cost of the global BA before
//!   the envelope solver (N = 6 × cameras; 6000 for 1000 frames).
//! - `--render-only`: render and stop. Rendering a long sequence in one process and reconstructing it in a second
//!   (`--data DIR` again) keeps the rendering's memory out of the reconstruction's peak.
//!
//! Memory run (issue 4: 1000 frames within 4 GiB):
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example sfm_benchmark -- --frames 1000 --data /tmp/synth1000 --render-only
//! timeout 1800 cargo run --release -p ba2det-pipeline --example sfm_benchmark -- --frames 1000 \
//!     --data /tmp/synth1000 --modes estimate
//! ```
//!
//! Stages (from [`ba2det_geom::sfm::StageTimes`] and the [`ba2det_pipeline::reconstruct::SequenceReport`]):
//! image decoding; KLT tracking with the essential check; two-view initialisation; registration (pose refinement /
//! PnP, which includes the triangulation of new tracks and the windowed BA, also shown on their own); global BA
//! (both passes and the outlier removal); dynamic-point tests (box-track triangulation, RMSE test, ground plane
//! and contact tests); output writing (COLMAP text, PLY, JSON, BEV picture). A stage's frames/s is the sequence's
//! frame count over that stage's time.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::synth::{SynthConfig, generate_dataset};
use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{SequenceReport, open_odometry, open_sequences, reconstruct_sequence};
use clap::{Parser, ValueEnum};

/// Which poses a reconstruction uses.
#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    /// The dataset's poses, held fixed.
    Given,
    /// Monocular SfM, metric scale from the camera height.
    Estimate,
}

impl From<Mode> for PoseMode {
    fn from(mode: Mode) -> Self {
        match mode {
            Mode::Given => PoseMode::Given,
            Mode::Estimate => PoseMode::Estimate,
        }
    }
}

/// Speed and memory benchmark of the reconstruction on a rendered synthetic sequence.
#[derive(Parser)]
struct Args {
    /// Seed of the rendered sequence.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frames rendered.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Pose modes reconstructed, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Mode::Given, Mode::Estimate])]
    modes: Vec<Mode>,
    /// Render into this folder (kept), or reuse the dataset already there if its `synth.json` has the same seed
    /// and frame count (default: a temporary folder).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Folder that receives the reconstructions (default: a temporary folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Render and stop.
    #[arg(long)]
    render_only: bool,
    /// Do not time `../shared/data/kitti-odometry-seq1`.
    #[arg(long)]
    no_kitti: bool,
    /// Only time one dense `N × N` Cholesky (nalgebra).
    #[arg(long)]
    dense_probe: Option<usize>,
}

/// Peak resident set size of this process (`VmHWM` of `/proc/self/status`), when the platform has it.
fn peak_rss() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or_else(
            || "unavailable".to_string(),
            |kb| format!("{:.0} MiB ({:.2} GiB)", kb / 1024.0, kb / 1024.0 / 1024.0),
        )
}

fn fps(frames: usize, seconds: f64) -> String {
    if seconds <= 0.0 {
        "—".to_string()
    } else {
        format!("{:.1}", frames as f64 / seconds)
    }
}

fn print_report(label: &str, report: &SequenceReport) {
    let Some(s) = &report.stats else {
        println!("{label}: skipped: {:?}", report.skipped);
        return;
    };
    let n = s.frames;
    let t = &s.times;
    let stage = |name: &str, secs: f64| println!("  {name:<34} {secs:>8.2} s  {:>8} frames/s", fps(n, secs));
    println!("{label}: {} frames, {} registered", n, s.registered);
    stage("image decoding", report.image_loading_s);
    stage("feature tracking (KLT + essential)", t.tracking_s);
    stage("initialisation", t.initialisation_s);
    stage("registration (all)", t.registration_s);
    stage("  of which triangulation", t.triangulation_s);
    stage("  of which windowed BA", t.window_ba_s);
    stage("global BA", t.global_ba_s);
    stage("dynamic-point tests + ground", t.dynamics_s + t.ground_s);
    stage("output writing", report.writing_s);
    stage("total (end to end)", report.total_s);
    println!(
        "  accuracy: reprojection RMSE {:.3} px (bar 1 px), {} points ({} ground, {} dynamic), global BA {} iterations{}",
        s.reprojection_rmse_px,
        s.points,
        s.ground_points,
        s.dynamic_points,
        s.global_ba_iterations,
        s.lost
            .map_or_else(String::new, |l| format!(", tracking lost at frame {}", l.frame))
    );
    if let Some(tr) = &report.trajectory {
        println!(
            "  accuracy: ATE (sim3) {:.4} m = {:.4} % of {:.1} m (bar 0.5 % synthetic / 0.1 % KITTI), scale error {:.2} % (bar 5 %)",
            tr.ate_sim3_m, tr.ate_sim3_percent, tr.path_length_m, tr.scale_error_percent
        );
    }
}

fn existing_dataset_matches(dir: &Path, config: &SynthConfig) -> bool {
    std::fs::read_to_string(dir.join("synth.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<SynthConfig>(&s).ok())
        .is_some_and(|c| &c == config)
}

/// What the global BA cost before the envelope solver: one dense `n × n` Cholesky (nalgebra), as the reduced
/// camera system of `n / 6` cameras was factorised on every Levenberg–Marquardt step.
fn dense_probe(n: usize) {
    let start = Instant::now();
    let a = nalgebra::DMatrix::<f64>::from_fn(n, n, |r, c| {
        if r == c {
            4.0
        } else if r.abs_diff(c) < 180 {
            1.0 / (1.0 + r.abs_diff(c) as f64)
        } else {
            0.0
        }
    });
    let built = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let ok = a.cholesky().is_some();
    println!(
        "dense probe: {n} x {n} f64 = {:.0} MiB, built in {built:.1} s, nalgebra Cholesky {:.1} s (ok: {ok}); peak RSS {}",
        (n * n * 8) as f64 / 1048576.0,
        start.elapsed().as_secs_f64(),
        peak_rss()
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if let Some(n) = args.dense_probe {
        dense_probe(n);
        return Ok(());
    }
    let temp = tempfile::tempdir()?;
    let data = args.data.clone().unwrap_or_else(|| temp.path().join("synth"));
    let out = args.out.clone().unwrap_or_else(|| temp.path().join("out"));
    let config = SynthConfig {
        seed: args.seed,
        frames: args.frames,
        sequences: 1,
        ..SynthConfig::default()
    };
    println!(
        "sfm_benchmark: seed {}, {} frames at 1242 x 375, {} core(s) available",
        args.seed,
        args.frames,
        std::thread::available_parallelism().map_or(1, usize::from)
    );
    if existing_dataset_matches(&data, &config) {
        println!("rendering: reusing {data:?}");
    } else {
        let start = Instant::now();
        generate_dataset(&config, &data, &mut |_| {})?;
        let secs = start.elapsed().as_secs_f64();
        println!(
            "rendering: {} frames in {secs:.1} s = {} frames/s (not part of the reconstruction); peak RSS so far {}",
            args.frames,
            fps(args.frames, secs),
            peak_rss()
        );
    }
    if args.render_only {
        return Ok(());
    }
    let inputs = open_sequences(&data, None)?;
    for input in &inputs {
        for mode in args.modes.iter().map(|&m| PoseMode::from(m)) {
            let sfm = SfmConfig {
                pose_mode: mode,
                ..SfmConfig::default()
            };
            let dir = out.join(format!("{}-{mode:?}", input.name).to_lowercase());
            std::fs::create_dir_all(&dir)?;
            let report = reconstruct_sequence(input, &sfm, &dir, &|_, _| {})?;
            print_report(&format!("synthetic seq {} poses {mode:?}", input.name), &report);
            println!("  peak RSS so far {}", peak_rss());
        }
    }
    let kitti = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-odometry-seq1"
    ));
    if !args.no_kitti && args.frames == 100 {
        if kitti.is_dir() {
            let input = open_odometry(&kitti)?;
            let dir = out.join("kitti-odometry-seq1-estimate");
            std::fs::create_dir_all(&dir)?;
            let report = reconstruct_sequence(&input, &SfmConfig::default(), &dir, &|_, _| {})?;
            print_report("kitti-odometry-seq1 poses Estimate", &report);
        } else {
            println!("kitti-odometry-seq1: skipped, {kitti:?} not found");
        }
    }
    println!("peak RSS {}", peak_rss());
    Ok(())
}
