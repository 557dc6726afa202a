//! Tests of the gba stage: the learner on synthetic reconstructions, and the stage end to end on a tiny
//! rendered dataset.

use ba2det_data::kitti::TrackedObject;
use ba2det_geom::cluster::synthetic::{SceneConfig, SyntheticScene};
use ba2det_geom::iou::bev_iou;
use ba2det_pipeline::pseudo::PseudoConfig;

use super::*;
use crate::stages::gba::completion::choose_box;
use crate::stages::gba::learner::{LearnedBox, train_learner};
use ba2det_pipeline::pseudo::Provenance;

/// A synthetic reconstruction (ground truth known) pseudo-labelled by the stage's clustering.
pub(crate) fn synthetic_sequence(seed: u64, pseudo: &PseudoConfig) -> (SyntheticScene, LabelledSequence) {
    let scene = SyntheticScene::generate(&SceneConfig {
        seed,
        ..SceneConfig::default()
    })
    .unwrap();
    let name = format!("{seed:04}");
    let sequence = LabelledSequence::from_boxes(
        &name,
        scene.reconstruction.clone(),
        &scene.boxes_per_frame,
        pseudo,
    )
    .unwrap();
    (scene, sequence)
}

fn small_config() -> GbaConfig {
    GbaConfig {
        epochs: 25,
        samples_per_object: 8,
        ..GbaConfig::default()
    }
}

#[test]
fn the_learner_completes_held_out_synthetic_objects_at_least_as_well_as_the_fit_and_knows_when_it_is_right() {
    let pseudo = PseudoConfig::default();
    let config = small_config();
    let prior = *pseudo.boxfit.prior("Car").unwrap();
    let train: Vec<LabelledSequence> = [31, 32]
        .iter()
        .map(|&s| synthetic_sequence(s, &pseudo).1)
        .collect();
    let objects = complete_objects(&train, "Car");
    assert!(
        objects.len() >= 10,
        "only {} complete objects to train on",
        objects.len()
    );
    let device = Device::default();
    let (model, model_config, report) =
        train_learner(&objects, &config, &prior, &pseudo.boxfit, &device, false).unwrap();
    let learner = super::ClassLearner {
        class: "Car".into(),
        model,
        config: model_config,
    };
    assert!(
        report.last_epoch_loss[0] < 0.7 * report.first_epoch_loss[0],
        "loss {:?} → {:?}",
        report.first_epoch_loss,
        report.last_epoch_loss
    );

    // Held-out scene: how many incomplete static cars each method gets right at BEV IoU 0.5.
    let (scene, held_out) = synthetic_sequence(33, &pseudo);
    let all = GbaConfig {
        min_confidence: 0.0,
        min_agreement: 0.0,
        ..config.clone()
    };
    let (learned, asked) = complete_sequence(&held_out, &learner, &all, &pseudo.boxfit, &device).unwrap();
    let truth: Vec<ba2det_geom::Box3d> = scene
        .objects
        .iter()
        .filter(|o| !o.moving)
        .map(|o| o.boxes_in_world[0])
        .collect();
    let hit = |b: &ba2det_geom::Box3d| truth.iter().any(|t| bev_iou(b, t) >= 0.5);
    let (mut fit_right, mut learned_right, mut confident, mut confident_right) = (0, 0, 0, 0);
    for (record, l) in held_out.result.provenance.objects.iter().zip(&learned) {
        let Some(l) = l else { continue };
        fit_right += usize::from(record.box_in_world.as_ref().is_some_and(hit));
        learned_right += usize::from(hit(&l.box_in_world));
        if l.confidence >= config.min_confidence {
            confident += 1;
            confident_right += usize::from(hit(&l.box_in_world));
        }
    }
    println!(
        "asked {asked}: box fit right {fit_right}, G_θ right {learned_right}, confident {confident} \
         ({confident_right} right); {report:?}"
    );
    assert!(
        asked >= 5,
        "only {asked} incomplete objects in the held-out scene"
    );
    assert!(
        learned_right >= fit_right,
        "G_θ right on {learned_right} of {asked}, box fit on {fit_right}"
    );
    assert!(
        confident >= asked / 2 && confident_right as f64 >= 0.8 * confident as f64,
        "{confident} of {asked} confident, {confident_right} of them right"
    );
}

#[test]
fn with_learned_boxes_puts_the_g_theta_box_in_every_line_of_the_object() {
    let pseudo = PseudoConfig::default();
    let (_, sequence) = synthetic_sequence(34, &pseudo);
    let records = &sequence.result.provenance.objects;
    let target = records
        .iter()
        .position(|r| r.provenance == Provenance::Incomplete)
        .expect("an incomplete object");
    let mut learned = vec![None; records.len()];
    let fake = ba2det_geom::Box3d::new(
        nalgebra::Point3::new(3.0, 1.65, 12.0),
        ba2det_geom::Dimensions::new(1.5, 1.6, 3.9),
        0.25,
    );
    learned[target] = Some(LearnedBox {
        box_in_world: fake,
        confidence: 0.9,
        agreement: None,
        source: super::learner::CompletionSource::Learner,
    });
    let (result, written, modulo_pi) = output::with_learned_boxes(&sequence, &learned, false);
    let track = records[target].track_id;
    assert_eq!(written.len(), 1);
    assert!(modulo_pi.contains(&track));
    assert_eq!(result.provenance.objects[target].provenance, Provenance::Learned);
    let lines: Vec<&TrackedObject> = result.labels.iter().filter(|l| l.track_id == track).collect();
    assert!(!lines.is_empty());
    for l in lines {
        let i = l.frame as usize;
        let pose: ba2det_geom::CameraFromCamera =
            sequence.reconstruction.camera_from_world(i).unwrap().relabel();
        let expected = fake.transformed(&pose);
        let got = l
            .object
            .box3d()
            .expect("a 3D box on every line of the learned object");
        assert!(
            (got.bottom_center - expected.bottom_center).norm() < 0.02,
            "frame {i}: {got:?} vs {expected:?}"
        );
    }
    // The other lines are the box fit's, except those of moving objects with a ground-contact trajectory.
    let tracked: std::collections::BTreeSet<i64> = result
        .provenance
        .objects
        .iter()
        .filter(|r| r.provenance == Provenance::Tracked)
        .map(|r| r.track_id)
        .collect();
    let untouched = result
        .labels
        .iter()
        .zip(&sequence.result.labels)
        .filter(|(a, _)| a.track_id != track && !tracked.contains(&a.track_id))
        .all(|(a, b)| a == b);
    assert!(untouched);
}

fn tiny_dataset(dir: &Path, sequences: usize) {
    ba2det_data::synth::render_and_open(dir, 1, sequences, 8, 0.5).unwrap();
}

#[test]
fn the_stage_writes_both_label_sets_falls_back_without_complete_objects_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data, 2);
    let run = dir.path().join("run");
    let mut config = Ba2detConfig {
        gba: GbaConfig {
            min_complete_objects: 1000,
            ..GbaConfig::default()
        },
        ..Ba2detConfig::default()
    };
    // The fallback of G_θ alone: ground-contact candidates (their own source, on by default) add lines of their
    // own once the tiny video reconstructs with a road plane.
    config.pseudo.contact.enabled = false;
    let options = StageOptions::default();
    let summary = run_gba(&run, &data, &config, &Device::default(), &options).unwrap();
    println!("{summary}");
    // Two sequences: the last is validation, so one is labelled.
    assert_eq!(summary.sequences, vec!["0000".to_string()]);
    assert!(matches!(
        summary.learner("Car"),
        LearnerStatus::TooFewCompleteObjects { needed: 1000, .. }
    ));
    let layout = RunLayout::new(&run);
    for set in [layout.boxfit_labels(), layout.gba_labels()] {
        assert!(
            ba2det_pipeline::labels::has_label_set(&set, "0000"),
            "{}",
            set.display()
        );
        assert!(RunLayout::provenance_file(&set, "0000").is_file());
    }
    assert!(!ba2det_pipeline::labels::has_label_set(
        &layout.gba_labels(),
        "0001"
    ));
    assert!(layout.gba_dir().join(METRICS_FILE).is_file());
    assert_eq!(
        summary.labels_3d.0, summary.labels_3d.1,
        "fallback labels differ from box fit"
    );
    if summary.skipped.is_empty() {
        assert!(layout.reconstruction_file("0000").is_file());
    }
    let again = run_gba(&run, &data, &config, &Device::default(), &options).unwrap();
    assert_eq!(again.cached_reconstructions, vec!["0000".to_string()]);
    assert_eq!(again.boxfit_counts, summary.boxfit_counts);
}

#[test]
fn semi_supervised_sequences_get_their_ground_truth_and_no_reconstruction() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data, 2);
    let run = dir.path().join("run");
    let config = Ba2detConfig {
        gt_fraction: 1.0,
        ..Ba2detConfig::default()
    };
    let summary = run_gba(&run, &data, &config, &Device::default(), &StageOptions::default()).unwrap();
    let layout = RunLayout::new(&run);
    assert_eq!(summary.gt_sequences, vec!["0000".to_string()]);
    assert!(!layout.reconstruction_dir("0000").exists());
    let (labels, heading) = ba2det_pipeline::labels::read_label_set(&layout.gba_labels(), "0000").unwrap();
    let truth = ba2det_data::kitti::TrackingDataset::open(&data)
        .unwrap()
        .load_sequence("0000")
        .unwrap()
        .labels;
    assert_eq!(labels.len(), truth.len());
    assert!(heading.modulo_pi_tracks.is_empty());
    assert!(summary.final_counts.ground_truth > 0, "{summary}");
}

/// The cached G_θ is reused only while what it trained on is unchanged: dropping one line of the dataset's 2D
/// labels changes the box fits under the same config, and the stage trains G_θ again.
#[test]
fn changed_box_fits_retrain_the_cached_learner_under_the_same_config() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data, 2);
    let run = dir.path().join("run");
    let mut config = Ba2detConfig {
        gba: GbaConfig {
            min_complete_objects: 1,
            samples_per_object: 1,
            epochs: 1,
            max_steps: Some(1),
            ..GbaConfig::default()
        },
        ..Ba2detConfig::default()
    };
    // Every fitted box counts as complete: 8 tiny frames see no car from 30° of directions.
    config.pseudo.boxfit.completeness = ba2det_geom::boxfit::CompletenessConfig {
        min_view_span_deg: 0.0,
        min_points: 0,
        min_extent_fraction: 0.0,
        min_agreement: 0.0,
    };
    let (device, options) = (Device::default(), StageOptions::default());
    let first = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(first.learner("Car"), LearnerStatus::Trained, "{first}");
    let again = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(again.learner("Car"), LearnerStatus::Cached, "{again}");

    let labels = data.join("label_02").join("0000.txt");
    let text = std::fs::read_to_string(&labels).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(&labels, lines[..lines.len() - 1].join("\n") + "\n").unwrap();
    let changed = run_gba(&run, &data, &config, &device, &options).unwrap();
    // The 2D boxes are part of the reconstruction's fingerprint (they mask its tracks): it is recomputed.
    assert!(changed.cached_reconstructions.is_empty(), "{changed}");
    assert_eq!(changed.learner("Car"), LearnerStatus::Trained, "{changed}");
    let last = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(last.learner("Car"), LearnerStatus::Cached, "{last}");

    // A changed G_θ setting trains it again (the reconstructions stay cached).
    config.gba.samples_per_object = 2;
    let retuned = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(retuned.learner("Car"), LearnerStatus::Trained, "{retuned}");
    assert!(!retuned.cached_reconstructions.is_empty(), "{retuned}");

    // A run folder left by an older release: the same inputs under another code version.
    let layout = RunLayout::new(&run);
    let fingerprint_file = layout
        .gba_learner_dir("Car")
        .join(crate::stages::fingerprint::FINGERPRINT_FILE);
    let current = crate::stages::fingerprint::recorded(&fingerprint_file).unwrap();
    // The pseudo-labelled sequences: those with box-fit labels.
    let names: Vec<String> = std::fs::read_dir(layout.boxfit_labels().join("label_02"))
        .unwrap()
        .map(|e| {
            e.unwrap()
                .path()
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    let of = |version: &str| {
        let names = names.iter().map(String::as_str).collect();
        super::cache::learner_inputs(version, &layout, names, &config, "Car").unwrap()
    };
    assert_eq!(of(crate::stages::fingerprint::CODE_VERSION), current, "{names:?}");
    let older = of("ba2det 0.0.0");
    assert_ne!(older, current);
    crate::stages::fingerprint::record(&fingerprint_file, &older).unwrap();
    let upgraded = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(upgraded.learner("Car"), LearnerStatus::Trained, "{upgraded}");
    let cached = run_gba(&run, &data, &config, &device, &options).unwrap();
    assert_eq!(cached.learner("Car"), LearnerStatus::Cached, "{cached}");
}

#[test]
fn the_2d_boxes_choose_between_g_theta_and_the_box_fit() {
    let pseudo = PseudoConfig::default();
    let (scene, sequence) = synthetic_sequence(34, &pseudo);
    let config = GbaConfig::default();
    let records = &sequence.result.provenance.objects;
    // An incomplete static car with its hidden true box.
    let (index, truth) = records
        .iter()
        .enumerate()
        .filter(|(_, r)| r.provenance == Provenance::Incomplete)
        .find_map(|(i, r)| {
            let o = scene
                .objects
                .iter()
                .find(|o| !o.moving && r.label_track_ids.contains(&o.track_id))?;
            let object = &sequence.result.objects[i];
            let annotated = object
                .boxes
                .iter()
                .map(|b| (b.frame, sequence.frames[b.frame].labels[b.box_index].object.bbox));
            let scored = ba2det_geom::boxfit::box_agreement(
                &o.boxes_in_world[0],
                &sequence.reconstruction,
                annotated,
                &pseudo.boxfit.agreement,
            );
            scored.median_iou.is_some().then_some((i, o.boxes_in_world[0]))
        })
        .expect("an incomplete static car seen untruncated in enough frames");
    use super::learner::CompletionSource;
    let offer = |b: ba2det_geom::Box3d, confidence: f64| {
        Some(LearnedBox {
            box_in_world: b,
            confidence,
            agreement: None,
            source: CompletionSource::Learner,
        })
    };
    let boxfit = &pseudo.boxfit;

    // The true box wins and is scored.
    let chosen = choose_box(&sequence, index, offer(truth, 0.9), boxfit, &config).expect("a box");
    assert_eq!(chosen.source, CompletionSource::Learner);
    let a = chosen.agreement.expect("scored");
    assert!(a >= config.min_agreement, "agreement of the true box {a:.3}");

    // A confident box 4 m off loses: to the fit when the fit agrees well enough, else nothing is written.
    let off = ba2det_geom::Box3d {
        bottom_center: truth.bottom_center + nalgebra::Vector3::new(4.0, 0.0, 0.0),
        ..truth
    };
    let chosen = choose_box(&sequence, index, offer(off, 0.9), boxfit, &config);
    assert!(
        chosen.is_none_or(|c| c.source == CompletionSource::BoxFit && c.box_in_world != off),
        "{chosen:?}"
    );
    // Without the fit as a competitor, the misplaced box is dropped; with the gate off it is taken as it is.
    let no_select = GbaConfig {
        select_by_agreement: false,
        ..config.clone()
    };
    assert_eq!(
        choose_box(&sequence, index, offer(off, 0.9), boxfit, &no_select),
        None
    );
    let gate_off = GbaConfig {
        min_agreement: 0.0,
        ..config.clone()
    };
    let taken = choose_box(&sequence, index, offer(off, 0.9), boxfit, &gate_off).expect("a box");
    assert_eq!(taken.box_in_world, off);

    // An unconfident G_θ box is never written as G_θ's.
    let chosen = choose_box(&sequence, index, offer(truth, 0.1), boxfit, &config);
    assert!(
        chosen.is_none_or(|c| c.source == CompletionSource::BoxFit),
        "{chosen:?}"
    );
}

/// A complete box fit a metre and a half off is replaced by its ground-contact candidate, which its 2D boxes
/// place better; the fit as it came stays (the candidate does not agree better by the margin), and with
/// `challenge_complete` off nothing is replaced.
#[test]
fn a_complete_box_fit_that_its_2d_boxes_place_elsewhere_gives_way_to_its_ground_contact_candidate() {
    let pseudo = PseudoConfig::default();
    let mut found = None;
    for seed in 31..40 {
        let (_, sequence) = synthetic_sequence(seed, &pseudo);
        let records = &sequence.result.provenance.objects;
        let index = (0..records.len()).find(|&i| {
            records[i].provenance == Provenance::Complete
                && sequence.result.contacts[i]
                    .as_ref()
                    .is_some_and(|c| c.motion == ba2det_geom::contact::ContactMotion::Static)
        });
        if let Some(i) = index {
            found = Some((sequence, i));
            break;
        }
    }
    let (mut sequence, i) = found.expect("no complete object with a static candidate in seeds 31–39");
    let none = vec![None; sequence.result.provenance.objects.len()];
    let strict = PseudoConfig {
        contact: ba2det_geom::contact::ContactConfig {
            complete_margin: 0.5,
            ..pseudo.contact.clone()
        },
        ..pseudo.clone()
    };
    // As fitted: kept when the candidate must agree much better.
    let kept = with_contacts(&sequence, none.clone(), &strict);
    assert!(kept[i].is_none(), "{:?}", kept[i]);

    // Moved 1.5 m along the line of sight of its first frame: the candidate takes its place.
    let fitted = sequence.result.provenance.objects[i].box_in_world.unwrap();
    let frame = sequence.result.objects[i].boxes[0].frame;
    let camera = sequence
        .reconstruction
        .camera_from_world(frame)
        .unwrap()
        .inverse();
    let eye = camera.transform_point(&nalgebra::Point3::origin());
    let mut moved = fitted;
    let ray = (fitted.bottom_center - eye).normalize();
    moved.bottom_center += 1.5 * ray;
    sequence.result.provenance.objects[i].box_in_world = Some(moved);
    let replaced = with_contacts(&sequence, none.clone(), &pseudo);
    let l = replaced[i].expect("the moved box kept its place");
    assert_eq!(l.source, super::learner::CompletionSource::Contact);
    assert!(
        bev_iou(&l.box_in_world, &fitted) > bev_iou(&moved, &fitted),
        "{l:?}"
    );
    let off = PseudoConfig {
        contact: ba2det_geom::contact::ContactConfig {
            challenge_complete: false,
            ..pseudo.contact.clone()
        },
        ..pseudo
    };
    assert!(with_contacts(&sequence, none, &off)[i].is_none());
}
