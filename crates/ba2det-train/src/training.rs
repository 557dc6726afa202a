//! The supervised training run: data → batches → AdamW steps with warm-up + cosine, a checkpoint every
//! epoch, per-epoch validation, curves, and resumption.
//!
//! This is a custom loop in the shape of burn's `custom-training-loop` example rather than burn's `Learner`:
//! the run must stop on a NaN/inf loss naming the step and the last good checkpoint, skip (or stop on) bad
//! input files by name, validate with `ba2det-eval`'s detection metrics on decoded 3D boxes, and keep its
//! checkpoints in the SafeTensors + config form `ba2det-cli detect` loads — all of which would need custom
//! hooks around the `Learner`, while the loop is ~100 lines.
//!
//! ```text
//! RUN/
//!   config.toml                  the resolved TrainingConfig (written before step 0)
//!   checkpoints/epoch-NNN/       model.safetensors + model.json after each epoch, and the optimiser state:
//!                                optimizer.bpk (AdamW's moments and step counts, burnpack) + optimizer.json
//!                                (the parameter ids the state is keyed by, in module order: stable ids,
//!                                see [`with_stable_param_ids`])
//!   checkpoints/latest.json      the newest checkpoint, epochs done and step (what --resume reads)
//!   model/                       the final checkpoint
//!   train_log.csv, validation.csv, curves.png
//!   summary.json                 the TrainSummary, written last (its presence marks a finished run)
//! ```
//!
//! **Exact resume.** A run killed at any moment and resumed with `--resume` ends with the same weights, bit for
//! bit, as one never interrupted: it restarts after the last finished epoch from that epoch's weights (batch-norm
//! statistics included) and AdamW state, and every random choice is a pure function of the config's `seed`, the
//! epoch and the item (the shuffle is seeded per epoch, the augmentation per item; the network draws no random
//! numbers while training), so the RNG state needs no saving. The logs are written before the checkpoint and
//! cut back to the checkpoint's step on resume.
//!
//! The labels come from the dataset's 3D ground truth ([`train_supervised`]) or from a label set folder of
//! pseudo labels ([`train_detector`] with [`LabelSource::LabelSet`]); validation always scores against the
//! dataset's 3D ground truth of the validation sequences.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{read_json, write_atomic, write_json_atomic};
use ba2det_data::kitti::TrackingDataset;
use ba2det_model::{Detector, DetectorConfig, LOSS_NAMES, save_checkpoint};
use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::TrainError;
use crate::batcher::{DetectionBatch, DetectionBatcher, for_each_batch};
use crate::config::{OptimizerConfig, TrainingConfig};
use crate::curves::{Series, read_csv_rows, write_csv, write_curves_png};
use crate::data_parallel::DataParallel;
use crate::dataset::{DetectionDataset, split_sequences};
use crate::validation::{ValidationMetrics, predict_items, score};

/// Folder of the per-epoch checkpoints inside the run folder.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// Folder of the final checkpoint inside the run folder.
pub const FINAL_MODEL_DIR: &str = "model";
/// The resolved config inside the run folder.
pub const RUN_CONFIG_FILE: &str = "config.toml";

/// Options of a run that are not part of the config.
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Continue from `RUN/checkpoints/latest.json`: weights, AdamW state, epoch and step (see the module docs).
    pub resume: bool,
    /// Skip unreadable sequences and images with a warning instead of stopping.
    pub skip_bad: bool,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Epochs completed (including earlier runs resumed from).
    pub epochs: usize,
    /// Optimiser steps in total.
    pub steps: usize,
    /// Training frames.
    pub train_frames: usize,
    /// Validation frames.
    pub val_frames: usize,
    /// The final checkpoint folder.
    pub checkpoint: PathBuf,
    /// Validation after each validated epoch (1-based epoch, metrics).
    pub validation: Vec<(usize, ValidationMetrics)>,
    /// Wall time of this invocation, seconds.
    pub seconds: f64,
    /// Mean optimiser steps per second in this invocation.
    pub steps_per_second: f64,
}

/// Where the training labels come from.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum LabelSource {
    /// The dataset's own `label_02` (3D ground truth, every heading known).
    #[default]
    GroundTruth,
    /// A label set folder (`DIR/label_02/SSSS.txt` + `DIR/heading/SSSS.json`, see
    /// [`ba2det_pipeline::labels`]): pseudo labels, some 2D-only, some with a heading known only modulo π.
    LabelSet(PathBuf),
}

/// The summary a finished run leaves in its folder.
pub const SUMMARY_FILE: &str = "summary.json";

/// `checkpoints/latest.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LatestCheckpoint {
    epochs_done: usize,
    step: usize,
    checkpoint: PathBuf,
    /// The validations of the epochs done, so that a resumed run's summary lists them as an uninterrupted
    /// run's does (absent from the files of earlier versions).
    #[serde(default)]
    validation: Vec<(usize, ValidationMetrics)>,
}

const TRAIN_LOG: &str = "train_log.csv";
const VALIDATION_LOG: &str = "validation.csv";
const VALIDATION_HEADER: &str = "epoch,let_ap,ap3d_05,frames,gt_objects,predictions";

/// A stable per-item seed for the augmentation of item `index` in `epoch`.
fn item_seed(seed: u64, epoch: usize, index: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((epoch as u64) << 32) ^ index as u64
}

/// Trains the detector with full 3D supervision on the KITTI tracking folder `data_root`, writing into `run`.
///
/// `device` is a plain device (flex, ndarray, wgpu or cuda); training runs on its autodiff decorator.
///
/// # Errors
/// Config/selection errors; a dataset or image file that cannot be read (named; skipped with `skip_bad`);
/// [`TrainError::NonFiniteLoss`] naming the step and the last good checkpoint; run-folder write errors.
pub fn train_supervised(
    run: &Path,
    data_root: &Path,
    config: &TrainingConfig,
    device: &Device,
    options: &TrainOptions,
) -> Result<TrainSummary, TrainError> {
    train_detector(run, data_root, &LabelSource::GroundTruth, config, device, options)
}

/// Trains the detector on the KITTI tracking folder `data_root` (images, calibration) with the training labels
/// from `labels`, writing into `run`; validation scores the dataset's 3D ground truth of the validation
/// sequences. With a label set, each object's heading comes from the set's heading file (the orientation-flip
/// loss for modulo-π tracks) and objects without 3D fields get only the heatmap and 2D terms.
///
/// # Errors
/// As [`train_supervised`]; a label-set file that is missing or malformed, named.
pub fn train_detector(
    run: &Path,
    data_root: &Path,
    labels: &LabelSource,
    config: &TrainingConfig,
    device: &Device,
    options: &TrainOptions,
) -> Result<TrainSummary, TrainError> {
    let start = Instant::now();
    config.validate().map_err(|reason| TrainError::Config {
        path: run.join(RUN_CONFIG_FILE),
        reason,
    })?;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io("creating", run, e))?;
    // The summary marks a finished run; this invocation's config replaces the old one before any step.
    let summary_path = run.join(SUMMARY_FILE);
    if summary_path.is_file() {
        std::fs::remove_file(&summary_path).map_err(|e| TrainError::io("removing", &summary_path, e))?;
    }
    let config_path = run.join(RUN_CONFIG_FILE);
    let toml = config.to_toml().map_err(|reason| TrainError::Config {
        path: config_path.clone(),
        reason,
    })?;
    write_atomic(&config_path, toml.as_bytes())?;

    let dataset = TrackingDataset::open(data_root)?;
    let (train_names, val_names) = split_sequences(
        &dataset.sequence_names(),
        &config.data.train_sequences,
        &config.data.val_sequences,
    )?;
    let train = match labels {
        LabelSource::GroundTruth => DetectionDataset::from_tracking(
            &dataset,
            &train_names,
            config.data.train_frame_step,
            options.skip_bad,
        )?,
        LabelSource::LabelSet(dir) => DetectionDataset::from_label_set(
            &dataset,
            dir,
            &train_names,
            config.data.train_frame_step,
            options.skip_bad,
        )?,
    };
    let val =
        DetectionDataset::from_tracking(&dataset, &val_names, config.data.val_frame_step, options.skip_bad)?;
    if train.items().is_empty() {
        return Err(TrainError::Selection(format!(
            "no training frames in sequences {train_names:?}"
        )));
    }
    tracing::info!(
        "training on {} frames of {:?} ({}), validating on {} frames of {:?}",
        train.items().len(),
        train_names,
        match labels {
            LabelSource::GroundTruth => "3D ground truth".to_string(),
            LabelSource::LabelSet(dir) => format!("labels of {}", dir.display()),
        },
        val.items().len(),
        val_names
    );

    let train_device = device.clone().autodiff();
    let devices = crate::data_parallel::training_devices(device, config.devices).map_err(|reason| {
        TrainError::Config {
            path: config_path.clone(),
            reason,
        }
    })?;
    // One device: the plain step below. Several: burn's multi-device step (`crate::data_parallel`).
    let parallel =
        (devices.len() > 1).then(|| DataParallel::new(devices.into_iter().map(Device::autodiff).collect()));
    if let Some(p) = &parallel {
        tracing::info!(
            "each batch is split over {} devices: {:?}",
            p.devices().len(),
            p.devices()
        );
    }
    let latest_path = run.join(CHECKPOINTS_DIR).join("latest.json");
    let mut optim = optimizer(&config.optimizer);
    let (mut model, first_epoch, mut step, mut last_checkpoint, mut validation) =
        if options.resume && latest_path.is_file() {
            let latest: LatestCheckpoint = read_json(&latest_path)?;
            let (model, saved) = ba2det_model::load_checkpoint(&latest.checkpoint, &train_device)?;
            if saved != config.model {
                return Err(TrainError::Config {
                    path: latest.checkpoint.join(ba2det_model::checkpoint::CONFIG_FILE),
                    reason: "the checkpoint's model config differs from the run's config".into(),
                });
            }
            let model = with_stable_param_ids(model);
            optim = optim.load_record(load_optimizer_state(&latest.checkpoint, &model)?);
            tracing::info!(
                "resuming after epoch {} (step {}) from {}",
                latest.epochs_done,
                latest.step,
                latest.checkpoint.display()
            );
            (
                model,
                latest.epochs_done,
                latest.step,
                Some(latest.checkpoint),
                latest.validation,
            )
        } else {
            // Seeded so that two runs of one config start from the same weights (the backend's RNG may be global).
            train_device.seed(config.seed);
            (
                with_stable_param_ids(config.model.init(&train_device)),
                0,
                0,
                None,
                Vec::new(),
            )
        };

    let batch_size = config.data.batch_size;
    let batches_per_epoch = train.items().len().div_ceil(batch_size);
    let mut total_steps = config.epochs * batches_per_epoch;
    if let Some(max) = config.max_steps {
        total_steps = total_steps.min(max);
    }
    let batcher = DetectionBatcher::new(config.model.clone(), config.data.clone());
    let loss_header = format!("step,epoch,learning_rate,{}", LOSS_NAMES.join(","));
    // The logs are written before each checkpoint: rows past the checkpoint resumed from are redone.
    let (mut log_rows, mut val_rows) = if options.resume {
        let before = |rows: Vec<String>, limit: usize| -> Vec<String> {
            rows.into_iter()
                .filter(|r| {
                    r.split(',')
                        .next()
                        .and_then(|v| v.parse::<usize>().ok())
                        .is_some_and(|v| v < limit)
                })
                .collect()
        };
        (
            before(read_csv_rows(&run.join(TRAIN_LOG)), step),
            before(read_csv_rows(&run.join(VALIDATION_LOG)), first_epoch + 1),
        )
    } else {
        (Vec::new(), Vec::new())
    };
    let bar = ba2det_pipeline::progress::bar(options.progress, total_steps as u64, "", "steps", true);
    bar.set_position(step as u64);
    let steps_at_start = step;
    let items = train.items();

    let mut epoch = first_epoch;
    while epoch < config.epochs && step < total_steps {
        let mut order: Vec<usize> = (0..items.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            config.seed.wrapping_add(epoch as u64),
        ));
        let seed_of = |i: usize| item_seed(config.seed, epoch, i);
        // The model moves into the step and back, so that no second handle keeps AdamW from updating the
        // parameters in place.
        let mut current = Some(model);
        for_each_batch(
            &batcher,
            items,
            &order,
            batch_size,
            config.data.prefetch_batches,
            &seed_of,
            |results| {
                if step >= total_steps {
                    return Ok(false);
                }
                let mut loaded = Vec::with_capacity(results.len());
                for r in results {
                    match r {
                        Ok(l) => loaded.push(l),
                        Err(e) if options.skip_bad => bar.suspend(|| tracing::warn!("skipping: {e}")),
                        Err(e) => return Err(e),
                    }
                }
                if loaded.is_empty() {
                    return Ok(true);
                }
                let lr = config.optimizer.learning_rate_at(step, total_steps);
                let taken = current
                    .take()
                    .unwrap_or_else(|| unreachable!("the model is put back"));
                let (stepped, values) = match &parallel {
                    Some(p) => p.step(taken, &mut optim, &batcher, &loaded, &config.model, lr)?,
                    None => {
                        let batch = batcher.batch(&loaded, &train_device)?;
                        train_step(taken, &mut optim, &batch, &config.model, lr)
                    }
                };
                current = Some(stepped);
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(TrainError::NonFiniteLoss {
                        step,
                        epoch,
                        value: values[0],
                        last_checkpoint: last_checkpoint.clone(),
                    });
                }
                let terms: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
                log_rows.push(format!("{step},{epoch},{lr:.6e},{}", terms.join(",")));
                bar.set_message(format!("epoch {} loss {:.3}", epoch + 1, values[0]));
                bar.inc(1);
                step += 1;
                Ok(step < total_steps)
            },
        )?;
        model = current.unwrap_or_else(|| unreachable!("the model is put back"));
        epoch += 1;

        let inference = model.valid();
        let last_epoch = epoch >= config.epochs || step >= total_steps;
        let every = config.validation.every_epochs;
        if !val.items().is_empty() && every > 0 && (epoch % every == 0 || last_epoch) {
            let predictions = bar.suspend(|| {
                predict_items(
                    &inference.fused(),
                    &batcher,
                    val.items(),
                    &config.validation.decode,
                    batch_size,
                    device,
                )
            })?;
            let classes = crate::validation::detector_classes(&config.model);
            let m = score(
                val.items(),
                &predictions,
                config.validation.max_distance,
                &classes,
            );
            bar.suspend(|| {
                tracing::info!(
                    "epoch {epoch}: LET-AP@0.5 {:.3}, 3D AP@0.5 {:.3} ({} within {} m; {} GT, {} predictions)",
                    m.let_ap,
                    m.ap3d_05,
                    classes.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(", "),
                    config.validation.max_distance,
                    m.gt_objects,
                    m.predictions
                )
            });
            val_rows.push(format!(
                "{epoch},{:.6},{:.6},{},{},{}",
                m.let_ap, m.ap3d_05, m.frames, m.gt_objects, m.predictions
            ));
            validation.push((epoch, m));
        }
        write_curves(run, &loss_header, &log_rows, &val_rows)?;
        // Last: the checkpoint, then `latest.json` naming it (a kill before the rename resumes from the
        // previous epoch, whose logs are cut back to it).
        let checkpoint = run.join(CHECKPOINTS_DIR).join(format!("epoch-{epoch:03}"));
        save_checkpoint(&checkpoint, &inference, &config.model)?;
        save_optimizer_state(&checkpoint, &optim, &model)?;
        write_json_atomic(
            &latest_path,
            &LatestCheckpoint {
                epochs_done: epoch,
                step,
                checkpoint: checkpoint.clone(),
                validation: validation.clone(),
            },
        )?;
        last_checkpoint = Some(checkpoint);
    }
    bar.finish_and_clear();

    let final_dir = run.join(FINAL_MODEL_DIR);
    save_checkpoint(&final_dir, &model.valid(), &config.model)?;
    let seconds = start.elapsed().as_secs_f64();
    let summary = TrainSummary {
        epochs: epoch,
        steps: step,
        train_frames: items.len(),
        val_frames: val.items().len(),
        checkpoint: final_dir,
        validation,
        seconds,
        steps_per_second: (step - steps_at_start) as f64 / seconds.max(1e-9),
    };
    write_json_atomic(&summary_path, &summary)?;
    Ok(summary)
}

/// The optimiser state file inside a checkpoint folder (burnpack, AdamW's moments and step counts).
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
/// The parameter ids of [`OPTIMIZER_FILE`] in module order, inside a checkpoint folder.
pub const OPTIMIZER_IDS_FILE: &str = "optimizer.json";

/// `optimizer.json`: the ids the optimiser state is keyed by, in the order the module visits its parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptimizerIds {
    param_ids: Vec<u64>,
}

/// Collects the ids of a module's float parameters in visiting order.
struct CollectIds(Vec<u64>);

impl burn::module::ModuleVisitor for CollectIds {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        self.0.push(param.id.val());
    }
}

/// Gives a module's float parameters the ids `ids`, in visiting order.
struct AssignIds<'a> {
    ids: &'a [u64],
    seen: usize,
}

impl burn::module::ModuleMapper for AssignIds<'_> {
    fn map_float<const D: usize>(
        &mut self,
        mut param: burn::module::Param<Tensor<D>>,
    ) -> burn::module::Param<Tensor<D>> {
        if let Some(&id) = self.ids.get(self.seen) {
            param.id = burn::module::ParamId::from(id);
        }
        self.seen += 1;
        param
    }
}

/// The first of the ids [`with_stable_param_ids`] gives (`ba2d` in ASCII, then the parameter's index).
pub const STABLE_PARAM_ID_BASE: u64 = 0x6261_3264_0000_0000;

/// `model` with its float parameters numbered [`STABLE_PARAM_ID_BASE`] + their index in visiting order, instead
/// of burn's random ids: the optimiser state is keyed by these ids, so that two runs (and a resumed one) write
/// the same bytes and a checkpoint's state fits the network rebuilt from it.
pub fn with_stable_param_ids(model: Detector) -> Detector {
    let mut count = CollectIds(Vec::new());
    model.visit(&mut count);
    let ids: Vec<u64> = (0..count.0.len() as u64)
        .map(|i| STABLE_PARAM_ID_BASE + i)
        .collect();
    model.map(&mut AssignIds { ids: &ids, seen: 0 })
}

/// Saves `optim`'s state for `model` into the checkpoint folder `dir`: [`OPTIMIZER_FILE`] with its tensors in
/// name order (burn writes them in hash-map order, which differs between runs) and [`OPTIMIZER_IDS_FILE`], each
/// atomically.
///
/// # Errors
/// [`TrainError::Checkpoint`] or a dataset I/O error naming the file.
fn save_optimizer_state(dir: &Path, optim: &ModuleOptimizer, model: &Detector) -> Result<(), TrainError> {
    use burn::store::burn_pack::{Reader, Writer};
    let path = dir.join(OPTIMIZER_FILE);
    let checkpoint_error = |reason: String| TrainError::Checkpoint {
        path: path.clone(),
        reason,
    };
    let bytes = optim
        .to_record()
        .into_bytes()
        .map_err(|e| checkpoint_error(e.to_string()))?;
    let reader = Reader::from_bytes(bytes).map_err(|e| checkpoint_error(e.to_string()))?;
    let scalars = reader.scalars().clone();
    let metadata = reader.metadata().clone();
    let mut tensors = reader
        .into_tensors()
        .map_err(|e| checkpoint_error(e.to_string()))?;
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut writer = Writer::new(tensors);
    for (key, value) in &scalars {
        writer = writer.with_scalar(key, *value);
    }
    for (key, value) in &metadata {
        writer = writer.with_metadata(key, value);
    }
    let bytes = writer.into_bytes().map_err(|e| checkpoint_error(e.to_string()))?;
    write_atomic(&path, &bytes)?;
    write_json_atomic(
        &dir.join(OPTIMIZER_IDS_FILE),
        &OptimizerIds {
            param_ids: stable_ids(model),
        },
    )?;
    Ok(())
}

/// The ids [`with_stable_param_ids`] gave `model`'s parameters. The batch-norm running statistics keep ids of
/// their own (burn's `RunningState` ignores a mapper's id); they are not trained, so the optimiser state never
/// names them.
fn stable_ids(model: &Detector) -> Vec<u64> {
    let mut ids = CollectIds(Vec::new());
    model.visit(&mut ids);
    ids.0
        .into_iter()
        .filter(|id| id.wrapping_sub(STABLE_PARAM_ID_BASE) < 1 << 32)
        .collect()
}

/// Reads the optimiser state of the checkpoint folder `dir` for `model` (numbered by
/// [`with_stable_param_ids`]).
///
/// # Errors
/// [`TrainError::Checkpoint`] naming the file when it is missing, corrupt or made for another network.
fn load_optimizer_state(dir: &Path, model: &Detector) -> Result<burn::optim::OptimizerRecord, TrainError> {
    let path = dir.join(OPTIMIZER_FILE);
    let ids_path = dir.join(OPTIMIZER_IDS_FILE);
    let saved: OptimizerIds = read_json(&ids_path)?;
    let ids = stable_ids(model);
    if saved.param_ids != ids {
        return Err(TrainError::Checkpoint {
            path: ids_path,
            reason: format!(
                "the optimiser state is for another network: {} parameters, this one has {}",
                saved.param_ids.len(),
                ids.len()
            ),
        });
    }
    let bytes = std::fs::read(&path).map_err(|e| TrainError::io("reading", &path, e))?;
    burn::optim::OptimizerRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes)).map_err(|e| {
        TrainError::Checkpoint {
            path: path.clone(),
            reason: format!("cannot read the optimiser state: {e}"),
        }
    })
}

/// The run's AdamW with its weight decay and gradient clipping.
pub fn optimizer(config: &OptimizerConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(config.weight_decay as f32)
        .with_grad_clipping(
            config
                .clip_grad_norm
                .map(|c| GradientClippingConfig::Norm(c as f32)),
        )
        .init()
}

/// One optimiser step of the detector on `batch` (on an autodiff device) at learning rate `lr`: forward,
/// loss, backward and the optimiser update. Returns the updated model and the loss terms
/// ([`ba2det_model::DetectionLoss::values`]); when a term is not finite the model is returned unchanged (no update).
pub fn train_step(
    model: Detector,
    optim: &mut ModuleOptimizer,
    batch: &DetectionBatch,
    config: &DetectorConfig,
    lr: f64,
) -> (Detector, [f64; 7]) {
    let loss = model.forward_loss(batch.images.clone(), &batch.cameras, &batch.targets, config);
    let values = loss.values();
    if values.iter().any(|v| !v.is_finite()) {
        return (model, values);
    }
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    (optim.step(lr, model, grads), values)
}

/// Writes the CSV logs and `curves.png`.
fn write_curves(
    run: &Path,
    loss_header: &str,
    log_rows: &[String],
    val_rows: &[String],
) -> Result<(), TrainError> {
    write_csv(&run.join(TRAIN_LOG), loss_header, log_rows)?;
    write_csv(&run.join(VALIDATION_LOG), VALIDATION_HEADER, val_rows)?;
    let column = |rows: &[String], x: usize, y: usize| -> Vec<(f64, f64)> {
        rows.iter()
            .filter_map(|r| {
                let f: Vec<&str> = r.split(',').collect();
                Some((f.get(x)?.parse().ok()?, f.get(y)?.parse().ok()?))
            })
            .collect()
    };
    let mut series: Vec<Series> = LOSS_NAMES
        .iter()
        .enumerate()
        .map(|(i, name)| Series {
            name: format!("loss {name} (mean of 20 steps)"),
            x_label: "step".into(),
            y_label: "loss".into(),
            points: smooth(&column(log_rows, 0, 3 + i)),
        })
        .collect();
    series.push(Series {
        name: "validation LET-AP@0.5".into(),
        x_label: "epoch".into(),
        y_label: "LET-AP@0.5".into(),
        points: column(val_rows, 0, 1),
    });
    series.push(Series {
        name: "validation 3D AP@0.5".into(),
        x_label: "epoch".into(),
        y_label: "3D AP@0.5".into(),
        points: column(val_rows, 0, 2),
    });
    write_curves_png(&run.join("curves.png"), &series)
}

/// A running mean over 20 steps, so the curves show the trend.
fn smooth(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    const WINDOW: usize = 20;
    (0..points.len())
        .map(|i| {
            let lo = i.saturating_sub(WINDOW - 1);
            let mean = points[lo..=i].iter().map(|p| p.1).sum::<f64>() / (i - lo + 1) as f64;
            (points[i].0, mean)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_data::synth::render_and_open;

    fn tiny_dataset(root: &Path) {
        render_and_open(root, 1, 2, 3, 0.25).unwrap();
    }

    fn tiny_config() -> TrainingConfig {
        TrainingConfig {
            model: DetectorConfig {
                input_width: 128,
                input_height: 64,
                neck_channels: 16,
                head_channels: 16,
                ..DetectorConfig::default()
            },
            data: crate::DataConfig {
                batch_size: 2,
                ..crate::DataConfig::default()
            },
            epochs: 1,
            max_steps: Some(2),
            ..TrainingConfig::default()
        }
    }

    #[test]
    fn a_short_run_writes_config_checkpoints_curves_and_resumes() {
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("data"), dir.path().join("run"));
        tiny_dataset(&data);
        let config = tiny_config();
        let summary =
            train_supervised(&run, &data, &config, &Device::default(), &TrainOptions::default()).unwrap();
        assert_eq!(summary.steps, 2);
        assert_eq!(summary.validation.len(), 1, "{summary:?}");
        for file in [
            "config.toml",
            "train_log.csv",
            "validation.csv",
            "curves.png",
            "model/model.safetensors",
            "model/model.json",
            "checkpoints/epoch-001/model.safetensors",
            "checkpoints/latest.json",
        ] {
            assert!(run.join(file).is_file(), "missing {file}");
        }
        let resolved = TrainingConfig::from_toml_file(&run.join(RUN_CONFIG_FILE)).unwrap();
        assert_eq!(resolved, config);
        // Resuming a finished run trains no further but keeps the log.
        let config2 = TrainingConfig {
            epochs: 2,
            max_steps: Some(3),
            ..config
        };
        let options = TrainOptions {
            resume: true,
            ..TrainOptions::default()
        };
        let resumed = train_supervised(&run, &data, &config2, &Device::default(), &options).unwrap();
        assert_eq!(resumed.steps, 3, "{resumed:?}");
        assert_eq!(read_csv_rows(&run.join(TRAIN_LOG)).len(), 3);
    }

    #[test]
    fn a_corrupt_image_stops_the_run_naming_it_or_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("data"), dir.path().join("run"));
        tiny_dataset(&data);
        // Cut inside the pixel data: the header (read when the sequence is loaded) is whole, the decoding of the
        // frame fails. (A file whose header does not read already fails the sequence's load, naming it, and
        // `skip_bad` skips that sequence.)
        let bad = data.join("image_02/0000/000001.png");
        let bytes = std::fs::read(&bad).unwrap();
        std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        let config = TrainingConfig {
            max_steps: Some(3),
            ..tiny_config()
        };
        let err =
            train_supervised(&run, &data, &config, &Device::default(), &TrainOptions::default()).unwrap_err();
        assert!(err.to_string().contains("image_02/0000/000001.png"), "{err}");
        let options = TrainOptions {
            skip_bad: true,
            ..TrainOptions::default()
        };
        let summary = train_supervised(&run, &data, &config, &Device::default(), &options).unwrap();
        assert!(summary.steps >= 1, "{summary:?}");
    }
}
