//! Settings of the GBA-Learner network.

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Sizes of the GBA-Learner; saved beside every checkpoint (`gba_learner.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GbaLearnerConfig {
    /// Features per point (the caller's encoding).
    pub point_features: usize,
    /// Features of the per-object context vector (2D boxes, rays, fitted box).
    pub context_features: usize,
    /// Points per object fed to the network; more are subsampled, fewer padded and masked.
    pub max_points: usize,
    /// Widths of the shared point MLP (the last is the pooled feature size).
    pub point_channels: Vec<usize>,
    /// Width of the context MLP (two layers).
    pub context_channels: usize,
    /// Width of the fused head (two layers).
    pub head_channels: usize,
    /// Class prior (height, width, length) the log-size is relative to, metres.
    pub prior_hwl: [f64; 3],
}

impl Default for GbaLearnerConfig {
    /// 4 point features, 24 context features, 64 points, a 32-64-128 point MLP, 64-wide context and 128-wide
    /// head (≈ 45 k parameters: trains in about a minute on 2 CPU cores), the KITTI car prior.
    fn default() -> Self {
        Self {
            point_features: 4,
            context_features: 24,
            max_points: 64,
            point_channels: vec![32, 64, 128],
            context_channels: 64,
            head_channels: 128,
            prior_hwl: [1.53, 1.63, 3.88],
        }
    }
}

impl GbaLearnerConfig {
    /// Checks the sizes.
    ///
    /// # Errors
    /// [`ModelError::Config`] naming the field with a zero size or a non-positive prior.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &'static str, value: String| Err(ModelError::Config { field, value });
        if self.point_features == 0 || self.context_features == 0 || self.max_points == 0 {
            return bad(
                "gba point_features / context_features / max_points",
                format!(
                    "{} / {} / {}",
                    self.point_features, self.context_features, self.max_points
                ),
            );
        }
        if self.point_channels.is_empty() || self.point_channels.contains(&0) {
            return bad("gba point_channels", format!("{:?}", self.point_channels));
        }
        if self.context_channels == 0 || self.head_channels == 0 {
            return bad(
                "gba context_channels / head_channels",
                format!("{} / {}", self.context_channels, self.head_channels),
            );
        }
        if !self.prior_hwl.iter().all(|v| v.is_finite() && *v > 0.0) {
            return bad("gba prior_hwl", format!("{:?}", self.prior_hwl));
        }
        Ok(())
    }
}
