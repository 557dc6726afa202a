use super::*;
use crate::stages::fingerprint::{FINGERPRINT_FILE, record, recorded};
use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_data::synth::render_and_open;
use ba2det_model::DetectorConfig;
use ba2det_pipeline::labels::{read_label_set, write_label_set};
use ba2det_pipeline::lba::{LbaConfig, MergePolicy};

/// A stand-in for the GBA stage: the ground truth with the moving tracks 2D-only and the rest modulo π.
fn write_gba_labels(data: &Path, layout: &RunLayout) {
    let dataset = TrackingDataset::open(data).unwrap();
    for name in dataset.sequence_names() {
        let s = dataset.load_sequence(&name).unwrap();
        let meta = s.meta.clone().unwrap();
        let mut modulo_pi = BTreeSet::new();
        let labels: Vec<TrackedObject> = s
            .labels
            .iter()
            .map(|l| {
                let mut l = l.clone();
                if meta.is_moving(l.track_id) == Some(true) {
                    l.object = KittiObject::new_2d(l.object.class.clone(), l.object.bbox);
                } else if l.object.has_3d() {
                    modulo_pi.insert(l.track_id);
                }
                l
            })
            .collect();
        write_label_set(&layout.gba_labels(), &name, &labels, &modulo_pi).unwrap();
    }
}

/// A 128 × 64 detector trained for one step of 2 images.
fn tiny_config() -> Ba2detConfig {
    let mut config = Ba2detConfig::default();
    config.detector.model = DetectorConfig {
        input_width: 128,
        input_height: 64,
        neck_channels: 16,
        head_channels: 16,
        ..DetectorConfig::default()
    };
    config.detector.data.batch_size = 2;
    config.detector.epochs = 1;
    config.detector.max_steps = Some(1);
    config
}

#[test]
fn the_lba_section_round_trips_through_toml() {
    let mut config = Ba2detConfig::default();
    config.lba.refine.min_score = 0.4;
    config.lba.merge = MergePolicy::Replace;
    let text = config.to_toml().unwrap();
    let back: Ba2detConfig = toml::from_str(&text).unwrap();
    assert_eq!(back.lba, config.lba, "{text}");
    let partial: Ba2detConfig =
        toml::from_str("[lba]\nbatch_size = 2\n[lba.refine]\ngate_iou = 0.6\n").unwrap();
    assert_eq!((partial.lba.batch_size, partial.lba.refine.gate_iou), (2, 0.6));
    assert_eq!(partial.lba.refine.min_score, LbaConfig::default().min_score);
}

#[test]
fn moving_recall_is_one_for_the_ground_truth_and_zero_for_2d_only_moving_lines() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let dataset = render_and_open(&data, 1, 1, 3, 0.25).unwrap();
    let layout = RunLayout::new(dir.path().join("run"));
    write_gba_labels(&data, &layout);
    let s = dataset.load_sequence(&dataset.sequence_names()[0]).unwrap();
    let car = ba2det_data::kitti::ObjectClass::Car;
    let gt = moving_ground_truth(&s, &car).expect("the synthetic sequence has moving cars");
    let all = moving_recall(&gt, &s.name, &s.labels, &car);
    assert!(all.gt > 0 && all.matched == all.gt, "{all:?}");
    let (gba, _) = read_label_set(&layout.gba_labels(), &s.name).unwrap();
    let none = moving_recall(&gt, &s.name, &gba, &car);
    assert_eq!((none.matched, none.gt), (0, all.gt), "{none:?}");
}

#[test]
fn the_stage_writes_a_label_set_and_metrics_and_a_second_run_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    render_and_open(&data, 1, 2, 4, 0.25).unwrap();
    let layout = RunLayout::new(&run);
    let mut config = tiny_config();
    let options = StageOptions::default();
    let device = Device::default();

    let err = run_lba(&run, &data, &config, &device, &options).unwrap_err();
    assert!(err.to_string().contains("run the gba stage first"), "{err}");

    write_gba_labels(&data, &layout);
    let first = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!first.detector_reused && first.sequences_reused == 0, "{first}");
    // Validation scores the held-out sequence's ground truth.
    let training = first.training.as_ref().unwrap();
    assert!(
        training.val_frames > 0 && training.validation.len() == 1,
        "{training:?}"
    );
    // The default split holds the last sequence out: one training video.
    assert_eq!(first.sequences.len(), 1, "{first}");
    let name = &first.sequences[0].sequence;
    let (labels, _) = read_label_set(&layout.lba_labels(), name).unwrap();
    let (base, _) = read_label_set(&layout.gba_labels(), name).unwrap();
    assert_eq!(labels.len(), base.len());
    // FillMissing never removes a GBA 3D box.
    assert!(
        first.sequences[0].merged_3d >= first.sequences[0].gba_3d,
        "{first}"
    );
    assert!(
        first.sequences[0].moving_recall_by_class.contains_key("Car"),
        "{first}"
    );
    assert!(run.join("lba").join(LBA_METRICS_FILE).is_file());
    let provenance: LbaSequenceProvenance =
        read_json(&RunLayout::provenance_file(&layout.lba_labels(), name)).unwrap();
    let c = provenance.counts;
    assert_eq!(
        (provenance.labels, c.gba + c.tracking),
        (labels.len(), first.sequences[0].merged_3d),
        "{c:?}"
    );
    assert_eq!(c.gba, first.sequences[0].gba_3d, "{c:?}");

    let second = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(second.detector_reused && second.sequences_reused == 1, "{second}");
    assert_eq!(second.sequences, first.sequences);
    // A changed detector config trains on (resuming its checkpoint) and refines again.
    config.detector.epochs = 2;
    config.detector.max_steps = Some(2);
    let third = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!third.detector_reused && third.sequences_reused == 0, "{third}");
    assert_eq!(third.training.as_ref().map(|t| t.steps), Some(2), "{third}");
}

/// The finished detector is reused only while the GBA labels it trained on are unchanged: new GBA labels
/// under the same config train it again from scratch and refine every video again.
#[test]
fn changed_gba_labels_retrain_the_finished_detector_under_the_same_config() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    render_and_open(&data, 1, 2, 4, 0.25).unwrap();
    let layout = RunLayout::new(&run);
    let config = tiny_config();
    let (device, options) = (Device::default(), StageOptions::default());
    write_gba_labels(&data, &layout);
    let first = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!first.detector_reused, "{first}");
    let again = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(again.detector_reused && again.sequences_reused == 1, "{again}");

    // The GBA stage ran again and one track lost its labels.
    let name = &first.sequences[0].sequence;
    let (labels, heading) = read_label_set(&layout.gba_labels(), name).unwrap();
    let dropped = labels[0].track_id;
    let kept: Vec<TrackedObject> = labels.into_iter().filter(|l| l.track_id != dropped).collect();
    write_label_set(&layout.gba_labels(), name, &kept, &heading.modulo_pi_tracks).unwrap();
    let changed = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(
        !changed.detector_reused && changed.sequences_reused == 0,
        "{changed}"
    );
    // Started over and took its step (resuming the finished checkpoint would take none).
    let training = changed.training.as_ref().unwrap();
    assert!(
        training.steps == 1 && training.steps_per_second > 0.0,
        "{training:?}"
    );
    assert_eq!(changed.sequences[0].labels, kept.len(), "{changed}");
    let last = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(last.detector_reused, "{last}");
}

/// The finished detector is also retrained when it was made by another release of ba2det (the code version in
/// its fingerprint) or when a frame it trained on changed, and reused again afterwards.
#[test]
fn another_code_version_or_a_changed_frame_retrains_the_finished_detector() {
    let dir = tempfile::tempdir().unwrap();
    let (data, run) = (dir.path().join("data"), dir.path().join("run"));
    render_and_open(&data, 1, 2, 4, 0.25).unwrap();
    let layout = RunLayout::new(&run);
    let config = tiny_config();
    let (device, options) = (Device::default(), StageOptions::default());
    write_gba_labels(&data, &layout);
    let first = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!first.detector_reused, "{first}");

    // A run folder left by an older release: the same labels and frames under another code version.
    let dataset = TrackingDataset::open(&data).unwrap();
    let (train_names, _) = detector_split(&dataset.sequence_names(), &config.detector).unwrap();
    let fingerprint_file = layout.lba_detector().join(FINGERPRINT_FILE);
    let older =
        detector::detector_inputs("ba2det 0.0.0", &dataset, &layout.gba_labels(), &train_names).unwrap();
    assert_ne!(recorded(&fingerprint_file).as_deref(), Some(older.as_str()));
    record(&fingerprint_file, &older).unwrap();
    let upgraded = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!upgraded.detector_reused, "{upgraded}");
    let again = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(again.detector_reused, "{again}");

    // One pixel of one training frame.
    let frame = dataset.load_sequence(&train_names[0]).unwrap().frames[1]
        .image_path
        .clone();
    let mut image = image::open(&frame).unwrap().to_rgb8();
    let pixel = image.get_pixel_mut(3, 3);
    pixel.0[0] = pixel.0[0].wrapping_add(1);
    image.save(&frame).unwrap();
    let changed = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(!changed.detector_reused, "{changed}");
    let last = run_lba(&run, &data, &config, &device, &options).unwrap();
    assert!(last.detector_reused, "{last}");
}

/// Base: the ground truth with the moving cars 2D-only; merged: the ground truth, as if tracking had filled
/// every moving car with a moving box and one static track with a modulo-π box.
#[test]
fn provenance_names_the_gba_and_the_tracked_lines_and_the_moving_tracks() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = render_and_open(&dir.path().join("data"), 1, 1, 3, 0.25).unwrap();
    let s = dataset.load_sequence("0000").unwrap();
    let meta = s.meta.clone().unwrap();
    let is_moving = |l: &TrackedObject| meta.is_moving(l.track_id) == Some(true);
    let mut base = s.labels.clone();
    let static_track = s
        .labels
        .iter()
        .find(|l| l.object.has_3d() && !is_moving(l) && l.object.class != ObjectClass::DontCare)
        .unwrap()
        .track_id;
    for l in base
        .iter_mut()
        .filter(|l| is_moving(l) || l.track_id == static_track)
    {
        l.object = KittiObject::new_2d(l.object.class.clone(), l.object.bbox);
    }
    let merged = s.labels.clone();
    let tracked_modulo_pi = BTreeSet::from([static_track]);
    let p = lba_provenance(
        "0000",
        &base,
        &merged,
        &BTreeSet::new(),
        &tracked_modulo_pi,
        false,
        MergePolicy::FillMissing,
    );
    let cared = |l: &&TrackedObject| l.object.class != ObjectClass::DontCare;
    let moving_3d = merged
        .iter()
        .filter(cared)
        .filter(|l| l.object.has_3d() && is_moving(l))
        .count();
    let static_lines = merged.iter().filter(|l| l.track_id == static_track).count();
    assert!(moving_3d > 0, "the synthetic sequence has moving cars");
    assert_eq!(p.labels, merged.len());
    assert_eq!(
        (p.counts.tracking, p.counts.tracking_moving),
        (moving_3d + static_lines, moving_3d),
        "{:?}",
        p.counts
    );
    assert_eq!(
        p.counts.gba + p.counts.tracking + p.counts.two_d_only,
        merged.iter().filter(cared).count(),
        "{:?}",
        p.counts
    );
    assert_eq!(p.counts.gba, count_3d(&base), "{:?}", p.counts);
    let track = p.tracks.iter().find(|t| t.track_id == static_track).unwrap();
    assert_eq!(
        (track.moving, track.tracking_frames.len()),
        (Some(false), static_lines)
    );
    for t in &p.tracks {
        let tracked = !t.tracking_frames.is_empty();
        assert_eq!(t.moving.is_some(), tracked, "{t:?}");
        if t.moving == Some(true) {
            assert_eq!(meta.is_moving(t.track_id), Some(true), "{t:?}");
        }
    }
    // Copied ground truth is ground truth, whatever the tracker thought.
    let gt = lba_provenance(
        "0000",
        &merged,
        &merged,
        &BTreeSet::new(),
        &BTreeSet::new(),
        true,
        MergePolicy::FillMissing,
    );
    assert_eq!(gt.counts.ground_truth, count_3d(&merged), "{:?}", gt.counts);
    assert_eq!(gt.counts.gba + gt.counts.tracking, 0, "{:?}", gt.counts);
}
