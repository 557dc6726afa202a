//! Atomic file output: write to a temporary file beside the target, then rename.
//!
//! A killed process leaves either the old file or the new one, never half of one.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::DatasetError;

/// The temporary path used while writing `path` (same folder, so the rename is atomic).
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically, creating parent folders.
///
/// # Errors
/// [`DatasetError::Io`] naming the path when a folder cannot be created or the file cannot be written or renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(DatasetError::io(path, e));
    }
    Ok(())
}

/// Serialises `value` as pretty JSON to `path` atomically.
///
/// # Errors
/// [`DatasetError::Json`] when serialisation fails, [`DatasetError::Io`] when writing fails.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| DatasetError::Json {
        path: path.into(),
        source: e,
    })?;
    write_atomic(path, &bytes)
}

/// Reads and parses a JSON file.
///
/// # Errors
/// [`DatasetError::Io`] or [`DatasetError::Json`] naming the path.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| DatasetError::Json {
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
    fn unwritable_target_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("file"), b"x").unwrap();
        let err = write_atomic(&dir.path().join("file/child.txt"), b"x").unwrap_err();
        assert!(err.to_string().contains("file"), "{err}");
    }
}
