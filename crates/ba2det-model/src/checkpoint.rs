//! Checkpoints: the weights as SafeTensors (burn-store) with the [`DetectorConfig`] as JSON beside them, so a
//! checkpoint folder alone rebuilds and runs the detector.
//!
//! ```text
//! CKPT/
//!   model.safetensors   weights (batch-norm statistics included)
//!   model.json          the DetectorConfig
//! ```
//! Both files are written atomically (temporary file in the same folder, then rename); the weights go first,
//! so a folder whose `model.json` exists has complete weights of that config.

use std::io::Write;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};

use crate::ModelError;
use crate::config::DetectorConfig;
use crate::detector::Detector;

/// File name of the weights inside a checkpoint folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the config inside a checkpoint folder.
pub const CONFIG_FILE: &str = "model.json";

pub(crate) fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.tmp", std::process::id()));
    let tmp = path.with_file_name(name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io_error(path))
}

/// `bytes` of a SafeTensors file with its JSON header rewritten in a canonical form: keys in sorted order at
/// every level, compact, space-padded to a multiple of 8 bytes as the format asks. burn-store writes the
/// `__metadata__` map in the order of a randomly seeded hash map, so two saves of the same weights would
/// otherwise differ in their header; the tensor entries keep their data offsets, so the data is untouched.
///
/// # Errors
/// A message when the header cannot be read (shorter than its declared length, not JSON, not an object).
pub fn canonical_safetensors(bytes: &[u8]) -> Result<Vec<u8>, String> {
    fn sorted(value: serde_json::Value) -> serde_json::Value {
        match value {
            serde_json::Value::Object(map) => {
                let entries: std::collections::BTreeMap<String, serde_json::Value> =
                    map.into_iter().map(|(k, v)| (k, sorted(v))).collect();
                serde_json::Value::Object(entries.into_iter().collect())
            }
            serde_json::Value::Array(items) => {
                serde_json::Value::Array(items.into_iter().map(sorted).collect())
            }
            other => other,
        }
    }
    let length = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .ok_or("shorter than the 8-byte header length")?;
    let end = usize::try_from(length)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&end| end <= bytes.len())
        .ok_or_else(|| format!("header length {length} exceeds the file's {} bytes", bytes.len()))?;
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| format!("header is not JSON: {e}"))?;
    if !header.is_object() {
        return Err("header is not a JSON object".into());
    }
    let mut text = serde_json::to_vec(&sorted(header)).map_err(|e| e.to_string())?;
    text.resize(text.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - end);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[end..]);
    Ok(out)
}

/// The checkpoint folder for `path`: the folder itself, or the parent of a `model.safetensors` / `model.json`.
pub fn checkpoint_dir(path: &Path) -> PathBuf {
    if path.is_file() {
        path.parent().map(Path::to_path_buf).unwrap_or_default()
    } else {
        path.to_path_buf()
    }
}

/// Saves `model` and `config` into the folder `dir` (created if needed).
///
/// # Errors
/// [`ModelError::Io`] or [`ModelError::Weights`] naming the file that could not be written.
pub fn save_checkpoint(dir: &Path, model: &Detector, config: &DetectorConfig) -> Result<(), ModelError> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let weights = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_bytes(None).metadata("producer", "ba2det-model");
    model.save_into(&mut store).map_err(|e| ModelError::Weights {
        path: weights.clone(),
        reason: e.to_string(),
    })?;
    let bytes = store.get_bytes().map_err(|e| ModelError::Weights {
        path: weights.clone(),
        reason: e.to_string(),
    })?;
    let bytes = canonical_safetensors(&bytes).map_err(|reason| ModelError::Weights {
        path: weights.clone(),
        reason,
    })?;
    write_atomic(&weights, &bytes)?;
    let config_path = dir.join(CONFIG_FILE);
    let json = serde_json::to_vec_pretty(config).map_err(|source| ModelError::ConfigFile {
        path: config_path.clone(),
        source,
    })?;
    write_atomic(&config_path, &json)
}

/// Reads the config of a checkpoint (a folder, or a file inside it).
///
/// # Errors
/// [`ModelError::Io`] / [`ModelError::ConfigFile`] naming `model.json`, [`ModelError::Config`] when it is invalid.
pub fn load_checkpoint_config(path: &Path) -> Result<DetectorConfig, ModelError> {
    let config_path = checkpoint_dir(path).join(CONFIG_FILE);
    let bytes = std::fs::read(&config_path).map_err(io_error(&config_path))?;
    let config: DetectorConfig = serde_json::from_slice(&bytes).map_err(|source| ModelError::ConfigFile {
        path: config_path.clone(),
        source,
    })?;
    config.validate()?;
    Ok(config)
}

/// Loads a checkpoint (a folder, or a file inside it) onto `device`.
///
/// # Errors
/// Those of [`load_checkpoint_config`]; [`ModelError::Io`] or [`ModelError::Weights`] naming the weights file
/// when it is missing, corrupt or does not match the config.
pub fn load_checkpoint(path: &Path, device: &Device) -> Result<(Detector, DetectorConfig), ModelError> {
    let config = load_checkpoint_config(path)?;
    let mut model = config.init(device);
    load_weights(&mut model, &checkpoint_dir(path).join(WEIGHTS_FILE))?;
    Ok((model, config))
}

/// burn-store's message for a file of another network lists every tensor of another shape (dozens); this keeps
/// the first and counts the others, so that the error stays one readable line.
fn first_of_import_errors(message: &str) -> String {
    const ITEM: &str = "ShapeMismatch {";
    let count = message.matches(ITEM).count();
    let Some(start) = message.find(ITEM) else {
        return message.to_string();
    };
    match message[start + ITEM.len()..].find(ITEM) {
        Some(next) if count > 1 => {
            let first = message[start..start + ITEM.len() + next].trim_end_matches([',', ' ']);
            format!(
                "the weights are another network's: {count} tensors have another shape, the first {first}"
            )
        }
        _ => format!("the weights are another network's: {}", &message[start..]),
    }
}

/// Applies the weights in `weights` (a SafeTensors file) to `model`; every tensor must match.
///
/// # Errors
/// [`ModelError::Io`] or [`ModelError::Weights`] naming the file.
pub fn load_weights(model: &mut Detector, weights: &Path) -> Result<(), ModelError> {
    let bytes = std::fs::read(weights).map_err(io_error(weights))?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false);
    let result = model.load_from(&mut store).map_err(|e| ModelError::Weights {
        path: weights.to_path_buf(),
        reason: first_of_import_errors(&e.to_string()),
    })?;
    if !result.errors.is_empty() || !result.missing.is_empty() {
        return Err(ModelError::Weights {
            path: weights.to_path_buf(),
            reason: format!("missing tensors {:?}, errors {:?}", result.missing, result.errors),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_then_load_gives_identical_outputs() {
        let device = Device::default();
        let config = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        let model = config.init(&device);
        let dir = std::env::temp_dir().join(format!("ba2det-ckpt-test-{}", std::process::id()));
        save_checkpoint(&dir, &model, &config).unwrap();
        let (loaded, loaded_config) = load_checkpoint(&dir, &device).unwrap();
        assert_eq!(loaded_config, config);
        let x = Tensor::<4>::random(
            [1, 3, 32, 64],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let camera = crate::detector::tests::camera();
        let a = model
            .forward(x.clone(), &[camera])
            .heatmap
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        let b = loaded
            .forward(x, &[camera])
            .heatmap
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        let max_diff = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(max_diff == 0.0, "outputs differ by up to {max_diff}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn two_saves_of_one_network_write_the_same_bytes_and_load_back() {
        let device = Device::default();
        let config = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        let model = config.init(&device);
        let dir = std::env::temp_dir().join(format!("ba2det-ckpt-bytes-{}", std::process::id()));
        let mut saved = Vec::new();
        for name in ["a", "b", "c"] {
            save_checkpoint(&dir.join(name), &model, &config).unwrap();
            saved.push(std::fs::read(dir.join(name).join(WEIGHTS_FILE)).unwrap());
        }
        assert!(
            saved[0] == saved[1] && saved[1] == saved[2],
            "the weights files differ"
        );
        let length = u64::from_le_bytes(saved[0][..8].try_into().unwrap()) as usize;
        assert_eq!(length % 8, 0);
        let header = std::str::from_utf8(&saved[0][8..8 + length]).unwrap();
        assert!(
            header.contains("\"__metadata__\":{\"format\":\"safetensors\",\"producer\""),
            "{header}"
        );
        load_checkpoint(&dir.join("a"), &device).unwrap();
        // The header is canonical already: a second pass changes nothing.
        assert_eq!(canonical_safetensors(&saved[0]).unwrap(), saved[0]);
        assert!(
            canonical_safetensors(&saved[0][..20])
                .unwrap_err()
                .contains("exceeds")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_checkpoint_names_the_file() {
        let err = load_checkpoint(Path::new("/nonexistent/ckpt"), &Device::default()).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/ckpt/model.json"), "{err}");
    }
}
