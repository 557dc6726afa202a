//! Host-side evidence and targets, their batching into tensors, and the decoding of predictions into boxes.

use ba2det_geom::pose::wrap_angle_half;
use ba2det_geom::{Box3d, Dimensions};
use burn::prelude::*;
use nalgebra::Point3;

use super::{GbaLearnerConfig, GbaOutput};
use crate::ModelError;

/// Bound on the predicted log-size ratios, so their exponentials stay finite.
pub const MAX_LOG_SIZE: f64 = 1.5;

/// The encoded evidence of one object (see the gba stage for the encoding).
#[derive(Debug, Clone, PartialEq)]
pub struct GbaEvidence {
    /// Row-major `[n, point_features]` point features.
    pub points: Vec<f32>,
    /// `[context_features]` context features.
    pub context: Vec<f32>,
}

impl GbaEvidence {
    /// Number of points, for `point_features` features per point.
    pub fn point_count(&self, point_features: usize) -> usize {
        self.points.len() / point_features.max(1)
    }
}

/// The regression target of one object: its box in the object's reference frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GbaTarget {
    /// The box (KITTI convention, reference frame).
    pub box_in_reference: Box3d,
}

impl GbaTarget {
    /// `[x, y, z]` bottom centre, metres.
    pub fn centre(&self) -> [f32; 3] {
        let c = self.box_in_reference.bottom_center;
        [c.x as f32, c.y as f32, c.z as f32]
    }

    /// `[ln h/h̄, ln w/w̄, ln l/l̄]` for the prior `(h̄, w̄, l̄)`.
    pub fn log_size(&self, prior_hwl: [f64; 3]) -> [f32; 3] {
        let d = self.box_in_reference.dimensions;
        [
            (d.height / prior_hwl[0]).ln().clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE) as f32,
            (d.width / prior_hwl[1]).ln().clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE) as f32,
            (d.length / prior_hwl[2]).ln().clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE) as f32,
        ]
    }

    /// `[cos 2θ, sin 2θ]` of the yaw: the same for θ and θ + π.
    pub fn angle(&self) -> [f32; 2] {
        let a = 2.0 * self.box_in_reference.yaw;
        [a.cos() as f32, a.sin() as f32]
    }
}

/// A batch of evidence as tensors on one device.
#[derive(Debug, Clone)]
pub struct GbaBatch {
    /// `[batch, max_points, point_features]`.
    pub points: Tensor<3>,
    /// `[batch, max_points]`: 1 for real points.
    pub mask: Tensor<2>,
    /// `[batch, context_features]`.
    pub context: Tensor<2>,
}

impl GbaBatch {
    /// Stacks `evidence`; objects with more than `max_points` points keep an evenly spaced subset (shuffle
    /// the points beforehand for a random one), fewer are zero-padded and masked.
    ///
    /// # Errors
    /// [`ModelError::Shape`] when the batch is empty or an item's feature counts do not match the config.
    pub fn new(
        evidence: &[&GbaEvidence],
        config: &GbaLearnerConfig,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let (b, n, fp, fc) = (
            evidence.len(),
            config.max_points,
            config.point_features,
            config.context_features,
        );
        if b == 0 {
            return Err(ModelError::Shape {
                what: "gba batch",
                expected: "at least one object".into(),
                got: "0".into(),
            });
        }
        let mut points = vec![0.0f32; b * n * fp];
        let mut mask = vec![0.0f32; b * n];
        let mut context = Vec::with_capacity(b * fc);
        for (i, e) in evidence.iter().enumerate() {
            if e.context.len() != fc || e.points.len() % fp != 0 {
                return Err(ModelError::Shape {
                    what: "gba evidence (points, context) features",
                    expected: format!("a multiple of {fp}, {fc}"),
                    got: format!("{}, {}", e.points.len(), e.context.len()),
                });
            }
            context.extend_from_slice(&e.context);
            let count = e.point_count(fp);
            let kept = count.min(n);
            for k in 0..kept {
                let source = if count <= n { k } else { k * count / n };
                let dst = (i * n + k) * fp;
                points[dst..dst + fp].copy_from_slice(&e.points[source * fp..(source + 1) * fp]);
                mask[i * n + k] = 1.0;
            }
        }
        Ok(Self {
            points: Tensor::from_data(TensorData::new(points, [b, n, fp]), device),
            mask: Tensor::from_data(TensorData::new(mask, [b, n]), device),
            context: Tensor::from_data(TensorData::new(context, [b, fc]), device),
        })
    }
}

/// One decoded prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GbaPrediction {
    /// The box in the object's reference frame (yaw known modulo π).
    pub box_in_reference: Box3d,
    /// Sigmoid of the confidence logit, 0–1.
    pub confidence: f64,
}

fn read(t: Tensor<2>, what: &'static str) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| ModelError::Readback {
            what,
            reason: format!("{e:?}"),
        })
}

impl GbaPrediction {
    /// Decodes a batch of outputs with the class prior `(h̄, w̄, l̄)`.
    ///
    /// # Errors
    /// [`ModelError::Readback`] when a tensor cannot be read back.
    pub fn decode(output: &GbaOutput, prior_hwl: [f64; 3]) -> Result<Vec<Self>, ModelError> {
        let centre = read(output.centre.clone(), "gba centre")?;
        let log_size = read(
            output.log_size.clone().clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE),
            "gba log-size",
        )?;
        let angle = read(output.angle.clone(), "gba angle")?;
        let confidence = read(output.confidence.clone().unsqueeze_dim::<2>(1), "gba confidence")?;
        Ok((0..confidence.len())
            .map(|i| {
                let c = Point3::new(
                    centre[3 * i] as f64,
                    centre[3 * i + 1] as f64,
                    centre[3 * i + 2] as f64,
                );
                let size = |k: usize| prior_hwl[k] * (log_size[3 * i + k] as f64).exp();
                let yaw = 0.5 * (angle[2 * i + 1] as f64).atan2(angle[2 * i] as f64);
                Self {
                    box_in_reference: Box3d::new(
                        c,
                        Dimensions::new(size(0), size(1), size(2)),
                        wrap_angle_half(yaw),
                    ),
                    confidence: 1.0 / (1.0 + (-(confidence[i] as f64)).exp()),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_target_round_trips_through_its_encoding_modulo_pi() {
        let prior = [1.53, 1.63, 3.88];
        let truth = Box3d::new(Point3::new(0.4, 0.1, -0.7), Dimensions::new(1.4, 1.7, 4.2), 2.5);
        let t = GbaTarget {
            box_in_reference: truth,
        };
        let device = Device::default();
        let tensor = |v: Vec<f32>, k: usize| Tensor::<2>::from_data(TensorData::new(v, [1, k]), &device);
        let output = GbaOutput {
            centre: tensor(t.centre().to_vec(), 3),
            log_size: tensor(t.log_size(prior).to_vec(), 3),
            angle: tensor(t.angle().to_vec(), 2),
            confidence: Tensor::<1>::from_data(TensorData::new(vec![0.0f32], [1]), &device),
        };
        let p = GbaPrediction::decode(&output, prior).unwrap()[0];
        let b = p.box_in_reference;
        assert!((b.bottom_center - truth.bottom_center).norm() < 1e-5, "{b:?}");
        assert!(
            (b.dimensions.length - 4.2).abs() < 1e-5 && (b.dimensions.height - 1.4).abs() < 1e-5,
            "{b:?}"
        );
        let yaw_error = ba2det_geom::pose::angle_distance_mod_pi(b.yaw, truth.yaw);
        assert!(
            yaw_error < 1e-5,
            "yaw {} vs {} (mod π error {yaw_error})",
            b.yaw,
            truth.yaw
        );
        assert!((p.confidence - 0.5).abs() < 1e-9);
    }

    #[test]
    fn batches_pad_and_subsample_to_max_points() {
        let config = GbaLearnerConfig {
            point_features: 2,
            context_features: 1,
            max_points: 3,
            ..GbaLearnerConfig::default()
        };
        let few = GbaEvidence {
            points: vec![1.0, 1.0],
            context: vec![0.5],
        };
        let many = GbaEvidence {
            points: (0..12).map(|v| v as f32).collect(),
            context: vec![0.25],
        };
        let batch = GbaBatch::new(&[&few, &many], &config, &Device::default()).unwrap();
        assert_eq!(batch.points.dims(), [2, 3, 2]);
        let mask = batch.mask.into_data().try_into_vec_as::<f32>().unwrap();
        assert_eq!(mask, vec![1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let points = batch.points.into_data().try_into_vec_as::<f32>().unwrap();
        // 6 points subsampled to 3: points 0, 2, 4.
        assert_eq!(&points[6..], &[0.0, 1.0, 4.0, 5.0, 8.0, 9.0]);
    }

    #[test]
    fn evidence_with_the_wrong_feature_count_is_refused() {
        let config = GbaLearnerConfig::default();
        let bad = GbaEvidence {
            points: vec![0.0; 3],
            context: vec![0.0; config.context_features],
        };
        let err = GbaBatch::new(&[&bad], &config, &Device::default()).unwrap_err();
        assert!(err.to_string().contains("got 3"), "{err}");
    }
}
