//! The detector network: backbone → neck (stride 4) → the cells' viewing rays appended → heads.

use ba2det_geom::PinholeCamera;
use burn::nn::Relu;
use burn::nn::conv::Conv2d;
use burn::prelude::*;

use crate::backbone::Backbone;
use crate::config::{DetectorConfig, HeadBatching};
use crate::conv::{ConvAlgorithm, forward_conv};
use crate::head::{
    BOX2D_CHANNELS, DEPTH_CHANNELS, DIMENSION_CHANNELS, DetectorOutput, HEATMAP_PRIOR_BIAS, Head, HeadConfig,
    OFFSET_CHANNELS, ORIENTATION_CHANNELS, forward_stacked, hidden_conv,
};
use crate::input::{RAY_CHANNELS, ray_map};
use crate::neck::{Neck, NeckConfig};

impl DetectorConfig {
    /// Builds the detector with fresh weights on `device`.
    ///
    /// # Panics
    /// If the configuration breaks a contract [`DetectorConfig::validate`] checks; call it first on user input.
    pub fn init(&self, device: &Device) -> Detector {
        if let Err(e) = self.validate() {
            panic!("DetectorConfig::init: {e}");
        }
        let m = self.batch_norm_momentum;
        let head_in = self.neck_channels + if self.ray_input { RAY_CHANNELS } else { 0 };
        let head = |out: usize, bias: f64| {
            HeadConfig::new(head_in, self.head_channels, out)
                .with_bias_init(bias)
                .with_own_hidden(!self.shared_head)
                .with_conv_algorithm(self.conv_algorithm)
                .init(device)
        };
        Detector {
            trunk: self
                .shared_head
                .then(|| hidden_conv(head_in, self.head_channels, device)),
            activation: Relu::new(),
            ray_input: self.ray_input,
            head_batching: self.head_batching,
            conv_algorithm: self.conv_algorithm,
            backbone: self.backbone.init(m, self.conv_algorithm, device),
            neck: NeckConfig::new(self.backbone.stage_channels.clone(), self.neck_channels)
                .with_momentum(m)
                .with_conv_algorithm(self.conv_algorithm)
                .init(device),
            heatmap: head(self.num_classes(), HEATMAP_PRIOR_BIAS),
            box2d: head(BOX2D_CHANNELS, 0.0),
            offset: head(OFFSET_CHANNELS, 0.0),
            depth: head(DEPTH_CHANNELS, 0.0),
            dimensions: head(DIMENSION_CHANNELS, 0.0),
            orientation: head(ORIENTATION_CHANNELS, 0.0),
        }
    }
}

/// The CenterNet-style monocular 3D detector.
#[derive(Module, Debug)]
pub struct Detector {
    backbone: Backbone,
    neck: Neck,
    /// The 3×3 convolution shared by every head ([`DetectorConfig::shared_head`]).
    trunk: Option<Conv2d>,
    activation: Relu,
    /// Whether the heads see the cells' viewing rays ([`DetectorConfig::ray_input`]).
    #[module(skip)]
    ray_input: bool,
    /// How the separate heads' 3×3 convolutions run ([`DetectorConfig::head_batching`]).
    #[module(skip)]
    head_batching: HeadBatching,
    /// How the trunk's convolution runs ([`DetectorConfig::conv_algorithm`]).
    #[module(skip)]
    conv_algorithm: ConvAlgorithm,
    heatmap: Head,
    box2d: Head,
    offset: Head,
    depth: Head,
    dimensions: Head,
    orientation: Head,
}

impl Detector {
    /// The network for inference with every batch norm folded into the convolution before it
    /// ([`crate::backbone::ConvBn::fused`]): the same outputs (to rounding) in fewer passes over the feature
    /// maps. Call it on the plain-device model ([`burn::module::Module::valid`]); the fused model does
    /// not train, and its record is not a checkpoint's (save the unfused model).
    pub fn fused(&self) -> Detector {
        Detector {
            backbone: self.backbone.fused(),
            neck: self.neck.fused(),
            ..self.clone()
        }
    }

    /// Runs the network on normalised images (see [`crate::input`]) taken by `cameras` (one per image, the
    /// network-input intrinsics: the heads see each cell's viewing ray when [`DetectorConfig::ray_input`]).
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, H, W]` with `H`, `W` the configured input size
    /// - output maps: `[batch, channels, H / 4, W / 4]` (channel layouts in [`crate::head`])
    ///
    /// # Panics
    /// If the number of cameras differs from the batch size.
    pub fn forward(&self, images: Tensor<4>, cameras: &[PinholeCamera]) -> DetectorOutput {
        let [batch, _, _, _] = images.dims();
        assert_eq!(
            cameras.len(),
            batch,
            "Detector::forward: {} cameras for {batch} images",
            cameras.len()
        );
        let device = images.device();
        let features = self.backbone.forward(images); // [batch, c_i, H/2^(i+2), W/2^(i+2)]
        let x = self.neck.forward(features); // [batch, neck_channels, H/4, W/4]
        let x = if self.ray_input {
            let [_, _, h, w] = x.dims();
            let rays = ray_map(cameras, w, h, &device); // [batch, 2, H/4, W/4]
            Tensor::cat(vec![x, rays], 1) // [batch, neck_channels + 2, H/4, W/4]
        } else {
            x
        };
        let x = match &self.trunk {
            Some(trunk) => self
                .activation
                .forward(forward_conv(trunk, x, self.conv_algorithm)), // [batch, head_channels, H/4, W/4]
            None => x,
        };
        if self.trunk.is_none() && self.head_batching == HeadBatching::Stacked {
            let heads = [
                &self.heatmap,
                &self.box2d,
                &self.offset,
                &self.depth,
                &self.dimensions,
                &self.orientation,
            ];
            let [heatmap, box2d, offset, depth, dimensions, orientation] = forward_stacked(heads, x); // [batch, c_i, H/4, W/4]
            return DetectorOutput {
                heatmap,
                box2d,
                offset,
                depth,
                dimensions,
                orientation,
            };
        }
        DetectorOutput {
            heatmap: self.heatmap.forward(x.clone()), // [batch, classes, H/4, W/4]
            box2d: self.box2d.forward(x.clone()),     // [batch, 4, H/4, W/4]
            offset: self.offset.forward(x.clone()),   // [batch, 2, H/4, W/4]
            depth: self.depth.forward(x.clone()),     // [batch, 2, H/4, W/4]
            dimensions: self.dimensions.forward(x.clone()), // [batch, 3, H/4, W/4]
            orientation: self.orientation.forward(x), // [batch, 12, H/4, W/4]
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ba2det_geom::Intrinsics;

    /// A camera of the 64×32 test input.
    pub(crate) fn camera() -> PinholeCamera {
        PinholeCamera::new(
            Intrinsics {
                fx: 40.0,
                fy: 40.0,
                cx: 31.5,
                cy: 15.5,
            },
            64,
            32,
        )
    }

    #[test]
    fn forward_gives_stride_4_maps_with_the_documented_channels() {
        let device = Device::default();
        let config = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        let model = config.init(&device);
        let out = model.forward(Tensor::zeros([2, 3, 32, 64], &device), &[camera(); 2]);
        assert_eq!(out.heatmap.dims(), [2, 1, 8, 16]);
        assert_eq!(out.box2d.dims(), [2, 4, 8, 16]);
        assert_eq!(out.offset.dims(), [2, 2, 8, 16]);
        assert_eq!(out.depth.dims(), [2, 2, 8, 16]);
        assert_eq!(out.dimensions.dims(), [2, 3, 8, 16]);
        assert_eq!(out.orientation.dims(), [2, 12, 8, 16]);
    }

    #[test]
    fn a_shared_trunk_gives_the_same_maps_with_fewer_weights() {
        let device = Device::default();
        let separate = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        let shared = DetectorConfig {
            shared_head: true,
            ..separate.clone()
        };
        let (a, b) = (separate.init(&device), shared.init(&device));
        let images = Tensor::zeros([1, 3, 32, 64], &device);
        let (oa, ob) = (
            a.forward(images.clone(), &[camera()]),
            b.forward(images, &[camera()]),
        );
        assert_eq!(oa.heatmap.dims(), ob.heatmap.dims());
        assert_eq!(oa.orientation.dims(), ob.orientation.dims());
        // Six 3×3 head convolutions (on the neck's channels and the two ray channels) become one.
        let per_head = 9 * (64 + RAY_CHANNELS) * 64 + 64;
        assert_eq!(a.num_params() - b.num_params(), 5 * per_head);
    }

    #[test]
    fn the_fused_network_gives_the_unfused_outputs() {
        let device = Device::default();
        let train_device = device.clone().autodiff();
        let config = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        train_device.seed(3);
        let model = config.init(&train_device);
        // Training-mode passes move the batch norms' running statistics away from (0, 1).
        for _ in 0..3 {
            let images = Tensor::random(
                [2, 3, 32, 64],
                burn::tensor::Distribution::Normal(0.5, 2.0),
                &train_device,
            );
            let _ = model.forward(images, &[camera(); 2]);
        }
        let plain = model.valid();
        let fused = plain.fused();
        let images = Tensor::random(
            [2, 3, 32, 64],
            burn::tensor::Distribution::Normal(0.5, 2.0),
            &device,
        );
        let (a, b) = (
            plain.forward(images.clone(), &[camera(); 2]),
            fused.forward(images, &[camera(); 2]),
        );
        for (name, x, y) in [
            ("heatmap", a.heatmap, b.heatmap),
            ("depth", a.depth, b.depth),
            ("orientation", a.orientation, b.orientation),
        ] {
            let scale = (x.clone().abs().max().into_scalar::<f32>() as f64).max(1e-6);
            let diff = (x - y).abs().max().into_scalar::<f32>() as f64;
            assert!(
                diff <= 1e-4 * scale,
                "{name}: max difference {diff} at scale {scale}"
            );
        }
    }

    /// Stacking the heads' 3×3 convolutions ([`HeadBatching::Stacked`]), the im2col convolution
    /// ([`ConvAlgorithm::Im2col`]) and the GEMM kernels ([`ConvAlgorithm::Gemm`]) change how the network is computed, not what: weights saved from the
    /// per-head, burn-convolution detector (the layout checkpoints of earlier versions have) load into each
    /// variant, which gives the same outputs and the same gradients of every parameter.
    #[test]
    fn stacked_heads_im2col_and_gemm_give_the_per_head_outputs_and_gradients() {
        let device = Device::default().autodiff();
        let base = DetectorConfig {
            input_width: 64,
            input_height: 32,
            head_batching: HeadBatching::PerHead,
            conv_algorithm: ConvAlgorithm::Burn,
            ..DetectorConfig::default()
        };
        let images = Tensor::random(
            [2, 3, 32, 64],
            burn::tensor::Distribution::Normal(0.5, 2.0),
            &device,
        );
        let reference = base.init(&device);
        let loss = |model: &Detector| {
            let out = model.forward(images.clone(), &[camera(); 2]);
            // A loss reaching every head, weighted so that no two heads' gradients cancel.
            let loss = out.heatmap.clone().sum()
                + out.box2d.clone().powi_scalar(2).sum()
                + out.offset.clone().sum() * 3.0
                + out.depth.clone().powi_scalar(2).sum() * 0.5
                + out.dimensions.clone().sum() * 2.0
                + out.orientation.clone().powi_scalar(2).sum();
            (out, loss)
        };
        let (out0, loss0) = loss(&reference);
        let grads0 = loss0.backward();
        let weights0 = [
            reference.heatmap.hidden.as_ref().map(|c| c.weight.grad(&grads0)),
            reference
                .orientation
                .hidden
                .as_ref()
                .map(|c| c.weight.grad(&grads0)),
            Some(reference.depth.output.weight.grad(&grads0)),
            Some(reference.backbone.stem_parameters().0.grad(&grads0)),
        ];
        let stem_gamma0 = reference.backbone.stem_parameters().1.grad(&grads0);
        for (head_batching, conv_algorithm) in [
            (HeadBatching::Stacked, ConvAlgorithm::Burn),
            (HeadBatching::PerHead, ConvAlgorithm::Im2col),
            (HeadBatching::Stacked, ConvAlgorithm::Im2col),
            (HeadBatching::PerHead, ConvAlgorithm::Gemm),
            (HeadBatching::Stacked, ConvAlgorithm::Gemm),
        ] {
            let what = format!("{head_batching:?}, {conv_algorithm:?}");
            let config = DetectorConfig {
                head_batching,
                conv_algorithm,
                ..base.clone()
            };
            // Other initial weights, replaced by the reference's.
            let model = config.init(&device).load_record(reference.clone().into_record());
            let (out, loss) = loss(&model);
            for (name, a, b) in [
                ("heatmap", &out0.heatmap, &out.heatmap),
                ("box2d", &out0.box2d, &out.box2d),
                ("offset", &out0.offset, &out.offset),
                ("depth", &out0.depth, &out.depth),
                ("dimensions", &out0.dimensions, &out.dimensions),
                ("orientation", &out0.orientation, &out.orientation),
            ] {
                let scale = (a.clone().abs().max().into_scalar::<f32>() as f64).max(1e-6);
                let diff = (a.clone() - b.clone()).abs().max().into_scalar::<f32>() as f64;
                assert!(
                    diff <= 1e-5 * scale,
                    "{what}: {name} differs by {diff} at scale {scale}"
                );
            }
            let grads = loss.backward();
            let weights = [
                model.heatmap.hidden.as_ref().map(|c| c.weight.grad(&grads)),
                model.orientation.hidden.as_ref().map(|c| c.weight.grad(&grads)),
                Some(model.depth.output.weight.grad(&grads)),
                Some(model.backbone.stem_parameters().0.grad(&grads)),
            ];
            let stem_gamma = model.backbone.stem_parameters().1.grad(&grads);
            match (&stem_gamma0, stem_gamma) {
                (Some(a), Some(b)) => {
                    let scale = (a.clone().abs().max().into_scalar::<f32>() as f64).max(1e-6);
                    let diff = (a.clone() - b).abs().max().into_scalar::<f32>() as f64;
                    assert!(
                        diff <= 1e-3 * scale,
                        "{what}: stem γ gradient differs by {diff} at scale {scale}"
                    );
                }
                _ => panic!("{what}: stem γ gradient missing"),
            }
            for (k, (a, b)) in weights0.iter().zip(weights).enumerate() {
                let (a, b) = match (a.clone().flatten(), b.flatten()) {
                    (Some(a), Some(b)) => (a, b),
                    _ => panic!("{what}: gradient {k} missing"),
                };
                let scale = (a.clone().abs().max().into_scalar::<f32>() as f64).max(1e-6);
                let diff = (a - b).abs().max().into_scalar::<f32>() as f64;
                assert!(
                    diff <= 1e-4 * scale,
                    "{what}: gradient {k} differs by {diff} at scale {scale}"
                );
            }
        }
    }

    #[test]
    #[should_panic = "DetectorConfig::init: invalid detector config input_width/input_height"]
    fn init_rejects_an_input_size_off_the_stride() {
        let config = DetectorConfig {
            input_width: 70,
            ..DetectorConfig::default()
        };
        let _ = config.init(&Device::default());
    }

    #[test]
    fn parameter_counts_match_the_documented_sizes() {
        let device = Device::default();
        let small = DetectorConfig::default().init(&device).num_params();
        assert!(
            (200_000..800_000).contains(&small),
            "small model has {small} parameters"
        );
    }
}
