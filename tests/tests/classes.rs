//! More than cars, end to end on a tiny rendered dataset: the generator's vans get 3D pseudo labels beside the
//! cars (given prior, then estimated from the complete fits), each class gets its own G_θ, and class-agnostic
//! boxes (every box `Object`, its prior estimated) get 3D labels too.

use std::path::Path;

use ba2det_data::kitti::TrackedObject;
use ba2det_geom::boxfit::{CompletenessConfig, PriorSetting};
use ba2det_pipeline::labels::read_label_set;
use ba2det_train::stages::gba::{GbaConfig, GbaMode, LearnerStatus};
use ba2det_train::{Ba2detConfig, RunLayout, StageOptions, stages::run_gba};

/// The 3D and all label lines of `class` in `RUN/pseudo` for `sequence`.
fn lines_of(run: &Path, sequence: &str, class: &str) -> Result<(usize, usize), Box<dyn std::error::Error>> {
    let (labels, _) = read_label_set(&RunLayout::new(run).gba_labels(), sequence)?;
    let of: Vec<&TrackedObject> = labels
        .iter()
        .filter(|l| l.object.class.as_str() == class)
        .collect();
    Ok((of.iter().filter(|l| l.object.has_3d()).count(), of.len()))
}

/// Box fit only, and every fit complete (12 small frames see few objects from 30° of directions): what is
/// tested is that the classes reach the labels, not the completeness gate.
fn config() -> Ba2detConfig {
    let mut config = Ba2detConfig {
        gba: GbaConfig {
            mode: GbaMode::BoxFitOnly,
            ..GbaConfig::default()
        },
        ..Ba2detConfig::default()
    };
    config.pseudo.boxfit.completeness = CompletenessConfig {
        min_view_span_deg: 0.0,
        min_points: 0,
        min_extent_fraction: 0.0,
        min_agreement: 0.0,
    };
    config
}

#[test]
fn a_second_class_and_class_agnostic_boxes_get_3d_pseudo_labels() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // Seed 1: the labelled sequence 0000 has parked vans among its cars.
    ba2det_data::synth::render_and_open(&data, 1, 2, 12, 0.5).unwrap();
    let (device, options) = (ba2det_train::default_device(), StageOptions::default());

    // Vans with their KITTI prior (the default config lists Car, Van, Truck, Pedestrian, Cyclist).
    let run = dir.path().join("given");
    let summary = run_gba(&run, &data, &config(), &device, &options).unwrap();
    println!("{summary}");
    let (van_3d, vans) = lines_of(&run, "0000", "Van").unwrap();
    let (car_3d, cars) = lines_of(&run, "0000", "Car").unwrap();
    println!("given prior: Van {van_3d} of {vans} lines 3D, Car {car_3d} of {cars}");
    assert!(vans > 0, "the rendered sequence has no vans: pick another seed");
    assert!(
        van_3d > 0 && car_3d > 0,
        "Van {van_3d} of {vans}, Car {car_3d} of {cars}"
    );

    // The Van prior estimated from its complete fits (few here: the minimum lowered to 2).
    let mut estimated = config();
    estimated
        .pseudo
        .boxfit
        .priors
        .insert("Van".into(), PriorSetting::Estimate);
    estimated.pseudo.boxfit.prior_estimate.min_objects = 2;
    let run = dir.path().join("estimated");
    let summary = run_gba(&run, &data, &estimated, &device, &options).unwrap();
    println!("{summary}");
    assert_eq!(summary.priors.len(), 1, "{summary}");
    let van = &summary.priors[0];
    assert_eq!(van.class, "Van");
    // (Its sizes are not checked here: with the completeness gate off, partly seen vans count as complete;
    // ba2det-pipeline's `an_estimated_prior_matches_the_hidden_sizes…` checks them against the hidden boxes.)
    assert!(van.objects >= 2, "{van:?}");
    assert!(RunLayout::new(&run).gba_dir().join("priors.json").is_file());
    let resolved = Ba2detConfig::from_toml_file(&RunLayout::new(&run).config_file()).unwrap();
    assert_eq!(resolved.pseudo.boxfit.prior("Van"), Some(&van.prior));
    let (van_3d, _) = lines_of(&run, "0000", "Van").unwrap();
    assert!(van_3d > 0, "no 3D Van line with the estimated prior");
    // Every video with its 3D ground truth: nothing to estimate the prior from, and nothing needs it.
    let all_gt = Ba2detConfig {
        gt_fraction: 1.0,
        ..estimated.clone()
    };
    let summary = run_gba(&dir.path().join("all-gt"), &data, &all_gt, &device, &options).unwrap();
    assert!(
        summary.priors.is_empty() && !summary.gt_sequences.is_empty(),
        "{summary}"
    );

    // One G_θ per class: cars and vans each trained on their own complete objects, cached apart, and the
    // funnel counts both classes.
    let mut learners = config();
    learners.gba = GbaConfig {
        mode: GbaMode::Learner,
        classes: vec!["Car".into(), "Van".into()],
        min_complete_objects: 1,
        samples_per_object: 1,
        epochs: 1,
        max_steps: Some(1),
        ..GbaConfig::default()
    };
    let run = dir.path().join("learners");
    let summary = run_gba(&run, &data, &learners, &device, &options).unwrap();
    println!("{summary}");
    let classes: Vec<&str> = summary.learners.iter().map(|l| l.class.as_str()).collect();
    assert_eq!(classes, ["Car", "Van"], "{summary}");
    for class in ["Car", "Van"] {
        assert_eq!(summary.learner(class), LearnerStatus::Trained, "{summary}");
        let dir = RunLayout::new(&run).gba_learner_dir(class);
        assert!(dir.join("inputs.fingerprint").is_file(), "{}", dir.display());
    }
    let funnel = summary
        .funnel
        .as_ref()
        .expect("the rendered dataset has 3D ground truth");
    let vans_counted = funnel.of("Van").static_objects.gt + funnel.of("Van").moving_objects.gt;
    assert!(vans_counted > 0, "{funnel}");
    assert!(funnel.of("Car").static_objects.gt > 0, "{funnel}");
    // Dropping Van from G_θ's classes keeps the car learner's checkpoint (its inputs are unchanged).
    learners.gba.classes = vec!["Car".into()];
    let again = run_gba(&run, &data, &learners, &device, &options).unwrap();
    assert_eq!(again.learner("Car"), LearnerStatus::Cached, "{again}");
    assert_eq!(again.learner("Van"), LearnerStatus::Disabled, "{again}");

    // Class-agnostic boxes: every box `Object`, the prior estimated; too strict a minimum is a clear error.
    for entry in std::fs::read_dir(data.join("label_02")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let relabelled: Vec<String> = text
            .lines()
            .map(|line| {
                let mut fields: Vec<&str> = line.split(' ').collect();
                if fields[2] != "DontCare" {
                    fields[2] = "Object";
                }
                fields.join(" ")
            })
            .collect();
        std::fs::write(&path, relabelled.join("\n") + "\n").unwrap();
    }
    let mut agnostic = config();
    agnostic
        .pseudo
        .boxfit
        .priors
        .insert("Object".into(), PriorSetting::Estimate);
    agnostic.pseudo.boxfit.prior_estimate.min_objects = 1000;
    let run = dir.path().join("agnostic");
    let err = run_gba(&run, &data, &agnostic, &device, &options)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("pseudo.boxfit.priors.Object") && err.contains("at least 1000"),
        "{err}"
    );
    agnostic.pseudo.boxfit.prior_estimate.min_objects = 2;
    let summary = run_gba(&run, &data, &agnostic, &device, &options).unwrap();
    println!("{summary}");
    let (object_3d, objects) = lines_of(&run, "0000", "Object").unwrap();
    println!("class-agnostic: Object {object_3d} of {objects} lines 3D");
    assert!(
        object_3d > 0 && objects >= vans + cars,
        "Object {object_3d} of {objects}"
    );
}
