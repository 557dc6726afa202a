//! `ba2det-train --stage gba`, `--stage lba` and `--stage retrain` killed (SIGKILL) at random moments and run
//! again (the same command: the stages reuse what is finished by themselves) write the bytes of an uninterrupted
//! run, on 1 thread against 2: labels, provenance, reconstructions, G_θ, every checkpoint with its AdamW state,
//! logs and metrics (without their wall-clock times; see `ba2det-cli/tests/support/kill.rs`).
//!
//! The dataset is tiny (3 sequences of 30 frames at half size, the smallest synthetic videos that reconstruct:
//! 2 train, 1 validates) and so is the detector;
//! the lba and retrain tests start from a copy of a run folder the earlier stages finished. `BA2DET_KILL_SEED=N`
//! replays the kill moments of a failure (each test prints its seed).

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

#[path = "../../ba2det-cli/tests/support/kill.rs"]
mod kill;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use kill::{assert_same_trees, kill_and_rerun, kill_seed, run_to_end};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-train");

/// The whole-run config: a 128 × 48 detector trained 2 epochs of 4 steps (a kill in the second resumes from the
/// first's checkpoint), G_θ 3 steps on every fitted box, tracking and local BA on every detection, one retrain
/// round. About 5 s a stage on 2 cores.
const CONFIG: &str = concat!(
    r#"
gt_fraction = 0.0

[detector.data]
train_sequences = ["0000", "0001"]
val_sequences = ["0002"]
train_frame_step = 2
val_frame_step = 4
batch_size = 8

"#,
    include_str!("../../ba2det-cli/tests/support/tiny_stages.toml")
);

/// A scratch folder with the dataset and the config.
fn setup(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("ba2det-train-killed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    ba2det_data::synth::render_and_open(&data, 1, 3, 30, 0.5).unwrap();
    let config = dir.join("run.toml");
    std::fs::write(&config, CONFIG).unwrap();
    (dir, data, config)
}

/// `ba2det-train --stage STAGE` on `threads` threads, quiet.
fn stage(stage: &str, config: &Path, data: &Path, run: &Path, threads: usize) -> Command {
    let mut command = Command::new(BIN);
    command
        .args(["--stage", stage, "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--run")
        .arg(run)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("RUST_LOG", "off")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

/// Runs `before` to the end into one run folder, copies it twice, then runs `killed_stage` into the first copy
/// uninterrupted (1 thread) and into the second killed `kills` times and run again (2 threads), and compares.
fn killed_stage_after(name: &str, before: &[&str], killed_stage: &str, kills: usize) {
    let (dir, data, config) = setup(name);
    let base = dir.join("base");
    for s in before {
        run_to_end(s, &mut stage(s, &config, &data, &base, 2));
    }
    let (straight, killed) = (dir.join("straight"), dir.join("killed"));
    if base.exists() {
        copy_dir(&base, &straight);
        copy_dir(&base, &killed);
    }
    let duration = run_to_end(
        killed_stage,
        &mut stage(killed_stage, &config, &data, &straight, 1),
    );
    let seed = kill_seed();
    let count = kill_and_rerun(killed_stage, seed, kills, duration, &|| {
        stage(killed_stage, &config, &data, &killed, 2)
    });
    eprintln!("seed {seed}: {killed_stage}: {count} kill(s) of a {duration:?} run");
    assert_same_trees(seed, killed_stage, &straight, &killed);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_gba_stage_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    killed_stage_after("gba", &[], "gba", 3);
}

#[test]
fn an_lba_stage_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    killed_stage_after("lba", &["gba"], "lba", 3);
}

#[test]
fn a_retrain_stage_killed_at_random_moments_and_run_again_writes_the_bytes_of_an_uninterrupted_one() {
    killed_stage_after("retrain", &["gba", "lba"], "retrain", 3);
}
