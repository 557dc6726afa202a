//! The completion step of the `gba` stage: G_θ asked for the incomplete objects of a sequence, and the box
//! written for each chosen with its 2D boxes as the judge.

use ba2det_geom::Box2d;
use ba2det_pipeline::pseudo::Provenance;
use burn::prelude::Device;

use super::GbaConfig;
use super::evidence::ObjectEvidence;
use super::learner::{ClassLearner, CompletionSource, LearnedBox, predict_boxes};
use super::sequence::LabelledSequence;
use crate::TrainError;

/// Whether `class`'s G_θ should complete object `record`: an incomplete fit, or a plausible static cluster with
/// enough points that got no box, of that class.
fn wants_completion(
    record: &ba2det_pipeline::pseudo::ObjectProvenance,
    class: &str,
    config: &GbaConfig,
) -> bool {
    record.class == class
        && record.point_count >= config.min_points
        && match record.provenance {
            Provenance::Incomplete => true,
            Provenance::TwoDOnly => record.outcome == ba2det_geom::cluster::ClusterOutcome::Object,
            _ => false,
        }
}

/// Completes the incomplete objects of `learner`'s class in one sequence with its G_θ: the boxes per object
/// index (`None`: not asked, of another class or not confident), and how many were asked.
///
/// # Errors
/// [`TrainError::Model`] for batching or readback failures.
pub fn complete_sequence(
    sequence: &LabelledSequence,
    learner: &ClassLearner,
    config: &GbaConfig,
    boxfit: &ba2det_geom::boxfit::BoxFitConfig,
    device: &Device,
) -> Result<(Vec<Option<LearnedBox>>, usize), TrainError> {
    let records = &sequence.result.provenance.objects;
    let mut out = vec![None; records.len()];
    let Some(prior) = boxfit.prior(&learner.class) else {
        return Ok((out, 0));
    };
    let boxes = sequence.boxes();
    let asked: Vec<(usize, ObjectEvidence)> = records
        .iter()
        .enumerate()
        .filter(|(_, r)| wants_completion(r, &learner.class, config))
        .filter_map(|(i, _)| sequence.evidence(i, &boxes).map(|e| (i, e)))
        .collect();
    let ground = sequence.reconstruction.ground_plane;
    let inputs: Vec<(&ObjectEvidence, Option<&ba2det_geom::Plane>)> =
        asked.iter().map(|(_, e)| (e, ground.as_ref())).collect();
    let predicted = predict_boxes(
        &learner.model,
        &learner.config,
        &inputs,
        &sequence.reconstruction.camera,
        prior,
        boxfit,
        config.seed,
        device,
    )?;
    for ((i, _), p) in asked.iter().zip(predicted) {
        out[*i] = choose_box(sequence, *i, p, boxfit, config);
    }
    Ok((out, asked.len()))
}

/// The box written for object `index`, chosen with the 2D boxes as the judge.
///
/// Candidates: G_θ's box when its confidence reaches [`GbaConfig::min_confidence`] (its side faces refined
/// against the 2D boxes, as box fitting does, when [`GbaConfig::refine_learned`] and the object was seen over
/// the refinement's view span), and, with [`GbaConfig::select_by_agreement`], the object's own fitted box when
/// box fitting gave one. The candidate agreeing best with the object's 2D boxes (trimmed mean 2D IoU of its
/// projections, [`ba2det_geom::boxfit::box_agreement`]) wins when it reaches [`GbaConfig::min_agreement`].
/// Objects with too few untruncated frames to score keep G_θ's box on its confidence alone; with
/// `min_agreement` 0 G_θ's confident box is taken as it is.
pub(super) fn choose_box(
    sequence: &LabelledSequence,
    index: usize,
    learned: Option<LearnedBox>,
    boxfit: &ba2det_geom::boxfit::BoxFitConfig,
    config: &GbaConfig,
) -> Option<LearnedBox> {
    let confident = learned.filter(|l| l.confidence >= config.min_confidence);
    if config.min_agreement <= 0.0 {
        return confident;
    }
    let object = sequence.result.objects.get(index)?;
    let record = sequence.result.provenance.objects.get(index)?;
    let annotated = annotated_boxes(sequence, object);
    let reconstruction = &sequence.reconstruction;
    let agreement = |b: &ba2det_geom::Box3d| {
        ba2det_geom::boxfit::box_agreement(b, reconstruction, annotated.iter().copied(), &boxfit.agreement)
            .trimmed_mean_iou
    };
    let mut candidates: Vec<(LearnedBox, Option<f64>)> = Vec::new();
    if let Some(mut l) = confident {
        if config.refine_learned
            && let Some(prior) = boxfit.prior(&record.class)
        {
            let points: Vec<nalgebra::Point3<f64>> = object
                .points
                .iter()
                .map(|&p| reconstruction.points[p].position_in_world)
                .collect();
            let span = record.view_span_deg.unwrap_or(0.0).to_radians();
            l.box_in_world = ba2det_geom::boxfit::refine_with_prior(
                &l.box_in_world,
                span,
                reconstruction,
                &annotated,
                &points,
                prior,
                boxfit,
            );
        }
        let a = agreement(&l.box_in_world);
        l.agreement = a;
        candidates.push((l, a));
    }
    if config.select_by_agreement
        && record.provenance == Provenance::Incomplete
        && let Some(fitted) = record.box_in_world
    {
        let a = agreement(&fitted);
        if a.is_some() {
            candidates.push((
                LearnedBox {
                    box_in_world: fitted,
                    confidence: confident.map_or(0.0, |l| l.confidence),
                    agreement: a,
                    source: CompletionSource::BoxFit,
                },
                a,
            ));
        }
    }
    let best = candidates
        .iter()
        .filter(|(_, a)| a.is_some())
        .max_by(|x, y| x.1.unwrap_or(0.0).total_cmp(&y.1.unwrap_or(0.0)));
    match best {
        Some((l, Some(a))) => (*a >= config.min_agreement).then_some(*l),
        // Nothing could be scored: G_θ's confident box stands on its confidence.
        _ => candidates.first().map(|(l, _)| *l),
    }
}

/// `learned` (indexed like the clustering's objects) with the static ground-contact candidates of `sequence` in
/// place: a candidate fills an object nothing else completed, and replaces a completion that agrees less well
/// with the 2D boxes. A complete box fit keeps its box unless its candidate (with `[pseudo.contact]
/// challenge_complete`) agrees with the object's 2D boxes by at least `complete_margin` more, both scored alike
/// (trimmed mean 2D IoU of the projections, [`ba2det_geom::boxfit::box_agreement`]).
pub fn with_contacts(
    sequence: &LabelledSequence,
    mut learned: Vec<Option<LearnedBox>>,
    pseudo: &ba2det_pipeline::pseudo::PseudoConfig,
) -> Vec<Option<LearnedBox>> {
    let records = &sequence.result.provenance.objects;
    for (i, contact) in sequence.result.contacts.iter().enumerate() {
        let (Some(c), Some(record)) = (contact, records.get(i)) else {
            continue;
        };
        if c.motion != ba2det_geom::contact::ContactMotion::Static {
            continue;
        }
        let Some(&(_, box_in_world)) = c.boxes_in_world.first() else {
            continue;
        };
        let candidate = LearnedBox {
            box_in_world,
            confidence: 0.0,
            agreement: Some(c.agreement),
            source: CompletionSource::Contact,
        };
        if record.provenance == Provenance::Complete {
            if pseudo.contact.challenge_complete
                && let Some(fitted) = record.box_in_world
                && let (Some(a_fit), Some(a_candidate)) = (
                    agreement_with_boxes(sequence, i, &fitted, pseudo),
                    agreement_with_boxes(sequence, i, &box_in_world, pseudo),
                )
                && a_candidate >= a_fit + pseudo.contact.complete_margin
                && a_candidate > a_fit
                && let Some(slot) = learned.get_mut(i)
            {
                *slot = Some(candidate);
            }
            continue;
        }
        match learned.get_mut(i) {
            Some(slot @ None) => *slot = Some(candidate),
            Some(Some(l)) if l.agreement.is_none_or(|a| a < c.agreement) => *l = candidate,
            _ => {}
        }
    }
    learned
}

/// The trimmed mean 2D IoU of `b`'s projections with the 2D boxes of object `index` (`None`: too few
/// untruncated frames to score).
fn agreement_with_boxes(
    sequence: &LabelledSequence,
    index: usize,
    b: &ba2det_geom::Box3d,
    pseudo: &ba2det_pipeline::pseudo::PseudoConfig,
) -> Option<f64> {
    let object = sequence.result.objects.get(index)?;
    let annotated = annotated_boxes(sequence, object);
    ba2det_geom::boxfit::box_agreement(b, &sequence.reconstruction, annotated, &pseudo.boxfit.agreement)
        .trimmed_mean_iou
}

/// The annotated 2D boxes of a clustered object, with their frames.
fn annotated_boxes(
    sequence: &LabelledSequence,
    object: &ba2det_geom::cluster::ObjectCluster,
) -> Vec<(usize, Box2d)> {
    object
        .boxes
        .iter()
        .filter_map(|b| {
            let label = sequence.frames.get(b.frame)?.labels.get(b.box_index)?;
            Some((b.frame, label.object.bbox))
        })
        .collect()
}
