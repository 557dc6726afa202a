//! Data-parallel training steps on several devices, with burn-train's own multi-device step.
//!
//! [`DataParallel::step`] does what burn's `Learner` does with `ExecutionStrategy::MultiDevice(devices,
//! MultiDeviceOptim::OptimMainDevice)` for one batch (burn-train 0.22.1,
//! `learner/supervised/strategies/multi/epoch.rs`, `run_optim_main`): burn's
//! [`MultiDevicesTrainStep`] runs one worker thread per device, each forking the model onto its device and
//! running forward + backward on its shard; the gradients are moved to the first device
//! ([`GradientsParams::to_device`]), summed with burn's [`GradientsAccumulator`], and AdamW steps once there.
//!
//! ```text
//!   batch of B items ──split──▶ shard 0 (⌈B/N⌉) … shard N-1      each built on its own device
//!   MultiDevicesTrainStep:      worker 0 on device 0 … worker N-1 on device N-1   (forward + backward)
//!   gradients ──to_device(device 0)──▶ GradientsAccumulator (sum, in shard order) ──▶ one AdamW step
//! ```
//!
//! Each shard's loss is divided by the whole batch's object and peak counts
//! ([`DetectionTargets::from_shard_of`](ba2det_model::DetectionTargets::from_shard_of)), so the shards' losses
//! and gradients sum to the batch's. They are equal only where the network treats images independently:
//! in training, batch norm normalises each shard by its own statistics (burn has no synchronised batch norm),
//! and each worker updates the running statistics from its shard, which burn's `RunningState` averages over the
//! workers' threads. So N devices train the same model as one device up to batch norm's batch statistics — as
//! data-parallel training without synchronised batch norm does in every framework.
//!
//! On a CPU backend (flex, ndarray) burn has one device; several "devices" are then several workers on it,
//! which overlap the parts of a step that do not use every core.

use ba2det_model::{Detector, DetectorConfig};
use burn::data::dataloader::{DataLoaderIterator, Progress};
use burn::data::dataset::DatasetError;
use burn::optim::{GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::train::train::MultiDevicesTrainStep;
use burn::train::{InferenceStep, ItemLazy, TrainOutput, TrainStep};

use crate::TrainError;
use crate::batcher::{DetectionBatch, DetectionBatcher, LoadedItem};

/// The detector as burn-train's step traits see it (the traits are burn's and the detector is
/// `ba2det-model`'s, so the impls need a type of this crate).
#[derive(Module, Debug)]
pub struct ShardedDetector {
    /// The network.
    pub detector: Detector,
}

/// One device's part of a batch.
#[derive(Debug)]
pub struct Shard {
    /// Position of the shard in the batch.
    pub index: usize,
    /// The shard's tensors, on the worker's device, normalised by the whole batch's counts.
    pub batch: DetectionBatch,
    /// The detector's config (the loss weights).
    pub config: DetectorConfig,
}

/// A shard's loss terms ([`ba2det_model::DetectionLoss::values`]): its part of the batch's loss.
#[derive(Debug, Clone, Copy)]
pub struct ShardLoss {
    /// Position of the shard in the batch.
    pub index: usize,
    /// The loss terms in the order of [`ba2det_model::LOSS_NAMES`].
    pub values: [f64; 7],
}

impl ItemLazy for ShardLoss {
    fn sync(self) -> Result<Self, burn::tensor::ExecutionError> {
        Ok(self)
    }
}

impl TrainStep for ShardedDetector {
    type Input = Shard;
    type Output = ShardLoss;

    /// Forward and backward on one shard; no backward (empty gradients) when a loss term is not finite.
    fn step(&self, shard: Shard) -> TrainOutput<ShardLoss> {
        let b = &shard.batch;
        let loss = self
            .detector
            .forward_loss(b.images.clone(), &b.cameras, &b.targets, &shard.config);
        let values = loss.values();
        let grads = if values.iter().all(|v| v.is_finite()) {
            GradientsParams::from_grads(loss.total.backward(), &self.detector)
        } else {
            GradientsParams::new()
        };
        TrainOutput {
            grads,
            item: ShardLoss {
                index: shard.index,
                values,
            },
        }
    }
}

impl InferenceStep for ShardedDetector {
    type Input = Shard;
    type Output = ShardLoss;

    fn step(&self, shard: Shard) -> ShardLoss {
        let b = &shard.batch;
        let loss = self
            .detector
            .forward_loss(b.images.clone(), &b.cameras, &b.targets, &shard.config);
        ShardLoss {
            index: shard.index,
            values: loss.values(),
        }
    }
}

/// A data loader of one item: how a shard reaches burn's [`MultiDevicesTrainStep`], which takes one item from
/// each worker's loader per step.
struct OneShard(Option<Shard>);

impl Iterator for OneShard {
    type Item = Result<Shard, DatasetError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.0.take().map(Ok)
    }
}

impl DataLoaderIterator<Shard> for OneShard {
    fn progress(&self) -> Progress {
        Progress {
            items_processed: usize::from(self.0.is_none()),
            items_total: 1,
            unit: None,
        }
    }
}

/// The ranges of `len` items split into at most `parts` contiguous shards whose sizes differ by at most one
/// (the larger first); fewer shards when there are fewer items.
pub fn shard_ranges(len: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.clamp(1, len.max(1));
    let (size, extra) = (len / parts, len % parts);
    let mut start = 0;
    (0..parts)
        .map(|i| {
            let end = start + size + usize::from(i < extra);
            let range = start..end;
            start = end;
            range
        })
        .filter(|r| !r.is_empty())
        .collect()
}

/// Training steps split over several devices (see the module docs). Holds burn's worker threads, one per
/// device, for its lifetime.
pub struct DataParallel {
    devices: Vec<Device>,
    workers: MultiDevicesTrainStep<ShardedDetector>,
}

impl std::fmt::Debug for DataParallel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DataParallel")
            .field("devices", &self.devices)
            .finish_non_exhaustive()
    }
}

impl DataParallel {
    /// Workers on `devices` (autodiff devices; the first is where the optimiser runs). One device may be
    /// named more than once: it then has that many workers.
    ///
    /// # Panics
    /// If `devices` is empty (a bug: the config's `devices` is validated to be positive).
    pub fn new(devices: Vec<Device>) -> Self {
        assert!(!devices.is_empty(), "DataParallel::new: no devices");
        let workers = MultiDevicesTrainStep::new(&devices);
        Self { devices, workers }
    }

    /// The devices, the optimiser's first.
    pub fn devices(&self) -> &[Device] {
        &self.devices
    }

    /// The shards of `loaded` (one batch), each on its device.
    ///
    /// # Errors
    /// As [`DetectionBatcher::shard`].
    pub fn shards(
        &self,
        batcher: &DetectionBatcher,
        loaded: &[LoadedItem],
        config: &DetectorConfig,
    ) -> Result<Vec<Shard>, TrainError> {
        shard_ranges(loaded.len(), self.devices.len())
            .into_iter()
            .zip(&self.devices)
            .enumerate()
            .map(|(index, (range, device))| {
                Ok(Shard {
                    index,
                    batch: batcher.shard(&loaded[range], loaded, device)?,
                    config: config.clone(),
                })
            })
            .collect()
    }

    /// One optimiser step of `model` on the batch `loaded` split over the devices, at learning rate `lr`.
    /// Returns the updated model and the batch's loss terms (the sum of the shards'); when a term is not
    /// finite the model is returned unchanged (no update), as [`crate::training::train_step`] does.
    ///
    /// # Errors
    /// As [`DetectionBatcher::shard`]; [`TrainError::Device`] when a worker fails (its panic message).
    pub fn step(
        &self,
        model: Detector,
        optim: &mut ModuleOptimizer,
        batcher: &DetectionBatcher,
        loaded: &[LoadedItem],
        config: &DetectorConfig,
        lr: f64,
    ) -> Result<(Detector, [f64; 7]), TrainError> {
        let mut shards = self.shards(batcher, loaded, config)?.into_iter();
        // burn's step takes one loader per worker (it indexes them by worker); a batch with fewer items than
        // devices leaves the last workers an empty loader, and they sit that step out.
        let mut loaders: Vec<Box<dyn DataLoaderIterator<Shard>>> = self
            .devices
            .iter()
            .map(|_| Box::new(OneShard(shards.next())) as Box<dyn DataLoaderIterator<Shard>>)
            .collect();
        let module = ShardedDetector { detector: model };
        let (mut outputs, _) = self
            .workers
            .step(&mut loaders, &module)
            .map_err(|e| TrainError::Device(e.to_string()))?;
        let model = module.detector;
        merge_running_stats(&model);
        // Workers answer in the order they finish; summing in shard order keeps a run reproducible.
        outputs.sort_by_key(|o| o.output.item.index);
        let mut values = [0.0; 7];
        for o in &outputs {
            for (sum, v) in values.iter_mut().zip(o.output.item.values) {
                *sum += v;
            }
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Ok((model, values));
        }
        let main = &self.devices[0];
        let mut accumulator = GradientsAccumulator::<Detector>::new();
        for o in outputs {
            accumulator.accumulate(&model, o.output.grads.to_device(main, &model));
        }
        Ok((optim.step(lr, model, accumulator.grads()), values))
    }
}

/// Sets batch norm's running statistics of `model` to the mean of the workers' updates of this step.
///
/// burn keeps a running statistic's updates per thread ([`burn::module::RunningState`]) and merges them lazily:
/// a worker whose own update of the last step is still pending merges every pending one before it reads the
/// value, one whose update was already merged reads the value as it is. After a step that left a worker out
/// (a batch with fewer items than devices) it is a race which of the two a worker sees, so runs would not
/// repeat. Merging here, on the main thread after every step, leaves nothing pending: every worker starts each
/// step from the same value. `valid()` is burn's public way to merge (it syncs every running state in place,
/// for all clones of the model); the inference copy it returns is dropped.
fn merge_running_stats(model: &Detector) {
    drop(model.valid());
}

/// `n` training devices of the kind of `main` (a plain device), `main` first: on a backend with several
/// devices (CUDA, wgpu), `main` and the next ones burn enumerates; on a backend with one (flex, ndarray), `main`
/// `n` times, i.e. `n` workers on it.
///
/// # Errors
/// A message when `n` is 0, or when the backend has more than one device but fewer than `n`.
pub fn training_devices(main: &Device, n: usize) -> Result<Vec<Device>, String> {
    if n == 0 {
        return Err("devices must be positive, got 0".into());
    }
    if n == 1 {
        return Ok(vec![main.clone()]);
    }
    // The backends built in, in burn's priority order (the one `main` belongs to is found below).
    let kinds = [
        #[cfg(feature = "cuda")]
        burn::tensor::DeviceType::Cuda,
        #[cfg(feature = "wgpu")]
        burn::tensor::DeviceType::Wgpu,
        #[cfg(feature = "flex")]
        burn::tensor::DeviceType::Flex,
        #[cfg(feature = "ndarray")]
        burn::tensor::DeviceType::NdArray,
    ];
    let Some(same_kind) = kinds
        .into_iter()
        .map(|kind| Device::enumerate(kind).into_vec())
        .find(|k| k.contains(main))
    else {
        return Err(format!(
            "devices = {n}: burn does not list the device {main:?} among its devices, so no others of its kind \
             are known; use devices = 1"
        ));
    };
    if same_kind.len() == 1 {
        return Ok(vec![main.clone(); n]);
    }
    if same_kind.len() < n {
        return Err(format!(
            "devices = {n}, but the backend has {} devices: {same_kind:?}",
            same_kind.len()
        ));
    }
    let others = same_kind.into_iter().filter(|d| d != main);
    Ok(std::iter::once(main.clone()).chain(others).take(n).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DetectionDataset;
    use crate::training::{optimizer, with_stable_param_ids};
    use burn::module::{ModuleVisitor, Param};

    fn tiny_model() -> DetectorConfig {
        DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        }
    }

    /// Four loaded frames (no augmentation) of a one-sequence synthetic dataset in `dir`.
    fn four_frames(dir: &std::path::Path, config: &DetectorConfig) -> (DetectionBatcher, Vec<LoadedItem>) {
        let dataset = ba2det_data::synth::render_and_open(dir, 3, 1, 4, 0.25).unwrap();
        let frames = DetectionDataset::from_tracking(&dataset, &dataset.sequence_names(), 1, false).unwrap();
        let batcher = DetectionBatcher::new(config.clone(), crate::DataConfig::default());
        let items = frames
            .items()
            .iter()
            .map(|i| batcher.load(i, None).unwrap())
            .collect();
        (batcher, items)
    }

    /// Every trainable float parameter of `model` (those the optimiser updates), flattened in visiting order.
    /// Batch norm's running statistics are left out: burn keeps them per thread ([`burn::module::RunningState`])
    /// and each worker updates them from its own shard, while one thread running the shards one after the
    /// other chains the updates, so the two differ by design.
    fn weights(model: &Detector) -> Vec<f32> {
        struct Collect(Vec<f32>);
        impl ModuleVisitor for Collect {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let value = param.val();
                if value.is_require_grad() {
                    self.0.extend(value.into_data().try_to_vec::<f32>().unwrap());
                }
            }
        }
        let mut c = Collect(Vec::new());
        model.visit(&mut c);
        c.0
    }

    fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() as f64)
            .fold(0.0, f64::max)
    }

    fn seeded_model(config: &DetectorConfig, device: &Device) -> Detector {
        device.seed(11);
        with_stable_param_ids(config.init(device))
    }

    #[test]
    fn two_devices_update_the_weights_as_one_device_summing_the_same_shards() {
        let dir = tempfile::tempdir().unwrap();
        let config = tiny_model();
        let (batcher, items) = four_frames(dir.path(), &config);
        let device = Device::default().autodiff();
        let lr = 1e-3;
        let opt = crate::OptimizerConfig::default();

        // Two workers (burn's MultiDevicesTrainStep) on two CPU devices.
        let parallel = DataParallel::new(vec![device.clone(); 2]);
        let before = seeded_model(&config, &device);
        let initial = weights(&before);
        // A clone, not a second seeded init: the backend's RNG is global, and tests running beside this one
        // draw from it.
        let model = before.clone();
        let (two, values_two) = parallel
            .step(before, &mut optimizer(&opt), &batcher, &items, &config, lr)
            .unwrap();

        // The reference: the same two shards on one device in this thread, gradients summed, one step.
        let mut accumulator = GradientsAccumulator::<Detector>::new();
        let mut values_one = [0.0; 7];
        for shard in DataParallel::new(vec![device.clone(); 2])
            .shards(&batcher, &items, &config)
            .unwrap()
        {
            let b = shard.batch;
            let loss = model.forward_loss(b.images, &b.cameras, &b.targets, &config);
            for (sum, v) in values_one.iter_mut().zip(loss.values()) {
                *sum += v;
            }
            accumulator.accumulate(&model, GradientsParams::from_grads(loss.total.backward(), &model));
        }
        let one = optimizer(&opt).step(lr, model, accumulator.grads());

        let (w_two, w_one) = (weights(&two), weights(&one));
        let moved = max_abs_diff(&w_one, &initial);
        let diff = max_abs_diff(&w_two, &w_one);
        assert!(moved > 1e-4, "the step moved no weight: {moved:e}");
        assert!(
            diff <= 1e-6,
            "2 devices vs 1 device: weights differ by up to {diff:e} (the step moved them up to {moved:e})"
        );
        for (k, (a, b)) in values_two.iter().zip(values_one).enumerate() {
            assert!(
                (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                "loss term {k}: {a} vs {b}"
            );
        }
    }

    #[test]
    fn the_shard_losses_sum_to_the_batch_loss_where_images_are_independent() {
        // In inference mode batch norm uses its running statistics, so each image's output depends on that
        // image only: what is left is the shards' normalisation by the whole batch's counts.
        let dir = tempfile::tempdir().unwrap();
        let config = tiny_model();
        let (batcher, items) = four_frames(dir.path(), &config);
        let device = Device::default();
        let model = seeded_model(&config, &device);
        let batch = batcher.batch(&items, &device).unwrap();
        let whole = model
            .forward_loss(batch.images, &batch.cameras, &batch.targets, &config)
            .values();
        let mut summed = [0.0; 7];
        for range in shard_ranges(items.len(), 3) {
            let b = batcher.shard(&items[range], &items, &device).unwrap();
            let values = model
                .forward_loss(b.images, &b.cameras, &b.targets, &config)
                .values();
            for (sum, v) in summed.iter_mut().zip(values) {
                *sum += v;
            }
        }
        for (k, (a, b)) in summed.iter().zip(whole).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "loss term {} ({k}): shards sum to {a}, the batch has {b}",
                ba2det_model::LOSS_NAMES[k]
            );
        }
    }

    #[test]
    fn shards_cover_the_batch_in_order_with_sizes_differing_by_at_most_one() {
        assert_eq!(shard_ranges(8, 2), vec![0..4, 4..8]);
        assert_eq!(shard_ranges(7, 3), vec![0..3, 3..5, 5..7]);
        assert_eq!(shard_ranges(1, 2), vec![0..1]);
        assert_eq!(shard_ranges(5, 1), vec![0..5]);
    }

    #[test]
    fn a_cpu_backend_gives_several_workers_on_its_one_device() {
        let main = Device::default();
        assert_eq!(training_devices(&main, 1).unwrap(), vec![main.clone()]);
        assert_eq!(training_devices(&main, 3).unwrap(), vec![main.clone(); 3]);
        let err = training_devices(&main, 0).unwrap_err();
        assert_eq!(err, "devices must be positive, got 0");
    }
}
