//! `ba2det-cli reconstruct`, `synth`, `detect` and `demo` killed (SIGKILL) at random moments and run again write
//! the bytes of an uninterrupted run (every output is written atomically, a rerun removes the temporary files of
//! the killed one, and nothing draws a random number it does not seed), on 1 thread against 2.
//!
//! `BA2DET_KILL_SEED=N` replays the kill moments of a failure (each test prints its seed).

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

#[path = "support/kill.rs"]
mod kill;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use kill::{assert_same_trees, kill_and_rerun, kill_seed, run_to_end};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-cli");

/// `ba2det-cli ARGS…` on `threads` threads, quiet.
fn cli(args: &[&str], paths: &[(&str, &Path)], threads: usize) -> Command {
    let mut command = Command::new(BIN);
    command.args(args);
    for (flag, path) in paths {
        command.arg(flag).arg(path);
    }
    command
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("RUST_LOG", "off")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ba2det-killed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const SYNTH: [&str; 9] = [
    "synth",
    "--seed",
    "3",
    "--sequences",
    "2",
    "--frames",
    "24",
    "--scale",
    "0.25",
];

#[test]
fn a_synth_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    let dir = scratch("synth");
    let straight = dir.join("straight");
    let duration = run_to_end("synth", &mut cli(&SYNTH, &[("--out", &straight)], 1));
    let seed = kill_seed();
    let killed = dir.join("killed");
    let kills = kill_and_rerun("synth", seed, 3, duration, &|| {
        cli(&SYNTH, &[("--out", &killed)], 2)
    });
    eprintln!("seed {seed}: synth: {kills} kill(s) of a {duration:?} run");
    assert_same_trees(seed, "synth", &straight, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A detector trained for a few steps on a tiny synthetic dataset (through the library: the binary that trains
/// is another crate's).
fn tiny_detector(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    ba2det_data::synth::render_and_open(&data, 5, 2, 8, 0.25).unwrap();
    let config: ba2det_train::TrainingConfig = toml::from_str(
        r#"
        epochs = 1
        seed = 11
        [model]
        input_width = 128
        input_height = 64
        neck_channels = 16
        head_channels = 16
        [data]
        train_sequences = ["0000"]
        val_sequences = ["0001"]
        batch_size = 4
        [validation]
        every_epochs = 0
        "#,
    )
    .unwrap();
    let run = dir.join("detector");
    let options = ba2det_train::TrainOptions {
        resume: false,
        skip_bad: false,
        progress: false,
    };
    let summary =
        ba2det_train::train_supervised(&run, &data, &config, &ba2det_train::default_device(), &options)
            .unwrap();
    (summary.checkpoint, data)
}

#[test]
fn a_detect_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    let dir = scratch("detect");
    let (weights, data) = tiny_detector(&dir);
    // Every frame of both sequences, with pictures; a low threshold so that the labels hold boxes.
    let args = ["detect", "--score-threshold", "0.01", "--batch-size", "2"];
    let detect = |out: &Path, threads| {
        cli(
            &args,
            &[("--weights", &weights), ("--data", &data), ("--out", out)],
            threads,
        )
    };
    let straight = dir.join("straight");
    let duration = run_to_end("detect", &mut detect(&straight, 1));
    let seed = kill_seed();
    let killed = dir.join("killed");
    let kills = kill_and_rerun("detect", seed, 2, duration, &|| detect(&killed, 2));
    eprintln!("seed {seed}: detect: {kills} kill(s) of a {duration:?} run");
    assert!(
        straight.join("label_02/0000.txt").is_file() && straight.join("overlay").is_dir(),
        "{}",
        straight.display()
    );
    assert_same_trees(seed, "detect", &straight, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The smallest demo that goes through every resume path of the full one: a 3-sequence dataset (2 training, 1
/// held out) of 30 frames at half size (the smallest synthetic videos that reconstruct), a tiny detector, one retraining round, GT fractions 0 and 1 (the
/// second run copies the first's reconstructions and its retrain round copies the lba detector).
const TINY_DEMO: &str = concat!(
    r#"
gt_fraction = 0.0

[demo]
held_out_sequences = 1
gt_fractions = [0.0, 1.0]
max_distance = 50.0
far_distance = 80.0
eval_frame_step = 4

[demo.synth]
seed = 1
sequences = 3
frames = 30
scale = 0.5

[detector.data]
train_frame_step = 2
val_frame_step = 4
batch_size = 8

"#,
    include_str!("support/tiny_stages.toml")
);

#[test]
fn a_demo_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    let dir = scratch("demo");
    let config = dir.join("tiny_demo.toml");
    std::fs::write(&config, TINY_DEMO).unwrap();
    let demo = |out: &Path, threads| cli(&["demo"], &[("--config", &config), ("--out", out)], threads);
    let straight = dir.join("straight");
    let duration = run_to_end("demo", &mut demo(&straight, 1));
    let seed = kill_seed();
    let killed = dir.join("killed");
    let kills = kill_and_rerun("demo", seed, 3, duration, &|| demo(&killed, 2));
    eprintln!("seed {seed}: demo: {kills} kill(s) of a {duration:?} run");
    assert!(straight.join("report.md").is_file());
    assert_same_trees(seed, "demo", &straight, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

fn reconstruct(data: &Path, out: &Path, threads: usize) -> Command {
    let mut command = Command::new(BIN);
    command
        .arg("reconstruct")
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("RUST_LOG", "off")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

#[test]
fn a_reconstruction_killed_at_a_random_moment_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    let dir = std::env::temp_dir().join(format!("ba2det-killed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    // Half KITTI's size, 30 frames: the smallest synthetic video that reconstructs (a quarter is skipped).
    ba2det_data::synth::render_and_open(&data, 1, 1, 30, 0.5).unwrap();
    let straight = dir.join("straight");
    let start = Instant::now();
    let out = reconstruct(&data, &straight, 1).output().unwrap();
    let duration = start.elapsed();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // A seed from the clock (printed, so that a failure can be replayed with BA2DET_KILL_SEED).
    let seed: u64 = std::env::var("BA2DET_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| u64::from(start.elapsed().subsec_nanos()) ^ u64::from(std::process::id()));
    let fraction = 0.05 + 0.6 * (seed % 1000) as f64 / 1000.0;
    let killed = dir.join("killed");
    let mut child = reconstruct(&data, &killed, 2).spawn().unwrap();
    std::thread::sleep(duration.mul_f64(fraction));
    let was_running = child.try_wait().unwrap().is_none();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    eprintln!("seed {seed}: killed after {fraction:.2} of a {duration:?} run (still running: {was_running})");
    let out = reconstruct(&data, &killed, 2).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let folder = Path::new("reconstruction/0000");
    let files = [
        "reconstruction.json",
        "cameras.txt",
        "images.txt",
        "points3D.txt",
        "points.ply",
        "bev.png",
    ];
    for name in files {
        let a = std::fs::read(straight.join(folder).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let b = std::fs::read(killed.join(folder).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(a == b, "seed {seed}: {name} differs after a kill and a rerun");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
