//! The `gba` stage: reconstruction (cached per sequence), DoubleClustering, box fitting, GBA-Learner training
//! and completion → `RUN/pseudo`. (Being built in this session; see issue 7.)

use std::path::Path;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::{Ba2detConfig, StageOptions};
use crate::TrainError;

/// Settings of the GBA-Learner and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct GbaConfig {}

/// What the `gba` stage reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct GbaSummary {}

impl std::fmt::Display for GbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stage gba: done")
    }
}

/// Runs the `gba` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// Not built yet.
pub fn run_gba(
    _run: &Path,
    _data: &Path,
    _config: &Ba2detConfig,
    _device: &Device,
    _options: &StageOptions,
) -> Result<GbaSummary, TrainError> {
    Err(TrainError::Selection("the gba stage is not built yet".into()))
}
