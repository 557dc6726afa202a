//! Every file in `configs/` parses into the typed config it is for (STYLE rule 4: one test for all of them).

use std::path::{Path, PathBuf};

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

#[test]
fn every_config_file_parses_into_its_typed_config() {
    let mut checked = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(configs_dir())
        .expect("configs/ exists")
        .map(|e| e.expect("readable entry").path())
        .collect();
    entries.sort();
    for path in entries {
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        assert!(
            name.ends_with(".toml"),
            "configs/ holds TOML only (no YAML): found {name}"
        );
        let text = std::fs::read_to_string(&path).expect("readable config");
        if name.starts_with("detector_") {
            ba2det_train::config::TrainingConfig::from_toml_file(&path)
                .unwrap_or_else(|e| panic!("{name} does not parse as TrainingConfig: {e}"));
        } else if name.starts_with("ba2det_") {
            // Parses the stages' sections and the [demo] section and validates both.
            ba2det_train::demo::DemoRunConfig::from_toml_file(&path)
                .unwrap_or_else(|e| panic!("{name} does not parse as DemoRunConfig: {e}"));
        } else if name.starts_with("pseudo_") {
            toml::from_str::<ba2det_pipeline::pseudo::PseudoConfig>(&text)
                .unwrap_or_else(|e| panic!("{name} does not parse as PseudoConfig: {e}"));
        } else if name.starts_with("eval") {
            toml::from_str::<ba2det_eval::EvalConfig>(&text)
                .unwrap_or_else(|e| panic!("{name} does not parse as EvalConfig: {e}"));
        } else {
            panic!("configs/{name}: no typed config is known for this file; add it to this test");
        }
        checked.push(name);
    }
    assert!(
        checked.len() >= 3,
        "expected the detector and pseudo-label configs, checked {checked:?}"
    );
}

#[test]
fn the_whole_method_benchmark_trains_the_detector_benchmark_network() {
    let detector =
        ba2det_train::config::TrainingConfig::from_toml_file(&configs_dir().join("detector_cpu_synth.toml"))
            .expect("detector_cpu_synth.toml parses");
    let file =
        ba2det_train::demo::DemoRunConfig::from_toml_file(&configs_dir().join("ba2det_cpu_synth.toml"))
            .expect("ba2det_cpu_synth.toml parses");
    let whole = &file.stages;
    let mut expected = detector.clone();
    // The demo fills in the sequences. The detector benchmark trains on every 4th frame of 38 videos for more
    // steps, the whole method on every frame of its 8 reconstructed videos; network, optimiser, augmentation,
    // decoding and validation must match.
    expected.data.train_sequences = whole.detector.data.train_sequences.clone();
    expected.data.val_sequences = whole.detector.data.val_sequences.clone();
    expected.data.train_frame_step = whole.detector.data.train_frame_step;
    expected.epochs = whole.detector.epochs;
    assert_eq!(whole.detector, expected);
    let synth = &file.demo.synth;
    assert_eq!(
        (synth.seed, synth.sequences, synth.frames, synth.scale),
        (1, 10, 100, 1.0)
    );
    assert_eq!(file.demo.held_out_sequences, 2);
    assert_eq!(detector.data.val_sequences, ["0008", "0009"]);
}

/// The three trackers have distinct section names (`[sfm.klt]`, `[pseudo.track2d]`, `[lba.refine.tracker3d]`)
/// and enum values are snake_case; configs written with the earlier names (`tracker`, `"Given"`,
/// `"CameraMotion"`, `"Closeness"`) still read to the same values.
#[test]
fn tracker_sections_and_enum_values_read_in_new_and_earlier_spellings() {
    let new = r#"
[sfm]
pose_mode = "given"
[sfm.klt]
cell_size = 9
[pseudo.track2d]
prediction = "none"
[pseudo.boxfit]
criterion = "min_area"
[lba.refine.tracker3d]
min_score = 0.25
"#;
    let earlier = r#"
[sfm]
pose_mode = "Given"
[sfm.tracker]
cell_size = 9
[pseudo.tracker]
prediction = "None"
[pseudo.boxfit]
criterion = "MinArea"
[lba.refine.tracker]
min_score = 0.25
"#;
    let a = ba2det_train::demo::DemoRunConfig::from_toml_str(new).expect("new spellings parse");
    let b = ba2det_train::demo::DemoRunConfig::from_toml_str(earlier).expect("earlier spellings parse");
    assert_eq!(a, b);
    let s = &a.stages;
    assert_eq!(s.sfm.pose_mode, ba2det_geom::sfm::PoseMode::Given);
    assert_eq!(s.sfm.klt.cell_size, 9);
    assert_eq!(
        s.pseudo.track2d.prediction,
        ba2det_geom::track2d::MotionPrediction::None
    );
    assert_eq!(s.lba.refine.tracker3d.min_score, 0.25);
    let written = a.to_toml().expect("serialises");
    for section in ["[sfm.klt]", "[pseudo.track2d]", "[lba.refine.tracker3d]"] {
        assert!(
            written.contains(section),
            "the resolved config names {section}:\n{written}"
        );
    }
    assert!(written.contains("pose_mode = \"given\""), "{written}");
}
