//! From dataset items to tensors: image decoding, resizing to the network input (intrinsics scaled with it),
//! augmentation (horizontal flip of image, boxes and intrinsics together; photometric jitter), target encoding,
//! and stacking into a [`DetectionBatch`] on the device given.
//!
//! burn's `Batcher` trait cannot return an error, and a bad image must stop the run naming the file (or be
//! skipped under `--skip-bad`), so loading is a fallible step ([`DetectionBatcher::load`]) before the
//! infallible stacking ([`DetectionBatcher::batch`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use ba2det_data::kitti::KittiObject;
use ba2det_geom::{Intrinsics, PinholeCamera};
use ba2det_model::input::{batch_tensor, normalized_chw};
use ba2det_model::{DetectionTargets, DetectorConfig, Heading, ImageTargets, ObjectLabel, encode_targets};
use burn::prelude::*;
use image::RgbImage;
use rand::Rng;

use crate::TrainError;
use crate::config::{AugmentConfig, DataConfig};
use crate::dataset::DetectionItem;

/// Reads an image file as RGB8.
///
/// # Errors
/// [`TrainError::Image`] naming the file when it is missing or cannot be decoded.
pub fn load_rgb(path: &Path) -> Result<RgbImage, TrainError> {
    let image = image::open(path).map_err(|e| TrainError::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(image.to_rgb8())
}

/// The camera of an image resized from `camera.width × camera.height` to `width × height` (pixel centres kept
/// aligned, as [`ba2det_geom::Box2d::scaled`] does). The metric offset of KITTI's P2 is unchanged.
pub fn resized_camera(camera: &PinholeCamera, width: u32, height: u32) -> PinholeCamera {
    let sx = width as f64 / camera.width as f64;
    let sy = height as f64 / camera.height as f64;
    let k = &camera.intrinsics;
    let intrinsics = Intrinsics {
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
    };
    PinholeCamera {
        intrinsics,
        width,
        height,
        ..*camera
    }
}

/// An image resized to the network input with its camera.
#[derive(Debug, Clone)]
pub struct PreparedImage {
    /// The resized image.
    pub image: RgbImage,
    /// The camera of the resized image.
    pub camera: PinholeCamera,
    /// Scale factors (x, y) from the original image to the input.
    pub scale: (f64, f64),
}

/// Resizes `image` (seen by `camera`) to the model's input size.
pub fn prepare_image(image: &RgbImage, camera: &PinholeCamera, model: &DetectorConfig) -> PreparedImage {
    let (w, h) = (model.input_width as u32, model.input_height as u32);
    let original = PinholeCamera {
        width: image.width(),
        height: image.height(),
        ..*camera
    };
    let resized = if image.dimensions() == (w, h) {
        image.clone()
    } else {
        image::imageops::resize(image, w, h, image::imageops::FilterType::Triangle)
    };
    PreparedImage {
        image: resized,
        camera: resized_camera(&original, w, h),
        scale: (w as f64 / image.width() as f64, h as f64 / image.height() as f64),
    }
}

/// The model's labels of one frame: classes the model detects, 2D boxes scaled by `scale`, 3D boxes kept when
/// the object is nearer than `max_depth` (farther ones train as 2D-only objects). Ground truth has a known
/// heading.
pub fn labels_for_model(
    objects: &[KittiObject],
    model: &DetectorConfig,
    scale: (f64, f64),
    max_depth: f64,
) -> Vec<ObjectLabel> {
    labels_with_headings(objects, &[], model, scale, max_depth)
}

/// As [`labels_for_model`], with `headings[i]` the heading knowledge of `objects[i]` ([`Heading::Known`]
/// for objects without an entry). Objects without 3D fields (KITTI's unknown values) become 2D-only labels.
pub fn labels_with_headings(
    objects: &[KittiObject],
    headings: &[Heading],
    model: &DetectorConfig,
    scale: (f64, f64),
    max_depth: f64,
) -> Vec<ObjectLabel> {
    objects
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let class = model.class_index(o.class.as_str())?;
            let box3d = o
                .box3d()
                .filter(|b| b.center().z > 0.0 && b.center().z <= max_depth);
            Some(ObjectLabel {
                class,
                box2d: o.bbox.scaled(scale.0, scale.1),
                box3d,
                heading: headings.get(i).copied().unwrap_or_default(),
            })
        })
        .collect()
}

/// Flips image, camera and labels horizontally (the mirrored scene seen by the mirrored camera).
pub fn flip_horizontally(image: &mut RgbImage, camera: &mut PinholeCamera, labels: &mut [ObjectLabel]) {
    image::imageops::flip_horizontal_in_place(image);
    *camera = camera.flipped_horizontally();
    for l in labels.iter_mut() {
        l.box2d = l.box2d.flipped_horizontally(camera.width);
        l.box3d = l.box3d.map(|b| b.flipped_horizontally());
    }
}

/// Random brightness, contrast and saturation changes.
pub fn photometric_jitter(image: &mut RgbImage, config: &AugmentConfig, rng: &mut dyn rand::RngCore) {
    let draw = |rng: &mut dyn rand::RngCore, amount: f64| {
        if amount > 0.0 {
            1.0 + rng.random_range(-amount..amount)
        } else {
            1.0
        }
    };
    let brightness = draw(rng, config.brightness) as f32;
    let contrast = draw(rng, config.contrast) as f32;
    let saturation = draw(rng, config.saturation) as f32;
    let mean = {
        let sum: f64 = image
            .pixels()
            .map(|p| (p.0[0] as f64 + p.0[1] as f64 + p.0[2] as f64) / 3.0)
            .sum();
        (sum / (image.width() as f64 * image.height() as f64).max(1.0)) as f32
    };
    for p in image.pixels_mut() {
        let [r, g, b] = p.0.map(|v| v as f32 * brightness);
        let grey = 0.299 * r + 0.587 * g + 0.114 * b;
        let out = [r, g, b].map(|c| {
            let c = grey + (c - grey) * saturation;
            (mean * brightness + (c - mean * brightness) * contrast).clamp(0.0, 255.0)
        });
        p.0 = out.map(|v| v.round() as u8);
    }
}

/// One decoded, prepared and encoded frame.
#[derive(Debug, Clone)]
pub struct LoadedItem {
    /// Normalised `[3, H, W]` input values.
    pub values: Vec<f32>,
    /// Camera of the network input.
    pub camera: PinholeCamera,
    /// Scale factors (x, y) from the original image to the input.
    pub scale: (f64, f64),
    /// Encoded targets.
    pub targets: ImageTargets,
}

/// A batch on one device.
#[derive(Debug, Clone)]
pub struct DetectionBatch {
    /// `[batch, 3, H, W]` normalised images.
    pub images: Tensor<4>,
    /// Each image's network-input camera (the detector's ray input and decoding use it).
    pub cameras: Vec<PinholeCamera>,
    /// The targets.
    pub targets: DetectionTargets,
}

/// Images already decoded and resized to the network input, kept up to a byte budget so that epochs after
/// the first skip the decoding and resizing (measured at 1242×375 → 384×128 on 2 cores: the first epoch of the
/// benchmark took 144 s, later ones 111–115 s per 100 steps). Shared by the clones of a [`DetectionBatcher`];
/// images are keyed by path, so one cache serves one model input size.
#[derive(Debug, Default)]
pub struct ImageCache {
    budget_bytes: usize,
    state: Mutex<CacheState>,
}

#[derive(Debug, Default)]
struct CacheState {
    images: HashMap<PathBuf, Arc<PreparedImage>>,
    bytes: usize,
}

impl ImageCache {
    /// A cache holding at most `budget_mib` MiB of resized pixels (0: caches nothing).
    pub fn new(budget_mib: usize) -> Self {
        Self {
            budget_bytes: budget_mib.saturating_mul(1 << 20),
            state: Mutex::default(),
        }
    }

    /// The prepared image of `path`, decoded and resized on the first request.
    ///
    /// # Errors
    /// [`TrainError::Image`] naming the file when it cannot be read.
    pub fn prepared(
        &self,
        path: &Path,
        camera: &PinholeCamera,
        model: &DetectorConfig,
    ) -> Result<Arc<PreparedImage>, TrainError> {
        if let Some(hit) = self.lock().images.get(path) {
            return Ok(Arc::clone(hit));
        }
        let prepared = Arc::new(prepare_image(&load_rgb(path)?, camera, model));
        let size = prepared.image.as_raw().len();
        let mut state = self.lock();
        if state.bytes + size <= self.budget_bytes && !state.images.contains_key(path) {
            state.bytes += size;
            state.images.insert(path.to_path_buf(), Arc::clone(&prepared));
        }
        Ok(prepared)
    }

    /// Images held.
    pub fn len(&self) -> usize {
        self.lock().images.len()
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, CacheState> {
        // A panic while holding the lock leaves a consistent map (entries are inserted whole).
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// Loads items and stacks them into batches.
#[derive(Debug, Clone)]
pub struct DetectionBatcher {
    /// The model the batches are for.
    pub model: DetectorConfig,
    /// Data settings (augmentation, depth limit, image cache size).
    pub data: DataConfig,
    cache: Arc<ImageCache>,
}

impl DetectionBatcher {
    /// A batcher for `model` with its own image cache of `data.image_cache_mib`.
    pub fn new(model: DetectorConfig, data: DataConfig) -> Self {
        let cache = Arc::new(ImageCache::new(data.image_cache_mib));
        Self { model, data, cache }
    }

    /// The cache of resized images.
    pub fn cache(&self) -> &ImageCache {
        &self.cache
    }

    /// Decodes (or takes from the cache), resizes, (with `rng`) augments and encodes one item.
    ///
    /// # Errors
    /// [`TrainError::Image`] naming the image file when it cannot be read.
    pub fn load(
        &self,
        item: &DetectionItem,
        rng: Option<&mut dyn rand::RngCore>,
    ) -> Result<LoadedItem, TrainError> {
        let prepared = self.cache.prepared(&item.image_path, &item.camera, &self.model)?;
        let (mut image, mut camera) = (prepared.image.clone(), prepared.camera);
        let mut labels = labels_with_headings(
            &item.objects,
            &item.headings,
            &self.model,
            prepared.scale,
            self.data.max_depth,
        );
        if let Some(rng) = rng {
            let aug = &self.data.augment;
            if rng.random_bool(aug.flip_probability.clamp(0.0, 1.0)) {
                flip_horizontally(&mut image, &mut camera, &mut labels);
            }
            photometric_jitter(&mut image, aug, rng);
        }
        let values = normalized_chw(image.as_raw(), image.width() as usize, image.height() as usize)?;
        let targets = encode_targets(&self.model, &camera, &labels);
        Ok(LoadedItem {
            values,
            camera,
            scale: prepared.scale,
            targets,
        })
    }

    /// Stacks loaded items into tensors on `device`.
    ///
    /// # Errors
    /// [`TrainError::Model`] when an item has the wrong input size.
    pub fn batch(&self, items: &[LoadedItem], device: &Device) -> Result<DetectionBatch, TrainError> {
        let values: Vec<Vec<f32>> = items.iter().map(|i| i.values.clone()).collect();
        let images = batch_tensor(&values, self.model.input_width, self.model.input_height, device)?;
        let targets: Vec<ImageTargets> = items.iter().map(|i| i.targets.clone()).collect();
        Ok(DetectionBatch {
            images,
            cameras: items.iter().map(|i| i.camera).collect(),
            targets: DetectionTargets::from_images(&targets, device),
        })
    }

    /// The tensors of `shard`, a part of `batch`, on `device`, with the loss divided by `batch`'s counts
    /// ([`DetectionTargets::from_shard_of`]): the shards' losses, and so their gradients, sum to the batch's.
    ///
    /// # Errors
    /// As [`Self::batch`].
    pub fn shard(
        &self,
        shard: &[LoadedItem],
        batch: &[LoadedItem],
        device: &Device,
    ) -> Result<DetectionBatch, TrainError> {
        let values: Vec<Vec<f32>> = shard.iter().map(|i| i.values.clone()).collect();
        let images = batch_tensor(&values, self.model.input_width, self.model.input_height, device)?;
        let targets: Vec<ImageTargets> = shard.iter().map(|i| i.targets.clone()).collect();
        Ok(DetectionBatch {
            images,
            cameras: shard.iter().map(|i| i.camera).collect(),
            targets: DetectionTargets::from_shard_of(&targets, batch.iter().map(|i| &i.targets), device),
        })
    }
}

/// Loads the training batches of one epoch — `order` (indices into `items`) in chunks of `batch_size`, item
/// `i` augmented with the random stream `ChaCha8Rng::seed_from_u64(seed_of(i))` — and hands each chunk's
/// results, in order, to `consume`, which returns whether to go on.
///
/// With `ahead > 0` a background thread loads up to `ahead` batches ahead of `consume` (decoding, resizing,
/// augmenting and encoding overlap the optimiser step); with `ahead == 0` each chunk is loaded on the rayon
/// pool when `consume` is ready for it. Both give the same items in the same order.
///
/// # Errors
/// The first error `consume` returns (loading errors are handed to `consume` inside the results).
pub fn for_each_batch<F>(
    batcher: &DetectionBatcher,
    items: &[DetectionItem],
    order: &[usize],
    batch_size: usize,
    ahead: usize,
    seed_of: &(dyn Fn(usize) -> u64 + Sync),
    mut consume: F,
) -> Result<(), TrainError>
where
    F: FnMut(Vec<Result<LoadedItem, TrainError>>) -> Result<bool, TrainError>,
{
    use rand::SeedableRng;
    use rayon::prelude::*;
    let load = |i: usize| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed_of(i));
        batcher.load(&items[i], Some(&mut rng))
    };
    if ahead == 0 {
        for chunk in order.chunks(batch_size.max(1)) {
            if !consume(chunk.par_iter().map(|&i| load(i)).collect())? {
                break;
            }
        }
        return Ok(());
    }
    std::thread::scope(|scope| {
        let (sender, receiver) = std::sync::mpsc::sync_channel(ahead);
        scope.spawn(move || {
            for chunk in order.chunks(batch_size.max(1)) {
                let loaded: Vec<_> = chunk.iter().map(|&i| load(i)).collect();
                if sender.send(loaded).is_err() {
                    break; // the consumer stopped
                }
            }
        });
        for loaded in receiver {
            if !consume(loaded)? {
                break;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::{Box3d, Dimensions};
    use nalgebra::Point3;
    use rand::SeedableRng;

    #[test]
    fn a_flipped_frame_projects_its_flipped_boxes_onto_the_flipped_pixels() {
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 200.0,
                fy: 200.0,
                cx: 180.0,
                cy: 60.0,
            },
            384,
            128,
        );
        let b3 = Box3d::new(Point3::new(3.0, 1.6, 14.0), Dimensions::new(1.5, 1.6, 3.9), 0.7);
        let b2 = b3.project_to_image(&camera).unwrap();
        let mut labels = vec![ObjectLabel {
            class: 0,
            box2d: b2,
            box3d: Some(b3),
            heading: Heading::Known,
        }];
        let mut image = RgbImage::new(384, 128);
        image.put_pixel(10, 5, image::Rgb([255, 0, 0]));
        let mut cam = camera;
        flip_horizontally(&mut image, &mut cam, &mut labels);
        assert_eq!(image.get_pixel(373, 5).0, [255, 0, 0]);
        let reprojected = labels[0].box3d.unwrap().project_to_image(&cam).unwrap();
        assert!(
            reprojected.iou(&labels[0].box2d) > 0.999,
            "{reprojected:?} vs {:?}",
            labels[0].box2d
        );
    }

    #[test]
    fn a_resized_camera_projects_to_the_resized_pixel() {
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 721.5,
                fy: 721.5,
                cx: 609.6,
                cy: 172.9,
            },
            1242,
            375,
        );
        let small = resized_camera(&camera, 384, 128);
        let p = Point3::new(2.0, 1.0, 20.0);
        let a = camera.project(&p).unwrap();
        let b = small.project(&p).unwrap();
        let (sx, sy) = (384.0 / 1242.0, 128.0 / 375.0);
        assert!(((a.x + 0.5) * sx - 0.5 - b.x).abs() < 1e-9 && ((a.y + 0.5) * sy - 0.5 - b.y).abs() < 1e-9);
    }

    #[test]
    fn a_missing_image_is_named_in_the_error() {
        let err = load_rgb(Path::new("/nonexistent/000001.png")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/000001.png"), "{err}");
    }

    /// `frames` rendered frames at scale 0.25 under `dir`, and a 128 × 64 detector for them.
    fn tiny_frames(dir: &Path, frames: usize) -> (crate::DetectionDataset, DetectorConfig) {
        let dataset = ba2det_data::synth::render_and_open(&dir.join("data"), 1, 1, frames, 0.25).unwrap();
        let frames =
            crate::DetectionDataset::from_tracking(&dataset, &dataset.sequence_names(), 1, false).unwrap();
        let model = DetectorConfig {
            input_width: 128,
            input_height: 64,
            ..DetectorConfig::default()
        };
        (frames, model)
    }

    #[test]
    fn prefetched_batches_are_the_synchronous_ones_in_the_same_order_and_stopping_stops() {
        let dir = tempfile::tempdir().unwrap();
        let (frames, model) = tiny_frames(dir.path(), 5);
        let batcher = DetectionBatcher::new(model, DataConfig::default());
        let order = [4, 0, 3, 1, 2];
        let seed_of = |i: usize| 7 + i as u64;
        let collect = |ahead: usize, stop_after: usize| {
            let mut batches: Vec<Vec<Vec<f32>>> = Vec::new();
            for_each_batch(&batcher, frames.items(), &order, 2, ahead, &seed_of, |loaded| {
                batches.push(loaded.into_iter().map(|l| l.unwrap().values).collect());
                Ok(batches.len() < stop_after)
            })
            .unwrap();
            batches
        };
        let synchronous = collect(0, usize::MAX);
        assert_eq!(synchronous.iter().map(Vec::len).collect::<Vec<_>>(), [2, 2, 1]);
        assert_eq!(collect(2, usize::MAX), synchronous);
        assert_eq!(collect(1, 2), synchronous[..2]);
        // An error from the consumer ends the epoch and is returned.
        let err = for_each_batch(&batcher, frames.items(), &order, 2, 2, &seed_of, |_| {
            Err(TrainError::Selection("stop".into()))
        })
        .unwrap_err();
        assert!(err.to_string().contains("stop"), "{err}");
    }

    #[test]
    fn cached_images_give_the_same_items_and_the_budget_is_kept() {
        let dir = tempfile::tempdir().unwrap();
        let (frames, model) = tiny_frames(dir.path(), 3);
        let uncached = DetectionBatcher::new(
            model.clone(),
            DataConfig {
                image_cache_mib: 0,
                ..DataConfig::default()
            },
        );
        let cached = DetectionBatcher::new(model, DataConfig::default());
        let item = &frames.items()[0];
        for round in 0..2 {
            // Flipping (seed-dependent) must not leak into the cached image.
            for seed in [1_u64, 2, 3] {
                let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let x = uncached.load(item, Some(&mut a)).unwrap();
                let y = cached.load(item, Some(&mut b)).unwrap();
                assert_eq!(x.values, y.values, "round {round}, seed {seed}");
                assert_eq!(x.camera, y.camera);
            }
        }
        assert_eq!(cached.cache().len(), 1);
        assert!(uncached.cache().is_empty());
        // A budget smaller than one image caches nothing but still loads.
        let tiny = ImageCache::new(0);
        let p = tiny
            .prepared(&item.image_path, &item.camera, &cached.model)
            .unwrap();
        assert_eq!(p.image.dimensions(), (128, 64));
        assert!(tiny.is_empty());
        // A missing file is still named.
        let err = cached
            .cache()
            .prepared(&dir.path().join("missing.png"), &item.camera, &cached.model)
            .unwrap_err();
        assert!(err.to_string().contains("missing.png"), "{err}");
    }
}
