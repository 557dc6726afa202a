//! The `retrain` stage: rounds of relabelling the training videos with the detector and retraining
//! → `RUN/round-N`. (Being built in this session; see issue 9.)

use std::path::Path;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::{Ba2detConfig, StageOptions};
use crate::TrainError;

/// Settings of self-retraining.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetrainConfig {
    /// Relabel-and-retrain rounds.
    pub rounds: usize,
}

impl Default for RetrainConfig {
    /// One round.
    fn default() -> Self {
        Self { rounds: 1 }
    }
}

/// What the `retrain` stage reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RetrainSummary {}

impl std::fmt::Display for RetrainSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stage retrain: done")
    }
}

/// Runs the `retrain` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// Not built yet.
pub fn run_retrain(
    _run: &Path,
    _data: &Path,
    _config: &Ba2detConfig,
    _device: &Device,
    _options: &StageOptions,
) -> Result<RetrainSummary, TrainError> {
    Err(TrainError::Selection("the retrain stage is not built yet".into()))
}
