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
fn the_whole_method_benchmark_trains_the_demo_network_with_the_ablation() {
    let read = |name: &str| {
        ba2det_train::demo::DemoRunConfig::from_toml_file(&configs_dir().join(name))
            .unwrap_or_else(|e| panic!("{name} parses: {e}"))
    };
    let (demo, bench) = (read("ba2det_demo.toml"), read("ba2det_cpu_synth.toml"));
    // The benchmark is the demo at a larger size: the same network, optimiser, augmentation, decoding and
    // validation; more videos and steps, three GT fractions, the detector ablation and the unfiltered labels.
    let mut expected = demo.stages.detector.clone();
    expected.epochs = bench.stages.detector.epochs;
    assert_eq!(bench.stages.detector, expected);
    assert_eq!(bench.demo.gt_fractions, [0.0, 0.1, 1.0]);
    assert!(bench.demo.detector_ablation && bench.stages.retrain.write_unfiltered);
    assert!(bench.stages.retrain.rounds >= 1);
    let synth = &bench.demo.synth;
    assert_eq!(
        (synth.seed, synth.sequences, synth.frames, synth.scale),
        (1, 14, 50, 1.0)
    );
    assert_eq!(bench.demo.held_out_sequences, 2);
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
