//! The BA²-Det stages over one run folder: [`gba`] (reconstruction, DoubleClustering, box fitting and the
//! GBA-Learner → 3D pseudo labels), [`lba`] (the detector trained on the pseudo labels, 3D tracking and
//! object-centric local BA → labels for moving objects) and [`retrain`] (self-retraining rounds).
//!
//! Every stage reads the one [`Ba2detConfig`] and writes under the run folder laid out by [`RunLayout`], so a
//! killed run resumes from the artefacts already there.

pub(crate) mod fingerprint;
pub mod gba;
pub mod lba;
pub mod retrain;

use std::path::Path;

use ba2det_geom::sfm::SfmConfig;
use ba2det_pipeline::pseudo::PseudoConfig;
use serde::{Deserialize, Serialize};

use crate::dataset::split_sequences;
use crate::{TrainError, TrainingConfig};

pub use ba2det_pipeline::RunLayout;
pub use gba::{GbaConfig, GbaSummary, run_gba};
pub use lba::{LbaStageConfig, LbaSummary, run_lba};
pub use retrain::{RetrainConfig, RetrainSummary, run_retrain};

/// The configuration of a whole BA²-Det run (`configs/ba2det_*.toml`): one section per stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Ba2detConfig {
    /// Fraction of the training videos whose 3D ground truth is used instead of pseudo labels (semi-supervised
    /// mode): 0 is pure 2D supervision, 1 the fully supervised baseline. The first `ceil(F · N)` training
    /// sequences in name order get their ground truth.
    pub gt_fraction: f64,
    /// Structure-from-motion and global BA of each training video.
    pub sfm: SfmConfig,
    /// DoubleClustering and box fitting.
    pub pseudo: PseudoConfig,
    /// The GBA-Learner and its training.
    pub gba: GbaConfig,
    /// The detector (LBA-Learner) and its training; its `data` section also picks the training and
    /// validation sequences of every stage (validation sequences are never pseudo-labelled).
    pub detector: TrainingConfig,
    /// Tracking, object-centric local BA and moving-object labels.
    pub lba: LbaStageConfig,
    /// Self-retraining rounds.
    pub retrain: RetrainConfig,
    /// What `ba2det-cli demo` generates and compares (the synthetic dataset, held-out sequences, GT
    /// fractions); ignored by the stages.
    pub demo: crate::demo::DemoConfig,
}

impl Ba2detConfig {
    /// Reads a TOML config; missing fields take their defaults.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the file for unreadable or malformed TOML or an invalid value.
    pub fn from_toml_file(path: &Path) -> Result<Self, TrainError> {
        let config_error = |reason: String| TrainError::Config {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| config_error(e.to_string()))?;
        let config: Self = toml::from_str(&text).map_err(|e| config_error(e.to_string()))?;
        config.validate().map_err(config_error)?;
        Ok(config)
    }

    /// Checks the values.
    ///
    /// # Errors
    /// A message naming the bad field and value.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.gt_fraction) {
            return Err(format!(
                "gt_fraction must lie in [0, 1], got {}",
                self.gt_fraction
            ));
        }
        self.gba.model.validate().map_err(|e| format!("gba.model: {e}"))?;
        let boxfit = &self.pseudo.boxfit;
        boxfit
            .completeness
            .validate()
            .map_err(|e| format!("pseudo.boxfit.completeness: {e}"))?;
        boxfit
            .agreement
            .validate()
            .map_err(|e| format!("pseudo.boxfit.agreement: {e}"))?;
        boxfit
            .refine
            .validate()
            .map_err(|e| format!("pseudo.boxfit.refine: {e}"))?;
        if !(0.0..=1.0).contains(&self.gba.min_agreement) {
            return Err(format!(
                "gba.min_agreement must lie in [0, 1], got {}",
                self.gba.min_agreement
            ));
        }
        for (section, refine) in [
            ("lba.refine", &self.lba.refine),
            ("retrain.refine", &self.retrain.refine),
        ] {
            refine
                .tracker
                .validate()
                .map_err(|e| format!("{section}.tracker: {e}"))?;
            refine
                .object_ba
                .validate()
                .map_err(|e| format!("{section}.object_ba: {e}"))?;
        }
        self.detector.validate()
    }

    /// The config as TOML (what the run folder keeps).
    ///
    /// # Errors
    /// A message when serialisation fails.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string_pretty(self).map_err(|e| e.to_string())
    }
}

/// Options of a stage invocation that are not part of the config.
#[derive(Debug, Clone, Default)]
pub struct StageOptions {
    /// Recompute nothing that is already in the run folder (the default behaviour of every stage is to reuse
    /// finished artefacts; `fresh` recomputes them).
    pub fresh: bool,
    /// Skip unreadable sequences and images with a warning instead of stopping.
    pub skip_bad: bool,
    /// Show progress bars on stderr.
    pub progress: bool,
}

/// The sequences whose 3D ground truth is used at `gt_fraction`: the first `ceil(F · N)` of `train` in name
/// order.
pub fn gt_sequences(train: &[String], gt_fraction: f64) -> Vec<String> {
    let mut names = train.to_vec();
    names.sort();
    let count = ((gt_fraction.clamp(0.0, 1.0) * names.len() as f64) - 1e-9)
        .ceil()
        .max(0.0) as usize;
    names.truncate(count);
    names
}

/// The training sequences of a stage and the detector training config with that split written out.
///
/// `available` are the dataset's sequence names; `detector.data` picks the training and validation sequences
/// as [`split_sequences`] says. The returned config names both lists explicitly: naming only the training
/// sequences would leave its validation split empty. The `lba` and `retrain` stages both train on this split,
/// so the sequences they pseudo-label are exactly those their detectors train on.
///
/// # Errors
/// [`TrainError::Selection`] when a named sequence does not exist or the training split is empty.
pub(crate) fn detector_split(
    available: &[String],
    detector: &TrainingConfig,
) -> Result<(Vec<String>, TrainingConfig), TrainError> {
    let (train_names, val_names) = split_sequences(
        available,
        &detector.data.train_sequences,
        &detector.data.val_sequences,
    )?;
    let mut config = detector.clone();
    config.data.train_sequences = train_names.clone();
    config.data.val_sequences = val_names;
    Ok((train_names, config))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_gt_fraction_picks_the_first_sequences_rounding_up() {
        let train = names(&["0003", "0001", "0002", "0000"]);
        assert!(gt_sequences(&train, 0.0).is_empty());
        assert_eq!(gt_sequences(&train, 0.1), names(&["0000"]));
        assert_eq!(gt_sequences(&train, 0.5), names(&["0000", "0001"]));
        assert_eq!(
            gt_sequences(&train, 1.0),
            names(&["0000", "0001", "0002", "0003"])
        );
    }

    #[test]
    fn an_invalid_gba_learner_is_refused_before_any_network_is_built() {
        let mut config = Ba2detConfig::default();
        config.gba.model.point_channels.clear();
        let err = config.validate().unwrap_err();
        assert!(err.contains("gba.model"), "{err}");
    }

    #[test]
    fn bad_agreement_settings_are_refused_with_their_section() {
        let mut config = Ba2detConfig::default();
        config.pseudo.boxfit.refine.step_m = -0.1;
        let err = config.validate().unwrap_err();
        assert!(
            err.contains("pseudo.boxfit.refine") && err.contains("step_m"),
            "{err}"
        );
        let mut config = Ba2detConfig::default();
        config.pseudo.boxfit.completeness.min_agreement = f64::NAN;
        let err = config.validate().unwrap_err();
        assert!(
            err.contains("pseudo.boxfit.completeness") && err.contains("min_agreement"),
            "{err}"
        );
        let mut config = Ba2detConfig::default();
        config.gba.min_agreement = 1.5;
        let err = config.validate().unwrap_err();
        assert!(err.contains("gba.min_agreement") && err.contains("1.5"), "{err}");
    }

    #[test]
    fn a_gt_fraction_outside_the_unit_interval_is_refused() {
        let config = Ba2detConfig {
            gt_fraction: 1.5,
            ..Ba2detConfig::default()
        };
        let err = config.validate().unwrap_err();
        assert!(err.contains("1.5"), "{err}");
    }

    #[test]
    fn the_detector_split_names_both_the_training_and_the_validation_sequences() {
        let available = names(&["0000", "0001", "0002"]);
        let (train, config) = detector_split(&available, &TrainingConfig::default()).unwrap();
        assert_eq!(train, names(&["0000", "0001"]));
        assert_eq!(config.data.train_sequences, train);
        assert_eq!(config.data.val_sequences, names(&["0002"]));
        let mut unknown = TrainingConfig::default();
        unknown.data.val_sequences = names(&["0009"]);
        let err = detector_split(&available, &unknown).unwrap_err().to_string();
        assert!(err.contains("0009"), "{err}");
    }
}
