//! The `lba` stage's own section of the config (`[lba]`): decoding the detector over the training videos,
//! tracking and local BA, and how the refined labels merge with the GBA labels.

use ba2det_model::DecodeConfig;
use ba2det_pipeline::lba::{LbaConfig, MergePolicy};
use serde::{Deserialize, Serialize};

/// Settings of the `lba` stage after training the detector (`Ba2detConfig::detector` trains it).
///
/// `Default`: [`DecodeConfig::max_pool_peaks_heatmap_scored`] (top 50, heatmap score ≥ 0.1, no depth confidence: the tracker's
/// own score filter `refine.min_score` was set on heatmap scores), 8 images per forward pass, [`LbaConfig::default`], and
/// [`MergePolicy::FillMissing`] (only GBA lines without a 3D box take a tracked box).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LbaStageConfig {
    /// Decoding of the detector over the training videos (default [`DecodeConfig::max_pool_peaks_heatmap_scored`]: the
    /// tracker's score filter was set on heatmap scores of 3×3 max-pool peaks).
    pub decode: DecodeConfig,
    /// Images per forward pass.
    pub batch_size: usize,
    /// Tracking, keypoints, object-centric local BA and 2D gating.
    pub refine: LbaConfig,
    /// How the refined labels combine with the GBA labels.
    pub merge: MergePolicy,
}

impl Default for LbaStageConfig {
    fn default() -> Self {
        Self {
            decode: DecodeConfig::max_pool_peaks_heatmap_scored(),
            batch_size: 8,
            refine: LbaConfig::default(),
            merge: MergePolicy::FillMissing,
        }
    }
}
