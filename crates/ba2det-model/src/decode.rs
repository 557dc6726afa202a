//! Decoding: heatmap candidates → 2D and 3D boxes in each image's camera frame.
//!
//! Candidates are the top-K cells over all classes, optionally only those that are the maximum of their
//! neighbourhood (a max-pool "NMS", [`DecodeConfig::peak_window`]) — plain tensor ops that every backend
//! has (burn-vision's ops panic on ndarray and there is no peak op). Only the K candidates' values are then
//! read to the host, where the f32 head outputs become f64 geometry through the image's [`PinholeCamera`], so
//! images with different calibrations decode correctly. A greedy bird's-eye-view NMS of the rotated 3D boxes
//! follows on the host ([`DecodeConfig::bev_nms_iou`]; burn-vision's NMS takes axis-aligned 2D boxes).

use ba2det_geom::iou::bev_iou;
use ba2det_geom::{Box2d, Box3d, Dimensions, PinholeCamera, yaw_from_alpha};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use burn::tensor::module::max_pool2d;
use burn::tensor::ops::MaxPoolOptions;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::config::{DetectorConfig, OUTPUT_STRIDE};
use crate::head::{DetectorOutput, ORIENTATION_BINS, ORIENTATION_CHANNELS};
use crate::loss::{MAX_LOG_RATIO, MAX_LOG_SCALE, gather_at_cells};
use crate::targets::bin_center;

/// Decoding settings.
///
/// `Default`: every cell is a candidate (`peak_window = 1`); the best 100 per image with heatmap score ≥ 0.1
/// (the usual CenterNet/MonoFlex evaluation threshold) are decoded, each scored by its heatmap score times
/// the depth confidence `exp(−0.3·σ − 10·σ/z)`; a box is dropped when a better-scored one overlaps it in the
/// bird's-eye view by IoU > 0.1.
///
/// CenterNet's 3×3 max-pool peaks keep only the stronger of two cars whose projected centres fall in
/// neighbouring cells, as in a row of parked cars, where most largely occluded cars have such a neighbour.
/// The box NMS keeps both, since they lie at different depths, and drops the duplicates that neighbouring
/// cells of one car decode to.
///
/// The depth confidence ranks a detection whose depth the network is unsure of below a confident one of the
/// same heatmap score: a 3D box is only as good as its depth, which the heatmap score does not measure.
///
/// The candidates, the NMS IoU and the two depth-confidence weights were chosen on two synthetic videos of
/// seed 2, not the benchmark's; the README's benchmark section gives what they changed there against the 3×3
/// peaks of [`DecodeConfig::max_pool_peaks`]. [`DecodeConfig::max_pool_peaks_heatmap_scored`] leaves the score alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecodeConfig {
    /// Candidates (peaks) taken per image before the score threshold.
    pub top_k: usize,
    /// Minimum heatmap score kept (applied before the depth confidence below).
    pub score_threshold: f64,
    /// Weight `a` of the depth uncertainty σ (metres) in the score: a detection's score is its heatmap score
    /// times `exp(−a·σ − b·σ/z)` (GUPNet's depth confidence is `a = 1, b = 0`). `0`: σ plays no part.
    pub depth_confidence_per_metre: f64,
    /// Weight `b` of the relative depth uncertainty σ/z in the score (see above); `0`: none.
    pub depth_confidence_relative: f64,
    /// Side of the max-pool window that finds the heatmap peaks (odd): a cell is a peak when no cell of the
    /// window around it scores higher. `1` makes every cell a candidate, leaving the suppression of duplicates
    /// to [`Self::bev_nms_iou`].
    pub peak_window: usize,
    /// Greedy non-maximum suppression of the decoded 3D boxes: a detection is dropped when a better-scored one
    /// of its class overlaps it in the bird's-eye view by more than this IoU. `1`: no suppression beyond the
    /// peak window.
    pub bev_nms_iou: f64,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        Self {
            top_k: 100,
            score_threshold: 0.1,
            depth_confidence_per_metre: 0.3,
            depth_confidence_relative: 10.0,
            peak_window: 1,
            bev_nms_iou: 0.1,
        }
    }
}

impl DecodeConfig {
    /// CenterNet's peak decoding: a cell is a candidate when it is the maximum of its 3×3 neighbourhood, the
    /// best 50 per image are decoded and no box NMS follows; the default score.
    pub fn max_pool_peaks() -> Self {
        Self {
            top_k: 50,
            peak_window: 3,
            bev_nms_iou: 1.0,
            ..Self::default()
        }
    }

    /// [`Self::max_pool_peaks`] with the score left at the heatmap score (no depth confidence): for consumers
    /// whose score thresholds were set on heatmap scores of the 3×3 peaks (the lba stage's tracker, the
    /// self-retraining relabelling).
    pub fn max_pool_peaks_heatmap_scored() -> Self {
        Self {
            depth_confidence_per_metre: 0.0,
            depth_confidence_relative: 0.0,
            ..Self::max_pool_peaks()
        }
    }

    /// Checks the values.
    ///
    /// # Errors
    /// A message naming the first field that is negative or not finite.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("score_threshold", self.score_threshold),
            ("depth_confidence_per_metre", self.depth_confidence_per_metre),
            ("depth_confidence_relative", self.depth_confidence_relative),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("decode.{name} must be finite and ≥ 0, got {v}"));
            }
        }
        if self.peak_window.is_multiple_of(2) {
            return Err(format!(
                "decode.peak_window must be odd, got {}",
                self.peak_window
            ));
        }
        if !(0.0..=1.0).contains(&self.bev_nms_iou) {
            return Err(format!(
                "decode.bev_nms_iou must lie in [0, 1], got {}",
                self.bev_nms_iou
            ));
        }
        Ok(())
    }
}

/// One detected object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class index into [`DetectorConfig::classes`].
    pub class: usize,
    /// Score in (0, 1]: the heatmap score, times the depth confidence when [`DecodeConfig`] asks for it.
    pub score: f64,
    /// The heatmap score alone (equal to `score` without the depth confidence): what the score threshold and
    /// the pictures' draw thresholds compare against.
    pub heatmap_score: f64,
    /// 2D box in network-input pixels.
    pub box2d: Box2d,
    /// 3D box in the camera frame.
    pub box3d: Box3d,
    /// Predicted Laplacian scale of the depth, metres.
    pub depth_sigma: f64,
}

/// Reads a tensor back as f32 values.
fn host_values<const D: usize>(t: Tensor<D>, what: &'static str) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| ModelError::Readback {
            what,
            reason: format!("{e:?}"),
        })
}

/// Decodes raw outputs into detections, one list per image, best first.
///
/// `cameras[b]` is the camera of the network input of image `b` (intrinsics scaled to the input size).
///
/// # Errors
/// [`ModelError::Shape`] when the number of cameras differs from the batch, [`ModelError::Readback`] when a
/// tensor cannot be read back.
pub fn decode(
    out: DetectorOutput,
    config: &DetectorConfig,
    cameras: &[PinholeCamera],
    settings: &DecodeConfig,
) -> Result<Vec<Vec<Detection>>, ModelError> {
    let [b, c, h, w] = out.heatmap.dims();
    if cameras.len() != b {
        return Err(ModelError::Shape {
            what: "cameras for the batch",
            expected: b.to_string(),
            got: cameras.len().to_string(),
        });
    }
    let k = settings.top_k.min(c * h * w).max(1);
    let scores = sigmoid(out.heatmap); // [batch, classes, h, w]
    let peaks = if settings.peak_window > 1 {
        let (window, pad) = (settings.peak_window, settings.peak_window / 2);
        let pooled = max_pool2d(
            scores.clone(),
            MaxPoolOptions::new([window, window])
                .with_stride([1, 1])
                .with_padding([pad, pad]),
        );
        scores.clone().mask_fill(scores.not_equal(pooled), 0.0) // [batch, classes, h, w]
    } else {
        scores
    };
    let (top, flat) = peaks.reshape([b, c * h * w]).topk_with_indices(k, 1); // [batch, k]
    let cell = flat.clone().remainder_scalar((h * w) as i64); // [batch, k]
    let gather = |map: Tensor<4>| gather_at_cells(map, cell.clone()); // [batch, k, channels]
    let box2d = host_values(gather(out.box2d), "box2d")?;
    let offset = host_values(gather(out.offset), "offset")?;
    let depth = host_values(gather(out.depth), "depth")?;
    let dims = host_values(gather(out.dimensions), "dimensions")?;
    let orient = host_values(gather(out.orientation), "orientation")?;
    let top = host_values(top, "scores")?;
    let flat: Vec<i64> = flat
        .into_data()
        .try_into_vec_as::<i64>()
        .map_err(|e| ModelError::Readback {
            what: "peak indices",
            reason: format!("{e:?}"),
        })?;
    let s = OUTPUT_STRIDE as f64;
    let mut result = Vec::with_capacity(b);
    for (bi, camera) in cameras.iter().enumerate() {
        let mut dets = Vec::new();
        for ki in 0..k {
            let i = bi * k + ki;
            let heatmap_score = top[i] as f64;
            if heatmap_score < settings.score_threshold {
                continue;
            }
            let index = flat[i] as usize;
            let class = index / (h * w);
            let (cy, cx) = (((index % (h * w)) / w) as f64, (index % w) as f64);
            let bx = &box2d[i * 4..i * 4 + 4];
            let box2d = Box2d::new(
                (cx - bx[0] as f64) * s,
                (cy - bx[1] as f64) * s,
                (cx + bx[2] as f64) * s,
                (cy + bx[3] as f64) * s,
            );
            let centre_px = Point2::new(
                (cx + offset[i * 2] as f64) * s,
                (cy + offset[i * 2 + 1] as f64) * s,
            );
            let z = config.depth_reference * (depth[i * 2] as f64).clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO).exp();
            let depth_sigma = (depth[i * 2 + 1] as f64)
                .clamp(-MAX_LOG_SCALE, MAX_LOG_SCALE)
                .exp();
            let score = heatmap_score
                * (-settings.depth_confidence_per_metre * depth_sigma
                    - settings.depth_confidence_relative * depth_sigma / z)
                    .exp();
            let prior = config.classes[class].prior_hwl;
            let size = |j: usize| {
                prior[j]
                    * (dims[i * 3 + j] as f64)
                        .clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO)
                        .exp()
            };
            let dimensions = Dimensions::new(size(0), size(1), size(2));
            let o = &orient[i * ORIENTATION_CHANNELS..(i + 1) * ORIENTATION_CHANNELS];
            let bin = (0..ORIENTATION_BINS)
                .max_by(|&a, &b| o[a].total_cmp(&o[b]))
                .unwrap_or(0);
            let (sin, cos) = (
                o[ORIENTATION_BINS + 2 * bin] as f64,
                o[ORIENTATION_BINS + 2 * bin + 1] as f64,
            );
            let alpha = bin_center(bin) + sin.atan2(cos);
            let centre = camera.unproject(&centre_px, z);
            let box3d = Box3d::from_center(centre, dimensions, yaw_from_alpha(alpha, &centre));
            dets.push(Detection {
                class,
                score,
                heatmap_score,
                box2d,
                box3d,
                depth_sigma,
            });
        }
        // The depth confidence can reorder the peaks: best first again.
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        if settings.bev_nms_iou < 1.0 {
            dets = suppress_overlaps(dets, settings.bev_nms_iou);
        }
        result.push(dets);
    }
    Ok(result)
}

/// Greedy non-maximum suppression of `dets` (best first): keeps a detection unless a kept one of its class
/// overlaps it in the bird's-eye view by more than `threshold` IoU.
fn suppress_overlaps(dets: Vec<Detection>, threshold: f64) -> Vec<Detection> {
    let mut kept: Vec<Detection> = Vec::with_capacity(dets.len());
    for d in dets {
        if !kept
            .iter()
            .any(|k| k.class == d.class && bev_iou(&k.box3d, &d.box3d) > threshold)
        {
            kept.push(d);
        }
    }
    kept
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::targets::{Assignment, Heading, ImageTargets, ObjectLabel, alpha_to_bin, encode_targets};
    use ba2det_geom::Intrinsics;
    use nalgebra::Point3;

    /// The raw outputs a perfect network would give for `targets`.
    pub(crate) fn ideal_output(
        targets: &[ImageTargets],
        config: &DetectorConfig,
        device: &Device,
    ) -> DetectorOutput {
        let (b, c, h, w) = (
            targets.len(),
            config.num_classes(),
            config.output_height(),
            config.output_width(),
        );
        let mut heat = Vec::new();
        let mut maps: [Vec<f32>; 5] = std::array::from_fn(|_| Vec::new());
        let channels = [4, 2, 2, 3, ORIENTATION_CHANNELS];
        for t in targets {
            heat.extend(t.heatmap.iter().map(|&p| {
                let p = p.clamp(1e-4, 1.0 - 1e-4);
                (p / (1.0 - p)).ln()
            }));
            let mut local: [Vec<f32>; 5] = std::array::from_fn(|j| vec![0.0; channels[j] * h * w]);
            for o in &t.objects {
                let at = o.cell[1] * w + o.cell[0];
                let mut put = |j: usize, ch: usize, v: f32| local[j][ch * h * w + at] = v;
                for (ch, v) in o.box2d.iter().enumerate() {
                    put(0, ch, *v);
                }
                if o.assignment.supervises_3d() {
                    put(1, 0, o.offset[0]);
                    put(1, 1, o.offset[1]);
                    put(2, 0, (o.depth as f64 / config.depth_reference).ln() as f32);
                    for (ch, v) in o.log_dimensions.iter().enumerate() {
                        put(3, ch, *v);
                    }
                    let (bin, r) = alpha_to_bin(o.alpha as f64);
                    put(4, bin, 20.0);
                    put(4, ORIENTATION_BINS + 2 * bin, r.sin() as f32);
                    put(4, ORIENTATION_BINS + 2 * bin + 1, r.cos() as f32);
                }
            }
            for j in 0..5 {
                maps[j].extend_from_slice(&local[j]);
            }
        }
        let t4 = |v: Vec<f32>, ch: usize| Tensor::<4>::from_data(TensorData::new(v, [b, ch, h, w]), device);
        let [box2d, offset, depth, dims, orient] = maps;
        DetectorOutput {
            heatmap: t4(heat, c),
            box2d: t4(box2d, 4),
            offset: t4(offset, 2),
            depth: t4(depth, 2),
            dimensions: t4(dims, 3),
            orientation: t4(orient, ORIENTATION_CHANNELS),
        }
    }

    /// Asserts that a decoded box has `gt`'s centre (within 1 mm) and yaw (within 1e-4 rad).
    fn assert_same_centre_and_yaw(d: &Detection, gt: &Box3d) {
        let err = (d.box3d.center() - gt.center()).norm();
        assert!(
            err < 1e-3,
            "centre {} vs {} ({err} m)",
            d.box3d.center(),
            gt.center()
        );
        let yerr = ba2det_geom::pose::angle_distance(d.box3d.yaw, gt.yaw);
        assert!(yerr < 1e-4, "yaw {} vs {}", d.box3d.yaw, gt.yaw);
    }

    fn scene() -> Vec<Box3d> {
        vec![
            Box3d::new(Point3::new(-3.0, 1.6, 12.0), Dimensions::new(1.5, 1.7, 4.1), 0.4),
            Box3d::new(Point3::new(2.5, 1.7, 20.0), Dimensions::new(1.6, 1.6, 3.7), -2.0),
            Box3d::new(Point3::new(6.0, 1.5, 35.0), Dimensions::new(1.4, 1.8, 4.5), 1.55),
        ]
    }

    #[test]
    fn decoding_ideal_targets_gives_back_the_boxes_for_two_calibrations() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let cams = [
            PinholeCamera::new(
                Intrinsics {
                    fx: 200.0,
                    fy: 200.0,
                    cx: 191.5,
                    cy: 63.5,
                },
                384,
                128,
            ),
            PinholeCamera::new(
                Intrinsics {
                    fx: 260.0,
                    fy: 255.0,
                    cx: 180.0,
                    cy: 58.0,
                },
                384,
                128,
            ),
        ];
        let targets: Vec<ImageTargets> = cams
            .iter()
            .map(|cam| {
                let labels: Vec<ObjectLabel> = scene()
                    .into_iter()
                    .map(|b3| ObjectLabel {
                        class: 0,
                        box2d: b3.project_to_image(cam).unwrap(),
                        box3d: Some(b3),
                        heading: Heading::Known,
                    })
                    .collect();
                encode_targets(&config, cam, &labels)
            })
            .collect();
        let out = ideal_output(&targets, &config, &device);
        let decoded = decode(
            out,
            &config,
            &cams,
            &DecodeConfig::max_pool_peaks_heatmap_scored(),
        )
        .unwrap();
        for (cam, dets) in cams.iter().zip(&decoded) {
            assert_eq!(dets.len(), 3, "{dets:#?}");
            for gt in scene() {
                let d = dets
                    .iter()
                    .min_by(|a, b| {
                        (a.box3d.center() - gt.center())
                            .norm()
                            .total_cmp(&(b.box3d.center() - gt.center()).norm())
                    })
                    .unwrap();
                assert_same_centre_and_yaw(d, &gt);
                let derr = (d.box3d.dimensions.length - gt.dimensions.length).abs();
                assert!(derr < 1e-4, "length {derr}");
                let b2 = gt.project_to_image(cam).unwrap();
                assert!(d.box2d.iou(&b2) > 0.999, "{:?} vs {b2:?}", d.box2d);
                assert!(d.score > 0.99, "score {}", d.score);
            }
        }
    }

    #[test]
    fn a_truncated_car_decodes_to_its_3d_box_outside_the_image() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let cam = crate::targets::tests::camera();
        let b3 = Box3d::new(Point3::new(-8.5, 1.6, 8.0), Dimensions::new(1.5, 1.7, 4.1), 1.5);
        assert!(cam.project(&b3.center()).unwrap().x < 0.0);
        let label = ObjectLabel {
            class: 0,
            box2d: b3.project_to_image(&cam).unwrap(),
            box3d: Some(b3),
            heading: Heading::Known,
        };
        let t = encode_targets(&config, &cam, &[label]);
        assert_eq!(t.objects[0].assignment, Assignment::Truncated3d);
        let dets = decode(
            ideal_output(&[t], &config, &device),
            &config,
            std::slice::from_ref(&cam),
            &DecodeConfig::max_pool_peaks(),
        )
        .unwrap();
        assert_eq!(dets[0].len(), 1, "{:#?}", dets[0]);
        assert_same_centre_and_yaw(&dets[0][0], &b3);
    }

    #[test]
    fn the_depth_confidence_weights_the_score_by_the_depth_uncertainty_and_reorders() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let cam = crate::targets::tests::camera();
        let labels: Vec<ObjectLabel> = scene()
            .into_iter()
            .map(|b3| ObjectLabel {
                class: 0,
                box2d: b3.project_to_image(&cam).unwrap(),
                box3d: Some(b3),
                heading: Heading::Known,
            })
            .collect();
        let t = encode_targets(&config, &cam, &labels);
        // The ideal output says σ = 1 m everywhere (log-scale 0); give the nearest car σ = e² m instead.
        let out = ideal_output(std::slice::from_ref(&t), &config, &device);
        let (w, h) = (config.output_width(), config.output_height());
        let near = t.objects.iter().find(|o| o.depth == 12.0).unwrap();
        let mut depth = out.depth.clone().into_data().try_into_vec_as::<f32>().unwrap();
        depth[h * w + near.cell[1] * w + near.cell[0]] = 2.0;
        let out = DetectorOutput {
            depth: Tensor::from_data(TensorData::new(depth, [1, 2, h, w]), &device),
            ..out
        };
        let settings = DecodeConfig {
            depth_confidence_per_metre: 0.5,
            depth_confidence_relative: 3.0,
            ..DecodeConfig::max_pool_peaks_heatmap_scored()
        };
        let plain = decode(
            out.clone(),
            &config,
            std::slice::from_ref(&cam),
            &DecodeConfig::max_pool_peaks_heatmap_scored(),
        )
        .unwrap();
        let weighted = decode(out, &config, std::slice::from_ref(&cam), &settings).unwrap();
        assert_eq!(weighted[0].len(), 3);
        for d in &weighted[0] {
            let p = plain[0].iter().find(|p| p.box3d == d.box3d).unwrap();
            let z = d.box3d.center().z;
            let want = p.score * (-0.5 * d.depth_sigma - 3.0 * d.depth_sigma / z).exp();
            assert!((d.score - want).abs() < 1e-9, "{} vs {want}", d.score);
            assert_eq!(d.heatmap_score, p.score);
            assert_eq!(p.heatmap_score, p.score);
        }
        // The uncertain near car drops from the top of the list (ideal heatmap scores are all ≈ 1) to the bottom.
        assert!(
            (weighted[0][2].box3d.center().z - 12.0).abs() < 1e-3,
            "{:#?}",
            weighted[0]
        );
        assert!(weighted[0].windows(2).all(|p| p[0].score >= p[1].score));
        assert!(DecodeConfig::default().validate().is_ok());
        let bad = DecodeConfig {
            depth_confidence_relative: -1.0,
            ..DecodeConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("depth_confidence_relative"));
    }

    #[test]
    fn a_2d_only_object_decodes_to_its_2d_box() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let cam = PinholeCamera::new(
            Intrinsics {
                fx: 200.0,
                fy: 200.0,
                cx: 191.5,
                cy: 63.5,
            },
            384,
            128,
        );
        let b2 = Box2d::new(100.0, 40.0, 160.0, 90.0);
        let t = encode_targets(
            &config,
            &cam,
            &[ObjectLabel {
                class: 0,
                box2d: b2,
                box3d: None,
                heading: Heading::Known,
            }],
        );
        let dets = decode(
            ideal_output(&[t], &config, &device),
            &config,
            &[cam],
            &DecodeConfig::max_pool_peaks(),
        )
        .unwrap();
        assert_eq!(dets[0].len(), 1);
        assert!(dets[0][0].box2d.iou(&b2) > 0.999, "{:?}", dets[0][0].box2d);
    }

    /// A hand-made output on the default 96×32 map: car A's peak at cell (40, 16), a weaker duplicate of A one
    /// cell to the right (its offset points back at A's centre), and car B, 10 m behind A, peaking one cell
    /// above A.
    fn neighbouring_peaks(config: &DetectorConfig, device: &Device) -> DetectorOutput {
        let (h, w) = (config.output_height(), config.output_width());
        let mut heat = vec![-10.0f32; h * w];
        let mut maps: [Vec<f32>; 5] = [4, 2, 2, 3, ORIENTATION_CHANNELS].map(|ch| vec![0.0f32; ch * h * w]);
        let mut cell = |x: usize, y: usize, logit: f32, offset_x: f32, depth: f64| {
            let at = y * w + x;
            heat[at] = logit;
            for ch in 0..4 {
                maps[0][ch * h * w + at] = 2.0;
            }
            maps[1][at] = offset_x;
            maps[2][at] = (depth / config.depth_reference).ln() as f32;
            maps[4][(ORIENTATION_BINS + 1) * h * w + at] = 1.0; // residual (sin 0, cos 1): α = 0
        };
        cell(40, 16, 2.0, 0.0, 20.0);
        cell(41, 16, 1.5, -1.0, 20.0);
        cell(40, 15, 1.0, 0.0, 30.0);
        let t4 = |v: Vec<f32>, ch: usize| Tensor::<4>::from_data(TensorData::new(v, [1, ch, h, w]), device);
        let [box2d, offset, depth, dims, orient] = maps;
        DetectorOutput {
            heatmap: t4(heat, 1),
            box2d: t4(box2d, 4),
            offset: t4(offset, 2),
            depth: t4(depth, 2),
            dimensions: t4(dims, 3),
            orientation: t4(orient, ORIENTATION_CHANNELS),
        }
    }

    #[test]
    fn every_cell_with_box_nms_keeps_a_car_next_to_another_that_max_pool_peaks_lose() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let cam = crate::targets::tests::camera();
        // Ranked by heatmap score, so the order is A, duplicate, B.
        let run = |settings: &DecodeConfig| {
            let settings = DecodeConfig {
                depth_confidence_per_metre: 0.0,
                depth_confidence_relative: 0.0,
                ..settings.clone()
            };
            let out = neighbouring_peaks(&config, &device);
            let mut dets = decode(out, &config, std::slice::from_ref(&cam), &settings).unwrap();
            dets.remove(0)
        };
        let depths = |dets: &[Detection]| -> Vec<f64> {
            dets.iter()
                .map(|d| (d.box3d.center().z * 10.0).round() / 10.0)
                .collect()
        };
        // 3×3 peaks: B is not a local maximum (A is its neighbour), and neither is the duplicate.
        let pooled = run(&DecodeConfig::max_pool_peaks());
        assert_eq!(depths(&pooled), [20.0], "{pooled:#?}");
        // Every cell, no box NMS: A, its duplicate and B.
        let every_cell = DecodeConfig {
            bev_nms_iou: 1.0,
            ..DecodeConfig::default()
        };
        let all = run(&every_cell);
        assert_eq!(depths(&all), [20.0, 20.0, 30.0], "{all:#?}");
        assert!(bev_iou(&all[0].box3d, &all[1].box3d) > 0.99);
        // The default: the NMS drops the duplicate (same box) and keeps B (no overlap with A).
        let dets = run(&DecodeConfig::default());
        assert_eq!(depths(&dets), [20.0, 30.0], "{dets:#?}");
        assert!(dets[0].heatmap_score > dets[1].heatmap_score);
        // A window of 5 keeps only A too; an NMS IoU just below 1 drops only the exact duplicate.
        let window5 = DecodeConfig {
            peak_window: 5,
            ..DecodeConfig::max_pool_peaks()
        };
        assert_eq!(run(&window5).len(), 1);
        let exact = DecodeConfig {
            bev_nms_iou: 0.999,
            ..DecodeConfig::default()
        };
        assert_eq!(depths(&run(&exact)), [20.0, 30.0]);
        let tolerant = DecodeConfig {
            bev_nms_iou: 0.0,
            ..DecodeConfig::default()
        };
        assert_eq!(run(&tolerant).len(), 2);
        for (bad, field) in [
            (
                DecodeConfig {
                    peak_window: 2,
                    ..DecodeConfig::default()
                },
                "peak_window",
            ),
            (
                DecodeConfig {
                    bev_nms_iou: 1.5,
                    ..DecodeConfig::default()
                },
                "bev_nms_iou",
            ),
        ] {
            assert!(bad.validate().unwrap_err().contains(field));
        }
    }

    #[test]
    fn a_batch_with_the_wrong_number_of_cameras_is_an_error() {
        let config = DetectorConfig::default();
        let device = Device::default();
        let t = encode_targets(&config, &crate::targets::tests::camera(), &[]);
        let err = decode(
            ideal_output(&[t], &config, &device),
            &config,
            &[],
            &DecodeConfig::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("expected 1, got 0"), "{err}");
    }
}
