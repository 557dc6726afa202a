//! The demo's config (the `[demo]` section) and the file type of `configs/ba2det_*.toml`: the stages' config
//! ([`Ba2detConfig`]) beside a `[demo]` section, read by both `ba2det-train --stage …` and `ba2det-cli demo`.
//!
//! The core config does not know the demo: the file is split here, its `demo` table deserialised into
//! [`DemoConfig`] and the rest into [`Ba2detConfig`] (both with `deny_unknown_fields`, which serde's `flatten`
//! would switch off), and [`DemoRunConfig::validate`] checks every section before any work starts.

use std::path::Path;

use ba2det_data::synth::SynthConfig;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::stages::Ba2detConfig;

/// What the demo generates and compares (the `[demo]` section of `configs/ba2det_*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// The synthetic dataset: `synth.sequences` ordinary sequences, the last `held_out_sequences` of them held
    /// out.
    pub synth: SynthConfig,
    /// Sequences held out for evaluating the detectors (never pseudo-labelled, never trained on).
    pub held_out_sequences: usize,
    /// Fractions of the training videos with 3D ground truth, one run each.
    pub gt_fractions: Vec<f64>,
    /// Cars within this distance are scored, metres.
    pub max_distance: f64,
    /// The pseudo-label ablation also counts labels up to this distance, metres (where the 74–75 m filter acts).
    pub far_distance: f64,
    /// Score every n-th held-out frame.
    pub eval_frame_step: usize,
    /// The method's ablation as trained detectors, on the run with the least 3D ground truth: a detector on the
    /// box-fit labels alone, on the lba stage's labels (tracking and local BA), on the last self-retraining
    /// round's labels without the 74–75 m filter (needs `retrain.write_unfiltered`), beside the runs' own (gba
    /// labels: the lba stage's detector; self-retraining: the rounds'); and for each fraction strictly between
    /// 0 and 1, a detector on that fraction's 3D GT videos alone (no pseudo labels) against the run's own
    /// (GT + pseudo labels, the paper's semi-supervised claim). Each is one more training. Off by default.
    pub detector_ablation: bool,
}

impl Default for DemoConfig {
    /// Eight 40-frame sequences at 0.35 scale (435×131), the last two held out; runs at 0 %, 10 % and 100 % 3D
    /// GT; cars within 50 m; labels counted to 80 m; every held-out frame.
    fn default() -> Self {
        Self {
            synth: SynthConfig {
                sequences: 8,
                frames: 40,
                scale: 0.35,
                ..SynthConfig::default()
            },
            held_out_sequences: 2,
            gt_fractions: vec![0.0, 0.1, 1.0],
            max_distance: 50.0,
            far_distance: 80.0,
            eval_frame_step: 1,
            detector_ablation: false,
        }
    }
}

impl DemoConfig {
    /// Checks the values.
    ///
    /// # Errors
    /// A message naming the bad field and value.
    pub fn validate(&self) -> Result<(), String> {
        self.synth.validate().map_err(|e| e.to_string())?;
        if self.held_out_sequences == 0 || self.held_out_sequences >= self.synth.total_sequences() {
            return Err(format!(
                "demo.held_out_sequences must be in 1..{} (synth.sequences), got {}",
                self.synth.total_sequences(),
                self.held_out_sequences
            ));
        }
        if self.gt_fractions.is_empty() || self.gt_fractions.iter().any(|f| !(0.0..=1.0).contains(f)) {
            return Err(format!(
                "demo.gt_fractions must be a non-empty list of values in [0, 1], got {:?}",
                self.gt_fractions
            ));
        }
        if self.eval_frame_step == 0 || !(self.max_distance > 0.0 && self.far_distance >= self.max_distance) {
            return Err(format!(
                "demo.eval_frame_step must be positive and 0 < max_distance <= far_distance, got {}, {}, {}",
                self.eval_frame_step, self.max_distance, self.far_distance
            ));
        }
        Ok(())
    }
}

/// A whole-run config file (`configs/ba2det_*.toml`): the stages' sections and the `[demo]` section. A file
/// without `[demo]` (e.g. a run folder's `RUN/config.toml`) gets [`DemoConfig::default`].
///
/// Serialised as one TOML document: the stages' sections in [`Ba2detConfig`]'s order, then `[demo]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct DemoRunConfig {
    /// Everything the stages read.
    #[serde(flatten)]
    pub stages: Ba2detConfig,
    /// What `ba2det-cli demo` generates and compares (the synthetic dataset, held-out sequences, GT
    /// fractions); ignored by the stages.
    pub demo: DemoConfig,
}

impl DemoRunConfig {
    /// Parses a whole-run config; missing fields take their defaults. Does not validate.
    ///
    /// # Errors
    /// The TOML parser's or deserialiser's message on one line, with the line and column
    /// ([`crate::config::toml_error_line`]), for malformed TOML, an unknown field or a value of the wrong type,
    /// in either part.
    pub fn from_toml_str(text: &str) -> Result<Self, String> {
        let with_input = |e: toml::de::Error| crate::config::toml_error_line(&e, text);
        let mut root = toml::de::DeTable::parse(text).map_err(with_input)?;
        let demo = root.get_mut().remove("demo");
        let stages = Ba2detConfig::deserialize(toml::de::Deserializer::from(root)).map_err(with_input)?;
        let demo = match demo {
            Some(value) => DemoConfig::deserialize(toml::de::ValueDeserializer::from(value))
                .map_err(|e| format!("[demo]: {}", with_input(e)))?,
            None => DemoConfig::default(),
        };
        Ok(Self { stages, demo })
    }

    /// Reads and validates a whole-run config file.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the file for unreadable or malformed TOML or an invalid value.
    pub fn from_toml_file(path: &Path) -> Result<Self, TrainError> {
        let config_error = |reason: String| TrainError::Config {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| config_error(e.to_string()))?;
        let config = Self::from_toml_str(&text).map_err(config_error)?;
        config.validate().map_err(config_error)?;
        Ok(config)
    }

    /// Checks every section: the stages' ([`Ba2detConfig::validate`]) and the demo's ([`DemoConfig::validate`]).
    ///
    /// # Errors
    /// A message naming the bad field and value.
    pub fn validate(&self) -> Result<(), String> {
        self.stages.validate()?;
        self.demo.validate()
    }

    /// The config as one TOML document (what the demo keeps as `OUT/config.toml`).
    ///
    /// # Errors
    /// A message when serialisation fails.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string_pretty(self).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_demo_config_is_valid_and_bad_values_are_named() {
        DemoConfig::default().validate().unwrap();
        let c = DemoConfig {
            held_out_sequences: 8,
            ..DemoConfig::default()
        };
        let err = c.validate().unwrap_err();
        assert!(err.contains("held_out_sequences") && err.contains('8'), "{err}");
        let c = DemoConfig {
            gt_fractions: vec![0.0, 1.5],
            ..DemoConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("1.5"));
    }

    #[test]
    fn a_whole_run_file_splits_into_the_stages_and_the_demo_and_round_trips() {
        let text = "gt_fraction = 0.5\n[demo]\nheld_out_sequences = 3\n[demo.synth]\nframes = 7\n[lba]\nbatch_size = 2\n";
        let config = DemoRunConfig::from_toml_str(text).unwrap();
        assert_eq!(
            (config.stages.gt_fraction, config.stages.lba.batch_size),
            (0.5, 2)
        );
        assert_eq!((config.demo.held_out_sequences, config.demo.synth.frames), (3, 7));
        let back = DemoRunConfig::from_toml_str(&config.to_toml().unwrap()).unwrap();
        assert_eq!(back, config);
        // The stages' part alone is what a run folder keeps; it reads back with the default demo.
        let stages = DemoRunConfig::from_toml_str(&config.stages.to_toml().unwrap()).unwrap();
        assert_eq!(
            (stages.stages, stages.demo),
            (config.stages, DemoConfig::default())
        );
    }

    #[test]
    fn unknown_fields_are_refused_in_either_part_with_their_line() {
        let err = DemoRunConfig::from_toml_str("[lba]\nbatch_size = 2\nbatch = 3\n").unwrap_err();
        assert!(err.contains("batch") && err.contains("line 3"), "{err}");
        let err = DemoRunConfig::from_toml_str("[demo]\nheld_out = 3\n").unwrap_err();
        assert!(err.contains("held_out") && err.contains("[demo]"), "{err}");
    }

    /// The dotted paths of every table in `table` (nested tables and maps of tables, such as the size priors).
    fn table_paths(table: &toml::Table, prefix: &[String], out: &mut Vec<Vec<String>>) {
        out.push(prefix.to_vec());
        for (key, value) in table {
            if let toml::Value::Table(t) = value {
                let mut path = prefix.to_vec();
                path.push(key.clone());
                table_paths(t, &path, out);
            }
        }
    }

    #[test]
    fn an_unknown_key_in_any_section_of_the_resolved_config_is_refused_with_the_file_and_line() {
        let text = DemoRunConfig::default().to_toml().unwrap();
        let document: toml::Table = toml::from_str(&text).unwrap();
        let mut paths = Vec::new();
        table_paths(&document, &[], &mut paths);
        // The size priors of a class (`[pseudo.boxfit.priors.Car]`) and their `mean`/`min`/`max` are among them.
        assert!(
            paths
                .iter()
                .any(|p| p.ends_with(&["priors".into(), "Car".into(), "mean".into()])),
            "{paths:?}"
        );
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("typo.toml");
        let mut accepted = Vec::new();
        for path in &paths {
            // Skip a map keyed by class itself: a new key there is a new class, not a typo.
            if path
                .last()
                .is_some_and(|k| k == "priors" || k == "radius_by_class")
            {
                continue;
            }
            let mut edited = document.clone();
            let mut table = &mut edited;
            for key in path {
                table = table.get_mut(key).and_then(toml::Value::as_table_mut).unwrap();
            }
            table.insert("not_a_setting".into(), toml::Value::Integer(1));
            std::fs::write(&file, toml::to_string(&edited).unwrap()).unwrap();
            match DemoRunConfig::from_toml_file(&file) {
                Ok(_) => accepted.push(path.join(".")),
                Err(e) => {
                    let err = e.to_string();
                    assert!(
                        err.contains("typo.toml") && err.contains("not_a_setting") && err.contains("line "),
                        "[{}]: {err}",
                        path.join(".")
                    );
                }
            }
        }
        assert!(
            accepted.is_empty(),
            "sections that accept an unknown key: {accepted:?}"
        );
        assert!(paths.len() > 30, "only {} sections: {paths:?}", paths.len());
    }

    #[test]
    fn validation_covers_the_stages_and_the_demo() {
        let mut config = DemoRunConfig::default();
        config.validate().unwrap();
        config.demo.gt_fractions = vec![2.0];
        assert!(config.validate().unwrap_err().contains("gt_fractions"));
        let mut config = DemoRunConfig::default();
        config.stages.gt_fraction = -1.0;
        assert!(config.validate().unwrap_err().contains("gt_fraction"));
    }
}
