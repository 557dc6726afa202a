//! The label funnel: for every hidden ground-truth object within [`FUNNEL_MAX_DEPTH_M`] of a pseudo-labelled
//! video, of every class that gets 3D labels (a size prior in `[pseudo.boxfit.priors]`), the step where it was
//! lost, or the source of the label it got and whether that label is right (BEV IoU ≥ [`FUNNEL_BEV_IOU`]).
//!
//! Counted per 2D box (one object in one frame), per class, separately for static and moving objects (`meta/`
//! motion flags; objects without a flag are left out). It needs a dataset with 3D ground truth, i.e. the synthetic one; the 3D fields
//! are read here for scoring only, after every label has been written, and reach no label. Written as
//! `RUN/gba/funnel.json` and printed by the stage.

use std::collections::{BTreeMap, HashMap};

use ba2det_data::kitti::SequenceMeta;
use ba2det_geom::cluster::ClusterOutcome;
use ba2det_geom::contact::ContactRejection;
use ba2det_geom::iou::bev_iou;
use ba2det_geom::track2d::BoxRef;
use ba2det_pipeline::pseudo::{ObjectProvenance, Provenance, PseudoLabels};
use serde::{Deserialize, Serialize};

use super::LabelledSequence;

/// Ground-truth objects farther than this (depth) are not counted, metres.
pub const FUNNEL_MAX_DEPTH_M: f64 = 50.0;
/// A label is right when its BEV IoU with the object reaches this.
pub const FUNNEL_BEV_IOU: f64 = 0.5;

/// The funnel of one class in one motion state: ground-truth boxes, and how many ended at each step.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FunnelCounts {
    /// Ground-truth boxes counted.
    pub gt: usize,
    /// Boxes that got a right 3D label.
    pub right: usize,
    /// Boxes by where they ended: `"right: SOURCE"`, `"wrong: SOURCE"` (a 3D label below the BEV IoU) or
    /// `"lost: STEP"`.
    pub steps: BTreeMap<String, usize>,
}

impl FunnelCounts {
    fn add(&mut self, step: String, right: bool) {
        self.gt += 1;
        self.right += usize::from(right);
        *self.steps.entry(step).or_default() += 1;
    }

    /// Share of the ground-truth boxes with a right label.
    pub fn recall(&self) -> f64 {
        if self.gt == 0 {
            0.0
        } else {
            self.right as f64 / self.gt as f64
        }
    }
}

impl std::ops::AddAssign<&FunnelCounts> for FunnelCounts {
    fn add_assign(&mut self, o: &FunnelCounts) {
        self.gt += o.gt;
        self.right += o.right;
        for (k, v) in &o.steps {
            *self.steps.entry(k.clone()).or_default() += v;
        }
    }
}

/// The funnel of one class's static and moving objects.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Funnel {
    /// Static objects (`static_cars` in files written before the funnel counted other classes).
    #[serde(alias = "static_cars")]
    pub static_objects: FunnelCounts,
    /// Moving objects.
    #[serde(alias = "moving_cars")]
    pub moving_objects: FunnelCounts,
}

impl std::ops::AddAssign<&Funnel> for Funnel {
    fn add_assign(&mut self, o: &Funnel) {
        self.static_objects += &o.static_objects;
        self.moving_objects += &o.moving_objects;
    }
}

/// The funnels of a video or of a run, by class name.
pub type ClassFunnels = BTreeMap<String, Funnel>;

/// `RUN/gba/funnel.json`: per class, in total and per sequence.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FunnelReport {
    /// All sequences together, by class.
    pub total: ClassFunnels,
    /// By sequence, then class.
    pub sequences: BTreeMap<String, ClassFunnels>,
}

impl FunnelReport {
    /// Adds the funnels of sequence `name`.
    pub fn add(&mut self, name: &str, funnels: ClassFunnels) {
        for (class, f) in &funnels {
            *self.total.entry(class.clone()).or_default() += f;
        }
        self.sequences.insert(name.to_string(), funnels);
    }

    /// The funnel of `class` over all sequences (empty when it had no ground truth).
    pub fn of(&self, class: &str) -> Funnel {
        self.total.get(class).cloned().unwrap_or_default()
    }
}

impl std::fmt::Display for FunnelReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows = self.total.iter().flat_map(|(class, funnel)| {
            [
                (class, "static", &funnel.static_objects),
                (class, "moving", &funnel.moving_objects),
            ]
        });
        for (class, name, counts) in rows {
            if counts.gt == 0 {
                continue;
            }
            writeln!(
                f,
                "  funnel, {name} {class} ≤ {FUNNEL_MAX_DEPTH_M:.0} m: {} boxes, {} right at BEV IoU \
                 {FUNNEL_BEV_IOU} ({:.1} %)",
                counts.gt,
                counts.right,
                100.0 * counts.recall()
            )?;
            let mut steps: Vec<(&String, &usize)> = counts.steps.iter().collect();
            steps.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
            for (step, n) in steps {
                writeln!(
                    f,
                    "    {:>6} {:>5.1} %  {step}",
                    n,
                    100.0 * *n as f64 / counts.gt.max(1) as f64
                )?;
            }
        }
        Ok(())
    }
}

fn source(p: Provenance) -> &'static str {
    match p {
        Provenance::Complete => "complete box fit",
        Provenance::Incomplete => "incomplete box fit",
        Provenance::Learned => "G_θ",
        Provenance::Contact => "ground-contact candidate",
        Provenance::Tracked => "ground-contact trajectory",
        Provenance::GroundTruth => "ground truth",
        Provenance::TwoDOnly | Provenance::Moving | Provenance::Rejected => "2D-only verdict",
    }
}

/// Where an object without a 3D label was lost: the box-fit verdict, then what the ground-contact candidate said.
fn lost_step(record: &ObjectProvenance, chosen_elsewhere: bool) -> String {
    let verdict = match (record.provenance, record.outcome) {
        (Provenance::Moving, _) => "dynamic points",
        (Provenance::Rejected, _) => "implausible cluster",
        (Provenance::Incomplete, _) => "incomplete, not completed",
        (_, ClusterOutcome::TooFewPoints) => "too few points",
        (_, ClusterOutcome::Object) => "no box fitted",
        _ => "2D-only",
    };
    let contact = match record.contact {
        None => "no candidate tried".to_string(),
        Some(v) => match v.rejection {
            None if chosen_elsewhere => "candidate not chosen".to_string(),
            None => "candidate not written".to_string(),
            Some(ContactRejection::NoGroundPlane) => "no road plane".to_string(),
            Some(ContactRejection::TooFewBoxes) => "too few usable boxes".to_string(),
            Some(ContactRejection::TooFewClearBoxes) => "too few unoccluded boxes".to_string(),
            Some(ContactRejection::TooFar) => "too far".to_string(),
            Some(ContactRejection::Implausible) => "implausible trajectory".to_string(),
            Some(ContactRejection::AtFootprintBound) => "at the size bounds".to_string(),
            Some(ContactRejection::Disagrees { moving_agreement, .. }) => {
                if moving_agreement.is_some() {
                    "neither model agrees".to_string()
                } else {
                    "static model disagrees".to_string()
                }
            }
        },
    };
    format!("lost: {verdict}; candidate: {contact}")
}

/// The funnels of one sequence for each of `classes` (by name): `result` is its final label set (the stage's
/// `RUN/pseudo` lines for it). `None` when the sequence has no 3D ground truth or no motion flags.
pub fn sequence_funnel<'a>(
    sequence: &LabelledSequence,
    result: &PseudoLabels,
    meta: Option<&SequenceMeta>,
    classes: impl IntoIterator<Item = &'a str>,
) -> Option<ClassFunnels> {
    let meta = meta?;
    let mut owner: HashMap<BoxRef, usize> = HashMap::new();
    for (o, object) in result.objects.iter().enumerate() {
        for b in &object.boxes {
            owner.insert(*b, o);
        }
    }
    let mut funnels: ClassFunnels = classes
        .into_iter()
        .map(|c| (c.to_string(), Funnel::default()))
        .collect();
    let mut any = false;
    let mut line = 0usize;
    for (i, frame) in sequence.frames.iter().enumerate() {
        for (j, input) in frame.labels.iter().enumerate() {
            let written = result.labels.get(line);
            line += 1;
            let Some(gt) = input.object.box3d() else {
                continue;
            };
            any = true;
            let Some(funnel) = funnels.get_mut(input.object.class.as_str()) else {
                continue;
            };
            if gt.center().z > FUNNEL_MAX_DEPTH_M {
                continue;
            }
            let counts = match meta.is_moving(input.track_id) {
                Some(true) => &mut funnel.moving_objects,
                Some(false) => &mut funnel.static_objects,
                None => continue,
            };
            let Some(&o) = owner.get(&BoxRef {
                frame: i,
                box_index: j,
            }) else {
                counts.add("lost: no 2D track".into(), false);
                continue;
            };
            if sequence.reconstruction.camera_from_world(i).is_none() {
                counts.add("lost: frame not registered".into(), false);
                continue;
            }
            let record = &result.provenance.objects[o];
            match written.and_then(|l| l.object.box3d()) {
                Some(label) => {
                    let right = bev_iou(&label, &gt) >= FUNNEL_BEV_IOU;
                    let verdict = if right { "right" } else { "wrong" };
                    counts.add(format!("{verdict}: {}", source(record.provenance)), right);
                }
                None => {
                    let before = &sequence.result.provenance.objects[o];
                    let chosen_elsewhere = record.provenance != before.provenance;
                    counts.add(lost_step(before, chosen_elsewhere), false);
                }
            }
        }
    }
    any.then_some(funnels)
}
