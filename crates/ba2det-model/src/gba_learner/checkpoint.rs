//! GBA-Learner checkpoints: the weights as SafeTensors (burn-store) and the [`GbaLearnerConfig`] as JSON.
//!
//! ```text
//! DIR/
//!   gba_learner.safetensors   weights
//!   gba_learner.json          the GbaLearnerConfig
//! ```
//! Both are written atomically, the weights first, so a folder whose `gba_learner.json` exists has complete
//! weights of that config.

use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};

use super::{GbaLearner, GbaLearnerConfig};
use crate::ModelError;
use crate::checkpoint::{io_error, write_atomic};

/// File name of the weights inside a checkpoint folder.
pub const GBA_WEIGHTS_FILE: &str = "gba_learner.safetensors";
/// File name of the config inside a checkpoint folder.
pub const GBA_CONFIG_FILE: &str = "gba_learner.json";

/// Saves `model` and `config` into the folder `dir` (created if needed).
///
/// # Errors
/// [`ModelError::Io`] or [`ModelError::Weights`] naming the file that could not be written.
pub fn save_gba_checkpoint(
    dir: &Path,
    model: &GbaLearner,
    config: &GbaLearnerConfig,
) -> Result<(), ModelError> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let weights = dir.join(GBA_WEIGHTS_FILE);
    let weights_error = |e: String| ModelError::Weights {
        path: weights.clone(),
        reason: e,
    };
    let mut store = SafetensorsStore::from_bytes(None).metadata("producer", "ba2det-model gba_learner");
    model
        .save_into(&mut store)
        .map_err(|e| weights_error(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| weights_error(e.to_string()))?;
    let bytes = crate::checkpoint::canonical_safetensors(&bytes).map_err(weights_error)?;
    write_atomic(&weights, &bytes)?;
    let config_path = dir.join(GBA_CONFIG_FILE);
    let json = serde_json::to_vec_pretty(config).map_err(|source| ModelError::ConfigFile {
        path: config_path.clone(),
        source,
    })?;
    write_atomic(&config_path, &json)
}

/// Loads the checkpoint in folder `dir` onto `device`.
///
/// # Errors
/// [`ModelError::Io`] / [`ModelError::ConfigFile`] naming `gba_learner.json`, [`ModelError::Config`] for an
/// invalid config, [`ModelError::Io`] / [`ModelError::Weights`] naming the weights when they are missing,
/// corrupt or do not match the config.
pub fn load_gba_checkpoint(
    dir: &Path,
    device: &Device,
) -> Result<(GbaLearner, GbaLearnerConfig), ModelError> {
    let config_path = dir.join(GBA_CONFIG_FILE);
    let bytes = std::fs::read(&config_path).map_err(io_error(&config_path))?;
    let config: GbaLearnerConfig =
        serde_json::from_slice(&bytes).map_err(|source| ModelError::ConfigFile {
            path: config_path.clone(),
            source,
        })?;
    config.validate()?;
    let mut model = config.init(device);
    let weights = dir.join(GBA_WEIGHTS_FILE);
    let bytes = std::fs::read(&weights).map_err(io_error(&weights))?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(false);
    let result = model.load_from(&mut store).map_err(|e| ModelError::Weights {
        path: weights.clone(),
        reason: e.to_string(),
    })?;
    if !result.errors.is_empty() || !result.missing.is_empty() {
        return Err(ModelError::Weights {
            path: weights,
            reason: format!("missing tensors {:?}, errors {:?}", result.missing, result.errors),
        });
    }
    Ok((model, config))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_then_load_gives_identical_outputs() {
        let device = Device::default();
        let config = GbaLearnerConfig {
            max_points: 10,
            ..GbaLearnerConfig::default()
        };
        let model = config.init(&device);
        let dir = tempfile_dir("roundtrip");
        save_gba_checkpoint(&dir, &model, &config).unwrap();
        let (loaded, loaded_config) = load_gba_checkpoint(&dir, &device).unwrap();
        assert_eq!(loaded_config, config);
        let points = Tensor::<3>::random(
            [2, 10, config.point_features],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let mask = Tensor::<2>::ones([2, 10], &device);
        let context = Tensor::<2>::random(
            [2, config.context_features],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let run = |m: &GbaLearner| {
            let o = m.forward(points.clone(), mask.clone(), context.clone());
            let mut v = o.centre.into_data().try_into_vec_as::<f32>().unwrap();
            v.extend(o.confidence.into_data().try_into_vec_as::<f32>().unwrap());
            v
        };
        let (a, b) = (run(&model), run(&loaded));
        let diff = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(diff == 0.0, "outputs differ by up to {diff}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_checkpoint_names_the_file() {
        let err = load_gba_checkpoint(Path::new("/nonexistent/gba"), &Device::default()).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent/gba/gba_learner.json"),
            "{err}"
        );
    }

    fn tempfile_dir(tag: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("ba2det-gba-ckpt-{tag}-{}", std::process::id()))
    }
}
