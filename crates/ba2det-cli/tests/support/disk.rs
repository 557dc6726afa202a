//! Shared by the full-disk tests of `ba2det-cli` and `ba2det-train` (`#[path]`-included): a small tmpfs, and
//! the check of the one-line error a command writing into it must fail with.

// Helpers outside `#[test]` functions are test code too: a failed set-up should fail the test loudly.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// A tmpfs of `size` (mount's syntax, `300k`) mounted at a fresh folder, unmounted on drop.
pub struct SmallDisk {
    /// A scratch folder on the ordinary disk (the tmpfs is mounted inside it).
    pub dir: PathBuf,
    /// Where the tmpfs is mounted.
    pub mount: PathBuf,
}

impl SmallDisk {
    /// `None` (with the reason printed) when the tmpfs cannot be mounted.
    pub fn mount(name: &str, size: &str) -> Option<Self> {
        let dir = std::env::temp_dir().join(format!("ba2det-disk-full-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mount = dir.join("disk");
        std::fs::create_dir_all(&mount).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&mount)
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Self { dir, mount }),
            Ok(o) => {
                eprintln!(
                    "skipped: cannot mount a {size} tmpfs (needs root): {}",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                let _ = std::fs::remove_dir_all(&dir);
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount: {e}");
                let _ = std::fs::remove_dir_all(&dir);
                None
            }
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.mount).status();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Every file under `root`, relative paths.
pub fn files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut folders = vec![root.to_path_buf()];
    while let Some(folder) = folders.pop() {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_dir() {
                folders.push(path);
            } else {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// Runs `command` expecting exit code 1 and one `error:` line naming a file under `under` and the full disk.
pub fn fails_with_disk_full(command: &mut Command, under: &Path) -> String {
    let out = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "not one line:\n{stderr}");
    let line = lines[0];
    assert!(
        line.starts_with("error: ")
            && line.contains("No space left on device")
            && line.contains(&format!("{}/", under.display())),
        "{line}"
    );
    line.to_string()
}
