//! Losses of the detector and the batched target tensors they compare against.
//!
//! - heatmap: CenterNet's penalty-reduced focal loss (α = 2, β = 4), normalised by the number of peaks;
//! - box2d, offset, dimensions: L1, normalised by the number of supervised objects;
//! - depth: Laplacian negative log-likelihood `|d − d*| · e^(−s) + s` (MonoFlex's uncertainty loss);
//! - orientation: multi-bin (cross-entropy on the bin of α + L1 on the (sin, cos) of the in-bin residual; or,
//!   with [`DetectorConfig::orientation_bin_margin`] > 0, MonoFlex's overlapping bins: a binary "α in range"
//!   per bin + the residual L1 of every bin whose range holds α), with the **orientation-flip loss** for
//!   [`Heading::ModuloPi`] labels: the better of α and α + π.

use burn::prelude::*;
use burn::tensor::activation::{log_sigmoid, log_softmax, sigmoid};

use crate::config::DetectorConfig;
use crate::detector::Detector;
use crate::head::{DetectorOutput, ORIENTATION_BINS};
use crate::targets::{Heading, ImageTargets, alpha_to_bin, bin_center};
use ba2det_geom::pose::wrap_angle;

/// Focal-loss exponent on the prediction (CenterNet's α).
pub const FOCAL_ALPHA: i32 = 2;
/// Focal-loss exponent on the Gaussian's distance from the peak (CenterNet's β).
pub const FOCAL_BETA: i32 = 4;
/// Bound on the depth head's log-scale, so `e^(−s)` stays finite.
pub const MAX_LOG_SCALE: f64 = 8.0;
/// Bound on the log-ratio outputs (depth, dimensions), so their exponentials stay finite.
pub const MAX_LOG_RATIO: f64 = 5.0;

/// Orientation targets for one heading hypothesis.
#[derive(Debug, Clone)]
pub struct OrientationTargets {
    /// `[batch, objects, 4]` one-hot bin.
    pub bins: Tensor<3>,
    /// `[batch, objects, 2]` (sin, cos) of the in-bin residual.
    pub residual: Tensor<3>,
    /// `[batch, objects, 4]` |α − centre of bin k| (wrapped, radians): which overlapping bins contain α.
    pub bin_distance: Tensor<3>,
    /// `[batch, objects, 4, 2]` (sin, cos) of α − centre of bin k, for every bin.
    pub bin_residuals: Tensor<4>,
}

impl OrientationTargets {
    /// Builds the targets for the angles `alpha[b][m]` (row-major `[batch, objects]`).
    pub fn from_alphas(alpha: &[f64], batch: usize, objects: usize, device: &Device) -> Self {
        let mut bins = vec![0.0f32; batch * objects * ORIENTATION_BINS];
        let mut residual = vec![0.0f32; batch * objects * 2];
        let mut bin_distance = vec![0.0f32; batch * objects * ORIENTATION_BINS];
        let mut bin_residuals = vec![0.0f32; batch * objects * ORIENTATION_BINS * 2];
        for (i, &a) in alpha.iter().enumerate() {
            let (bin, r) = alpha_to_bin(a);
            bins[i * ORIENTATION_BINS + bin] = 1.0;
            residual[i * 2] = r.sin() as f32;
            residual[i * 2 + 1] = r.cos() as f32;
            for k in 0..ORIENTATION_BINS {
                let rk = wrap_angle(a - bin_center(k));
                let j = i * ORIENTATION_BINS + k;
                bin_distance[j] = rk.abs() as f32;
                bin_residuals[j * 2] = rk.sin() as f32;
                bin_residuals[j * 2 + 1] = rk.cos() as f32;
            }
        }
        let bins_shape = [batch, objects, ORIENTATION_BINS];
        Self {
            bins: Tensor::from_data(TensorData::new(bins, bins_shape), device),
            residual: Tensor::from_data(TensorData::new(residual, [batch, objects, 2]), device),
            bin_distance: Tensor::from_data(TensorData::new(bin_distance, bins_shape), device),
            bin_residuals: Tensor::from_data(
                TensorData::new(bin_residuals, [batch, objects, ORIENTATION_BINS, 2]),
                device,
            ),
        }
    }
}

/// The targets of a batch as tensors on one device. `objects` is the most objects of any image (at least 1);
/// padded entries have zero masks.
#[derive(Debug, Clone)]
pub struct DetectionTargets {
    /// `[batch, classes, h, w]` Gaussian heatmap.
    pub heatmap: Tensor<4>,
    /// `[batch, objects]` flat cell index `y · w + x`.
    pub indices: Tensor<2, Int>,
    /// `[batch, objects]` 1 for every real object (supervises the 2D head).
    pub mask_2d: Tensor<2>,
    /// `[batch, objects]` 1 for objects assigned at their 3D centre (supervise the 3D heads).
    pub mask_3d: Tensor<2>,
    /// `[batch, objects]` 1 for 3D objects whose heading is known only modulo π.
    pub modulo_pi: Tensor<2>,
    /// `[batch, objects, 4]` side distances.
    pub box2d: Tensor<3>,
    /// `[batch, objects, 2]` sub-cell offset.
    pub offset: Tensor<3>,
    /// `[batch, objects]` depth, metres.
    pub depth: Tensor<2>,
    /// `[batch, objects, 3]` log size ratios.
    pub log_dimensions: Tensor<3>,
    /// Orientation targets at α.
    pub orientation: OrientationTargets,
    /// Orientation targets at α + π.
    pub orientation_flipped: OrientationTargets,
    /// Number of heatmap peaks (objects painted), at least 1.
    pub num_peaks: f64,
    /// Number of 2D-supervised objects, at least 1.
    pub num_2d: f64,
    /// Number of 3D-supervised objects, at least 1.
    pub num_3d: f64,
}

impl DetectionTargets {
    /// Stacks per-image targets into tensors on `device`.
    ///
    /// # Panics
    /// If `images` is empty or the images disagree on the heatmap size.
    pub fn from_images(images: &[ImageTargets], device: &Device) -> Self {
        assert!(!images.is_empty(), "DetectionTargets::from_images: empty batch");
        let (c, h, w) = (images[0].classes, images[0].height, images[0].width);
        assert!(
            images.iter().all(|t| (t.classes, t.height, t.width) == (c, h, w)),
            "DetectionTargets::from_images: images have different heatmap sizes"
        );
        let b = images.len();
        let m = images.iter().map(|t| t.objects.len()).max().unwrap_or(0).max(1);
        let mut heatmap = Vec::with_capacity(b * c * h * w);
        let (mut indices, mut mask_2d, mut mask_3d, mut modulo_pi) = (
            vec![0i64; b * m],
            vec![0.0f32; b * m],
            vec![0.0f32; b * m],
            vec![0.0f32; b * m],
        );
        let (mut box2d, mut offset, mut depth, mut log_dims) = (
            vec![0.0f32; b * m * 4],
            vec![0.0f32; b * m * 2],
            vec![0.0f32; b * m],
            vec![0.0f32; b * m * 3],
        );
        let (mut alpha, mut alpha_flipped) = (vec![0.0f64; b * m], vec![0.0f64; b * m]);
        for (bi, t) in images.iter().enumerate() {
            heatmap.extend_from_slice(&t.heatmap);
            for (mi, o) in t.objects.iter().enumerate() {
                let i = bi * m + mi;
                indices[i] = (o.cell[1] * w + o.cell[0]) as i64;
                mask_2d[i] = 1.0;
                box2d[i * 4..i * 4 + 4].copy_from_slice(&o.box2d);
                if o.assignment.supervises_3d() {
                    mask_3d[i] = 1.0;
                    modulo_pi[i] = if o.heading == Heading::ModuloPi { 1.0 } else { 0.0 };
                    offset[i * 2..i * 2 + 2].copy_from_slice(&o.offset);
                    depth[i] = o.depth;
                    log_dims[i * 3..i * 3 + 3].copy_from_slice(&o.log_dimensions);
                    alpha[i] = o.alpha as f64;
                    alpha_flipped[i] = o.alpha as f64 + std::f64::consts::PI;
                }
            }
        }
        let [num_peaks, num_2d, num_3d] = Self::normalisers(images);
        let t2 = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [b, m]), device);
        let t3 = |v: Vec<f32>, k: usize| Tensor::<3>::from_data(TensorData::new(v, [b, m, k]), device);
        Self {
            heatmap: Tensor::from_data(TensorData::new(heatmap, [b, c, h, w]), device),
            indices: Tensor::from_data(TensorData::new(indices, [b, m]), device),
            num_2d,
            num_3d,
            num_peaks,
            mask_2d: t2(mask_2d),
            mask_3d: t2(mask_3d),
            modulo_pi: t2(modulo_pi),
            box2d: t3(box2d, 4),
            offset: t3(offset, 2),
            depth: t2(depth),
            log_dimensions: t3(log_dims, 3),
            orientation: OrientationTargets::from_alphas(&alpha, b, m, device),
            orientation_flipped: OrientationTargets::from_alphas(&alpha_flipped, b, m, device),
        }
    }

    /// The targets of `shard`, a part of `batch`, divided by `batch`'s counts ([`Self::num_peaks`],
    /// [`Self::num_2d`], [`Self::num_3d`]) instead of its own: every loss term is a sum over cells or objects
    /// divided by such a count, so the losses of a batch's shards sum to the loss of the whole batch (where the
    /// network treats images independently, i.e. up to batch norm's batch statistics). Data-parallel training
    /// sums the shards' gradients.
    ///
    /// # Panics
    /// As [`Self::from_images`].
    pub fn from_shard_of<'a>(
        shard: &[ImageTargets],
        batch: impl IntoIterator<Item = &'a ImageTargets>,
        device: &Device,
    ) -> Self {
        let [num_peaks, num_2d, num_3d] = Self::normalisers(batch);
        Self {
            num_peaks,
            num_2d,
            num_3d,
            ..Self::from_images(shard, device)
        }
    }

    /// `[num_peaks, num_2d, num_3d]` of `images`: heatmap peaks, objects, 3D-supervised objects, each at
    /// least 1.
    fn normalisers<'a>(images: impl IntoIterator<Item = &'a ImageTargets>) -> [f64; 3] {
        let (mut peaks, mut objects, mut objects_3d) = (0usize, 0usize, 0usize);
        for t in images {
            peaks += t.heatmap.iter().filter(|&&v| v >= 1.0).count();
            objects += t.objects.len();
            objects_3d += t.objects.iter().filter(|o| o.assignment.supervises_3d()).count();
        }
        [peaks, objects, objects_3d].map(|n| (n as f64).max(1.0))
    }
}

/// The loss of one batch: the weighted total and each term (unweighted), all `[1]` tensors.
#[derive(Debug, Clone)]
pub struct DetectionLoss {
    /// Weighted sum of the terms; what is minimised.
    pub total: Tensor<1>,
    /// Focal loss on the heatmap.
    pub heatmap: Tensor<1>,
    /// L1 on 2D side distances.
    pub box2d: Tensor<1>,
    /// L1 on the centre offset.
    pub offset: Tensor<1>,
    /// Laplacian depth loss.
    pub depth: Tensor<1>,
    /// L1 on log dimensions.
    pub dimensions: Tensor<1>,
    /// Multi-bin orientation loss (with the flip for modulo-π labels).
    pub orientation: Tensor<1>,
}

/// Names of the loss terms in the order of [`DetectionLoss::values`].
pub const LOSS_NAMES: [&str; 7] = [
    "total",
    "heatmap",
    "box2d",
    "offset",
    "depth",
    "dimensions",
    "orientation",
];

impl DetectionLoss {
    /// The terms read back to the host, in the order of [`LOSS_NAMES`].
    pub fn values(&self) -> [f64; 7] {
        let v = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        [
            v(&self.total),
            v(&self.heatmap),
            v(&self.box2d),
            v(&self.offset),
            v(&self.depth),
            v(&self.dimensions),
            v(&self.orientation),
        ]
    }
}

/// Gathers `map` at each object's cell.
///
/// # Shapes
/// - `map`: `[batch, k, h, w]`, `indices`: `[batch, objects]`
/// - output `[batch, objects, k]`
pub fn gather_at_cells(map: Tensor<4>, indices: Tensor<2, Int>) -> Tensor<3> {
    let [b, k, h, w] = map.dims();
    let [_, m] = indices.dims();
    let flat = map.reshape([b, k, h * w]); // [batch, k, h*w]
    let idx = indices.unsqueeze_dim::<3>(1).expand([b, k, m]); // [batch, k, objects]
    flat.gather(2, idx).swap_dims(1, 2) // [batch, objects, k]
}

/// CenterNet's penalty-reduced focal loss, summed and divided by `num_peaks`.
///
/// # Shapes
/// - `logits`, `target`: `[batch, classes, h, w]`; output `[1]`
pub fn focal_loss(logits: Tensor<4>, target: Tensor<4>, num_peaks: f64) -> Tensor<1> {
    let p = sigmoid(logits.clone());
    let log_p = log_sigmoid(logits.clone());
    let log_not_p = log_sigmoid(logits.neg());
    let pos = target.clone().greater_equal_elem(1.0).float();
    let neg = pos.clone().neg().add_scalar(1.0);
    let pos_loss = log_p * p.clone().neg().add_scalar(1.0).powi_scalar(FOCAL_ALPHA) * pos;
    let neg_weight = target.neg().add_scalar(1.0).powi_scalar(FOCAL_BETA);
    let neg_loss = log_not_p * p.powi_scalar(FOCAL_ALPHA) * neg_weight * neg;
    (pos_loss + neg_loss).sum().neg().div_scalar(num_peaks)
}

/// Per-object multi-bin loss for one hypothesis.
///
/// # Shapes
/// - `pred`: `[batch, objects, 12]`; output `[batch, objects]`
fn multibin_loss(pred: Tensor<3>, target: &OrientationTargets) -> Tensor<2> {
    let [b, m, _] = pred.dims();
    let logits = pred.clone().slice(s![.., .., 0..ORIENTATION_BINS]); // [batch, objects, 4]
    let ce = (log_softmax(logits, 2) * target.bins.clone()).sum_dim(2).neg(); // [batch, objects, 1]
    let residuals = pred
        .slice(s![.., .., ORIENTATION_BINS..3 * ORIENTATION_BINS])
        .reshape([b, m, ORIENTATION_BINS, 2]); // [batch, objects, 4, 2]
    let chosen = (residuals * target.bins.clone().unsqueeze_dim::<4>(3))
        .sum_dim(2)
        .reshape([b, m, 2]); // [batch, objects, 2]
    let l1 = (chosen - target.residual.clone()).abs().sum_dim(2); // [batch, objects, 1]
    (ce + l1).reshape([b, m])
}

/// Per-object loss of overlapping bins (MonoFlex): bin `k` covers `|α − centre_k| ≤ π/4 + margin`; each bin's
/// logit is a binary classification of "α in my range" (summed over the bins), and the residual L1 is averaged
/// over the bins whose range contains α.
///
/// # Shapes
/// - `pred`: `[batch, objects, 12]`; output `[batch, objects]`
fn overlapping_multibin_loss(pred: Tensor<3>, target: &OrientationTargets, margin: f64) -> Tensor<2> {
    let [b, m, _] = pred.dims();
    let in_range = target
        .bin_distance
        .clone()
        .lower_equal_elem(std::f64::consts::FRAC_PI_4 + margin)
        .float(); // [batch, objects, 4]
    let logits = pred.clone().slice(s![.., .., 0..ORIENTATION_BINS]); // [batch, objects, 4]
    let out_of_range = in_range.clone().neg().add_scalar(1.0);
    let bce = (log_sigmoid(logits.clone()) * in_range.clone() + log_sigmoid(logits.neg()) * out_of_range)
        .sum_dim(2)
        .neg(); // [batch, objects, 1]
    let residuals = pred
        .slice(s![.., .., ORIENTATION_BINS..3 * ORIENTATION_BINS])
        .reshape([b, m, ORIENTATION_BINS, 2]); // [batch, objects, 4, 2]
    let l1 = (residuals - target.bin_residuals.clone())
        .abs()
        .sum_dim(3)
        .reshape([b, m, ORIENTATION_BINS]); // [batch, objects, 4]
    // Every α lies in at least one range, so the count is ≥ 1 (padded entries carry α = 0).
    let l1 = (l1 * in_range.clone()).sum_dim(2) / in_range.sum_dim(2).clamp_min(1.0); // [batch, objects, 1]
    (bce + l1).reshape([b, m])
}

/// The orientation loss per object, with the orientation flip: `min(L(α), L(α + π))` where `modulo_pi` is 1,
/// `L(α)` where it is 0; disjoint bins (see [`orientation_loss_with_margin`]).
///
/// # Shapes
/// - `pred`: `[batch, objects, 12]`, `modulo_pi`: `[batch, objects]`; output `[batch, objects]`
pub fn orientation_loss(
    pred: Tensor<3>,
    target: &OrientationTargets,
    flipped: &OrientationTargets,
    modulo_pi: Tensor<2>,
) -> Tensor<2> {
    orientation_loss_with_margin(pred, target, flipped, modulo_pi, 0.0)
}

/// [`orientation_loss`] with the bins' overlap `margin` ([`DetectorConfig::orientation_bin_margin`]): `0` is
/// the softmax over disjoint bins, `> 0` the overlapping binary bins.
///
/// # Shapes
/// - `pred`: `[batch, objects, 12]`, `modulo_pi`: `[batch, objects]`; output `[batch, objects]`
pub fn orientation_loss_with_margin(
    pred: Tensor<3>,
    target: &OrientationTargets,
    flipped: &OrientationTargets,
    modulo_pi: Tensor<2>,
    margin: f64,
) -> Tensor<2> {
    let loss = |pred: Tensor<3>, t: &OrientationTargets| {
        if margin > 0.0 {
            overlapping_multibin_loss(pred, t, margin)
        } else {
            multibin_loss(pred, t)
        }
    };
    let direct = loss(pred.clone(), target);
    let reversed = loss(pred, flipped);
    let best = direct.clone().min_pair(reversed);
    direct.clone() + (best - direct) * modulo_pi
}

/// Mean over supervised objects of a per-object-summed L1.
fn masked_l1(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<2>, count: f64) -> Tensor<1> {
    ((pred - target).abs().sum_dim(2).squeeze_dim::<2>(2) * mask)
        .sum()
        .div_scalar(count)
}

impl Detector {
    /// Forward pass (images taken by `cameras`, see [`Detector::forward`]) and loss against `targets`.
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, H, W]`
    pub fn forward_loss(
        &self,
        images: Tensor<4>,
        cameras: &[ba2det_geom::PinholeCamera],
        targets: &DetectionTargets,
        config: &DetectorConfig,
    ) -> DetectionLoss {
        detection_loss(self.forward(images, cameras), targets, config)
    }
}

/// The loss of raw outputs against targets.
pub fn detection_loss(out: DetectorOutput, t: &DetectionTargets, config: &DetectorConfig) -> DetectionLoss {
    let w = &config.loss_weights;
    let heatmap = focal_loss(out.heatmap, t.heatmap.clone(), t.num_peaks);
    let box2d = masked_l1(
        gather_at_cells(out.box2d, t.indices.clone()),
        t.box2d.clone(),
        t.mask_2d.clone(),
        t.num_2d,
    );
    let offset = masked_l1(
        gather_at_cells(out.offset, t.indices.clone()),
        t.offset.clone(),
        t.mask_3d.clone(),
        t.num_3d,
    );
    let dimensions = masked_l1(
        gather_at_cells(out.dimensions, t.indices.clone()).clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO),
        t.log_dimensions.clone(),
        t.mask_3d.clone(),
        t.num_3d,
    );
    let depth_raw = gather_at_cells(out.depth, t.indices.clone()); // [batch, objects, 2]
    let [b, m, _] = depth_raw.dims();
    let log_ratio = depth_raw
        .clone()
        .slice(s![.., .., 0..1])
        .reshape([b, m])
        .clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO);
    let log_scale = depth_raw
        .slice(s![.., .., 1..2])
        .reshape([b, m])
        .clamp(-MAX_LOG_SCALE, MAX_LOG_SCALE);
    let depth_pred = log_ratio.exp().mul_scalar(config.depth_reference); // [batch, objects]
    let depth = (((depth_pred - t.depth.clone()).abs() * log_scale.clone().neg().exp() + log_scale)
        * t.mask_3d.clone())
    .sum()
    .div_scalar(t.num_3d);
    let orientation = (orientation_loss_with_margin(
        gather_at_cells(out.orientation, t.indices.clone()),
        &t.orientation,
        &t.orientation_flipped,
        t.modulo_pi.clone(),
        config.orientation_bin_margin,
    ) * t.mask_3d.clone())
    .sum()
    .div_scalar(t.num_3d);
    let total = heatmap.clone().mul_scalar(w.heatmap)
        + box2d.clone().mul_scalar(w.box2d)
        + offset.clone().mul_scalar(w.offset)
        + depth.clone().mul_scalar(w.depth)
        + dimensions.clone().mul_scalar(w.dimensions)
        + orientation.clone().mul_scalar(w.orientation);
    DetectionLoss {
        total,
        heatmap,
        box2d,
        offset,
        depth,
        dimensions,
        orientation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A prediction that is confident in the bin of `alpha` with the exact residual.
    fn confident_prediction(alpha: f64, device: &Device) -> Tensor<3> {
        let (bin, r) = alpha_to_bin(alpha);
        let mut v = vec![0.0f32; 12];
        v[bin] = 20.0;
        v[ORIENTATION_BINS + 2 * bin] = r.sin() as f32;
        v[ORIENTATION_BINS + 2 * bin + 1] = r.cos() as f32;
        Tensor::from_data(TensorData::new(v, [1, 1, 12]), device)
    }

    fn loss_of(pred_alpha: f64, label_alpha: f64, modulo_pi: bool) -> f64 {
        let device = Device::default();
        let t = OrientationTargets::from_alphas(&[label_alpha], 1, 1, &device);
        let f = OrientationTargets::from_alphas(&[label_alpha + std::f64::consts::PI], 1, 1, &device);
        let m = Tensor::from_data(
            TensorData::new(vec![if modulo_pi { 1.0f32 } else { 0.0 }], [1, 1]),
            &device,
        );
        orientation_loss(confident_prediction(pred_alpha, &device), &t, &f, m).into_scalar::<f32>() as f64
    }

    #[test]
    fn a_flipped_prediction_costs_nothing_for_a_modulo_pi_label() {
        for alpha in [-2.8, -1.2, 0.0, 0.4, 1.9, 3.0] {
            let flipped = ba2det_geom::pose::wrap_angle(alpha + std::f64::consts::PI);
            let l = loss_of(flipped, alpha, true);
            assert!(l < 1e-5, "alpha {alpha}: loss of the flipped prediction {l}");
            let exact = loss_of(alpha, alpha, true);
            assert!(
                exact < 1e-5,
                "alpha {alpha}: loss of the exact prediction {exact}"
            );
        }
    }

    #[test]
    fn a_flipped_prediction_costs_a_lot_for_a_known_heading() {
        for alpha in [-2.8, -1.2, 0.0, 0.4, 1.9, 3.0] {
            let flipped = ba2det_geom::pose::wrap_angle(alpha + std::f64::consts::PI);
            let l = loss_of(flipped, alpha, false);
            assert!(l > 10.0, "alpha {alpha}: loss of the flipped prediction only {l}");
            let exact = loss_of(alpha, alpha, false);
            assert!(
                exact < 1e-5,
                "alpha {alpha}: loss of the exact prediction {exact}"
            );
        }
    }

    #[test]
    fn a_wrong_but_not_flipped_prediction_costs_for_both_kinds_of_label() {
        let wrong = loss_of(1.6, 0.0, true);
        assert!(
            wrong > 10.0,
            "a 90° error must cost under the flip loss too: {wrong}"
        );
    }

    /// A prediction confident in every overlapping bin containing `alpha` (and against the others), with each
    /// in-range bin's exact residual; `winner` (if in range) gets the highest logit.
    fn overlapping_prediction(alpha: f64, margin: f64, winner: usize, device: &Device) -> Tensor<3> {
        let mut v = vec![0.0f32; 12];
        for k in 0..ORIENTATION_BINS {
            let r = wrap_angle(alpha - bin_center(k));
            let inside = r.abs() <= std::f64::consts::FRAC_PI_4 + margin;
            v[k] = match (inside, k == winner) {
                (true, true) => 25.0,
                (true, false) => 20.0,
                (false, _) => -20.0,
            };
            v[ORIENTATION_BINS + 2 * k] = r.sin() as f32;
            v[ORIENTATION_BINS + 2 * k + 1] = r.cos() as f32;
        }
        Tensor::from_data(TensorData::new(v, [1, 1, 12]), device)
    }

    fn overlapping_loss(pred: Tensor<3>, label_alpha: f64, modulo_pi: bool, margin: f64) -> f64 {
        let device = Device::default();
        let t = OrientationTargets::from_alphas(&[label_alpha], 1, 1, &device);
        let f = OrientationTargets::from_alphas(&[label_alpha + std::f64::consts::PI], 1, 1, &device);
        let m = Tensor::from_data(
            TensorData::new(vec![if modulo_pi { 1.0f32 } else { 0.0 }], [1, 1]),
            &device,
        );
        orientation_loss_with_margin(pred, &t, &f, m, margin).into_scalar::<f32>() as f64
    }

    #[test]
    fn overlapping_bins_train_both_neighbours_of_an_angle_near_a_boundary() {
        let device = Device::default();
        let margin = std::f64::consts::PI / 6.0;
        // 40° lies 5° inside bin 0 (centre 0°) and 50° from bin 1 (centre 90°): in both ranges (≤ 75°).
        let alpha = 40f64.to_radians();
        for winner in [0, 1] {
            let exact = overlapping_loss(
                overlapping_prediction(alpha, margin, winner, &device),
                alpha,
                false,
                margin,
            );
            assert!(
                exact < 1e-5,
                "winner bin {winner}: loss of the exact prediction {exact}"
            );
        }
        // Trained only in bin 0 (bin 1 claimed out of range) costs: the neighbour must learn the angle too.
        let mut v: Vec<f32> = overlapping_prediction(alpha, margin, 0, &device)
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        v[1] = -20.0;
        let one_bin = overlapping_loss(
            Tensor::from_data(TensorData::new(v, [1, 1, 12]), &device),
            alpha,
            false,
            margin,
        );
        assert!(
            one_bin > 10.0,
            "a bin in range predicted out of range costs only {one_bin}"
        );
        // A wrong residual in the second in-range bin costs too.
        let mut v: Vec<f32> = overlapping_prediction(alpha, margin, 0, &device)
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        v[ORIENTATION_BINS + 2] = 0.0;
        v[ORIENTATION_BINS + 3] = 1.0;
        let wrong = overlapping_loss(
            Tensor::from_data(TensorData::new(v, [1, 1, 12]), &device),
            alpha,
            false,
            margin,
        );
        assert!(
            wrong > 0.2,
            "a wrong residual in the neighbour bin costs only {wrong}"
        );
    }

    #[test]
    fn overlapping_bins_keep_the_orientation_flip() {
        let device = Device::default();
        let margin = std::f64::consts::PI / 6.0;
        for alpha in [-2.8, -1.2, 0.0, 0.7, 1.9, 3.0] {
            let flipped = wrap_angle(alpha + std::f64::consts::PI);
            let pred = || overlapping_prediction(flipped, margin, 4, &device);
            let free = overlapping_loss(pred(), alpha, true, margin);
            assert!(
                free < 1e-5,
                "alpha {alpha}: flipped prediction under the flip loss {free}"
            );
            let costly = overlapping_loss(pred(), alpha, false, margin);
            assert!(
                costly > 10.0,
                "alpha {alpha}: flipped prediction for a known heading only {costly}"
            );
        }
    }

    #[test]
    fn focal_loss_is_small_for_a_confident_correct_heatmap() {
        let device = Device::default();
        let target = Tensor::<4>::from_data(
            TensorData::new(vec![0.0f32, 0.5, 1.0, 0.0], [1, 1, 2, 2]),
            &device,
        );
        let good = Tensor::<4>::from_data(
            TensorData::new(vec![-9.0f32, -9.0, 9.0, -9.0], [1, 1, 2, 2]),
            &device,
        );
        let bad = Tensor::<4>::from_data(
            TensorData::new(vec![9.0f32, 9.0, -9.0, 9.0], [1, 1, 2, 2]),
            &device,
        );
        let lg = focal_loss(good, target.clone(), 1.0).into_scalar::<f32>() as f64;
        let lb = focal_loss(bad, target, 1.0).into_scalar::<f32>() as f64;
        assert!(lg < 1e-3 && lb > 10.0, "good {lg}, bad {lb}");
    }
}
