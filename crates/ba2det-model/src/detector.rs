//! The detector network: backbone → neck (stride 4) → the cells' viewing rays appended → heads.

use ba2det_geom::PinholeCamera;
use burn::nn::Relu;
use burn::nn::conv::Conv2d;
use burn::prelude::*;

use crate::backbone::Backbone;
use crate::config::DetectorConfig;
use crate::head::{
    BOX2D_CHANNELS, DEPTH_CHANNELS, DIMENSION_CHANNELS, DetectorOutput, HEATMAP_PRIOR_BIAS, Head, HeadConfig,
    OFFSET_CHANNELS, ORIENTATION_CHANNELS, hidden_conv,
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
                .init(device)
        };
        Detector {
            trunk: self
                .shared_head
                .then(|| hidden_conv(head_in, self.head_channels, device)),
            activation: Relu::new(),
            ray_input: self.ray_input,
            backbone: self.backbone.init(m, device),
            neck: NeckConfig::new(self.backbone.stage_channels.clone(), self.neck_channels)
                .with_momentum(m)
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
            Some(trunk) => self.activation.forward(trunk.forward(x)), // [batch, head_channels, H/4, W/4]
            None => x,
        };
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
