//! The box-fit step of the `gba` stage: a sequence pseudo-labelled by DoubleClustering and box fitting, held in
//! memory between the stage's passes ([`LabelledSequence`]), and what the learner takes from it: its complete
//! objects and the tracks whose boxes were fitted.

use std::collections::BTreeSet;

use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::track2d::LabelledBox;
use ba2det_geom::{Box2d, Reconstruction};
use ba2det_pipeline::pseudo::{FrameLabels, Provenance, PseudoLabels, pseudo_label};

use super::evidence::ObjectEvidence;
use super::learner::CompleteObject;
use crate::TrainError;

/// One pseudo-labelled sequence, held in memory between the stage's passes.
pub struct LabelledSequence {
    /// The sequence's name.
    pub name: String,
    /// Its 2D labels frame by frame.
    pub frames: Vec<FrameLabels>,
    /// Its reconstruction.
    pub reconstruction: Reconstruction,
    /// Clustering and box fitting.
    pub result: PseudoLabels,
}

impl LabelledSequence {
    /// Pseudo-labels a reconstruction whose 2D boxes come as [`LabelledBox`]es (e.g. a synthetic scene of
    /// [`ba2det_geom::cluster::synthetic`], for measurements); frame `i` of the labels is frame `i` of the
    /// reconstruction.
    ///
    /// # Errors
    /// [`TrainError::Pipeline`] when the reconstruction and the boxes disagree on the number of frames.
    pub fn from_boxes(
        name: &str,
        reconstruction: Reconstruction,
        boxes_per_frame: &[Vec<LabelledBox>],
        pseudo: &ba2det_pipeline::pseudo::PseudoConfig,
    ) -> Result<Self, TrainError> {
        let frames: Vec<FrameLabels> = boxes_per_frame
            .iter()
            .enumerate()
            .map(|(f, boxes)| FrameLabels {
                frame: f as u32,
                labels: boxes
                    .iter()
                    .map(|b| TrackedObject {
                        frame: f as u32,
                        track_id: b.track_id.unwrap_or(-1),
                        object: KittiObject::new_2d(
                            ObjectClass::parse(&b.class).unwrap_or(ObjectClass::DontCare),
                            b.bbox,
                        ),
                    })
                    .collect(),
            })
            .collect();
        let result = pseudo_label(name, &reconstruction, &frames, pseudo)?;
        Ok(Self {
            name: name.to_string(),
            frames,
            reconstruction,
            result,
        })
    }

    /// The 2D boxes of each frame, as the clustering indexes them.
    pub fn boxes(&self) -> Vec<Vec<Box2d>> {
        self.frames
            .iter()
            .map(|f| f.labels.iter().map(|l| l.object.bbox).collect())
            .collect()
    }

    /// The evidence of object `index` of the clustering.
    pub fn evidence(&self, index: usize, boxes: &[Vec<Box2d>]) -> Option<ObjectEvidence> {
        let object = self.result.objects.get(index)?;
        Some(ObjectEvidence::from_cluster(&self.reconstruction, object, boxes))
    }
}

/// The complete objects of `class` in `sequences`: training data for G_θ.
pub fn complete_objects(sequences: &[LabelledSequence], class: &str) -> Vec<CompleteObject> {
    let mut out = Vec::new();
    for s in sequences {
        let boxes = s.boxes();
        for (i, record) in s.result.provenance.objects.iter().enumerate() {
            if record.provenance != Provenance::Complete || record.class != class {
                continue;
            }
            let (Some(target), Some(evidence)) = (record.box_in_world, s.evidence(i, &boxes)) else {
                continue;
            };
            out.push(CompleteObject {
                evidence,
                target_in_world: target,
                ground: s.reconstruction.ground_plane,
                camera: s.reconstruction.camera,
            });
        }
    }
    out
}

/// The modulo-π track ids of a box-fit result: every object whose label lines carry a fitted box.
pub(super) fn fitted_tracks(result: &PseudoLabels, write_incomplete: bool) -> BTreeSet<i64> {
    result
        .provenance
        .objects
        .iter()
        .filter(|r| match r.provenance {
            Provenance::Complete => true,
            Provenance::Incomplete => write_incomplete,
            _ => false,
        })
        .map(|r| r.track_id)
        .collect()
}
