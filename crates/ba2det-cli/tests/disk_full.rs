//! A full disk, shown on a small tmpfs: `ba2det-cli synth` and `ba2det-cli detect` writing into it fail with one
//! `error:` line naming the file and "No space left on device", exit code 1 (not a panic's 101), and leave no
//! temporary or truncated file (synth removes what it wrote; detect's finished files are whole).
//!
//! Mounting needs root (CAP_SYS_ADMIN): where `mount -t tmpfs` fails (CI runners without root), each test prints
//! why and returns without checking anything.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used)]

#[path = "support/disk.rs"]
mod disk;

use std::path::Path;
use std::process::Command;

use disk::{SmallDisk, fails_with_disk_full, files};

const BIN: &str = env!("CARGO_BIN_EXE_ba2det-cli");

#[test]
fn synth_into_a_full_disk_names_the_file_and_leaves_nothing_behind() {
    let Some(disk) = SmallDisk::mount("synth", "300k") else {
        return;
    };
    let out = disk.mount.join("data");
    let line = fails_with_disk_full(
        Command::new(BIN)
            .args([
                "synth",
                "--sequences",
                "2",
                "--frames",
                "40",
                "--scale",
                "0.25",
                "--out",
            ])
            .arg(&out),
        &out,
    );
    eprintln!("synth: {line}");
    let left = files(&disk.mount);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn detect_into_a_full_disk_names_the_file_and_leaves_no_temporary_or_truncated_file() {
    let Some(disk) = SmallDisk::mount("detect", "200k") else {
        return;
    };
    let data = disk.dir.join("data");
    ba2det_data::synth::render_and_open(&data, 5, 1, 12, 0.25).unwrap();
    // Untrained weights: what is written, not what is found, matters here.
    let config = ba2det_model::DetectorConfig {
        input_width: 128,
        input_height: 64,
        neck_channels: 16,
        head_channels: 16,
        ..ba2det_model::DetectorConfig::default()
    };
    let device = ba2det_train::default_device();
    let weights = disk.dir.join("weights");
    ba2det_model::save_checkpoint(&weights, &config.init(&device), &config).unwrap();
    let out = disk.mount.join("detect");
    let line = fails_with_disk_full(
        Command::new(BIN)
            .args(["detect", "--score-threshold", "0.01", "--weights"])
            .arg(&weights)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&out),
        &out,
    );
    eprintln!("detect: {line}");
    // Whatever was finished before the disk filled is whole: JSON parses, pictures decode; nothing is temporary.
    let left = files(&out);
    assert!(!left.is_empty(), "nothing was written before the disk filled");
    for path in &left {
        let name = path.display().to_string();
        assert!(!name.ends_with(".tmp"), "a temporary file is left: {name}");
        if name.ends_with(".json") {
            let text = std::fs::read_to_string(path).unwrap();
            assert!(
                serde_json::from_str::<serde_json::Value>(&text).is_ok(),
                "truncated: {name}"
            );
        } else if name.ends_with(".png") {
            assert!(image_decodes(path), "truncated: {name}");
        }
    }
}

/// Whether `path` is a whole PNG: it ends with the IEND chunk.
fn image_decodes(path: &Path) -> bool {
    let bytes = std::fs::read(path).unwrap();
    bytes.len() > 12 && bytes[bytes.len() - 12..].starts_with(&[0, 0, 0, 0, b'I', b'E', b'N', b'D'])
}
