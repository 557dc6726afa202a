//! The prediction heads on the stride-4 map. Each head is a 3×3 convolution, ReLU and a 1×1 convolution; with
//! a shared trunk ([`crate::DetectorConfig::shared_head`]) the 3×3 convolution and ReLU are computed once and
//! each head is its 1×1 convolution.
//!
//! Channel layouts (what [`mod@crate::decode`] and [`crate::loss`] read):
//! - heatmap: one logit per class;
//! - box2d: distances from the peak cell to the left, top, right and bottom box sides, in stride units;
//! - offset: sub-cell offset (x, y) from the peak cell to the projected 3D centre, in stride units;
//! - depth: `ln(depth / depth_reference)` and the log of the Laplacian scale `ln σ` (metres);
//! - dimensions: `ln(size / prior)` for height, width, length;
//! - orientation: 4 bin logits (bins centred at 0, π/2, π, −π/2 on the observation angle α), then per bin
//!   the (sin, cos) of the in-bin residual: 12 channels.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, PaddingConfig2d, Relu};
use burn::prelude::*;

use crate::conv::{ConvAlgorithm, conv2d_by, forward_conv};

/// Channels of the box-2D head.
pub const BOX2D_CHANNELS: usize = 4;
/// Channels of the offset head.
pub const OFFSET_CHANNELS: usize = 2;
/// Channels of the depth head (log-depth, log-scale).
pub const DEPTH_CHANNELS: usize = 2;
/// Channels of the dimension head.
pub const DIMENSION_CHANNELS: usize = 3;
/// Orientation bins (MonoFlex's 4 bins on α).
pub const ORIENTATION_BINS: usize = 4;
/// Channels of the orientation head: bin logits + (sin, cos) per bin.
pub const ORIENTATION_CHANNELS: usize = ORIENTATION_BINS * 3;
/// Initial bias of the heatmap logits: sigmoid(−2.19) ≈ 0.1, CenterNet's prior.
pub const HEATMAP_PRIOR_BIAS: f64 = -2.19;

/// Output channels of the six heads in [`DetectorOutput`]'s order (heatmap, box2d, offset, depth, dimensions,
/// orientation) for `classes` classes.
pub fn head_output_channels(classes: usize) -> [usize; 6] {
    [
        classes,
        BOX2D_CHANNELS,
        OFFSET_CHANNELS,
        DEPTH_CHANNELS,
        DIMENSION_CHANNELS,
        ORIENTATION_CHANNELS,
    ]
}

/// One head: 3×3 conv, ReLU, 1×1 conv (or only the 1×1 conv on a shared trunk).
#[derive(Config, Debug)]
pub struct HeadConfig {
    /// Input channels.
    pub channels_in: usize,
    /// Hidden channels.
    pub channels_hidden: usize,
    /// Output channels.
    pub channels_out: usize,
    /// Constant the output bias starts at (the heatmap prior; 0 for regression heads).
    #[config(default = 0.0)]
    pub bias_init: f64,
    /// Whether the head has its own 3×3 convolution and ReLU; `false` on a shared trunk, where the input
    /// already has `channels_hidden` channels.
    #[config(default = true)]
    pub own_hidden: bool,
    /// How the head's convolutions are computed.
    #[config(default = "ConvAlgorithm::Gemm")]
    pub conv_algorithm: ConvAlgorithm,
}

/// The 3×3 convolution a head (or the shared trunk) starts with.
pub fn hidden_conv(channels_in: usize, channels_hidden: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([channels_in, channels_hidden], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl HeadConfig {
    /// Builds the head.
    pub fn init(&self, device: &Device) -> Head {
        Head {
            hidden: self
                .own_hidden
                .then(|| hidden_conv(self.channels_in, self.channels_hidden, device)),
            activation: Relu::new(),
            conv_algorithm: self.conv_algorithm,
            output: {
                let mut conv = Conv2dConfig::new([self.channels_hidden, self.channels_out], [1, 1])
                    .with_initializer(Initializer::Normal { mean: 0.0, std: 0.01 })
                    .init(device);
                conv.bias = Some(
                    Initializer::Constant {
                        value: self.bias_init,
                    }
                    .init([self.channels_out], device),
                );
                conv
            },
        }
    }
}

/// A prediction head.
#[derive(Module, Debug)]
pub struct Head {
    pub(crate) hidden: Option<Conv2d>,
    activation: Relu,
    pub(crate) output: Conv2d,
    #[module(skip)]
    conv_algorithm: ConvAlgorithm,
}

impl Head {
    /// # Shapes
    /// - input `[batch, channels_in, h, w]` (`[batch, channels_hidden, h, w]`, after ReLU, on a shared trunk)
    /// - output `[batch, channels_out, h, w]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = match &self.hidden {
            Some(hidden) => self
                .activation
                .forward(forward_conv(hidden, x, self.conv_algorithm)), // [batch, channels_hidden, h, w]
            None => x,
        };
        forward_conv(&self.output, x, self.conv_algorithm) // [batch, channels_out, h, w]
    }
}

/// Runs heads that each have their own 3×3 convolution ([`HeadConfig::own_hidden`]) on the same input, with
/// those convolutions stacked into one ([`crate::HeadBatching::Stacked`]): their weights and biases are
/// concatenated along the output channels, the stacked output is split back into the heads' hidden maps, and
/// each head's ReLU and 1×1 convolution follow. The same values as each head's [`Head::forward`] (to
/// rounding), and the same gradients for every weight.
///
/// # Shapes
/// - input `[batch, channels_in, h, w]`
/// - output `i`: `[batch, heads[i]'s channels_out, h, w]`
///
/// # Panics
/// If a head has no 3×3 convolution of its own or the heads' hidden widths differ.
pub fn forward_stacked<const N: usize>(heads: [&Head; N], x: Tensor<4>) -> [Tensor<4>; N] {
    let hidden: Vec<&Conv2d> = heads
        .iter()
        .map(|h| {
            h.hidden
                .as_ref()
                .unwrap_or_else(|| panic!("forward_stacked: a head without its own 3×3 convolution"))
        })
        .collect();
    // burn initialises a parameter when it is first read, from the device's random stream: read every head's
    // parameters in the order the per-head path does (3×3 weight, bias, 1×1 weight, bias, head by head), so
    // that a seed gives the same initial weights either way.
    for (h, c) in heads.iter().zip(&hidden) {
        for conv in [*c, &h.output] {
            let _ = conv.weight.val();
            let _ = conv.bias.as_ref().map(|b| b.val());
        }
    }
    let widths: Vec<usize> = hidden.iter().map(|c| c.weight.dims()[0]).collect();
    assert!(
        widths.iter().all(|&w| w == widths[0]),
        "forward_stacked: hidden widths {widths:?} differ"
    );
    let weight = Tensor::cat(hidden.iter().map(|c| c.weight.val()).collect(), 0); // [N·hidden, c_in, 3, 3]
    let bias = hidden
        .iter()
        .map(|c| c.bias.as_ref().map(|b| b.val()))
        .collect::<Option<Vec<_>>>()
        .map(|b| Tensor::cat(b, 0)); // [N·hidden]
    let algorithm = heads[0].conv_algorithm;
    let stacked = Relu::new().forward(conv2d_by(algorithm, x, weight, bias, 1, 1)); // [batch, N·hidden, h, w]
    let mut parts = stacked.chunk(N, 1).into_iter(); // N × [batch, hidden, h, w]
    heads.map(|h| {
        let part = parts
            .next()
            .unwrap_or_else(|| unreachable!("chunk gives N parts of equal widths"));
        forward_conv(&h.output, part, h.conv_algorithm) // [batch, channels_out, h, w]
    })
}

/// The raw outputs of every head, at stride 4 (`h = H / 4`, `w = W / 4`).
#[derive(Debug, Clone)]
pub struct DetectorOutput {
    /// `[batch, classes, h, w]` heatmap logits.
    pub heatmap: Tensor<4>,
    /// `[batch, 4, h, w]` side distances (stride units).
    pub box2d: Tensor<4>,
    /// `[batch, 2, h, w]` offset to the projected 3D centre (stride units).
    pub offset: Tensor<4>,
    /// `[batch, 2, h, w]` log-depth ratio and log-scale.
    pub depth: Tensor<4>,
    /// `[batch, 3, h, w]` log size ratios to the class prior.
    pub dimensions: Tensor<4>,
    /// `[batch, 12, h, w]` orientation bin logits and residuals.
    pub orientation: Tensor<4>,
}
