//! The BA²-Det stages over one run folder: [`gba`] (reconstruction, DoubleClustering, box fitting and the
//! GBA-Learner → 3D pseudo labels), [`lba`] (the detector trained on the pseudo labels, 3D tracking and
//! object-centric local BA → labels for moving objects) and [`retrain`] (self-retraining rounds).
//!
//! Every stage reads the one [`Ba2detConfig`] and writes under the run folder laid out by [`RunLayout`], so a
//! killed run resumes from the artefacts already there.
//!
//! `--stage gba --shard I/N` runs the per-sequence part of the gba stage as one of N jobs ([`shard`]).
//!
//! What the stages share lives beside them, each in one file: the split of the videos ([`split`]), reading and
//! writing one sequence of a label set (`labels.rs`), the ego poses ([`poses`]) and the fingerprints that
//! decide whether a finished artefact is reused (`fingerprint.rs`).

pub(crate) mod fingerprint;
pub mod gba;
pub(crate) mod labels;
pub mod lba;
pub mod poses;
pub mod retrain;
pub mod shard;
pub mod split;

use std::path::Path;

use ba2det_geom::sfm::SfmConfig;
use ba2det_pipeline::pseudo::PseudoConfig;
use serde::{Deserialize, Serialize};

use crate::{TrainError, TrainingConfig};

pub use ba2det_pipeline::RunLayout;
pub use gba::{GbaConfig, GbaSummary, run_gba};
pub use lba::{LbaStageConfig, LbaSummary, run_lba};
pub use poses::ego_poses;
pub use retrain::{RetrainConfig, RetrainSummary, run_retrain};
pub use shard::{GbaShardSummary, Shard, run_gba_shard};
pub use split::gt_sequences;

/// The configuration of a whole BA²-Det run: one section per stage. The files `configs/ba2det_*.toml` hold it
/// beside a `[demo]` section and are read as a [`crate::demo::DemoRunConfig`]; the resolved config a stage
/// writes into its run folder (`RUN/config.toml`) is this type alone.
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
}

impl Ba2detConfig {
    /// Reads a TOML config of the stages alone (e.g. `RUN/config.toml`; a file with a `[demo]` section is a
    /// [`crate::demo::DemoRunConfig`]); missing fields take their defaults.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the file for unreadable or malformed TOML or an invalid value.
    pub fn from_toml_file(path: &Path) -> Result<Self, TrainError> {
        let config_error = |reason: String| TrainError::Config {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| config_error(e.to_string()))?;
        let config: Self =
            toml::from_str(&text).map_err(|e| config_error(crate::config::toml_error_line(&e, &text)))?;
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
        self.sfm.validate().map_err(|e| format!("sfm: {e}"))?;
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
        validate_classes(self)?;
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
                .tracker3d
                .validate()
                .map_err(|e| format!("{section}.tracker3d: {e}"))?;
            refine
                .object_ba
                .validate()
                .map_err(|e| format!("{section}.object_ba: {e}"))?;
            if !(0.0..=50.0).contains(&refine.gate_edge_tolerance_px) {
                return Err(format!(
                    "{section}.gate_edge_tolerance_px must lie in [0, 50], got {}",
                    refine.gate_edge_tolerance_px
                ));
            }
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

/// Writes the resolved `config` as `RUN/config.toml` (what [`gba::run_gba`] writes first; the train binary
/// writes it for `--stage lba` and `--stage retrain` too, so every stage's run folder holds the config it ran
/// with).
///
/// # Errors
/// [`TrainError::Config`] when the config cannot be serialised; [`TrainError::Dataset`] naming the file when it
/// cannot be written.
pub fn write_run_config(run: &Path, config: &Ba2detConfig) -> Result<(), TrainError> {
    let layout = RunLayout::new(run);
    let toml = config.to_toml().map_err(|reason| TrainError::Config {
        path: layout.config_file(),
        reason,
    })?;
    ba2det_data::io::write_atomic(&layout.config_file(), toml.as_bytes())?;
    Ok(())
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

/// The class names of the config: every key of `pseudo.boxfit.priors`, `gba.classes` and the detector's classes
/// must be class names ([`ObjectClass::parse`]: KITTI's or any open-set word), given priors must be ordered
/// sizes, and each of G_θ's classes must have a prior (given or `"estimate"`), once.
fn validate_classes(config: &Ba2detConfig) -> Result<(), String> {
    use ba2det_data::kitti::ObjectClass;
    let name_ok = |field: &str, name: &str| match ObjectClass::parse(name) {
        Some(ObjectClass::DontCare) => Err(format!("{field}: DontCare regions are no class to label")),
        Some(_) => Ok(()),
        None => Err(format!(
            "{field}: {}",
            ObjectClass::name_error(name).unwrap_or_default()
        )),
    };
    let boxfit = &config.pseudo.boxfit;
    boxfit
        .prior_estimate
        .validate()
        .map_err(|e| format!("pseudo.boxfit.prior_estimate: {e}"))?;
    for (name, setting) in &boxfit.priors {
        name_ok(&format!("pseudo.boxfit.priors.{name}"), name)?;
        if let Some(p) = setting.sizes() {
            let ordered = [
                (p.min.height, p.mean.height, p.max.height),
                (p.min.width, p.mean.width, p.max.width),
                (p.min.length, p.mean.length, p.max.length),
            ]
            .iter()
            .all(|&(lo, mid, hi)| lo > 0.0 && lo <= mid && mid <= hi && hi.is_finite());
            if !ordered {
                return Err(format!(
                    "pseudo.boxfit.priors.{name}: sizes must satisfy 0 < min ≤ mean ≤ max (finite) in height, \
                     width and length, got {p:?}"
                ));
            }
        }
    }
    if config.gba.mode == gba::GbaMode::Learner && config.gba.classes.is_empty() {
        return Err(
            "gba.classes: empty; name the classes G_θ completes, or set gba.mode = \"box_fit_only\"".into(),
        );
    }
    for (i, class) in config.gba.classes.iter().enumerate() {
        name_ok(&format!("gba.classes[{i}]"), class)?;
        if config.gba.classes[..i].contains(class) {
            return Err(format!("gba.classes: {class:?} is listed twice"));
        }
        if config.gba.mode == gba::GbaMode::Learner && !boxfit.priors.contains_key(class) {
            return Err(format!(
                "gba.classes: {class:?} has no size prior: add [pseudo.boxfit.priors.{class}] with its sizes or \
                 \"estimate\" (priors are given for {})",
                boxfit.priors.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
    }
    for (i, c) in config.detector.model.classes.iter().enumerate() {
        name_ok(&format!("detector.model.classes[{i}].name"), &c.name)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn an_unknown_sfm_key_or_a_bad_sfm_value_or_gate_tolerance_is_refused_naming_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        std::fs::write(&path, "[sfm]\ncamera_hieght_m = 1.5\n").unwrap();
        let err = Ba2detConfig::from_toml_file(&path).unwrap_err().to_string();
        assert!(
            err.contains("run.toml") && err.contains("camera_hieght_m"),
            "{err}"
        );
        std::fs::write(&path, "[sfm.klt]\ncel_size = 8\n").unwrap();
        let err = Ba2detConfig::from_toml_file(&path).unwrap_err().to_string();
        assert!(err.contains("cel_size"), "{err}");
        let mut config = Ba2detConfig::default();
        config.sfm.essential_threshold_px = -1.0;
        let err = config.validate().unwrap_err();
        assert!(
            err.contains("sfm") && err.contains("essential_threshold_px"),
            "{err}"
        );
        let mut config = Ba2detConfig::default();
        config.retrain.refine.gate_edge_tolerance_px = -2.0;
        let err = config.validate().unwrap_err();
        assert!(err.contains("retrain.refine.gate_edge_tolerance_px"), "{err}");
    }

    #[test]
    fn classes_are_read_by_any_name_with_given_or_estimated_priors_and_bad_ones_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        let text = r#"
[pseudo.boxfit.priors]
Car = { mean = { height = 1.53, width = 1.63, length = 3.88 }, min = { height = 1.3, width = 1.4, length = 3.2 }, max = { height = 2.0, width = 2.0, length = 5.2 } }
Van = "estimate"
Object = "estimate"

[pseudo.boxfit.priors.Bus]
mean = { height = 3.1, width = 2.55, length = 12.0 }
min = { height = 2.6, width = 2.3, length = 8.0 }
max = { height = 3.6, width = 2.6, length = 18.75 }

[gba]
class = "Bus"

[detector.model]
classes = [{ name = "Car", prior_hwl = [1.53, 1.63, 3.88] }, { name = "Bus", prior_hwl = [3.1, 2.55, 12.0] }]
"#;
        std::fs::write(&path, text).unwrap();
        let config = Ba2detConfig::from_toml_file(&path).unwrap();
        let boxfit = &config.pseudo.boxfit;
        assert_eq!(boxfit.estimated_classes(), vec!["Object", "Van"]);
        assert_eq!(boxfit.prior("Bus").unwrap().max.length, 18.75);
        assert!(boxfit.prior("Van").is_none() && boxfit.prior("Truck").is_none());
        // `class = "Bus"` is G_θ's list of one; the resolved config written to the run folder reads back the same.
        assert_eq!(config.gba.classes, ["Bus"]);
        let again: Ba2detConfig = toml::from_str(&config.to_toml().unwrap()).unwrap();
        assert_eq!(again, config);
        let both = text.replace("class = \"Bus\"", "classes = [\"Bus\", \"Van\"]");
        std::fs::write(&path, &both).unwrap();
        let config = Ba2detConfig::from_toml_file(&path).unwrap();
        assert_eq!(config.gba.classes, ["Bus", "Van"]);

        let cases = [
            (
                text.replace("Van = ", "van = "),
                "pseudo.boxfit.priors.van: \"van\" is no class name",
            ),
            (
                text.replace("\"estimate\"\nObject", "\"estimated\"\nObject"),
                "\"estimated\"",
            ),
            (
                text.replace("class = \"Bus\"", "class = \"Tractor\""),
                "gba.classes: \"Tractor\" has no size prior",
            ),
            (
                text.replace("class = \"Bus\"", "classes = [\"Bus\", \"Car\", \"Bus\"]"),
                "gba.classes: \"Bus\" is listed twice",
            ),
            (
                text.replace("class = \"Bus\"", "classes = [\"Car\", \"bus\"]"),
                "gba.classes[1]: \"bus\" is no class name",
            ),
            (
                text.replace("name = \"Bus\"", "name = \"bus\""),
                "detector.model.classes[1].name",
            ),
            (
                text.replace("length = 18.75", "length = 7.0"),
                "pseudo.boxfit.priors.Bus: sizes must satisfy",
            ),
        ];
        for (bad, wanted) in cases {
            std::fs::write(&path, bad).unwrap();
            let err = Ba2detConfig::from_toml_file(&path).unwrap_err().to_string();
            assert!(
                err.contains("run.toml") && err.contains(wanted),
                "{wanted:?} not in {err}"
            );
        }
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
}
