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

/// Applies the weights in `weights` (a SafeTensors file) to `model`; every tensor must match.
///
/// # Errors
/// [`ModelError::Io`] or [`ModelError::Weights`] naming the file.
pub fn load_weights(model: &mut Detector, weights: &Path) -> Result<(), ModelError> {
    let bytes = std::fs::read(weights).map_err(io_error(weights))?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false);
    let result = model.load_from(&mut store).map_err(|e| ModelError::Weights {
        path: weights.to_path_buf(),
        reason: e.to_string(),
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
    fn a_missing_checkpoint_names_the_file() {
        let err = load_checkpoint(Path::new("/nonexistent/ckpt"), &Device::default()).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/ckpt/model.json"), "{err}");
    }
}
