//! The GT-only breakdown shards and which objects count in each.

use serde::{Deserialize, Serialize};

use super::config::WaymoConfig;

/// Waymo's overlap below which an unmatched prediction is not attributed to a GT's breakdown shard.
pub(super) const BREAKDOWN_OVERLAP: f64 = 0.01;

/// A GT-only breakdown shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Breakdown {
    /// Every object.
    All,
    /// GT whose distance is in `[min, max)` metres.
    Distance {
        /// Lower bound, metres (inclusive).
        min: f64,
        /// Upper bound, metres (exclusive).
        max: f64,
    },
    /// GT marked moving in `meta/SSSS.json`.
    Moving,
    /// GT marked static in `meta/SSSS.json`.
    Static,
    /// GT at most partly occluded (KITTI occlusion level 0 or 1: at most half of the object hidden), like
    /// Waymo's difficulty levels: predictions matched to or overlapping a largely occluded GT count neither as
    /// true nor as false positives here.
    Visible,
}

impl std::fmt::Display for Breakdown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::All => f.write_str("all"),
            Self::Distance { min, max } => write!(f, "{min:.0}-{max:.0} m"),
            Self::Moving => f.write_str("moving"),
            Self::Static => f.write_str("static"),
            Self::Visible => f.write_str("occl. <= 1"),
        }
    }
}

/// The shards of this evaluation: all, at most partly occluded, the distance bins, and moving/static when any GT
/// has the flag.
pub(super) fn shards(cfg: &WaymoConfig, has_motion: bool) -> Vec<Breakdown> {
    let mut s = vec![Breakdown::All, Breakdown::Visible];
    s.extend(
        cfg.distance_bins
            .iter()
            .map(|b| Breakdown::Distance { min: b[0], max: b[1] }),
    );
    if has_motion {
        s.push(Breakdown::Moving);
        s.push(Breakdown::Static);
    }
    s
}

/// Whether an object at `distance` (moving flag `moving`, KITTI occlusion level `occluded`) counts in shard `s`;
/// `attributed_pred` marks an unmatched prediction that overlaps no GT, which counts in both motion shards and in
/// the visible shard.
pub(super) fn in_shard(
    s: &Breakdown,
    distance: f64,
    moving: Option<bool>,
    occluded: i32,
    attributed_pred: bool,
) -> bool {
    match s {
        Breakdown::All => true,
        Breakdown::Visible => attributed_pred || (0..=1).contains(&occluded),
        Breakdown::Distance { min, max } => distance >= *min && distance < *max,
        Breakdown::Moving => {
            if attributed_pred {
                true
            } else {
                moving == Some(true)
            }
        }
        Breakdown::Static => {
            if attributed_pred {
                true
            } else {
                moving == Some(false)
            }
        }
    }
}
