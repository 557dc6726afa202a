//! Ground-truth facts the KITTI label format has no column for, kept beside it in `meta/SSSS.json`.
//!
//! Written by the synthetic generator (and by converters of datasets that know them); read by evaluation for its
//! moving/static breakdown. Never an input to the 2D-supervised pipeline.
//!
//! ```json
//! { "tracks": [ { "track_id": 3, "class": "Car", "moving": true } ] }
//! ```

use serde::{Deserialize, Serialize};

use super::ObjectClass;

/// Facts about one track of a sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackMeta {
    /// The track id used in `label_02/SSSS.txt`.
    pub track_id: i64,
    /// Its class.
    pub class: ObjectClass,
    /// Whether the object moves at any time during the sequence.
    pub moving: bool,
}

/// The `meta/SSSS.json` file of one sequence.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SequenceMeta {
    /// One entry per track.
    pub tracks: Vec<TrackMeta>,
}

impl SequenceMeta {
    /// Whether track `track_id` is marked moving (`None` when the track is not listed).
    pub fn is_moving(&self, track_id: i64) -> Option<bool> {
        self.tracks
            .iter()
            .find(|t| t.track_id == track_id)
            .map(|t| t.moving)
    }
}
