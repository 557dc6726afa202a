//! Speed (and memory) benchmark of the reconstruction: renders one synthetic 1242 × 375 sequence, reconstructs
//! it with the poses given and with the poses estimated (metric scale from the camera height), and prints the
//! frames/s of every stage and end to end — always next to the accuracy (reprojection RMSE, ATE) — and the
//! process's peak resident memory. With the default 100 frames it also times `../shared/data/kitti-odometry-seq1`
//! (51 real frames, poses estimated) when that folder exists.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example sfm_benchmark -- [--seed 1 | --seeds 1,2,3] [--frames 100]
//!     [--scene urban|stop|traffic-jam] [--modes given,estimate] [--data DIR] [--render-only] [--out DIR] [--no-kitti]
//!     [--kitti-boxes none,hand,hand-mask40,mask60] [--legacy] [--verified-box-tracks] [--dense-probe N]
//! ```
//!
//! It ends with one table: per sequence, frames registered (in the main segment), ATE after a similarity
//! alignment in % of the path, the error of the camera-height scale, and frames/s end to end. The issue-20
//! table (dense traffic; build with `cargo build --release --workspace --all-targets --locked` first):
//!
//! ```text
//! target/release/examples/sfm_benchmark --scene stop --seeds 1,2,3 --modes estimate \
//!     --kitti-boxes none,hand,hand-mask40,mask60            # add --legacy for the settings before issue 20
//! ```
//!
//! - `--kitti-boxes`: the 2D boxes given with `../shared/data/kitti-odometry-seq1`: `none`; `hand` (the two
//!   parked cars of `tests/data/kitti-odometry-seq1-boxes.json`); `hand-mask40` (those plus two boxes fixed in
//!   the image on the left and right that mask 40 % of every frame, as trucks driving beside the car would);
//!   `mask60` (side boxes masking 60 %). The masked scene is static, so the tracks in those boxes are good
//!   evidence of the ego-motion that the static test may admit.
//! - `--legacy`: box tracks excluded from pose estimation, no stationary-frame test, initial pair by median flow
//!   ≥ 20 px alone (the defaults before issue 20), for before/after tables.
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

use ba2det_data::synth::{SceneKind, SynthConfig, generate_dataset};
use ba2det_geom::Box2d;
use ba2det_geom::sfm::{BoxTrackPolicy, PoseMode, SfmConfig};
use ba2det_pipeline::reconstruct::{
    SequenceInput, SequenceReport, open_odometry, open_sequences, reconstruct_sequence,
};
use clap::{Parser, ValueEnum};
use serde::Deserialize;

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

/// Which synthetic scene is rendered.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Scene {
    /// The default urban street.
    Urban,
    /// Only the stop sequence: the ego car brakes to a standstill for about a third of the frames.
    Stop,
    /// Dense stop-and-go traffic (`ba2det-cli synth --scene traffic-jam`).
    TrafficJam,
}

/// The 2D boxes given with the KITTI odometry frames.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum KittiBoxes {
    /// No boxes.
    None,
    /// The hand boxes of the two parked cars (`tests/data/kitti-odometry-seq1-boxes.json`).
    Hand,
    /// The hand boxes plus side boxes masking 40 % of every frame.
    HandMask40,
    /// Side boxes masking 60 % of every frame.
    Mask60,
}

impl KittiBoxes {
    fn label(self) -> &'static str {
        match self {
            Self::None => "no boxes",
            Self::Hand => "hand boxes",
            Self::HandMask40 => "hand boxes + 40 % masked",
            Self::Mask60 => "60 % masked",
        }
    }
}

/// Speed and memory benchmark of the reconstruction on a rendered synthetic sequence.
#[derive(Parser)]
struct Args {
    /// Seed of the rendered sequence.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Several seeds, comma-separated, one sequence each (instead of `--seed`).
    #[arg(long, value_delimiter = ',')]
    seeds: Vec<u64>,
    /// The synthetic scene.
    #[arg(long, value_enum, default_value_t = Scene::Urban)]
    scene: Scene,
    /// The 2D boxes given with the KITTI odometry frames, comma-separated variants (each reconstructed).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [KittiBoxes::None])]
    kitti_boxes: Vec<KittiBoxes>,
    /// The reconstruction settings before issue 20 (box tracks excluded, no stationary test, initial pair by
    /// median flow ≥ 20 px).
    #[arg(long)]
    legacy: bool,
    /// Box tracks that pass the static test join pose estimation (`box_tracks = "verified"`).
    #[arg(long)]
    verified_box_tracks: bool,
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

/// One row of the final table.
struct Row {
    label: String,
    frames: usize,
    registered: Option<usize>,
    segments: usize,
    ate_percent: Option<f64>,
    scale_error_percent: Option<f64>,
    fps: f64,
}

impl Row {
    fn new(label: String, report: &SequenceReport, frames: usize) -> Self {
        let stats = report.stats.as_ref();
        Self {
            label,
            frames,
            registered: stats.map(|s| s.registered),
            segments: stats.map_or(0, |s| s.segments.len()),
            ate_percent: report.trajectory.map(|t| t.ate_sim3_percent),
            scale_error_percent: report.trajectory.map(|t| t.scale_error_percent),
            fps: report.frames_per_second,
        }
    }
}

fn print_table(rows: &[Row], legacy: bool) {
    let settings = if legacy {
        "settings before issue 20 (--legacy)"
    } else {
        "default settings"
    };
    println!("\nsummary ({settings}; bars: ≥ 95 % registered, ATE ≤ 1 % of the path, scale within 5 %):");
    println!(
        "| {:<44} | {:>10} | {:>8} | {:>10} | {:>9} | {:>8} |",
        "sequence", "registered", "segments", "ATE % path", "scale err", "frames/s"
    );
    println!(
        "|{:-<46}|{:->12}|{:->10}|{:->12}|{:->11}|{:->10}|",
        "", "", "", "", "", ""
    );
    let pct =
        |v: Option<f64>, digits: usize| v.map_or_else(|| "—".to_string(), |v| format!("{v:.digits$} %"));
    for r in rows {
        println!(
            "| {:<44} | {:>10} | {:>8} | {:>10} | {:>9} | {:>8.1} |",
            r.label,
            r.registered
                .map_or_else(|| "skipped".to_string(), |n| format!("{n}/{}", r.frames)),
            r.segments,
            pct(r.ate_percent, 3),
            pct(r.scale_error_percent, 1),
            r.fps
        );
    }
}

/// The settings of a run: the defaults, or those before issue 20.
fn sfm_config(mode: PoseMode, legacy: bool, verified: bool) -> SfmConfig {
    let config = SfmConfig {
        pose_mode: mode,
        box_tracks: if verified {
            BoxTrackPolicy::Verified
        } else {
            BoxTrackPolicy::Excluded
        },
        ..SfmConfig::default()
    };
    if legacy {
        SfmConfig {
            box_tracks: BoxTrackPolicy::Excluded,
            stationary_max_flow_px: 0.0,
            init_min_flow_px: 20.0,
            init_min_parallax_px: 1e-9,
            ..config
        }
    } else {
        config
    }
}

#[derive(Deserialize)]
struct HandBoxes {
    frames: Vec<HandBoxFrame>,
}

#[derive(Deserialize)]
struct HandBoxFrame {
    frame: usize,
    boxes: Vec<HandBox>,
}

#[derive(Deserialize)]
struct HandBox {
    bbox: [f64; 4],
}

/// Two boxes fixed in the image, on the left and right from a quarter of the height down, together masking
/// `fraction` of a `width × height` frame.
fn side_masks(width: f64, height: f64, fraction: f64) -> [Box2d; 2] {
    let side = fraction * width / 1.5;
    let top = 0.25 * height;
    [
        Box2d::new(0.0, top, side, height),
        Box2d::new(width - side, top, width, height),
    ]
}

/// `input` with the 2D boxes of `variant`.
fn with_kitti_boxes(
    mut input: SequenceInput,
    variant: KittiBoxes,
) -> Result<SequenceInput, Box<dyn std::error::Error>> {
    let (w, h) = (f64::from(input.camera.width), f64::from(input.camera.height));
    if matches!(variant, KittiBoxes::Hand | KittiBoxes::HandMask40) {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/kitti-odometry-seq1-boxes.json"
        );
        let hand: HandBoxes = ba2det_data::io::read_json(Path::new(path))?;
        for f in hand.frames {
            if let Some(slot) = input.boxes.get_mut(f.frame) {
                slot.extend(
                    f.boxes
                        .iter()
                        .map(|b| Box2d::new(b.bbox[0], b.bbox[1], b.bbox[2], b.bbox[3])),
                );
            }
        }
    }
    let fraction = match variant {
        KittiBoxes::HandMask40 => 0.4,
        KittiBoxes::Mask60 => 0.6,
        KittiBoxes::None | KittiBoxes::Hand => 0.0,
    };
    if fraction > 0.0 {
        for slot in &mut input.boxes {
            slot.extend(side_masks(w, h, fraction));
        }
    }
    Ok(input)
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
    let out = args.out.clone().unwrap_or_else(|| temp.path().join("out"));
    let seeds = if args.seeds.is_empty() {
        vec![args.seed]
    } else {
        args.seeds.clone()
    };
    let scene_name = match args.scene {
        Scene::Urban => "urban",
        Scene::Stop => "stop",
        Scene::TrafficJam => "traffic-jam",
    };
    let mut rows = Vec::new();
    for &seed in &seeds {
        let data = match &args.data {
            Some(d) if seeds.len() == 1 => d.clone(),
            Some(d) => d.join(format!("{scene_name}-{seed}")),
            None => temp.path().join(format!("synth-{scene_name}-{seed}")),
        };
        let config = SynthConfig {
            seed,
            frames: args.frames,
            scene: if args.scene == Scene::TrafficJam {
                SceneKind::TrafficJam
            } else {
                SceneKind::Urban
            },
            sequences: usize::from(args.scene != Scene::Stop),
            stop_sequence: args.scene == Scene::Stop,
            ..SynthConfig::default()
        };
        println!(
            "sfm_benchmark: {scene_name} seed {seed}, {} frames at 1242 x 375, {} core(s) available",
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
            continue;
        }
        let inputs = open_sequences(&data, None)?;
        for input in &inputs {
            for mode in args.modes.iter().map(|&m| PoseMode::from(m)) {
                let sfm = sfm_config(mode, args.legacy, args.verified_box_tracks);
                let dir = out.join(format!("{scene_name}-{seed}-{}-{mode:?}", input.name).to_lowercase());
                std::fs::create_dir_all(&dir)?;
                let report = reconstruct_sequence(input, &sfm, &dir, &|_, _| {})?;
                let label = format!("{scene_name} seed {seed} seq {} poses {mode:?}", input.name);
                print_report(&format!("synthetic {label}"), &report);
                println!("  peak RSS so far {}", peak_rss());
                rows.push(Row::new(label, &report, input.image_paths.len()));
            }
        }
    }
    if args.render_only {
        return Ok(());
    }
    let kitti = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-odometry-seq1"
    ));
    if !args.no_kitti && args.frames == 100 {
        if kitti.is_dir() {
            for &variant in &args.kitti_boxes {
                let input = with_kitti_boxes(open_odometry(&kitti)?, variant)?;
                let masked: f64 = {
                    let (w, h) = (input.camera.width as usize, input.camera.height as usize);
                    let mut mask = vec![false; w * h];
                    for b in &input.boxes[0] {
                        for y in (b.y1.max(0.0) as usize)..(b.y2.min(h as f64) as usize) {
                            for x in (b.x1.max(0.0) as usize)..(b.x2.min(w as f64) as usize) {
                                mask[y * w + x] = true;
                            }
                        }
                    }
                    mask.iter().filter(|m| **m).count() as f64 / (w * h) as f64
                };
                let dir = out.join(format!(
                    "kitti-odometry-seq1-estimate-{}",
                    variant.label().replace([' ', '%', '+'], "")
                ));
                std::fs::create_dir_all(&dir)?;
                let report = reconstruct_sequence(
                    &input,
                    &sfm_config(PoseMode::Estimate, args.legacy, args.verified_box_tracks),
                    &dir,
                    &|_, _| {},
                )?;
                let label = format!(
                    "kitti seq1 {} ({:.0} % of frame 0 boxed)",
                    variant.label(),
                    100.0 * masked
                );
                print_report(&label, &report);
                rows.push(Row::new(label, &report, input.image_paths.len()));
            }
        } else {
            println!("kitti-odometry-seq1: skipped, {kitti:?} not found");
        }
    }
    print_table(&rows, args.legacy);
    println!("peak RSS {}", peak_rss());
    Ok(())
}
