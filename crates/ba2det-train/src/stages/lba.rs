//! The `lba` stage: the detector trained on `RUN/pseudo`, 3D tracking and object-centric local BA
//! → `RUN/pseudo-lba`. (Being built in this session; see issue 8.)

use std::path::Path;

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

use super::{Ba2detConfig, StageOptions};
use crate::TrainError;

/// Settings of tracking, local BA and moving-object labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct LbaStageConfig {}

/// What the `lba` stage reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct LbaSummary {}

impl std::fmt::Display for LbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stage lba: done")
    }
}

/// Runs the `lba` stage on the training sequences of `data` into `run`.
///
/// # Errors
/// Not built yet.
pub fn run_lba(
    _run: &Path,
    _data: &Path,
    _config: &Ba2detConfig,
    _device: &Device,
    _options: &StageOptions,
) -> Result<LbaSummary, TrainError> {
    Err(TrainError::Selection("the lba stage is not built yet".into()))
}
