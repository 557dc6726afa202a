//! The one-command demo (`ba2det-cli demo`): generate the embedded synthetic dataset, run gba → lba → retrain
//! for each fraction of 3D ground truth, score every detector on held-out sequences and every stage's pseudo
//! labels against the hidden ground truth (with `demo.detector_ablation` also the method's ablation as trained
//! detectors), and write the report.
//!
//! ```text
//! OUT/data/                      the synthetic dataset (KITTI tracking layout; reused when synth.json matches)
//! OUT/config.toml                the resolved DemoRunConfig (training / held-out split filled in)
//! OUT/gt-000/, gt-010/, gt-100/  one run folder per GT fraction (RunLayout); the reconstructions of the first
//!                                run are copied into the later ones (they do not depend on the fraction)
//! OUT/gt-000/ablation/NAME/      with `demo.detector_ablation`: detectors trained on the box-fit labels
//!                                (`boxfit`), the lba labels (`lba-labels`), the last round's unfiltered labels
//!                                (`round-N-unfiltered`) of the run with the least 3D GT, and on the GT videos
//!                                alone (`gt-only`) of each run strictly between 0 and 100 % GT
//! OUT/overlay-gt-NNN.png         a held-out frame: GT 2D boxes (green), the run's final detector (magenta), BEV
//! OUT/report.md, OUT/metrics.json
//! ```
//!
//! A stage that fails (or is not built) is reported as missing with its error, and the stages after it in the
//! same run are skipped; nothing is filled in for it. A killed demo resumes: the dataset is reused when its
//! config matches, and every stage reuses the artefacts already in its run folder.
//!
//! The demo's own config and the file type of `configs/ba2det_*.toml` are in [`config`].

pub mod config;

use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{
    copy_atomic, read_json, remove_stale_temp_files, write_atomic, write_json_atomic, write_png_atomic,
};
use ba2det_data::kitti::TrackingDataset;
use ba2det_data::synth::{SynthConfig, generate_dataset};
use ba2det_pipeline::progress;
use burn::prelude::Device;

use crate::TrainError;
use crate::report::{
    DemoReport, DetectorRow, LabelRow, LabelScoring, StepTiming, evaluate_detector, label_set_quality,
    overlay_picture, read_ground_truth,
};
use crate::stages::lba::detector::detector_on;
use crate::stages::retrain::UNFILTERED_LABELS_DIR;
use crate::stages::{RunLayout, StageOptions, gt_sequences, run_gba, run_lba, run_retrain};
use crate::training::{FINAL_MODEL_DIR, LabelSource};

pub use self::config::{DemoConfig, DemoRunConfig};

/// The run folder name of a GT fraction: `gt-000`, `gt-010`, `gt-100`.
pub fn run_name(gt_fraction: f64) -> String {
    format!("gt-{:03}", (100.0 * gt_fraction).round() as i64)
}

/// Copies the folder `from` into `to` (files that exist in `to` are kept), each file atomically so that a killed
/// copy leaves no truncated file to be kept by the next one.
fn copy_tree(from: &Path, to: &Path) -> Result<(), TrainError> {
    std::fs::create_dir_all(to).map_err(|e| TrainError::io("creating", to, e))?;
    let list = |e| TrainError::io("listing", from, e);
    for entry in std::fs::read_dir(from).map_err(list)? {
        let path = entry.map_err(list)?.path();
        let target = to.join(path.file_name().unwrap_or_default());
        if path.is_dir() {
            copy_tree(&path, &target)?;
        } else if !target.exists() {
            copy_atomic(&path, &target)?;
        }
    }
    Ok(())
}

/// Generates the dataset unless `data` already holds the one `synth` describes.
fn prepare_dataset(data: &Path, synth: &SynthConfig, options: &StageOptions) -> Result<bool, TrainError> {
    // `synth.json` is written last: it marks a finished dataset (a killed generator leaves none).
    let existing: Option<SynthConfig> = read_json(&data.join(ba2det_data::synth::SYNTH_CONFIG_FILE)).ok();
    if !options.fresh && existing.as_ref() == Some(synth) && data.join("label_02").is_dir() {
        return Ok(false);
    }
    let progress = progress::bar(
        options.progress,
        (synth.total_sequences() * synth.frames) as u64,
        "synthetic dataset",
        "frames",
        false,
    );
    generate_dataset(synth, data, &mut |p| progress.set_position(p.frames_done as u64)).map_err(
        |source| TrainError::Synth {
            root: data.to_path_buf(),
            source,
        },
    )?;
    progress.finish_and_clear();
    Ok(true)
}

/// The outcome of one stage of one run.
#[derive(Debug, Clone)]
enum Outcome {
    Done,
    Failed(String),
    Skipped(String),
}

impl Outcome {
    fn text(&self) -> String {
        match self {
            Self::Done => "done".into(),
            Self::Failed(e) => format!("failed: {e}"),
            Self::Skipped(e) => format!("skipped: {e}"),
        }
    }

    fn missing(&self) -> Option<String> {
        match self {
            Self::Done => None,
            Self::Failed(e) | Self::Skipped(e) => Some(e.clone()),
        }
    }
}

/// Runs the demo into `out` with `config` (its `demo` section says what to generate and compare, its `stages`
/// how every run is made); `command` is recorded in the report.
///
/// # Errors
/// [`TrainError::Config`] for an invalid section (every section is checked before any work starts); dataset,
/// picture and report write errors. Errors of a stage do not stop the demo: they are reported as missing rows.
pub fn run_demo(
    out: &Path,
    config: &DemoRunConfig,
    command: &str,
    device: &Device,
    options: &StageOptions,
) -> Result<DemoReport, TrainError> {
    let start = Instant::now();
    let demo = &config.demo;
    let config_error = |reason: String| TrainError::Config {
        path: out.join("config.toml"),
        reason,
    };
    config.validate().map_err(config_error)?;
    std::fs::create_dir_all(out).map_err(|e| TrainError::io("creating", out, e))?;
    // What a killed demo left half-written (the finished files it wrote are reused below).
    remove_stale_temp_files(out)?;
    let mut report = DemoReport {
        command: command.to_string(),
        max_distance: demo.max_distance,
        ..DemoReport::default()
    };

    // The dataset and the split.
    let data = out.join("data");
    let t = Instant::now();
    let generated = prepare_dataset(&data, &demo.synth, options)?;
    report.timings.push(StepTiming {
        run: "data".into(),
        step: "synthetic dataset".into(),
        seconds: t.elapsed().as_secs_f64(),
        outcome: if generated { "done" } else { "reused" }.into(),
    });
    let names = TrackingDataset::open(&data)?.sequence_names();
    let split = names.len().saturating_sub(demo.held_out_sequences);
    let (train, held_out) = (names[..split].to_vec(), names[split..].to_vec());
    let s = &demo.synth;
    report.dataset = format!(
        "synthetic (seed {}), {} training + {} held-out sequences of {} frames at {}×{} px",
        s.seed,
        train.len(),
        held_out.len(),
        s.frames,
        (ba2det_data::synth::KITTI_WIDTH as f64 * s.scale).round(),
        (ba2det_data::synth::KITTI_HEIGHT as f64 * s.scale).round()
    );
    report.held_out = held_out.clone();
    let mut resolved = config.clone();
    resolved.stages.detector.data.train_sequences = train.clone();
    resolved.stages.detector.data.val_sequences = held_out.clone();
    let toml = resolved.to_toml().map_err(config_error)?;
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    let base = resolved.stages.clone();

    // The runs.
    let mut runs: Vec<(f64, PathBuf, [Outcome; 3])> = Vec::new();
    for &fraction in &demo.gt_fractions {
        let run = out.join(run_name(fraction));
        let mut c = base.clone();
        c.gt_fraction = fraction;
        if let Some((_, first, _)) = runs.first() {
            let recon = RunLayout::new(first).reconstruction_root();
            if recon.is_dir() {
                copy_tree(&recon, &RunLayout::new(&run).reconstruction_root())?;
            }
        }
        let name = run_name(fraction);
        let mut outcomes = [
            Outcome::Skipped("not run".into()),
            Outcome::Skipped("not run".into()),
            Outcome::Skipped("not run".into()),
        ];
        type StageFn<'a> = Box<dyn Fn() -> Result<String, TrainError> + 'a>;
        let stages: [(&str, StageFn); 3] = [
            (
                "gba",
                Box::new(|| run_gba(&run, &data, &c, device, options).map(|s| s.to_string())),
            ),
            (
                "lba",
                Box::new(|| run_lba(&run, &data, &c, device, options).map(|s| s.to_string())),
            ),
            (
                "retrain",
                Box::new(|| run_retrain(&run, &data, &c, device, options).map(|s| s.to_string())),
            ),
        ];
        for (i, (stage, call)) in stages.iter().enumerate() {
            let t = Instant::now();
            let previous_failed = i > 0 && !matches!(outcomes[i - 1], Outcome::Done);
            outcomes[i] = if previous_failed {
                Outcome::Skipped(format!(
                    "needs the {} stage: {}",
                    stages[i - 1].0,
                    outcomes[i - 1].missing().unwrap_or_default()
                ))
            } else {
                if options.progress {
                    eprintln!("demo {name}: stage {stage}");
                }
                match call() {
                    Ok(summary) => {
                        if options.progress {
                            eprintln!("{summary}");
                        }
                        Outcome::Done
                    }
                    Err(e) => {
                        tracing::warn!("demo {name}: stage {stage} failed: {e}");
                        Outcome::Failed(e.to_string())
                    }
                }
            };
            report.timings.push(StepTiming {
                run: name.clone(),
                step: stage.to_string(),
                seconds: t.elapsed().as_secs_f64(),
                outcome: outcomes[i].text(),
            });
        }
        drop(stages);
        runs.push((fraction, run, outcomes));
    }

    // Every detector on the held-out sequences.
    let rounds = config.stages.retrain.rounds;
    let progress = progress::bar(
        options.progress,
        (runs.len() * (rounds + 1)) as u64,
        "held-out evaluation",
        "detectors",
        false,
    );
    for (fraction, run, outcomes) in &runs {
        let layout = RunLayout::new(run);
        let gt_count = gt_sequences(&train, *fraction).len();
        let mut detectors = vec![("lba".to_string(), layout.lba_detector(), &outcomes[1])];
        for r in 1..=rounds {
            detectors.push((format!("round {r}"), layout.round_detector(r), &outcomes[2]));
        }
        let mut final_eval = None;
        for (label, dir, outcome) in detectors {
            let t = Instant::now();
            let weights = dir.join(FINAL_MODEL_DIR);
            let relative = weights
                .strip_prefix(out)
                .unwrap_or(&weights)
                .display()
                .to_string();
            let mut row = DetectorRow {
                gt_fraction: *fraction,
                gt_sequences: (gt_count, train.len()),
                detector: label.clone(),
                checkpoint: relative,
                metrics: None,
                missing: None,
            };
            if weights.join(ba2det_model::checkpoint::CONFIG_FILE).is_file() {
                match evaluate_detector(
                    &weights,
                    &data,
                    &held_out,
                    demo.eval_frame_step,
                    &config.stages.detector.validation.decode,
                    demo.max_distance,
                    device,
                ) {
                    Ok(e) => {
                        row.metrics = Some(e.metrics.clone());
                        final_eval = Some((label.clone(), e));
                    }
                    Err(e) => row.missing = Some(format!("evaluation failed: {e}")),
                }
            } else {
                row.missing = Some(
                    outcome
                        .missing()
                        .unwrap_or_else(|| format!("no checkpoint at {}", weights.display())),
                );
            }
            report.timings.push(StepTiming {
                run: run_name(*fraction),
                step: format!("evaluate {label}"),
                seconds: t.elapsed().as_secs_f64(),
                outcome: if row.metrics.is_some() { "done" } else { "missing" }.into(),
            });
            report.detectors.push(row);
            progress.inc(1);
        }
        // The overlay of the run's final detector on the middle frame of the first held-out sequence.
        if let Some((label, e)) = final_eval {
            let first: Vec<usize> = (0..e.items.len())
                .filter(|&i| e.items[i].sequence == held_out[0])
                .collect();
            if let Some(&i) = first.get(first.len() / 2) {
                let title = format!(
                    "{} % 3D GT, {label}: GT 2D boxes green, predictions magenta ({} {})",
                    (100.0 * fraction).round(),
                    e.items[i].sequence,
                    e.items[i].frame
                );
                let picture = overlay_picture(&e.items[i], &e.predictions[i], &e.heatmap_scores[i], &title)?;
                let file = format!("overlay-{}.png", run_name(*fraction));
                write_png_atomic(&out.join(&file), &picture)?;
                report.pictures.push((
                    file,
                    format!(
                        "Held-out frame, detector trained with {} % 3D GT ({label}); right: bird's-eye view, 10 m grid",
                        (100.0 * fraction).round()
                    ),
                ));
            }
            let curves = run.join(match label.strip_prefix("round ") {
                Some(r) => format!("round-{r}/detector/curves.png"),
                None => "lba/detector/curves.png".into(),
            });
            if curves.is_file() {
                report.pictures.push((
                    curves.strip_prefix(out).unwrap_or(&curves).display().to_string(),
                    format!(
                        "Training curves of the {} % GT run's final detector ({label})",
                        (100.0 * fraction).round()
                    ),
                ));
            }
        }
    }
    progress.finish_and_clear();

    // The pseudo-label ablation on the run with the least ground truth.
    if let Some((fraction, run, outcomes)) = runs.iter().min_by(|a, b| a.0.total_cmp(&b.0)) {
        let t = Instant::now();
        let layout = RunLayout::new(run);
        let gt_names = gt_sequences(&train, *fraction);
        let pseudo: Vec<String> = train.iter().filter(|n| !gt_names.contains(n)).cloned().collect();
        report.ablation_run = run_name(*fraction);
        let mut sets = vec![
            (
                "box fit (DoubleClustering)".to_string(),
                layout.boxfit_labels(),
                &outcomes[0],
            ),
            ("+ G_θ (gba stage)".to_string(), layout.gba_labels(), &outcomes[0]),
            (
                "+ tracking & local BA (lba stage)".to_string(),
                layout.lba_labels(),
                &outcomes[1],
            ),
        ];
        for r in 1..=rounds {
            sets.push((
                format!("+ retrain round {r}, 74–75 m filter"),
                layout.round_labels(r),
                &outcomes[2],
            ));
            if config.stages.retrain.write_unfiltered {
                sets.push((
                    format!("+ retrain round {r}, no 74–75 m filter"),
                    layout.round_dir(r).join(UNFILTERED_LABELS_DIR),
                    &outcomes[2],
                ));
            }
        }
        let scoring = LabelScoring {
            max_distance: demo.max_distance,
            far_distance: demo.far_distance,
        };
        let gt = if pseudo.is_empty() {
            None
        } else {
            Some(read_ground_truth(&data, &pseudo)?)
        };
        for (stage, dir, outcome) in sets {
            let relative = dir.strip_prefix(out).unwrap_or(&dir).display().to_string();
            let mut row = LabelRow {
                stage,
                labels: relative,
                quality: None,
                missing: None,
            };
            match &gt {
                None => row.missing = Some("every training video uses its 3D GT".into()),
                Some(_) if !dir.join("label_02").is_dir() => {
                    row.missing = Some(
                        outcome
                            .missing()
                            .unwrap_or_else(|| format!("no labels at {}", dir.display())),
                    )
                }
                Some(gt) => match label_set_quality(gt, &dir, &pseudo, &scoring) {
                    Ok(q) => row.quality = Some(q),
                    Err(e) => row.missing = Some(e.to_string()),
                },
            }
            report.labels.push(row);
        }
        report.timings.push(StepTiming {
            run: run_name(*fraction),
            step: "pseudo-label ablation".into(),
            seconds: t.elapsed().as_secs_f64(),
            outcome: "done".into(),
        });
    }

    if demo.detector_ablation {
        let ablation = Ablation {
            out,
            data: &data,
            train: &train,
            held_out: &held_out,
            config: &resolved,
            device,
            options,
        };
        ablation.run(&runs, &mut report)?;
    }

    report.total_seconds = start.elapsed().as_secs_f64();
    write_json_atomic(&out.join("metrics.json"), &report)?;
    write_atomic(&out.join("report.md"), report.to_markdown().as_bytes())?;
    Ok(report)
}

/// The folder of the detector ablation's trainings in a run folder.
pub const ABLATION_DIR: &str = "ablation";

/// What the detector ablation (`demo.detector_ablation`) needs of the demo.
struct Ablation<'a> {
    out: &'a Path,
    data: &'a Path,
    train: &'a [String],
    held_out: &'a [String],
    /// The resolved config (training and held-out sequences filled in).
    config: &'a DemoRunConfig,
    device: &'a Device,
    options: &'a StageOptions,
}

/// Where a row of the detector ablation comes from.
enum AblationSource {
    /// A detector a run trained already (its folder).
    Existing(PathBuf),
    /// A detector to train into `target` on `labels`, over the training sequences `sequences`.
    Train {
        labels: LabelSource,
        sequences: Vec<String>,
        target: PathBuf,
    },
}

impl Ablation<'_> {
    /// Trains (or reuses) and scores every row of the ablation into `report.detector_ablation`; a row whose
    /// labels or training are missing is reported as missing.
    ///
    /// # Errors
    /// Dataset errors; report write errors. Training and evaluation errors become missing rows.
    fn run(&self, runs: &[(f64, PathBuf, [Outcome; 3])], report: &mut DemoReport) -> Result<(), TrainError> {
        let rounds = self.config.stages.retrain.rounds;
        let mut rows: Vec<(f64, String, AblationSource)> = Vec::new();
        // The method's rows need pseudo labels: a run with some videos without 3D GT.
        if let Some((fraction, run, _)) = runs
            .iter()
            .filter(|r| r.0 < 1.0)
            .min_by(|a, b| a.0.total_cmp(&b.0))
        {
            let layout = RunLayout::new(run);
            let all = self.train.to_vec();
            let train_on = |dir: PathBuf, name: &str| AblationSource::Train {
                labels: LabelSource::LabelSet(dir),
                sequences: all.clone(),
                target: run.join(ABLATION_DIR).join(name),
            };
            rows.push((
                *fraction,
                "box-fit labels only (DoubleClustering)".into(),
                train_on(layout.boxfit_labels(), "boxfit"),
            ));
            rows.push((
                *fraction,
                "+ G_θ: gba labels (the lba stage's detector)".into(),
                AblationSource::Existing(layout.lba_detector()),
            ));
            rows.push((
                *fraction,
                "+ tracking & local BA: lba labels".into(),
                train_on(layout.lba_labels(), "lba-labels"),
            ));
            for r in 1..=rounds {
                rows.push((
                    *fraction,
                    format!("+ self-retraining round {r} (74–75 m filter)"),
                    AblationSource::Existing(layout.round_detector(r)),
                ));
            }
            if rounds > 0 && self.config.stages.retrain.write_unfiltered {
                rows.push((
                    *fraction,
                    format!("+ self-retraining round {rounds}, no 74–75 m filter"),
                    train_on(
                        layout.round_dir(rounds).join(UNFILTERED_LABELS_DIR),
                        &format!("round-{rounds}-unfiltered"),
                    ),
                ));
            }
        }
        // The semi-supervised comparison: x % GT alone against x % GT + pseudo labels.
        for (fraction, run, _) in runs.iter().filter(|r| r.0 > 0.0 && r.0 < 1.0) {
            let percent = (100.0 * fraction).round();
            rows.push((
                *fraction,
                format!("{percent} % GT videos alone (no pseudo labels)"),
                AblationSource::Train {
                    labels: LabelSource::GroundTruth,
                    sequences: gt_sequences(self.train, *fraction),
                    target: run.join(ABLATION_DIR).join("gt-only"),
                },
            ));
            let layout = RunLayout::new(run);
            let last = if rounds > 0 {
                layout.round_detector(rounds)
            } else {
                layout.lba_detector()
            };
            rows.push((
                *fraction,
                format!("{percent} % GT + pseudo labels (the run's final detector)"),
                AblationSource::Existing(last),
            ));
        }
        let dataset = TrackingDataset::open(self.data)?;
        let progress = progress::bar(
            self.options.progress,
            rows.len() as u64,
            "detector ablation",
            "detectors",
            false,
        );
        for (fraction, label, source) in rows {
            let t = Instant::now();
            let gt_count = gt_sequences(self.train, fraction).len();
            let (dir, missing) = match source {
                AblationSource::Existing(dir) => (dir, None),
                AblationSource::Train {
                    labels,
                    sequences,
                    target,
                } => {
                    let missing = self.train_one(&dataset, &labels, sequences, &target).err();
                    (target, missing)
                }
            };
            let weights = dir.join(FINAL_MODEL_DIR);
            let mut row = DetectorRow {
                gt_fraction: fraction,
                gt_sequences: (gt_count, self.train.len()),
                detector: label.clone(),
                checkpoint: weights
                    .strip_prefix(self.out)
                    .unwrap_or(&weights)
                    .display()
                    .to_string(),
                metrics: None,
                missing,
            };
            // A run's own detector was scored on the same held-out frames already.
            let scored = report
                .detectors
                .iter()
                .find(|d| d.checkpoint == row.checkpoint)
                .and_then(|d| d.metrics.clone());
            if row.missing.is_none() && scored.is_some() {
                row.metrics = scored;
            } else if row.missing.is_none() {
                if weights.join(ba2det_model::checkpoint::CONFIG_FILE).is_file() {
                    match evaluate_detector(
                        &weights,
                        self.data,
                        self.held_out,
                        self.config.demo.eval_frame_step,
                        &self.config.stages.detector.validation.decode,
                        self.config.demo.max_distance,
                        self.device,
                    ) {
                        Ok(e) => row.metrics = Some(e.metrics),
                        Err(e) => row.missing = Some(format!("evaluation failed: {e}")),
                    }
                } else {
                    row.missing = Some(format!("no checkpoint at {}", weights.display()));
                }
            }
            report.timings.push(StepTiming {
                run: run_name(fraction),
                step: format!("ablation: {label}"),
                seconds: t.elapsed().as_secs_f64(),
                outcome: row.missing.clone().unwrap_or_else(|| "done".into()),
            });
            report.detector_ablation.push(row);
            progress.inc(1);
        }
        progress.finish_and_clear();
        Ok(())
    }

    /// Trains (or reuses) one ablation detector into `target`: the run's detector config over `sequences`, its
    /// epochs scaled so that it takes as many optimiser steps as the runs' detectors. Returns why it is missing
    /// on failure.
    fn train_one(
        &self,
        dataset: &TrackingDataset,
        labels: &LabelSource,
        sequences: Vec<String>,
        target: &Path,
    ) -> Result<(), String> {
        if let LabelSource::LabelSet(dir) = labels
            && !dir.join("label_02").is_dir()
        {
            return Err(format!("no labels at {}", dir.display()));
        }
        if sequences.is_empty() {
            return Err("no training sequence".into());
        }
        let mut detector_config = self.config.stages.detector.clone();
        // The same number of optimiser steps as the runs' detectors: fewer training frames (the GT videos
        // alone) get proportionally more epochs.
        let frames = |names: &[String]| -> Result<usize, String> {
            names.iter().try_fold(0, |sum, name| {
                let sequence = dataset.load_sequence(name).map_err(|e| e.to_string())?;
                Ok(sum + sequence.frames.len())
            })
        };
        let (all, these) = (frames(self.train)?, frames(&sequences)?);
        if these == 0 {
            return Err("no training frame".into());
        }
        detector_config.epochs = ((detector_config.epochs * all) as f64 / these as f64)
            .round()
            .max(1.0) as usize;
        detector_config.data.train_sequences = sequences;
        if self.options.progress {
            eprintln!("demo ablation: training {}", target.display());
        }
        detector_on(
            target,
            labels,
            dataset,
            &detector_config,
            self.device,
            self.options,
        )
        .map(|_| ())
        .map_err(|e| {
            tracing::warn!("demo ablation: {} failed: {e}", target.display());
            e.to_string()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_folders_are_named_by_percent() {
        assert_eq!(run_name(0.0), "gt-000");
        assert_eq!(run_name(0.1), "gt-010");
        assert_eq!(run_name(1.0), "gt-100");
    }
}
