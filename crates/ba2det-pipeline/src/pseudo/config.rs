//! Settings of the pseudo-label stage (`configs/pseudo_labels.toml`).

use ba2det_geom::boxfit::BoxFitConfig;
use ba2det_geom::cluster::ClusterConfig;
use ba2det_geom::contact::ContactConfig;
use ba2det_geom::track2d::Track2dConfig;
use serde::{Deserialize, Serialize};

/// What the label file gets for objects whose cluster is incomplete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IncompletePolicy {
    /// Only the 2D box (KITTI's unknown 3D fields); the fitted box stays in the provenance file.
    TwoDOnly,
    /// The fitted box, completed with the class prior.
    FittedBox,
}

/// Settings of [`super::pseudo_label`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PseudoConfig {
    /// 2D tracking of boxes without track ids (`[pseudo.track2d]`; `[pseudo.tracker]`, its earlier name, is
    /// still read).
    #[serde(alias = "tracker")]
    pub track2d: Track2dConfig,
    /// DoubleClustering.
    pub cluster: ClusterConfig,
    /// Box fitting.
    pub boxfit: BoxFitConfig,
    /// Label-file policy for incomplete clusters.
    pub incomplete: IncompletePolicy,
    /// Ground-contact candidates for the objects box fitting left incomplete or 2D-only (`[pseudo.contact]`):
    /// computed here, written by the `gba` stage's final label set.
    pub contact: ContactConfig,
}

impl Default for PseudoConfig {
    /// The geometry defaults; incomplete clusters get 2D-only labels (the method trains 3D only on complete ones
    /// and lets the learner predict the rest).
    fn default() -> Self {
        Self {
            track2d: Track2dConfig::default(),
            cluster: ClusterConfig::default(),
            boxfit: BoxFitConfig::default(),
            incomplete: IncompletePolicy::TwoDOnly,
            contact: ContactConfig::default(),
        }
    }
}
