//! 2D gating of 3D boxes onto the given 2D labels, and merging refined labels into a base label set.

use std::collections::{BTreeSet, HashMap};

use ba2det_data::kitti::dataset::Sequence;
use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::{Box2d, Box3d};
use serde::{Deserialize, Serialize};

use super::refine::RefinedSequence;

/// A 3D box offered to the 2D labels of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GateCandidate {
    /// Its class; only labels of the same class can take it.
    pub class: ObjectClass,
    /// The detector's 2D box.
    pub bbox: Box2d,
    /// The 3D box projected into the image (clipped), when it is in view.
    pub projected: Option<Box2d>,
    /// The box in the frame's camera frame.
    pub box_in_camera: Box3d,
    /// Whether its heading is known only modulo π.
    pub modulo_pi: bool,
}

impl GateCandidate {
    /// Overlap with a label's 2D box: the larger IoU of the detected and the projected 2D box, edge errors up to
    /// `edge_tolerance_px` forgiven ([`Box2d::iou_with_tolerance`]; 0: the plain IoU).
    pub fn iou(&self, label: &Box2d, edge_tolerance_px: f64) -> f64 {
        let projected = self
            .projected
            .map_or(0.0, |p| p.iou_with_tolerance(label, edge_tolerance_px));
        self.bbox
            .iou_with_tolerance(label, edge_tolerance_px)
            .max(projected)
    }
}

/// Gives every 2D label line of `sequence` the 3D box of the best-overlapping candidate of its frame (IoU ≥
/// `gate_iou` with edge errors up to `edge_tolerance_px` forgiven, same class, one-to-one per frame, greedily by
/// decreasing IoU). `candidates[i]` belong to `sequence.frames[i]`.
///
/// Every output line keeps the label's class, 2D box, truncation, occlusion and track id; unmatched labels and
/// DontCare regions are 2D-only (KITTI's unknown 3D fields). No 3D field of the given labels is read. Returns the
/// lines in the order of `sequence.labels` and the label track ids that took a box with a heading known only
/// modulo π.
pub fn gate_labels(
    sequence: &Sequence,
    candidates: &[Vec<GateCandidate>],
    gate_iou: f64,
    edge_tolerance_px: f64,
) -> (Vec<TrackedObject>, BTreeSet<i64>) {
    let position: HashMap<u32, usize> = sequence
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| (f.index, i))
        .collect();
    let mut by_frame: HashMap<u32, Vec<usize>> = HashMap::new();
    for (i, l) in sequence.labels.iter().enumerate() {
        if l.object.class != ObjectClass::DontCare {
            by_frame.entry(l.frame).or_default().push(i);
        }
    }
    let mut assigned: HashMap<usize, &GateCandidate> = HashMap::new();
    for (frame, lines) in &by_frame {
        let Some(frame_candidates) = position.get(frame).and_then(|&p| candidates.get(p)) else {
            continue;
        };
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for &line in lines {
            let label = &sequence.labels[line].object;
            for (c, candidate) in frame_candidates.iter().enumerate() {
                if candidate.class != label.class {
                    continue;
                }
                let iou = candidate.iou(&label.bbox, edge_tolerance_px);
                if iou >= gate_iou {
                    pairs.push((iou, line, c));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut used = vec![false; frame_candidates.len()];
        for (_, line, c) in pairs {
            if used[c] || assigned.contains_key(&line) {
                continue;
            }
            used[c] = true;
            assigned.insert(line, &frame_candidates[c]);
        }
    }
    let mut modulo_pi = BTreeSet::new();
    let labels = sequence
        .labels
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let input = &l.object;
            let mut object = match assigned.get(&i) {
                Some(candidate) => {
                    if candidate.modulo_pi {
                        modulo_pi.insert(l.track_id);
                    }
                    KittiObject::new_3d(input.class.clone(), input.bbox, &candidate.box_in_camera)
                }
                None => KittiObject::new_2d(input.class.clone(), input.bbox),
            };
            object.truncated = input.truncated;
            object.occluded = input.occluded;
            TrackedObject {
                frame: l.frame,
                track_id: l.track_id,
                object,
            }
        })
        .collect();
    (labels, modulo_pi)
}

/// How [`merge_labels`] combines a base label set with refined labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergePolicy {
    /// Only base lines without a 3D box take the refined box (the `lba` stage: adds the moving objects the
    /// global reconstruction left 2D-only).
    FillMissing,
    /// A refined 3D box replaces the base box wherever the refined line has one (self-retraining).
    Replace,
}

/// Merges refined labels into base labels of the same sequence.
///
/// Lines are matched by `(frame, track id, class)` (first unused match, so duplicated keys pair up in order); base
/// lines decide which lines exist, refined lines without a base line are ignored, DontCare lines are kept from the
/// base. A track id is in the returned modulo-π set when a kept base 3D line of it was modulo π or a taken refined
/// line of it was.
pub fn merge_labels(
    base: &[TrackedObject],
    base_modulo_pi: &BTreeSet<i64>,
    refined: &RefinedSequence,
    policy: MergePolicy,
) -> (Vec<TrackedObject>, BTreeSet<i64>) {
    let mut pool: HashMap<(u32, i64, ObjectClass), Vec<usize>> = HashMap::new();
    for (i, l) in refined.labels.iter().enumerate().rev() {
        pool.entry((l.frame, l.track_id, l.object.class.clone()))
            .or_default()
            .push(i);
    }
    let mut modulo_pi = BTreeSet::new();
    let merged = base
        .iter()
        .map(|b| {
            if b.object.class == ObjectClass::DontCare {
                return b.clone();
            }
            let other = pool
                .get_mut(&(b.frame, b.track_id, b.object.class.clone()))
                .and_then(Vec::pop)
                .map(|i| &refined.labels[i]);
            let take = other.is_some_and(|r| {
                r.object.has_3d()
                    && match policy {
                        MergePolicy::FillMissing => !b.object.has_3d(),
                        MergePolicy::Replace => true,
                    }
            });
            match other {
                Some(r) if take => {
                    if refined.modulo_pi_tracks.contains(&r.track_id) {
                        modulo_pi.insert(b.track_id);
                    }
                    let mut object = KittiObject {
                        truncated: b.object.truncated,
                        occluded: b.object.occluded,
                        score: b.object.score,
                        ..r.object.clone()
                    };
                    object.bbox = b.object.bbox;
                    TrackedObject {
                        frame: b.frame,
                        track_id: b.track_id,
                        object,
                    }
                }
                _ => {
                    if b.object.has_3d() && base_modulo_pi.contains(&b.track_id) {
                        modulo_pi.insert(b.track_id);
                    }
                    b.clone()
                }
            }
        })
        .collect();
    (merged, modulo_pi)
}
