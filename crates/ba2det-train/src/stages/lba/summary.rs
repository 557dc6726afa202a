//! What the `lba` stage reports: per video ([`LbaSequenceMetrics`], `RUN/lba/sequences/SSSS.json`) and over
//! the stage ([`LbaSummary`], `RUN/lba/metrics.json`), with the moving-car recall of each label variant.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ba2det_eval::labels::{RECALL_BEV_IOU, RecallCount};
use serde::{Deserialize, Serialize};

use crate::{TrainSummary, ValidationMetrics};

/// Moving-car recall of the label variants of one or more videos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct MovingRecall {
    /// The GBA labels (`RUN/pseudo`).
    pub gba: RecallCount,
    /// The detector's raw boxes gated onto the 2D labels (no tracking, no local BA).
    pub detections: RecallCount,
    /// Tracking + object-centric local BA, gated onto the 2D labels.
    pub refined: RecallCount,
    /// The merged labels written to `RUN/pseudo-lba`.
    pub merged: RecallCount,
}

impl MovingRecall {
    pub(super) fn add(&mut self, other: &Self) {
        self.gba.add(&other.gba);
        self.detections.add(&other.detections);
        self.refined.add(&other.refined);
        self.merged.add(&other.merged);
    }
}

/// What the stage did with one training video.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LbaSequenceMetrics {
    /// Sequence name.
    pub sequence: String,
    /// Whether its 3D ground truth was used (copied unchanged, not refined).
    pub ground_truth: bool,
    /// Frames.
    pub frames: usize,
    /// Label lines (DontCare included).
    pub labels: usize,
    /// GBA label lines with a 3D box.
    pub gba_3d: usize,
    /// Merged label lines with a 3D box.
    pub merged_3d: usize,
    /// Track ids with a heading known only modulo π in the merged labels.
    pub merged_modulo_pi_tracks: usize,
    /// Detections left after the score filter and depth cap.
    pub kept_detections: usize,
    /// 3D tracks.
    pub tracks: usize,
    /// Tracks local BA refined.
    pub refined_tracks: usize,
    /// Refined tracks whose heading came from their motion.
    pub moving_tracks: usize,
    /// Moving-object recall by class (the detector's classes with moving objects in the 3D ground truth, when
    /// the dataset has it with motion flags).
    #[serde(default)]
    pub moving_recall_by_class: BTreeMap<String, MovingRecall>,
    /// Wall time of detection + refinement, seconds.
    pub seconds: f64,
}

/// What the `lba` stage reports (also `RUN/lba/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct LbaSummary {
    /// The detector's final checkpoint.
    pub detector: PathBuf,
    /// Whether a finished detector was reused instead of trained in this invocation.
    pub detector_reused: bool,
    /// The detector's training summary.
    pub training: Option<TrainSummary>,
    /// The label set written.
    pub labels: PathBuf,
    /// Per training video.
    pub sequences: Vec<LbaSequenceMetrics>,
    /// Videos whose labels were reused from an earlier invocation.
    pub sequences_reused: usize,
    /// Moving-object recall by class, summed over the videos that have ground truth (refined videos only).
    #[serde(default)]
    pub moving_recall_by_class: BTreeMap<String, MovingRecall>,
    /// Wall time of this invocation, seconds.
    pub seconds: f64,
}

impl LbaSummary {
    /// The last validation of the detector.
    pub fn last_validation(&self) -> Option<&(usize, ValidationMetrics)> {
        self.training.as_ref()?.validation.last()
    }
}

impl std::fmt::Display for LbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stage lba: detector {}", self.detector.display())?;
        if let Some(t) = &self.training {
            write!(
                f,
                " ({} after {} epochs / {} steps, {:.0} s",
                if self.detector_reused { "reused" } else { "trained" },
                t.epochs,
                t.steps,
                t.seconds
            )?;
            if let Some((epoch, m)) = self.last_validation() {
                write!(
                    f,
                    "; epoch {epoch} val LET-AP@0.5 {:.4}, 3D AP@0.5 {:.4}",
                    m.let_ap, m.ap3d_05
                )?;
            }
            write!(f, ")")?;
        }
        let sum = |g: fn(&LbaSequenceMetrics) -> usize| self.sequences.iter().map(g).sum::<usize>();
        write!(
            f,
            "\n  labels {}: {} videos ({} reused), {} lines, 3D {} → {}; {} kept detections, {} tracks, {} \
             refined ({} moving)",
            self.labels.display(),
            self.sequences.len(),
            self.sequences_reused,
            sum(|s| s.labels),
            sum(|s| s.gba_3d),
            sum(|s| s.merged_3d),
            sum(|s| s.kept_detections),
            sum(|s| s.tracks),
            sum(|s| s.refined_tracks),
            sum(|s| s.moving_tracks),
        )?;
        for (class, r) in &self.moving_recall_by_class {
            write!(
                f,
                "\n  moving {class}, recall at BEV IoU {RECALL_BEV_IOU} ({} GT): GBA labels {:.3}, raw detections \
                 {:.3}, tracking + local BA {:.3}, merged {:.3}",
                r.merged.gt,
                r.gba.recall(),
                r.detections.recall(),
                r.refined.recall(),
                r.merged.recall()
            )?;
        }
        Ok(())
    }
}
