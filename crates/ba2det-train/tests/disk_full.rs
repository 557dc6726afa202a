//! A full disk, shown on a small tmpfs: `ba2det-train --stage supervised` training into it fails with one
//! `error:` line naming the file and "No space left on device", exit code 1 (not a panic's 101), and leaves no
//! temporary or truncated file; the same command with `--resume` on a disk with room then finishes.
//!
//! Mounting needs root (CAP_SYS_ADMIN): where `mount -t tmpfs` fails (CI runners without root), the test prints
//! why and returns without checking anything.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

#[path = "../../ba2det-cli/tests/support/disk.rs"]
mod disk;

use std::process::Command;

use disk::{SmallDisk, fails_with_disk_full, files};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-train");

const CONFIG: &str = r#"
epochs = 2
seed = 11

[model]
input_width = 128
input_height = 64
neck_channels = 16
head_channels = 16

[data]
train_sequences = ["0000"]
val_sequences = ["0001"]
batch_size = 2

[validation]
every_epochs = 0
"#;

#[test]
fn supervised_training_into_a_full_disk_names_the_file_and_leaves_no_temporary_or_truncated_file() {
    // Room for the config, the logs and the curves, not for a checkpoint.
    let Some(disk) = SmallDisk::mount("train", "150k") else {
        return;
    };
    let data = disk.dir.join("data");
    ba2det_data::synth::render_and_open(&data, 5, 2, 6, 0.25).unwrap();
    let config = disk.dir.join("detector.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let run = disk.mount.join("run");
    let train = |run: &std::path::Path| {
        let mut command = Command::new(BIN);
        command
            .args(["--stage", "supervised", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--run")
            .arg(run);
        command
    };
    let line = fails_with_disk_full(&mut train(&run), &run);
    eprintln!("supervised: {line}");
    let left = files(&run);
    for path in &left {
        let name = path.display().to_string();
        assert!(!name.ends_with(".tmp"), "a temporary file is left: {name}");
    }
    assert!(
        !run.join("summary.json").exists() && !run.join("checkpoints/latest.json").exists(),
        "a failed run is marked finished or resumable: {left:?}"
    );
    // The files that are there are whole: the run folder moved to a disk with room resumes and finishes.
    let roomy = disk.dir.join("run");
    let status = Command::new("cp")
        .arg("-a")
        .arg(&run)
        .arg(&roomy)
        .status()
        .unwrap();
    assert!(status.success());
    let out = train(&roomy).arg("--resume").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(roomy.join("summary.json").is_file());
}
