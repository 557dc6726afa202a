//! From a reconstruction and a sequence's 2D labels to pseudo labels, provenance and picture.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ba2det_data::io::{write_json_atomic, write_png_atomic};
use ba2det_data::kitti::dataset::Sequence;
use ba2det_data::kitti::tracking::write_tracking_labels;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::boxfit::{FittedBox, fit_objects};
use ba2det_geom::cluster::{ClusterOutcome, ObjectCluster, double_cluster};
use ba2det_geom::contact::{
    ContactFit, ContactMotion, ContactObservation, ContactRejection, fit_track, hidden_edges,
};
use ba2det_geom::pose::CameraFromCamera;
use ba2det_geom::track2d::{BoxRef, LabelledBox, link_tracks};
use ba2det_geom::{Box3d, Dimensions, Reconstruction};
use serde::{Deserialize, Serialize};

use super::picture::draw_bev;
use super::{IncompletePolicy, PseudoConfig};
use crate::PipelineError;

/// The 2D labels of one frame. Position `i` in the list given to [`pseudo_label`] is reconstruction frame `i`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLabels {
    /// The frame's index in the label file.
    pub frame: u32,
    /// All its label lines in file order (DontCare included): the list the reconstruction's `box_index` refers to.
    /// Only `class`, `bbox`, `track_id`, `truncated` and `occluded` are read; 3D fields are ignored.
    pub labels: Vec<TrackedObject>,
}

/// Where an object's label came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Provenance {
    /// A fitted box from a cluster whose extent was observed.
    Complete,
    /// A fitted box completed with the class prior (not observed all round).
    Incomplete,
    /// No usable cluster (too few points, no prior for the class, an unregistered video): 2D box only.
    TwoDOnly,
    /// A moving object (its points are dynamic): 2D box only.
    Moving,
    /// A cluster larger than any object of the class (merged objects, a wall): 2D box only.
    Rejected,
    /// A box predicted by the GBA-Learner from incomplete evidence (written by the `gba` stage; never by
    /// [`pseudo_label`], whose `counts` cover only the five verdicts above).
    Learned,
    /// The dataset's 3D ground truth (semi-supervised sequences of the `gba` stage).
    GroundTruth,
    /// A static ground-contact candidate ([`ba2det_geom::contact`]) that agreed with the 2D boxes (written by the
    /// `gba` stage; never by [`pseudo_label`]).
    Contact,
    /// A moving object's ground-contact trajectory, one box per frame (written by the `gba` stage).
    Tracked,
}

/// What the ground-contact candidate of an object concluded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactVerdict {
    /// The model that explained the track; `None` when neither did.
    pub motion: Option<ContactMotion>,
    /// Its agreement with the 2D boxes (trimmed mean IoU).
    pub agreement: Option<f64>,
    /// What the static model reached.
    pub static_agreement: Option<f64>,
    /// Distance travelled, metres (moving model).
    pub travel_m: f64,
    /// Boxes whose bottom edge fixes the distance ([`ContactFit::ground_contacts`]; 0 without a candidate).
    #[serde(default)]
    pub ground_contacts: usize,
    /// Why there is no candidate.
    pub rejection: Option<ContactRejection>,
}

impl ContactVerdict {
    fn of(fit: &Result<ContactFit, ContactRejection>) -> Self {
        match fit {
            Ok(f) => Self {
                motion: Some(f.motion),
                agreement: Some(f.agreement),
                static_agreement: f.static_agreement,
                travel_m: f.travel_m,
                ground_contacts: f.ground_contacts,
                rejection: None,
            },
            Err(r) => Self {
                motion: None,
                agreement: None,
                static_agreement: match r {
                    ContactRejection::Disagrees { static_agreement, .. } => *static_agreement,
                    _ => None,
                },
                travel_m: 0.0,
                ground_contacts: 0,
                rejection: Some(*r),
            },
        }
    }
}

/// The provenance record of one object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectProvenance {
    /// Track id written to the label file for this object.
    pub track_id: i64,
    /// Class.
    pub class: String,
    /// The label files' track ids merged into this object.
    pub label_track_ids: Vec<i64>,
    /// Verdict.
    pub provenance: Provenance,
    /// What clustering concluded.
    pub outcome: ClusterOutcome,
    /// Number of 2D boxes.
    pub boxes: usize,
    /// Number of cluster points.
    pub point_count: usize,
    /// Fraction of the off-ground points in its boxes that are dynamic.
    pub dynamic_fraction: f64,
    /// Span of viewing directions, degrees (fitted objects).
    pub view_span_deg: Option<f64>,
    /// Whether the yaw is known only modulo π (fitted objects).
    pub yaw_modulo_pi: Option<bool>,
    /// Extent spanned by the points, before priors (fitted objects).
    pub observed: Option<Dimensions>,
    /// The fitted box in the world frame of the reconstruction.
    pub box_in_world: Option<Box3d>,
    /// The ground-contact candidate's verdict (objects box fitting did not complete, and complete ones with
    /// `[pseudo.contact] challenge_complete`; `None`: not tried).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactVerdict>,
}

/// The provenance file of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceProvenance {
    /// Sequence name.
    pub sequence: String,
    /// Label lines written, and how many carry a 3D box.
    pub labels: usize,
    /// Label lines with 3D fields.
    pub labels_3d: usize,
    /// Objects by provenance: complete, incomplete, 2D-only, moving, rejected.
    pub counts: [usize; 5],
    /// One record per object.
    pub objects: Vec<ObjectProvenance>,
}

/// Everything [`pseudo_label`] computed.
#[derive(Debug, Clone)]
pub struct PseudoLabels {
    /// The label lines, frame by frame, in the input's order.
    pub labels: Vec<TrackedObject>,
    /// The provenance records.
    pub provenance: SequenceProvenance,
    /// The object clusters.
    pub objects: Vec<ObjectCluster>,
    /// The fitted box of each object, when it has one.
    pub fits: Vec<Option<FittedBox>>,
    /// The ground-contact candidate of each object, when one agreed with its 2D boxes.
    pub contacts: Vec<Option<ContactFit>>,
}

/// The ground-contact observation of `label` in frame `frame`: marked occluded at KITTI occlusion levels 1 and
/// 2, its edges inside the boxes of nearer objects among `others` hidden ([`hidden_edges`]) unless the label says
/// it is fully visible (level 0) and `visible_flag_clears_edges`.
pub(crate) fn contact_observation<'a>(
    frame: usize,
    label: &KittiObject,
    others: impl IntoIterator<Item = &'a ba2det_geom::Box2d>,
    visible_flag_clears_edges: bool,
) -> ContactObservation {
    let visible = label.occluded == 0 && visible_flag_clears_edges;
    ContactObservation {
        frame,
        bbox: label.bbox,
        occluded: matches!(label.occluded, 1 | 2),
        hidden_edges: if visible {
            [false; 4]
        } else {
            hidden_edges(&label.bbox, others, 2.0)
        },
    }
}

fn is_dont_care(object: &KittiObject) -> bool {
    object.class == ObjectClass::DontCare
}

/// Tracks, clusters and fits the objects of one sequence, and derives its pseudo labels.
///
/// No 3D field of the input labels is read. DontCare regions are passed through as 2D-only lines.
///
/// # Errors
/// [`PipelineError::Invalid`] when `frames` and the reconstruction disagree on the number of frames.
pub fn pseudo_label(
    name: &str,
    reconstruction: &Reconstruction,
    frames: &[FrameLabels],
    config: &PseudoConfig,
) -> Result<PseudoLabels, PipelineError> {
    if frames.len() != reconstruction.frames.len() {
        return Err(PipelineError::Invalid {
            path: PathBuf::from(name),
            reason: format!(
                "{} labelled frames but the reconstruction has {} frames",
                frames.len(),
                reconstruction.frames.len()
            ),
        });
    }
    let boxes_per_frame: Vec<Vec<LabelledBox>> = frames
        .iter()
        .map(|f| {
            f.labels
                .iter()
                .map(|l| LabelledBox {
                    bbox: l.object.bbox,
                    class: l.object.class.as_str().to_string(),
                    track_id: (l.track_id >= 0).then_some(l.track_id),
                })
                .collect()
        })
        .collect();
    // A class with boxes but no size prior keeps 2D-only labels; say so once per class (a typo such as `Kar` is a
    // class name too).
    let mut unlisted: std::collections::BTreeMap<&str, usize> = std::collections::BTreeMap::new();
    for b in boxes_per_frame.iter().flatten() {
        if b.class != ObjectClass::DontCare.as_str() && !config.boxfit.priors.contains_key(&b.class) {
            *unlisted.entry(b.class.as_str()).or_default() += 1;
        }
    }
    for (class, count) in unlisted {
        tracing::warn!(
            "sequence {name}: {count} boxes of class {class:?} have no size prior in [pseudo.boxfit.priors]; they \
             keep 2D-only labels"
        );
    }
    let tracks: Vec<_> = link_tracks(&boxes_per_frame, reconstruction, &config.track2d)
        .into_iter()
        .filter(|t| t.class != ObjectClass::DontCare.as_str())
        .enumerate()
        .map(|(id, mut t)| {
            t.id = id;
            t
        })
        .collect();
    let objects = double_cluster(
        reconstruction,
        &boxes_per_frame,
        &tracks,
        &config.cluster,
        &config.boxfit.priors,
    );
    let fits = fit_objects(reconstruction, &objects, &boxes_per_frame, &config.boxfit);
    let contact_results: Vec<Option<Result<ContactFit, ContactRejection>>> = objects
        .iter()
        .zip(&fits)
        .map(|(object, fit)| {
            let prior = config.boxfit.prior(&object.class)?;
            let complete = fit.as_ref().is_some_and(|f| f.complete);
            let wanted = config.contact.enabled && (!complete || config.contact.challenge_complete);
            wanted.then(|| {
                let observations: Vec<ContactObservation> = object
                    .boxes
                    .iter()
                    .filter_map(|b| {
                        let frame = frames.get(b.frame)?;
                        let label = &frame.labels.get(b.box_index)?.object;
                        let others = frame
                            .labels
                            .iter()
                            .enumerate()
                            .filter(|(k, _)| *k != b.box_index)
                            .map(|(_, l)| &l.object.bbox);
                        Some(contact_observation(
                            b.frame,
                            label,
                            others,
                            config.contact.visible_flag_clears_edges,
                        ))
                    })
                    .collect();
                let points: Vec<nalgebra::Point3<f64>> = object
                    .points
                    .iter()
                    .map(|&p| reconstruction.points[p].position_in_world)
                    .collect();
                fit_track(
                    reconstruction,
                    &observations,
                    &points,
                    prior,
                    &config.boxfit.agreement,
                    &config.contact,
                )
            })
        })
        .collect();

    let mut records = Vec::with_capacity(objects.len());
    let mut owner: HashMap<BoxRef, usize> = HashMap::new();
    for ((object, fit), contact) in objects.iter().zip(&fits).zip(&contact_results) {
        for b in &object.boxes {
            owner.insert(*b, object.id);
        }
        let label_track_ids: Vec<i64> = object
            .tracks
            .iter()
            .filter_map(|&t| tracks[t].label_track_id)
            .collect();
        let provenance = match (object.outcome, fit) {
            (ClusterOutcome::Moving, _) => Provenance::Moving,
            (ClusterOutcome::Implausible { .. }, _) => Provenance::Rejected,
            (_, Some(f)) if f.complete => Provenance::Complete,
            (_, Some(_)) => Provenance::Incomplete,
            (_, None) => Provenance::TwoDOnly,
        };
        records.push(ObjectProvenance {
            track_id: label_track_ids.iter().copied().min().unwrap_or(object.id as i64),
            class: object.class.clone(),
            label_track_ids,
            provenance,
            outcome: object.outcome,
            boxes: object.boxes.len(),
            point_count: object.points.len(),
            dynamic_fraction: object.dynamic_fraction,
            view_span_deg: fit.map(|f| f.view_span.to_degrees()),
            yaw_modulo_pi: fit.map(|f| f.yaw_modulo_pi),
            observed: fit.map(|f| f.observed),
            box_in_world: fit.map(|f| f.box_in_world),
            contact: contact.as_ref().map(ContactVerdict::of),
        });
    }

    let mut labels = Vec::new();
    for (i, frame) in frames.iter().enumerate() {
        // The world is a y-down camera-style frame, so the camera-from-world pose maps boxes between "cameras".
        let camera_from_world: Option<CameraFromCamera> =
            reconstruction.camera_from_world(i).map(|p| p.relabel());
        for (j, label) in frame.labels.iter().enumerate() {
            let input = &label.object;
            let mut object = KittiObject::new_2d(input.class.clone(), input.bbox);
            object.truncated = input.truncated;
            object.occluded = input.occluded;
            let mut track_id = label.track_id;
            if !is_dont_care(input)
                && let Some(&o) = owner.get(&BoxRef {
                    frame: i,
                    box_index: j,
                })
            {
                let record = &records[o];
                track_id = record.track_id;
                let write_3d = match record.provenance {
                    Provenance::Complete => true,
                    Provenance::Incomplete => config.incomplete == IncompletePolicy::FittedBox,
                    _ => false,
                };
                if let (true, Some(world_box), Some(pose)) =
                    (write_3d, record.box_in_world, camera_from_world)
                {
                    let box_in_camera = world_box.transformed(&pose);
                    object = KittiObject {
                        truncated: input.truncated,
                        occluded: input.occluded,
                        ..KittiObject::new_3d(input.class.clone(), input.bbox, &box_in_camera)
                    };
                }
            }
            labels.push(TrackedObject {
                frame: frame.frame,
                track_id,
                object,
            });
        }
    }
    let mut counts = [0usize; 5];
    for r in &records {
        counts[r.provenance as usize] += 1;
    }
    let provenance = SequenceProvenance {
        sequence: name.to_string(),
        labels: labels.len(),
        labels_3d: labels.iter().filter(|l| l.object.has_3d()).count(),
        counts,
        objects: records,
    };
    let contacts = contact_results
        .into_iter()
        .map(|c| c.and_then(Result::ok))
        .collect();
    Ok(PseudoLabels {
        labels,
        provenance,
        objects,
        fits,
        contacts,
    })
}

/// The files one sequence's pseudo labels were written to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PseudoOutputs {
    /// `label_02/NAME.txt` (KITTI tracking format).
    pub labels: PathBuf,
    /// `provenance/NAME.json`.
    pub provenance: PathBuf,
    /// `bev/NAME.png`.
    pub bev: PathBuf,
}

/// Writes the pseudo labels, the provenance and the bird's-eye view of one sequence under `out_dir`.
///
/// `ground_truth` (label lines with 3D fields, e.g. the dataset's own) is drawn in the picture only.
///
/// # Errors
/// Writing errors; [`PipelineError::Picture`] when the picture cannot be drawn.
pub fn write_pseudo_labels(
    out_dir: &Path,
    reconstruction: &Reconstruction,
    result: &PseudoLabels,
    ground_truth: Option<&[FrameLabels]>,
) -> Result<PseudoOutputs, PipelineError> {
    let name = &result.provenance.sequence;
    let outputs = PseudoOutputs {
        labels: crate::labels::label_file(out_dir, name),
        provenance: crate::labels::provenance_file(out_dir, name),
        bev: out_dir.join("bev").join(format!("{name}.png")),
    };
    for path in [&outputs.labels, &outputs.provenance, &outputs.bev] {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| PipelineError::Invalid {
                path: parent.to_path_buf(),
                reason: format!("cannot create folder: {e}"),
            })?;
        }
    }
    write_tracking_labels(&outputs.labels, &result.labels)?;
    write_json_atomic(&outputs.provenance, &result.provenance)?;
    let image = draw_bev(&outputs.bev, reconstruction, result, ground_truth.unwrap_or(&[]))?;
    write_png_atomic(&outputs.bev, &image)?;
    Ok(outputs)
}

/// The [`FrameLabels`] of a loaded sequence, one per frame in its frame order.
pub fn frame_labels(sequence: &Sequence) -> Vec<FrameLabels> {
    sequence
        .frames
        .iter()
        .map(|f| FrameLabels {
            frame: f.index,
            labels: sequence.labels_in_frame(f.index).into_iter().cloned().collect(),
        })
        .collect()
}

/// Pseudo-labels one loaded sequence with its reconstruction and writes the outputs under `out_dir`; the
/// sequence's own 3D labels, when it has them, appear in the picture only.
///
/// # Errors
/// As [`pseudo_label`] and [`write_pseudo_labels`].
pub fn pseudo_label_sequence(
    reconstruction: &Reconstruction,
    sequence: &Sequence,
    config: &PseudoConfig,
    out_dir: &Path,
) -> Result<(PseudoLabels, PseudoOutputs), PipelineError> {
    let frames = frame_labels(sequence);
    let result = pseudo_label(&sequence.name, reconstruction, &frames, config)?;
    let outputs = write_pseudo_labels(out_dir, reconstruction, &result, Some(&frames))?;
    Ok((result, outputs))
}
