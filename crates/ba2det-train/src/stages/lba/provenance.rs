//! Where every 3D box of `RUN/pseudo-lba` came from (`RUN/pseudo-lba/provenance/SSSS.json`): the ground
//! truth, the GBA labels or a 3D track of the detector's boxes, per line and per track.

use std::collections::BTreeSet;

use ba2det_data::kitti::{ObjectClass, TrackedObject};
use ba2det_pipeline::lba::MergePolicy;
use serde::{Deserialize, Serialize};

/// Where the 3D box of a label line of `RUN/pseudo-lba` came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LbaLineSource {
    /// The sequence's 3D ground truth (semi-supervised mode), copied unchanged.
    GroundTruth,
    /// The GBA stage's label (`RUN/pseudo`), kept.
    Gba,
    /// A 3D track of the detector's detections (tracking, and local BA where it ran), gated onto the 2D box.
    Tracking,
    /// No 3D box: the line supervises the 2D box only.
    TwoDOnly,
}

/// Label lines of one sequence by [`LbaLineSource`] (DontCare lines not counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct LbaSourceCounts {
    /// [`LbaLineSource::GroundTruth`] lines.
    pub ground_truth: usize,
    /// [`LbaLineSource::Gba`] lines.
    pub gba: usize,
    /// [`LbaLineSource::Tracking`] lines.
    pub tracking: usize,
    /// Those of them whose track is moving (heading from the direction of motion).
    pub tracking_moving: usize,
    /// [`LbaLineSource::TwoDOnly`] lines.
    pub two_d_only: usize,
}

/// One track of a sequence of `RUN/pseudo-lba`: the frames of its lines by source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaTrackProvenance {
    /// The label track id.
    pub track_id: i64,
    /// Its class.
    pub class: ObjectClass,
    /// Whether its 3D heading is known only modulo π (as the label set's heading file says).
    pub modulo_pi: bool,
    /// For a track with [`LbaLineSource::Tracking`] lines: whether their boxes are a moving object's, with the
    /// heading from the direction of motion (local BA found it moving; otherwise the heading is modulo π).
    /// `None` without tracking lines.
    pub moving: Option<bool>,
    /// Frames of its [`LbaLineSource::GroundTruth`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ground_truth_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::Gba`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gba_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::Tracking`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tracking_frames: Vec<u32>,
    /// Frames of its [`LbaLineSource::TwoDOnly`] lines.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub two_d_only_frames: Vec<u32>,
}

/// `RUN/pseudo-lba/provenance/SSSS.json`: where every 3D box of a sequence's labels came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaSequenceProvenance {
    /// The sequence.
    pub sequence: String,
    /// How tracked boxes were merged into the GBA labels.
    pub merge: MergePolicy,
    /// Label lines written (DontCare included).
    pub labels: usize,
    /// Lines by source.
    pub counts: LbaSourceCounts,
    /// One record per non-DontCare track, by track id.
    pub tracks: Vec<LbaTrackProvenance>,
}

/// The provenance of one sequence's merged labels. `merged[i]` is the merge of `base[i]` (what
/// [`merge_labels`] returns: one line per base line, in its order); a line whose 3D box differs from its base
/// line's took a tracked box. `tracked_modulo_pi` are the track ids whose tracked boxes have a heading known
/// only modulo π (the others moved); `ground_truth` marks a sequence copied from its 3D ground truth.
pub(super) fn lba_provenance(
    sequence: &str,
    base: &[TrackedObject],
    merged: &[TrackedObject],
    merged_modulo_pi: &BTreeSet<i64>,
    tracked_modulo_pi: &BTreeSet<i64>,
    ground_truth: bool,
    merge: MergePolicy,
) -> LbaSequenceProvenance {
    let mut counts = LbaSourceCounts::default();
    let mut tracks: std::collections::BTreeMap<i64, LbaTrackProvenance> = std::collections::BTreeMap::new();
    for (b, m) in base.iter().zip(merged) {
        if m.object.class == ObjectClass::DontCare {
            continue;
        }
        let source = match (m.object.has_3d(), ground_truth) {
            (false, _) => LbaLineSource::TwoDOnly,
            (true, true) => LbaLineSource::GroundTruth,
            (true, false) if m.object == b.object => LbaLineSource::Gba,
            (true, false) => LbaLineSource::Tracking,
        };
        let moving = !tracked_modulo_pi.contains(&m.track_id);
        let track = tracks.entry(m.track_id).or_insert_with(|| LbaTrackProvenance {
            track_id: m.track_id,
            class: m.object.class.clone(),
            modulo_pi: merged_modulo_pi.contains(&m.track_id),
            moving: None,
            ground_truth_frames: Vec::new(),
            gba_frames: Vec::new(),
            tracking_frames: Vec::new(),
            two_d_only_frames: Vec::new(),
        });
        match source {
            LbaLineSource::GroundTruth => {
                counts.ground_truth += 1;
                track.ground_truth_frames.push(m.frame);
            }
            LbaLineSource::Gba => {
                counts.gba += 1;
                track.gba_frames.push(m.frame);
            }
            LbaLineSource::Tracking => {
                counts.tracking += 1;
                counts.tracking_moving += usize::from(moving);
                track.moving = Some(moving);
                track.tracking_frames.push(m.frame);
            }
            LbaLineSource::TwoDOnly => {
                counts.two_d_only += 1;
                track.two_d_only_frames.push(m.frame);
            }
        }
    }
    LbaSequenceProvenance {
        sequence: sequence.to_string(),
        merge,
        labels: merged.len(),
        counts,
        tracks: tracks.into_values().collect(),
    }
}
