//! Writing the stage's label sets: `RUN/pseudo-boxfit` (box fit only) and `RUN/pseudo` (box fit + G_θ, or 3D
//! ground truth), each as a label set ([`ba2det_pipeline::labels`]) with provenance and bird's-eye views.
//!
//! `RUN/pseudo/provenance/SSSS.json` is a [`GbaSequenceProvenance`]: the pseudo-label stage's
//! [`SequenceProvenance`] (whose `counts` stay the box-fit verdicts) with the learned objects marked
//! [`Provenance::Learned`] and their G_θ box as `box_in_world`, plus the confidences and counts over every
//! provenance.

use std::collections::{BTreeSet, HashMap};

use ba2det_data::io::write_json_atomic;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::contact::{ContactFit, ContactMotion};
use ba2det_geom::pose::CameraFromCamera;
use ba2det_geom::track2d::BoxRef;
use ba2det_pipeline::labels::{read_label_set, write_label_set};
use ba2det_pipeline::pseudo::{
    FrameLabels, ObjectProvenance, Provenance, PseudoLabels, SequenceProvenance, write_pseudo_labels,
};
use serde::{Deserialize, Serialize};

use super::LabelledSequence;
use super::learner::LearnedBox;
use crate::TrainError;
use crate::stages::RunLayout;

/// Objects per provenance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ProvenanceCounts {
    /// Fitted boxes of complete clusters.
    pub complete: usize,
    /// Incomplete clusters left as box fit made them.
    pub incomplete: usize,
    /// Incomplete objects completed by G_θ.
    pub learned: usize,
    /// No usable cluster.
    pub two_d_only: usize,
    /// Moving objects.
    pub moving: usize,
    /// Implausible clusters.
    pub rejected: usize,
    /// Objects with their 3D ground truth.
    pub ground_truth: usize,
    /// Static ground-contact candidates.
    #[serde(default)]
    pub contact: usize,
    /// Moving objects with a ground-contact trajectory.
    #[serde(default)]
    pub tracked: usize,
}

impl ProvenanceCounts {
    /// Counts the records.
    pub fn of(records: &[ObjectProvenance]) -> Self {
        let mut c = Self::default();
        for r in records {
            c.add(r.provenance);
        }
        c
    }

    fn add(&mut self, provenance: Provenance) {
        match provenance {
            Provenance::Complete => self.complete += 1,
            Provenance::Incomplete => self.incomplete += 1,
            Provenance::Learned => self.learned += 1,
            Provenance::TwoDOnly => self.two_d_only += 1,
            Provenance::Moving => self.moving += 1,
            Provenance::Rejected => self.rejected += 1,
            Provenance::GroundTruth => self.ground_truth += 1,
            Provenance::Contact => self.contact += 1,
            Provenance::Tracked => self.tracked += 1,
        }
    }
}

impl std::ops::AddAssign for ProvenanceCounts {
    fn add_assign(&mut self, o: Self) {
        self.complete += o.complete;
        self.incomplete += o.incomplete;
        self.learned += o.learned;
        self.two_d_only += o.two_d_only;
        self.moving += o.moving;
        self.rejected += o.rejected;
        self.ground_truth += o.ground_truth;
        self.contact += o.contact;
        self.tracked += o.tracked;
    }
}

impl std::fmt::Display for ProvenanceCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "complete {} / incomplete {} / learned {} / contact {} / tracked {} / 2D-only {} / moving {} / \
             rejected {} / ground truth {}",
            self.complete,
            self.incomplete,
            self.learned,
            self.contact,
            self.tracked,
            self.two_d_only,
            self.moving,
            self.rejected,
            self.ground_truth
        )
    }
}

/// A G_θ box in the provenance file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedRecord {
    /// Track id of the object in the label file.
    pub track_id: i64,
    /// What box fitting had concluded.
    pub boxfit_provenance: Provenance,
    /// The box and its confidence.
    pub learned: LearnedBox,
}

/// `RUN/pseudo/provenance/SSSS.json` (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GbaSequenceProvenance {
    /// The per-object records, learned objects marked [`Provenance::Learned`].
    #[serde(flatten)]
    pub records: SequenceProvenance,
    /// Objects by final provenance.
    pub provenance_counts: ProvenanceCounts,
    /// The G_θ boxes written.
    pub learned: Vec<LearnedRecord>,
}

fn provenance_path(dir: &std::path::Path, sequence: &str) -> std::path::PathBuf {
    RunLayout::provenance_file(dir, sequence)
}

/// Distinct non-DontCare track ids of `labels`, split by whether their lines carry 3D fields.
fn tracks(labels: &[TrackedObject]) -> (BTreeSet<i64>, BTreeSet<i64>) {
    let (mut with_3d, mut without) = (BTreeSet::new(), BTreeSet::new());
    for l in labels.iter().filter(|l| l.object.class != ObjectClass::DontCare) {
        if l.object.has_3d() {
            with_3d.insert(l.track_id);
        } else {
            without.insert(l.track_id);
        }
    }
    without.retain(|t| !with_3d.contains(t));
    (with_3d, without)
}

fn simple_provenance(
    sequence: &str,
    labels: &[TrackedObject],
    counts: ProvenanceCounts,
) -> GbaSequenceProvenance {
    GbaSequenceProvenance {
        records: SequenceProvenance {
            sequence: sequence.to_string(),
            labels: labels.len(),
            labels_3d: labels.iter().filter(|l| l.object.has_3d()).count(),
            counts: [0; 5],
            objects: Vec::new(),
        },
        provenance_counts: counts,
        learned: Vec::new(),
    }
}

/// Writes `labels` unchanged (headings known) into both label sets; their 3D objects count as ground truth.
///
/// # Errors
/// [`TrainError::Dataset`] / [`TrainError::Pipeline`] naming the file that could not be written.
pub fn write_ground_truth_set(
    layout: &RunLayout,
    sequence: &str,
    labels: &[TrackedObject],
) -> Result<ProvenanceCounts, TrainError> {
    let (with_3d, without) = tracks(labels);
    let counts = ProvenanceCounts {
        ground_truth: with_3d.len(),
        two_d_only: without.len(),
        ..ProvenanceCounts::default()
    };
    for dir in [layout.boxfit_labels(), layout.gba_labels()] {
        write_label_set(&dir, sequence, labels, &BTreeSet::new())?;
        write_json_atomic(
            &provenance_path(&dir, sequence),
            &simple_provenance(sequence, labels, counts),
        )?;
    }
    Ok(counts)
}

/// Writes the 2D boxes of a sequence without a reconstruction into both label sets.
///
/// # Errors
/// [`TrainError::Dataset`] / [`TrainError::Pipeline`] naming the file that could not be written.
pub fn write_two_d_set(
    layout: &RunLayout,
    sequence: &str,
    frames: &[FrameLabels],
) -> Result<ProvenanceCounts, TrainError> {
    let labels: Vec<TrackedObject> = frames
        .iter()
        .flat_map(|f| f.labels.iter())
        .map(|l| {
            let mut object = KittiObject::new_2d(l.object.class.clone(), l.object.bbox);
            object.truncated = l.object.truncated;
            object.occluded = l.object.occluded;
            TrackedObject {
                frame: l.frame,
                track_id: l.track_id,
                object,
            }
        })
        .collect();
    let (_, without) = tracks(&labels);
    let counts = ProvenanceCounts {
        two_d_only: without.len(),
        ..ProvenanceCounts::default()
    };
    for dir in [layout.boxfit_labels(), layout.gba_labels()] {
        write_label_set(&dir, sequence, &labels, &BTreeSet::new())?;
        write_json_atomic(
            &provenance_path(&dir, sequence),
            &simple_provenance(sequence, &labels, counts),
        )?;
    }
    Ok(counts)
}

/// Writes the box-fit labels, provenance and picture of one sequence into `RUN/pseudo-boxfit`.
///
/// # Errors
/// [`TrainError::Dataset`] / [`TrainError::Pipeline`] naming the file that could not be written.
pub fn write_boxfit_set(
    layout: &RunLayout,
    reconstruction: &ba2det_geom::Reconstruction,
    result: &PseudoLabels,
    frames: &[FrameLabels],
    modulo_pi: &BTreeSet<i64>,
) -> Result<(), TrainError> {
    let dir = layout.boxfit_labels();
    write_pseudo_labels(&dir, reconstruction, result, Some(frames))?;
    write_label_set(&dir, &result.provenance.sequence, &result.labels, modulo_pi)?;
    Ok(())
}

/// The box-fit result with the learned boxes in place: label lines, records and the modulo-π tracks.
pub fn with_learned_boxes(
    sequence: &LabelledSequence,
    learned: &[Option<LearnedBox>],
    write_incomplete: bool,
) -> (PseudoLabels, Vec<LearnedRecord>, BTreeSet<i64>) {
    let mut result = sequence.result.clone();
    let mut records = Vec::new();
    let mut owner: HashMap<BoxRef, usize> = HashMap::new();
    for (o, object) in result.objects.iter().enumerate() {
        for b in &object.boxes {
            owner.insert(*b, o);
        }
    }
    let mut modulo_pi = BTreeSet::new();
    for (record, l) in result.provenance.objects.iter_mut().zip(learned) {
        match (record.provenance, l) {
            (before, Some(l)) => {
                records.push(LearnedRecord {
                    track_id: record.track_id,
                    boxfit_provenance: before,
                    learned: *l,
                });
                record.provenance = if l.source == super::learner::CompletionSource::Contact {
                    Provenance::Contact
                } else {
                    Provenance::Learned
                };
                record.box_in_world = Some(l.box_in_world);
                record.yaw_modulo_pi = Some(true);
                modulo_pi.insert(record.track_id);
            }
            (Provenance::Complete, None) => {
                modulo_pi.insert(record.track_id);
            }
            (Provenance::Incomplete, None) if write_incomplete => {
                modulo_pi.insert(record.track_id);
            }
            _ => {}
        }
    }
    // Moving objects' trajectories: one box per frame, for objects nothing else gave a 3D box.
    let mut tracked: Vec<Option<&ContactFit>> = vec![None; result.objects.len()];
    for (o, record) in result.provenance.objects.iter_mut().enumerate() {
        let written = match record.provenance {
            Provenance::Complete | Provenance::Learned | Provenance::Contact => true,
            Provenance::Incomplete => write_incomplete,
            _ => false,
        };
        if let (false, Some(Some(c))) = (written, sequence.result.contacts.get(o))
            && c.motion == ContactMotion::Moving
        {
            record.provenance = Provenance::Tracked;
            record.box_in_world = None;
            record.yaw_modulo_pi = Some(c.yaw_modulo_pi);
            if c.yaw_modulo_pi {
                modulo_pi.insert(record.track_id);
            }
            tracked[o] = Some(c);
        }
    }
    let mut k = 0usize;
    for (i, frame) in sequence.frames.iter().enumerate() {
        let camera_from_world: Option<CameraFromCamera> =
            sequence.reconstruction.camera_from_world(i).map(|p| p.relabel());
        for (j, input) in frame.labels.iter().enumerate() {
            let line = k;
            k += 1;
            if input.object.class == ObjectClass::DontCare {
                continue;
            }
            let Some(&o) = owner.get(&BoxRef {
                frame: i,
                box_index: j,
            }) else {
                continue;
            };
            let box_in_world = match (learned.get(o).copied().flatten(), tracked[o]) {
                (Some(l), _) => l.box_in_world,
                (None, Some(c)) => match c.box_at(i) {
                    Some(b) => *b,
                    None => continue,
                },
                (None, None) => continue,
            };
            let (Some(pose), Some(label)) = (camera_from_world, result.labels.get_mut(line)) else {
                continue;
            };
            let box_in_camera = box_in_world.transformed(&pose);
            label.object = KittiObject {
                truncated: input.object.truncated,
                occluded: input.object.occluded,
                ..KittiObject::new_3d(input.object.class.clone(), input.object.bbox, &box_in_camera)
            };
        }
    }
    result.provenance.labels_3d = result.labels.iter().filter(|l| l.object.has_3d()).count();
    (result, records, modulo_pi)
}

/// Writes the final label set of one pseudo-labelled sequence into `RUN/pseudo`: box-fit labels with the
/// confident G_θ boxes of `learned` (indexed like the clustering's objects) in place.
/// Returns the objects by final provenance and the label set written.
///
/// # Errors
/// [`TrainError::Dataset`] / [`TrainError::Pipeline`] naming the file that could not be written.
pub fn write_final_set(
    layout: &RunLayout,
    sequence: &LabelledSequence,
    learned: &[Option<LearnedBox>],
    write_incomplete: bool,
) -> Result<(ProvenanceCounts, PseudoLabels), TrainError> {
    let (result, records, modulo_pi) = with_learned_boxes(sequence, learned, write_incomplete);
    let dir = layout.gba_labels();
    write_pseudo_labels(&dir, &sequence.reconstruction, &result, Some(&sequence.frames))?;
    write_label_set(&dir, &sequence.name, &result.labels, &modulo_pi)?;
    let counts = ProvenanceCounts::of(&result.provenance.objects);
    write_json_atomic(
        &provenance_path(&dir, &sequence.name),
        &GbaSequenceProvenance {
            records: result.provenance.clone(),
            provenance_counts: counts,
            learned: records,
        },
    )?;
    Ok((counts, result))
}

/// Label lines with 3D fields in `RUN/pseudo-boxfit` and `RUN/pseudo` over `sequences`.
///
/// # Errors
/// [`TrainError::Pipeline`] naming a label file that cannot be read.
pub fn count_3d_lines(layout: &RunLayout, sequences: &[String]) -> Result<(usize, usize), TrainError> {
    let mut out = (0, 0);
    for s in sequences {
        for (dir, n) in [
            (layout.boxfit_labels(), &mut out.0),
            (layout.gba_labels(), &mut out.1),
        ] {
            if ba2det_pipeline::labels::has_label_set(&dir, s) {
                let (labels, _) = read_label_set(&dir, s)?;
                *n += labels.iter().filter(|l| l.object.has_3d()).count();
            }
        }
    }
    Ok(out)
}
