//! Atomic file output: write to a temporary file beside the target, then rename.
//!
//! A killed process leaves either the old file or the new one, never half of one; what it does leave is its
//! temporary file (`NAME.PID.tmp`), which the next run removes with [`remove_stale_temp_files`].

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::DatasetError;

/// The temporary path used while writing `path` (same folder, so the rename is atomic).
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// The process id in a temporary file's name (`NAME.PID.tmp`), or `None` for any other name.
fn temp_file_pid(name: &str) -> Option<u32> {
    let stem = name.strip_suffix(".tmp")?;
    let (_, pid) = stem.rsplit_once('.')?;
    pid.parse().ok()
}

/// Removes, under `dir` and its subfolders, the temporary files of [`write_atomic`] (`NAME.PID.tmp`) whose
/// writer is no longer running: what a killed run leaves behind. Returns how many were removed.
///
/// A writer counts as running while `/proc/PID` exists, so that the temporary files of a live process writing
/// into the same folder (another shard of a stage) are left alone; where there is no `/proc` (not Linux),
/// nothing is removed. A missing `dir` has nothing to remove.
///
/// # Errors
/// [`DatasetError::Io`] naming the folder that cannot be listed or the file that cannot be removed.
pub fn remove_stale_temp_files(dir: &Path) -> Result<usize, DatasetError> {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return Ok(0);
    }
    let own = std::process::id();
    let mut removed = 0;
    let mut folders = vec![dir.to_path_buf()];
    while let Some(folder) = folders.pop() {
        let entries = match std::fs::read_dir(&folder) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(DatasetError::io(&folder, e)),
        };
        for entry in entries {
            let entry = entry.map_err(|e| DatasetError::io(&folder, e))?;
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| DatasetError::io(&path, e))?;
            if kind.is_dir() {
                folders.push(path);
                continue;
            }
            let stale = entry
                .file_name()
                .to_str()
                .and_then(temp_file_pid)
                .is_some_and(|pid| pid != own && !proc.join(pid.to_string()).exists());
            if stale {
                std::fs::remove_file(&path).map_err(|e| DatasetError::io(&path, e))?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Copies the file `from` to `to` atomically (through a temporary file beside `to` and a rename).
///
/// # Errors
/// [`DatasetError::Io`] naming `from` when it cannot be read, `to` when it cannot be written.
pub fn copy_atomic(from: &Path, to: &Path) -> Result<(), DatasetError> {
    let bytes = std::fs::read(from).map_err(|e| DatasetError::io(from, e))?;
    write_atomic(to, &bytes)
}

/// Writes `bytes` to `path` atomically, creating parent folders.
///
/// # Errors
/// [`DatasetError::Io`] naming the path when a folder cannot be created or the file cannot be written or renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically through `write`, which streams into the temporary file (so that a large file is
/// never held in memory whole), creating parent folders.
fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<(), DatasetError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        write(&mut w)?;
        let f = w.into_inner().map_err(std::io::IntoInnerError::into_error)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(DatasetError::io(path, e));
    }
    Ok(())
}

/// Serialises `value` as pretty JSON to `path` atomically, streamed (a 1,000-frame reconstruction is over
/// 100 MB of JSON).
///
/// # Errors
/// [`DatasetError::Json`] when serialisation fails, [`DatasetError::Io`] when writing fails.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let mut json_error = None;
    let result = write_atomic_with(path, |w| {
        serde_json::to_writer_pretty(w, value).map_err(|e| {
            if e.is_io() {
                // The original I/O error (a full disk), named with the path below.
                std::io::Error::from(e)
            } else {
                let text = e.to_string();
                json_error = Some(e);
                std::io::Error::other(text)
            }
        })
    });
    match json_error {
        Some(source) => Err(DatasetError::Json {
            path: path.into(),
            source,
        }),
        None => result,
    }
}

/// Reads and parses a JSON file.
///
/// # Errors
/// [`DatasetError::Io`] or [`DatasetError::Json`] naming the path.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    // Streamed, so that a large file (a long video's reconstruction) is not held in memory beside its value.
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    serde_json::from_reader(std::io::BufReader::new(file)).map_err(|e| DatasetError::Json {
        path: path.into(),
        source: e,
    })
}

/// Encodes an RGB image as PNG and writes it atomically.
///
/// # Errors
/// [`DatasetError::Image`] when encoding fails, [`DatasetError::Io`] when writing fails.
pub fn write_png_atomic(path: &Path, image: &image::RgbImage) -> Result<(), DatasetError> {
    let mut bytes = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| DatasetError::Image {
            path: path.into(),
            source: e,
        })?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/a.txt");
        write_atomic(&path, b"hello").unwrap();
        write_atomic(&path, b"world").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"world");
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn the_temporary_files_of_dead_writers_are_removed_and_those_of_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("a/b");
        std::fs::create_dir_all(&sub).unwrap();
        // A pid past Linux's largest (2^22) is never running; our own pid is.
        let dead = sub.join("x.png.4194305.tmp");
        let live = sub.join(format!("y.json.{}.tmp", std::process::id()));
        let other = sub.join("notes.tmp");
        for p in [&dead, &live, &other] {
            std::fs::write(p, b"half").unwrap();
        }
        let removed = remove_stale_temp_files(dir.path()).unwrap();
        if Path::new("/proc/self").exists() {
            assert_eq!(removed, 1);
            assert!(!dead.exists());
        }
        assert!(live.exists() && other.exists());
        assert_eq!(remove_stale_temp_files(&dir.path().join("missing")).unwrap(), 0);
        assert_eq!(temp_file_pid("a.png.123.tmp"), Some(123));
        assert_eq!(temp_file_pid("a.png.tmp"), None);
    }

    #[test]
    fn unwritable_target_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("file"), b"x").unwrap();
        let err = write_atomic(&dir.path().join("file/child.txt"), b"x").unwrap_err();
        assert!(err.to_string().contains("file"), "{err}");
    }
}
