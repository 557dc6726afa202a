//! Feature aggregation up to stride 4: a top-down path (FPN-like) that upsamples the deepest features by
//! nearest-neighbour interpolation and adds each shallower stage through a 1×1 lateral convolution, followed by
//! a 3×3 smoothing convolution at every level.

use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

use crate::backbone::{ConvBn, ConvBnConfig};
use crate::conv::ConvAlgorithm;

/// Neck configuration.
#[derive(Config, Debug)]
pub struct NeckConfig {
    /// Channels of each backbone stage, shallowest (stride 4) first.
    pub stage_channels: Vec<usize>,
    /// Channels of the aggregated map.
    pub channels: usize,
    /// Batch-norm momentum.
    #[config(default = 0.1)]
    pub momentum: f64,
    /// How the convolutions are computed.
    #[config(default = "ConvAlgorithm::Gemm")]
    pub conv_algorithm: ConvAlgorithm,
}

impl NeckConfig {
    /// Builds the neck.
    ///
    /// # Panics
    /// If `stage_channels` is empty.
    pub fn init(&self, device: &Device) -> Neck {
        assert!(
            !self.stage_channels.is_empty(),
            "NeckConfig: stage_channels must not be empty"
        );
        let laterals = self
            .stage_channels
            .iter()
            .map(|&c| {
                ConvBnConfig::new(c, self.channels)
                    .with_kernel(1)
                    .with_relu(false)
                    .with_momentum(self.momentum)
                    .with_conv_algorithm(self.conv_algorithm)
                    .init(device)
            })
            .collect();
        let smooth = (0..self.stage_channels.len() - 1)
            .map(|_| {
                ConvBnConfig::new(self.channels, self.channels)
                    .with_momentum(self.momentum)
                    .with_conv_algorithm(self.conv_algorithm)
                    .init(device)
            })
            .collect();
        Neck { laterals, smooth }
    }
}

/// Top-down aggregation to the stride-4 map.
#[derive(Module, Debug)]
pub struct Neck {
    laterals: Vec<ConvBn>,
    smooth: Vec<ConvBn>,
}

impl Neck {
    /// The neck with every batch norm folded into its convolution ([`ConvBn::fused`]); inference only.
    pub fn fused(&self) -> Neck {
        Neck {
            laterals: self.laterals.iter().map(ConvBn::fused).collect(),
            smooth: self.smooth.iter().map(ConvBn::fused).collect(),
        }
    }

    /// # Shapes
    /// - input `i`: `[batch, stage_channels[i], H / 2^(i+2), W / 2^(i+2)]`
    /// - output `[batch, channels, H / 4, W / 4]`
    ///
    /// # Panics
    /// If the number of feature maps differs from the configured stages.
    pub fn forward(&self, features: Vec<Tensor<4>>) -> Tensor<4> {
        assert_eq!(
            features.len(),
            self.laterals.len(),
            "Neck: got {} feature maps",
            features.len()
        );
        let mut features = features;
        let deepest = features.pop().unwrap_or_else(|| unreachable!("checked above"));
        let n = self.laterals.len();
        let mut y = self.laterals[n - 1].forward(deepest); // [batch, channels, H/2^(n+1), W/2^(n+1)]
        for i in (0..n - 1).rev() {
            let f = features.pop().unwrap_or_else(|| unreachable!("checked above"));
            let [_, _, h, w] = f.dims();
            let up = interpolate(
                y,
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]),
            ); // [batch, channels, h, w]
            y = self.smooth[i].forward(up + self.laterals[i].forward(f)); // [batch, channels, H/2^(i+2), W/2^(i+2)]
        }
        y
    }
}
