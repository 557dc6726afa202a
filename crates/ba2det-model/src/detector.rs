//! The detector network: backbone → neck (stride 4) → heads.

use burn::prelude::*;

use crate::backbone::Backbone;
use crate::config::DetectorConfig;
use crate::head::{
    BOX2D_CHANNELS, DEPTH_CHANNELS, DIMENSION_CHANNELS, DetectorOutput, HEATMAP_PRIOR_BIAS, Head, HeadConfig,
    OFFSET_CHANNELS, ORIENTATION_CHANNELS,
};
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
        let head = |out: usize, bias: f64| {
            HeadConfig::new(self.neck_channels, self.head_channels, out)
                .with_bias_init(bias)
                .init(device)
        };
        Detector {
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
    heatmap: Head,
    box2d: Head,
    offset: Head,
    depth: Head,
    dimensions: Head,
    orientation: Head,
}

impl Detector {
    /// Runs the network on normalised images (see [`crate::input`]).
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, H, W]` with `H`, `W` the configured input size
    /// - output maps: `[batch, channels, H / 4, W / 4]` (channel layouts in [`crate::head`])
    pub fn forward(&self, images: Tensor<4>) -> DetectorOutput {
        let features = self.backbone.forward(images); // [batch, c_i, H/2^(i+2), W/2^(i+2)]
        let x = self.neck.forward(features); // [batch, neck_channels, H/4, W/4]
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
mod tests {
    use super::*;

    #[test]
    fn forward_gives_stride_4_maps_with_the_documented_channels() {
        let device = Device::default();
        let config = DetectorConfig {
            input_width: 64,
            input_height: 32,
            ..DetectorConfig::default()
        };
        let model = config.init(&device);
        let out = model.forward(Tensor::zeros([2, 3, 32, 64], &device));
        assert_eq!(out.heatmap.dims(), [2, 1, 8, 16]);
        assert_eq!(out.box2d.dims(), [2, 4, 8, 16]);
        assert_eq!(out.offset.dims(), [2, 2, 8, 16]);
        assert_eq!(out.depth.dims(), [2, 2, 8, 16]);
        assert_eq!(out.dimensions.dims(), [2, 3, 8, 16]);
        assert_eq!(out.orientation.dims(), [2, 12, 8, 16]);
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
