//! The GBA-Learner ablation: pseudo-label recall and precision of static cars within 50 m at BEV IoU 0.5,
//! box fit only vs box fit + G_θ, on synthetic seeds the stage was not tuned on.
//!
//! ```text
//! cargo run --release -p ba2det-train --example gba_ablation -- [--frames N] [--sequences S] [--out DIR] [seeds…]
//!     [--min-agreement A] [--complete-agreement A] [--legacy] [--no-select] [--no-refine-learned] [--rendered-only]
//! ```
//! Seeds default to 401 402, with 3 sequences of 40 frames each.
//! `--complete-agreement` overrides the completeness gate of box fitting (`CompletenessConfig::min_agreement`);
//! `--legacy` restores the settings from before the 2D-agreement checks (no face refinement, no agreement
//! gates, completeness at 30° / 30 points / 80 % extent); `--no-select` keeps the fitted boxes of incomplete objects out of the choice (`GbaConfig::select_by_agreement`),
//! `--no-refine-learned` leaves G_θ's boxes unrefined (`GbaConfig::refine_learned`).
//! `--min-agreement` overrides the G_θ gate on the 2D agreement (`GbaConfig::min_agreement`, 0 off);
//! `--rendered-only` skips the reconstruction-level measurement; `--scene traffic-jam` renders dense stop-and-go
//! queues instead of the urban street, `--no-poses` deletes the rendered ego poses so that the stage estimates
//! them (monocular SfM, scale from the camera height).
//! Classes: `--class NAME` (repeatable; default Car) scores each named class of the rendered labels on its own
//! (the generator labels `Car`, `Van` and `Truck`); `--estimate NAME` (repeatable) sets that class's prior to
//! `"estimate"` and prints the estimate beside the hidden ground truth's sizes; `--gba-class NAME` picks G_θ's
//! class; `--class-agnostic` relabels every rendered 2D box `Object` (the open-set case: one class, its prior
//! estimated) and scores `Object` labels against all vehicles.
//! Two measurements per seed:
//! 1. **rendered** (end to end): `ba2det_data::synth` renders S sequences, the `gba` stage reconstructs them
//!    (dataset poses held fixed, or estimated with `--no-poses`), clusters, fits, trains G_θ on their complete objects and completes the rest;
//!    `RUN/pseudo-boxfit` and `RUN/pseudo` are scored against the hidden labels with
//!    `ba2det_eval::pseudo_label_quality` (label lines, static cars, depth ≤ 50 m). Also "all fitted" (every
//!    incomplete fit written with the class prior) for reference.
//! 2. **reconstruction-level**: the synthetic reconstructions of `ba2det_geom::cluster::synthetic` (dense
//!    points from ground truth, no rendering or SfM), G_θ trained on S scenes of the seed and applied to a
//!    held-out one; objects scored against the hidden static cars within 50 m of the trajectory.
//!
//! Writes under `OUT/SEED/` (`--out`, default `/tmp/ba2det-gba-ablation`).

use std::path::{Path, PathBuf};

use ba2det_data::kitti::{KittiObject, TrackedObject, TrackingDataset};
use ba2det_data::synth::{SceneKind, SynthConfig, generate_dataset};
use ba2det_eval::{FrameKey, Frames, GtObject, MotionFilter, PseudoLabelConfig, pseudo_label_quality};
use ba2det_geom::cluster::synthetic::{SceneConfig, SyntheticScene};
use ba2det_geom::iou::bev_iou;
use ba2det_geom::{Box3d, Cabin, Reconstruction};
use ba2det_pipeline::labels::read_label_set;
use ba2det_pipeline::pseudo::{IncompletePolicy, PseudoConfig, frame_labels, pseudo_label};
use ba2det_train::stages::gba::{
    ClassLearner, GbaConfig, LabelledSequence, complete_objects, complete_sequence, learner::train_learner,
};
use ba2det_train::{Ba2detConfig, RunLayout, StageOptions, stages::run_gba};
use clap::Parser;

/// The GBA-Learner ablation on synthetic seeds: box fit only vs box fit + G_θ.
#[derive(Parser)]
struct Args {
    /// Seeds, one measurement of each kind per seed (none: 401 402).
    seeds: Vec<u64>,
    /// Frames rendered per sequence.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Sequences rendered per seed (and synthetic scenes G_θ trains on at reconstruction level).
    #[arg(long, default_value_t = 3)]
    sequences: usize,
    /// Folder that receives each seed's dataset and run, in `SEED/`.
    #[arg(long, default_value = "/tmp/ba2det-gba-ablation")]
    out: PathBuf,
    /// Overrides the G_θ gate on the 2D agreement (`GbaConfig::min_agreement`, 0 off).
    #[arg(long)]
    min_agreement: Option<f64>,
    /// Overrides the completeness gate of box fitting (`CompletenessConfig::min_agreement`).
    #[arg(long)]
    complete_agreement: Option<f64>,
    /// The settings from before the 2D-agreement checks: no face refinement, no agreement gates, completeness
    /// at 30° / 30 points / 80 % extent.
    #[arg(long)]
    legacy: bool,
    /// Keeps the fitted boxes of incomplete objects out of the choice (`GbaConfig::select_by_agreement` off).
    #[arg(long)]
    no_select: bool,
    /// Leaves G_θ's boxes unrefined (`GbaConfig::refine_learned` off).
    #[arg(long)]
    no_refine_learned: bool,
    /// Skips the reconstruction-level measurement.
    #[arg(long)]
    rendered_only: bool,
    /// The rendered scene: `urban` (the default) or `traffic-jam` (dense stop-and-go queues).
    #[arg(long, default_value = "urban")]
    scene: String,
    /// Removes the rendered dataset's ego poses (`poses/`), so that the stage estimates them by monocular SfM
    /// with the metric scale from the camera height, as on real video without poses.
    #[arg(long)]
    no_poses: bool,
    /// Keeps a rendered dataset already in `OUT/SEED/data` and the run's cached reconstructions (for tuning the
    /// labelling after the reconstruction).
    #[arg(long)]
    reuse: bool,
    /// Compares the renderer's vehicle outline (`AgreementConfig::outline` 0.17 m, 0.19) scaled by its silhouette
    /// ratio 0.964 × 0.967 (`AgreementConfig::silhouette_scale`; measured by ba2det-pipeline's
    /// `examples/box_projection_bias --outline 0.17,0.19`), as the synthetic configs do.
    #[arg(long)]
    silhouette: bool,
    /// The renderer's outline with its cabin instead (`AgreementConfig::cabin` = `Cabin::RENDERED_CAR`, the
    /// annotations' half-pixel inset `AgreementConfig::edge_inset_px` 0.5, no ratio; measured by
    /// `examples/box_projection_bias --outline 0.17,0.19 --rendered-cabin`).
    #[arg(long, conflicts_with = "silhouette")]
    cabin: bool,
    /// Overrides the silhouette ratio (`AgreementConfig::silhouette_scale`), `W,H`; applied after `--silhouette`.
    #[arg(long, value_delimiter = ',')]
    silhouette_scale: Option<Vec<f64>>,
    /// Projects the vehicle outline (`AgreementConfig::outline`): `CLEARANCE_M,WHEEL_INSET`.
    #[arg(long, value_delimiter = ',')]
    outline: Option<Vec<f64>>,
    /// A run config (TOML, `Ba2detConfig`) to start from instead of the defaults; the other flags apply on top.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also runs the lba stage (detector on `RUN/pseudo`, 3D tracking, local BA) and scores `RUN/pseudo-lba`;
    /// its detector's size and steps come from `--config` (e.g. `configs/ba2det_demo.toml`) and `--max-steps`.
    #[arg(long)]
    lba: bool,
    /// Caps the lba detector's optimiser steps (`TrainingConfig::max_steps`).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Switches the ground-contact candidates off (`[pseudo.contact] enabled = false`).
    #[arg(long)]
    no_contact: bool,
    /// Classes scored, each on its own (repeatable; none: Car).
    #[arg(long = "class")]
    classes: Vec<String>,
    /// Classes whose size prior is estimated from their complete fits (repeatable).
    #[arg(long = "estimate")]
    estimate: Vec<String>,
    /// G_θ's classes (`GbaConfig::classes`, repeatable; none: the config's).
    #[arg(long)]
    gba_class: Vec<String>,
    /// Relabels every rendered 2D box (and its hidden GT) `Object`: class-agnostic boxes with an estimated
    /// prior, scored against all vehicles.
    #[arg(long)]
    class_agnostic: bool,
}

/// The class name every box gets with `--class-agnostic`.
const AGNOSTIC: &str = "Object";

/// Rewrites the `type` column of every label file of `data` to [`AGNOSTIC`] (DontCare kept).
fn relabel_class_agnostic(data: &Path) -> Result<(), Error> {
    for entry in std::fs::read_dir(data.join("label_02"))? {
        let path = entry?.path();
        let text = std::fs::read_to_string(&path)?;
        let lines: Vec<String> = text
            .lines()
            .map(|line| {
                let mut fields: Vec<&str> = line.split(' ').collect();
                if fields.len() > 2 && fields[2] != "DontCare" {
                    fields[2] = AGNOSTIC;
                }
                fields.join(" ")
            })
            .collect();
        std::fs::write(&path, lines.join("\n") + "\n")?;
    }
    Ok(())
}

/// Median height, width and length of the distinct GT objects of `class` (one size per track).
fn gt_sizes(data: &Path, names: &[String], class: &str) -> Result<(usize, [f64; 3]), Error> {
    let dataset = TrackingDataset::open(data)?;
    let mut sizes: std::collections::BTreeMap<(String, i64), [f64; 3]> = Default::default();
    for name in names {
        for l in dataset.load_sequence(name)?.labels {
            if l.object.class.as_str() == class && l.object.has_3d() {
                let d = l.object.dimensions;
                sizes.insert((name.clone(), l.track_id), [d.height, d.width, d.length]);
            }
        }
    }
    let median = |k: usize| {
        let mut v: Vec<f64> = sizes.values().map(|s| s[k]).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    Ok((sizes.len(), [median(0), median(1), median(2)]))
}

type Error = Box<dyn std::error::Error>;

fn quality(
    data: &Path,
    names: &[String],
    class: &str,
    labels: &dyn Fn(&str) -> Result<Vec<TrackedObject>, Error>,
) -> Result<(f64, f64, usize, usize), Error> {
    let dataset = TrackingDataset::open(data)?;
    let mut gt: Frames<GtObject> = Frames::new();
    let mut pred: Frames<KittiObject> = Frames::new();
    for name in names {
        let sequence = dataset.load_sequence(name)?;
        let meta = sequence.meta.clone().unwrap_or_default();
        for l in &sequence.labels {
            gt.entry(FrameKey::new(name, l.frame))
                .or_default()
                .push(GtObject {
                    object: l.object.clone(),
                    track_id: Some(l.track_id),
                    moving: meta.is_moving(l.track_id),
                });
        }
        for l in labels(name)? {
            pred.entry(FrameKey::new(name, l.frame))
                .or_default()
                .push(l.object);
        }
    }
    let eval = PseudoLabelConfig {
        bev_iou_thresholds: vec![0.5],
        error_match_iou: 0.5,
        max_distance: Some(50.0),
        motion: MotionFilter::Static,
        class: ba2det_data::kitti::ObjectClass::parse(class).ok_or_else(|| format!("--class {class:?}"))?,
        ..PseudoLabelConfig::default()
    };
    let q = pseudo_label_quality(&gt, &pred, &eval, |_| true);
    Ok((q.recall[0].recall, q.recall[0].precision, q.num_labels, q.num_gt))
}

fn rendered(seed: u64, args: &Args) -> Result<(), Error> {
    let (frames, sequences, min_agreement) = (args.frames, args.sequences, args.min_agreement);
    let dir = args.out.join(seed.to_string());
    let data = dir.join("data");
    let run = dir.join("run");
    let start = std::time::Instant::now();
    let scene: SceneKind = serde_json::from_value(serde_json::Value::String(args.scene.clone()))
        .map_err(|e| format!("--scene {}: {e}", args.scene))?;
    let synth = SynthConfig {
        seed,
        sequences,
        frames,
        scene,
        ..SynthConfig::default()
    };
    if !(args.reuse && data.join("label_02").is_dir()) {
        if data.is_dir() {
            std::fs::remove_dir_all(&data)?;
        }
        generate_dataset(&synth, &data, &mut |_| {})?;
        if args.class_agnostic {
            relabel_class_agnostic(&data)?;
        }
    }
    if args.no_poses {
        let poses = data.join("poses");
        if poses.is_dir() {
            std::fs::remove_dir_all(&poses)?;
        }
    }
    let names = TrackingDataset::open(&data)?.sequence_names();
    let render_s = start.elapsed().as_secs_f64();
    let mut config = match &args.config {
        Some(path) => Ba2detConfig::from_toml_file(path)?,
        None => Ba2detConfig::default(),
    };
    config.detector.data.train_sequences = names.clone();
    if let Some(a) = min_agreement {
        config.gba.min_agreement = a;
    }
    if let Some(a) = args.complete_agreement {
        config.pseudo.boxfit.completeness.min_agreement = a;
    }
    if args.legacy {
        // The settings before the 2D-agreement checks: no refinement, no gates, the old completeness limits.
        let boxfit = &mut config.pseudo.boxfit;
        boxfit.refine.enabled = false;
        boxfit.completeness.min_agreement = 0.0;
        boxfit.completeness.min_view_span_deg = 30.0;
        boxfit.completeness.min_points = 30;
        boxfit.completeness.min_extent_fraction = 0.8;
        config.gba.min_agreement = 0.0;
    }
    if args.no_select {
        config.gba.select_by_agreement = false;
    }
    let agreement = &mut config.pseudo.boxfit.agreement;
    if args.silhouette {
        agreement.silhouette_scale = [0.964, 0.967];
        agreement.outline = [0.17, 0.19];
    }
    if args.cabin {
        agreement.silhouette_scale = [1.0, 1.0];
        agreement.outline = [0.17, 0.19];
        agreement.cabin = Cabin::RENDERED_CAR;
        agreement.edge_inset_px = 0.5;
    }
    if let Some(s) = &args.silhouette_scale {
        if s.len() != 2 {
            return Err(format!("--silhouette-scale takes W,H, not {s:?}").into());
        }
        config.pseudo.boxfit.agreement.silhouette_scale = [s[0], s[1]];
    }
    if let Some(o) = &args.outline {
        if o.len() != 2 {
            return Err(format!("--outline takes CLEARANCE_M,WHEEL_INSET, not {o:?}").into());
        }
        config.pseudo.boxfit.agreement.outline = [o[0], o[1]];
    }
    if args.no_contact {
        config.pseudo.contact.enabled = false;
    }
    if args.no_refine_learned {
        config.gba.refine_learned = false;
    }
    let mut classes = args.classes.clone();
    let mut estimate = args.estimate.clone();
    if args.class_agnostic {
        classes = vec![AGNOSTIC.to_string()];
        estimate.push(AGNOSTIC.to_string());
        config.gba.classes = vec![AGNOSTIC.to_string()];
    }
    if classes.is_empty() {
        classes = vec!["Car".to_string()];
    }
    for class in &estimate {
        config
            .pseudo
            .boxfit
            .priors
            .insert(class.clone(), ba2det_geom::boxfit::PriorSetting::Estimate);
    }
    if !args.gba_class.is_empty() {
        config.gba.classes = args.gba_class.clone();
    }
    config.validate()?;
    let options = StageOptions {
        fresh: !args.reuse,
        ..StageOptions::default()
    };
    let summary = run_gba(&run, &data, &config, &ba2det_train::default_device(), &options)?;
    println!("seed {seed} (rendered, {sequences} × {frames} frames, render {render_s:.0} s):");
    for line in summary.to_string().lines() {
        println!("  | {line}");
    }
    let layout = RunLayout::new(&run);
    let from_set = |set: PathBuf| {
        move |name: &str| -> Result<Vec<TrackedObject>, Error> { Ok(read_label_set(&set, name)?.0) }
    };
    for e in &summary.priors {
        let (n, truth) = gt_sizes(&data, &names, &e.class)?;
        let m = &e.prior.mean;
        println!(
            "  prior of {}: estimated h × w × l {:.2} × {:.2} × {:.2} m from {} fits; hidden GT median {:.2} × {:.2} × \
             {:.2} m over {n} objects",
            e.class, m.height, m.width, m.length, e.objects, truth[0], truth[1], truth[2]
        );
    }
    // The box fit as the stage ran it: its resolved config (estimated priors in place).
    let resolved = Ba2detConfig::from_toml_file(&layout.config_file())?;
    let fitted_config = PseudoConfig {
        incomplete: IncompletePolicy::FittedBox,
        ..resolved.pseudo.clone()
    };
    let dataset = TrackingDataset::open(&data)?;
    let mut fitted_cache: std::collections::BTreeMap<String, Vec<TrackedObject>> = Default::default();
    for name in &names {
        let recon_path = layout.reconstruction_file(name);
        let labels = if recon_path.is_file() {
            let recon: Reconstruction = ba2det_data::io::read_json(&recon_path)?;
            let frames = frame_labels(&dataset.load_sequence(name)?);
            pseudo_label(name, &recon, &frames, &fitted_config)?.labels
        } else {
            Vec::new()
        };
        fitted_cache.insert(name.clone(), labels);
    }
    let all_fitted_labels = |name: &str| -> Result<Vec<TrackedObject>, Error> {
        Ok(fitted_cache.get(name).cloned().unwrap_or_default())
    };
    let gt = ba2det_eval::labels::read_ground_truth(&data, &names)?;
    let scoring = ba2det_eval::labels::LabelScoring {
        max_distance: 50.0,
        far_distance: 75.0,
    };
    let all = ba2det_eval::labels::label_set_quality(&gt, &layout.gba_labels(), &names, &scoring)?;
    println!(
        "  RUN/pseudo, all cars ≤ 50 m: recall {:.3} (static {:.3}, moving {:.3}) at precision {:.3} ({} labels, {} GT)",
        all.recall, all.recall_static, all.recall_moving, all.precision, all.labels, all.gt
    );
    if args.lba {
        if let Some(steps) = args.max_steps {
            config.detector.max_steps = Some(steps);
        }
        let t = std::time::Instant::now();
        ba2det_train::stages::lba::run_lba(&run, &data, &config, &ba2det_train::default_device(), &options)?;
        let lba = ba2det_eval::labels::label_set_quality(&gt, &layout.lba_labels(), &names, &scoring)?;
        println!(
            "  RUN/pseudo-lba, all cars ≤ 50 m: recall {:.3} (static {:.3}, moving {:.3}) at precision {:.3} ({} labels; lba stage {:.0} s)",
            lba.recall,
            lba.recall_static,
            lba.recall_moving,
            lba.precision,
            lba.labels,
            t.elapsed().as_secs_f64()
        );
    }
    for class in &classes {
        let boxfit = quality(&data, &names, class, &from_set(layout.boxfit_labels()))?;
        let learned = quality(&data, &names, class, &from_set(layout.gba_labels()))?;
        let all_fitted = quality(&data, &names, class, &all_fitted_labels)?;
        let gba = if resolved.gba.classes.contains(class) {
            "box fit + G_θ"
        } else {
            "box fit + contacts"
        };
        for (what, (recall, precision, n, gt)) in [
            ("box fit only (complete)", boxfit),
            (gba, learned),
            ("all fitted (prior-completed)", all_fitted),
        ] {
            println!(
                "  {class:<7} {what:<30} recall {recall:.3}  precision {precision:.3}  ({n} 3D lines vs {gt} static GT \
                 lines ≤ 50 m)"
            );
        }
    }
    Ok(())
}

/// Object-level recall / precision of world boxes against a synthetic scene's static cars within 50 m.
fn score(scene: &SyntheticScene, boxes: &[Box3d]) -> (f64, f64, usize, usize) {
    let near = |b: &Box3d| scene.distance_to_trajectory(&b.bottom_center) <= 50.0;
    let truth: Vec<Box3d> = scene
        .objects
        .iter()
        .filter(|o| !o.moving)
        .map(|o| o.boxes_in_world[0])
        .filter(near)
        .collect();
    let boxes: Vec<&Box3d> = boxes.iter().filter(|b| near(b)).collect();
    let recalled = truth
        .iter()
        .filter(|t| boxes.iter().any(|b| bev_iou(b, t) >= 0.5))
        .count();
    let right = boxes
        .iter()
        .filter(|b| truth.iter().any(|t| bev_iou(b, t) >= 0.5))
        .count();
    (
        recalled as f64 / truth.len().max(1) as f64,
        right as f64 / boxes.len().max(1) as f64,
        boxes.len(),
        truth.len(),
    )
}

fn reconstruction_level(seed: u64, sequences: usize) -> Result<(), Error> {
    let pseudo = PseudoConfig::default();
    let config = GbaConfig::default();
    let scene = |s: u64| -> Result<(SyntheticScene, LabelledSequence), Error> {
        let scene = SyntheticScene::generate(&SceneConfig {
            seed: s,
            ..SceneConfig::default()
        })?;
        let seq = LabelledSequence::from_boxes(
            &format!("{s}"),
            scene.reconstruction.clone(),
            &scene.boxes_per_frame,
            &pseudo,
        )?;
        Ok((scene, seq))
    };
    let train: Vec<LabelledSequence> = (0..sequences as u64)
        .map(|k| scene(seed * 100 + k).map(|(_, s)| s))
        .collect::<Result<_, _>>()?;
    let class = "Car";
    let objects = complete_objects(&train, class);
    let prior = *pseudo
        .boxfit
        .prior(class)
        .ok_or_else(|| format!("no size prior for {class}"))?;
    let device = ba2det_train::default_device();
    let (model, model_config, report) =
        train_learner(&objects, &config, &prior, &pseudo.boxfit, &device, false)?;
    let learner = ClassLearner {
        class: class.to_string(),
        model,
        config: model_config,
    };
    let (truth, held_out) = scene(seed * 100 + 99)?;
    let (learned, asked) = complete_sequence(&held_out, &learner, &config, &pseudo.boxfit, &device)?;
    let records = &held_out.result.provenance.objects;
    let complete: Vec<Box3d> = records
        .iter()
        .filter(|r| r.provenance == ba2det_pipeline::pseudo::Provenance::Complete)
        .filter_map(|r| r.box_in_world)
        .collect();
    let mut with_learned = complete.clone();
    with_learned.extend(learned.iter().flatten().map(|l| l.box_in_world));
    let all_fitted: Vec<Box3d> = records.iter().filter_map(|r| r.box_in_world).collect();
    println!(
        "seed {seed} (reconstruction-level): G_θ trained on {} complete objects of {sequences} scenes in {:.0} s \
         (loss {:.3} → {:.3}); held-out scene: {} asked, {} confident",
        objects.len(),
        report.seconds,
        report.first_epoch_loss[0],
        report.last_epoch_loss[0],
        asked,
        learned.iter().flatten().count()
    );
    for (what, boxes) in [
        ("box fit only (complete)", &complete),
        ("box fit + G_θ", &with_learned),
        ("all fitted (prior-completed)", &all_fitted),
    ] {
        let (recall, precision, n, gt) = score(&truth, boxes);
        println!(
            "  {what:<30} recall {recall:.3}  precision {precision:.3}  ({n} boxes vs {gt} static cars ≤ 50 m)"
        );
    }
    Ok(())
}

fn main() -> Result<(), Error> {
    let args = Args::parse();
    let mut seeds = args.seeds.clone();
    if seeds.is_empty() {
        seeds = vec![401, 402];
    }
    for &seed in &seeds {
        if !args.rendered_only {
            reconstruction_level(seed, args.sequences)?;
        }
        rendered(seed, &args)?;
    }
    Ok(())
}
