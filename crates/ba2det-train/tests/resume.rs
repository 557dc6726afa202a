//! Exact resume and determinism of `ba2det-train --stage supervised`, through the real binary.
//!
//! - An uninterrupted run on 1 thread and a run on 2 threads that is killed (SIGKILL) at a random moment and then
//!   resumed with `--resume` end with the same bytes: final weights (SafeTensors header included), every
//!   per-epoch checkpoint with its AdamW state, and the loss log.
//! - Flags the stage does not use are refused, and bad run configs and checkpoints are named.
//!
//! The run is tiny (4 epochs of 3 steps on 128 × 64 inputs), a few seconds per run in release.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use rand::{Rng, SeedableRng};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-train");

const CONFIG: &str = r#"
epochs = 4
seed = 11

[model]
input_width = 128
input_height = 64
neck_channels = 16
head_channels = 16

[optimizer]
warmup_steps = 2

[data]
train_sequences = ["0000"]
val_sequences = ["0001"]
batch_size = 2

[validation]
every_epochs = 0
"#;

/// Two sequences of 6 frames: 0000 trains (3 steps an epoch), 0001 is held out.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    ba2det_data::synth::render_and_open(&data, 5, 2, 6, 0.25).unwrap();
    let config = dir.join("detector.toml");
    std::fs::write(&config, CONFIG).unwrap();
    (data, config)
}

/// `ba2det-train --stage supervised …` on `threads` threads.
fn train(config: &Path, data: &Path, run: &Path, threads: usize, extra: &[&str]) -> Command {
    command("supervised", config, data, run, threads, extra)
}

fn command(stage: &str, config: &Path, data: &Path, run: &Path, threads: usize, extra: &[&str]) -> Command {
    let mut command = Command::new(BIN);
    command
        .args(["--stage", stage, "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--run")
        .arg(run)
        .args(extra)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("RUST_LOG", "error")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

/// Every file of the run that must not depend on threads or interruptions, with its bytes.
fn outputs(run: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = vec![
        "model/model.safetensors".to_string(),
        "model/model.json".to_string(),
    ];
    for epoch in 1..=4 {
        for name in ["model.safetensors", "optimizer.bpk", "optimizer.json"] {
            files.push(format!("checkpoints/epoch-{epoch:03}/{name}"));
        }
    }
    files.push("train_log.csv".into());
    files
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(run.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            (f, bytes)
        })
        .collect()
}

#[test]
fn a_run_killed_at_a_random_moment_and_resumed_ends_with_the_bytes_of_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());

    let straight = dir.path().join("straight");
    let start = Instant::now();
    let out = train(&config, &data, &straight, 1, &[]).output().unwrap();
    let duration = start.elapsed();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let expected = outputs(&straight);

    // Killed somewhere in the run (the seed is printed so that a failure can be replayed), on 2 threads.
    let seed: u64 = std::env::var("BA2DET_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| rand::rng().random());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let resumed = dir.path().join("resumed");
    let mut kills = 0;
    for attempt in 0..2 {
        let at = duration.mul_f64(rng.random_range(0.1..0.9));
        let extra: &[&str] = if attempt == 0 { &[] } else { &["--resume"] };
        let mut child = train(&config, &data, &resumed, 2, extra).spawn().unwrap();
        std::thread::sleep(at);
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            kills += 1;
        }
        child.wait().unwrap();
        eprintln!("seed {seed}: attempt {attempt} killed after {at:?} of a {duration:?} run");
    }
    let out = train(&config, &data, &resumed, 2, &["--resume"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    eprintln!("seed {seed}: {kills} kill(s)");

    for ((name, a), (_, b)) in expected.iter().zip(outputs(&resumed)) {
        assert!(
            *a == b,
            "seed {seed}: {name} differs between the uninterrupted 1-thread run and the killed and resumed \
             2-thread run ({} vs {} bytes)",
            a.len(),
            b.len()
        );
    }
}

/// Runs the binary expecting exit code 1 and one `error:` line on stderr, which is returned.
fn fails(command: &mut Command) -> String {
    let out = command.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "not one line:\n{stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    lines[0].to_string()
}

#[test]
fn flags_a_stage_does_not_use_bad_configs_and_bad_checkpoints_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let run = dir.path().join("run");
    for (flags, named) in [
        (&["--fresh"][..], "--fresh"),
        (&["--gt-fraction", "0.5"][..], "--gt-fraction"),
        (&["--rounds", "2", "--fresh"][..], "--fresh, --rounds"),
    ] {
        let line = fails(&mut train(&config, &data, &run, 1, flags));
        assert!(
            line.contains("--stage supervised does not use") && line.contains(named),
            "{line}"
        );
        eprintln!("{flags:?}: {line}");
    }
    assert!(!run.exists(), "a refused command wrote {}", run.display());
    let stages = dir.path().join("stages.toml");
    std::fs::write(&stages, "").unwrap();
    let line = fails(&mut command("gba", &stages, &data, &run, 1, &["--resume"]));
    assert!(line.contains("--stage gba does not use --resume"), "{line}");
    eprintln!("gba --resume: {line}");

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "epochs = 2\n[model]\ninput_widht = 64\n").unwrap();
    let line = fails(&mut train(&bad, &data, &run, 1, &[]));
    assert!(
        line.contains("bad.toml") && line.contains("line 3") && line.contains("input_widht"),
        "{line}"
    );
    eprintln!("unknown key: {line}");
    std::fs::write(&bad, "epochs = 2\n[data]\nbatch_size = 0\n").unwrap();
    let line = fails(&mut train(&bad, &data, &run, 1, &[]));
    assert!(line.contains("bad.toml") && line.contains("batch_size"), "{line}");
    eprintln!("out of range: {line}");
    assert!(!run.exists(), "a refused config wrote {}", run.display());

    // One epoch, then a corrupt optimiser state and a checkpoint of another network under --resume.
    std::fs::write(&bad, CONFIG.replace("epochs = 4", "epochs = 1")).unwrap();
    let out = train(&bad, &data, &run, 1, &[]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let state = run.join("checkpoints/epoch-001/optimizer.bpk");
    let good = std::fs::read(&state).unwrap();
    std::fs::write(&state, &good[..good.len() / 2]).unwrap();
    let line = fails(&mut train(&config, &data, &run, 1, &["--resume"]));
    assert!(line.contains("epoch-001/optimizer.bpk"), "{line}");
    eprintln!("corrupt optimiser state: {line}");
    std::fs::write(&state, &good).unwrap();
    let wider = dir.path().join("wider.toml");
    std::fs::write(&wider, CONFIG.replace("neck_channels = 16", "neck_channels = 8")).unwrap();
    let line = fails(&mut train(&wider, &data, &run, 1, &["--resume"]));
    assert!(
        line.contains("epoch-001/model.json") && line.contains("differs"),
        "{line}"
    );
    eprintln!("another network: {line}");
    std::fs::write(run.join("checkpoints/epoch-001/model.safetensors"), b"garbage").unwrap();
    let line = fails(&mut train(&config, &data, &run, 1, &["--resume"]));
    assert!(line.contains("epoch-001/model.safetensors"), "{line}");
    eprintln!("corrupt weights: {line}");
}
