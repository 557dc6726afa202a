//! The ResNet-like backbone: a stride-2 stem and stages of residual basic blocks, each stage halving the
//! resolution. It returns every stage's features so the neck can aggregate them.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d, Relu};
use burn::prelude::*;

use crate::config::BackboneConfig;
use crate::conv::{ConvAlgorithm, forward_conv};

/// A 3×3 (or 1×1) convolution, batch norm and optional ReLU.
#[derive(Config, Debug)]
pub struct ConvBnConfig {
    /// Input channels.
    pub channels_in: usize,
    /// Output channels.
    pub channels_out: usize,
    /// Square kernel size (odd).
    #[config(default = 3)]
    pub kernel: usize,
    /// Stride.
    #[config(default = 1)]
    pub stride: usize,
    /// Whether a ReLU follows the normalisation.
    #[config(default = true)]
    pub relu: bool,
    /// Batch-norm momentum.
    #[config(default = 0.1)]
    pub momentum: f64,
    /// How the convolution is computed.
    #[config(default = "ConvAlgorithm::Gemm")]
    pub conv_algorithm: ConvAlgorithm,
}

impl ConvBnConfig {
    /// Builds the block.
    ///
    /// # Panics
    /// If the kernel size is even (the padding would shift the features).
    pub fn init(&self, device: &Device) -> ConvBn {
        assert!(
            self.kernel % 2 == 1,
            "ConvBnConfig: kernel size must be odd, got {}",
            self.kernel
        );
        let pad = self.kernel / 2;
        ConvBn {
            conv: Conv2dConfig::new([self.channels_in, self.channels_out], [self.kernel, self.kernel])
                .with_stride([self.stride, self.stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(device),
            norm: BatchNormConfig::new(self.channels_out)
                .with_momentum(self.momentum)
                .init(device),
            relu: self.relu,
            activation: Relu::new(),
            fused: false,
            conv_algorithm: self.conv_algorithm,
        }
    }
}

/// Convolution + batch norm (+ ReLU).
#[derive(Module, Debug)]
pub struct ConvBn {
    conv: Conv2d,
    norm: BatchNorm,
    #[module(skip)]
    relu: bool,
    activation: Relu,
    /// Whether the batch norm's inference-time scale and shift are folded into `conv` ([`ConvBn::fused`]),
    /// so that `norm` is skipped.
    #[module(skip)]
    fused: bool,
    #[module(skip)]
    conv_algorithm: ConvAlgorithm,
}

impl ConvBn {
    /// # Shapes
    /// - input `[batch, channels_in, H, W]`
    /// - output `[batch, channels_out, H / stride, W / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = forward_conv(&self.conv, x, self.conv_algorithm); // [batch, channels_out, H/stride, W/stride]
        #[cfg(feature = "flex")]
        if let Some(y) = self.fused_norm_train(&x) {
            return y;
        }
        let x = if self.fused { x } else { self.norm.forward(x) };
        if self.relu { self.activation.forward(x) } else { x }
    }

    /// Batch norm (+ ReLU) in training by the flex kernels of [`crate::fused_norm`] (with
    /// [`ConvAlgorithm::Gemm`] on flex, where burn's batch norm would train: an autodiff device and the
    /// layer's training flag on), the running statistics updated as burn's `BatchNorm` does; `None` elsewhere.
    #[cfg(feature = "flex")]
    fn fused_norm_train(&self, x: &Tensor<4>) -> Option<Tensor<4>> {
        let device = x.device();
        let applies = self.conv_algorithm == ConvAlgorithm::Gemm
            && !self.fused
            && x.dtype() == burn::tensor::DType::F32
            && device.is_autodiff()
            && self.norm.training.is_enabled()
            && crate::flex_conv::is_flex(&device);
        if !applies {
            return None;
        }
        let norm = &self.norm;
        let (y, mean, variance) = crate::flex_conv::fused_batch_norm_train(
            x.clone(),
            norm.gamma.val(),
            norm.beta.val(),
            norm.epsilon,
            self.relu,
        );
        let m = norm.momentum;
        let running_mean = norm
            .running_mean
            .value_sync()
            .to_device(&device)
            .mul_scalar(1.0 - m)
            + mean.detach().mul_scalar(m);
        let running_var = norm
            .running_var
            .value_sync()
            .to_device(&device)
            .mul_scalar(1.0 - m)
            + variance.detach().mul_scalar(m);
        norm.running_mean.update(running_mean.detach());
        norm.running_var.update(running_var.detach());
        Some(y)
    }

    /// The block for inference with the batch norm folded into the convolution: with the running statistics
    /// `s = γ / √(var + ε)`, the weights of output channel `c` become `s_c · w_c` and the bias
    /// `β_c − s_c · mean_c` (plus `s_c ·` any bias the convolution had), which is what batch norm computes in
    /// inference, in one pass instead of two. For inference only: the fused block no longer trains its batch
    /// norm, and its record is not the unfused block's (do not save it as a checkpoint).
    pub fn fused(&self) -> ConvBn {
        if self.fused {
            return self.clone();
        }
        let norm = &self.norm;
        let scale = norm.gamma.val() / norm.running_var.value().add_scalar(norm.epsilon).sqrt(); // [c_out]
        let [c_out, _, _, _] = self.conv.weight.dims();
        let weight = self.conv.weight.val() * scale.clone().reshape([c_out, 1, 1, 1]);
        let shift = norm.beta.val() - norm.running_mean.value() * scale.clone();
        let bias = match &self.conv.bias {
            Some(b) => shift + b.val() * scale,
            None => shift,
        };
        let mut conv = self.conv.clone();
        conv.weight = burn::module::Param::from_tensor(weight);
        conv.bias = Some(burn::module::Param::from_tensor(bias));
        ConvBn {
            conv,
            norm: self.norm.clone(),
            relu: self.relu,
            activation: Relu::new(),
            fused: true,
            conv_algorithm: self.conv_algorithm,
        }
    }
}

/// A residual basic block (two 3×3 convolutions), with a 1×1 projection when the shape changes.
#[derive(Config, Debug)]
pub struct BasicBlockConfig {
    /// Input channels.
    pub channels_in: usize,
    /// Output channels.
    pub channels_out: usize,
    /// Stride of the first convolution (1 or 2).
    #[config(default = 1)]
    pub stride: usize,
    /// Batch-norm momentum.
    #[config(default = 0.1)]
    pub momentum: f64,
    /// How the convolutions are computed.
    #[config(default = "ConvAlgorithm::Gemm")]
    pub conv_algorithm: ConvAlgorithm,
}

impl BasicBlockConfig {
    /// Builds the block.
    pub fn init(&self, device: &Device) -> BasicBlock {
        let conv = |cin, stride, relu| {
            ConvBnConfig::new(cin, self.channels_out)
                .with_stride(stride)
                .with_relu(relu)
                .with_momentum(self.momentum)
                .with_conv_algorithm(self.conv_algorithm)
                .init(device)
        };
        let projection = (self.stride != 1 || self.channels_in != self.channels_out).then(|| {
            ConvBnConfig::new(self.channels_in, self.channels_out)
                .with_kernel(1)
                .with_stride(self.stride)
                .with_relu(false)
                .with_momentum(self.momentum)
                .with_conv_algorithm(self.conv_algorithm)
                .init(device)
        });
        BasicBlock {
            first: conv(self.channels_in, self.stride, true),
            second: conv(self.channels_out, 1, false),
            projection,
            activation: Relu::new(),
        }
    }
}

/// Residual basic block.
#[derive(Module, Debug)]
pub struct BasicBlock {
    first: ConvBn,
    second: ConvBn,
    projection: Option<ConvBn>,
    activation: Relu,
}

impl BasicBlock {
    /// # Shapes
    /// - input `[batch, channels_in, H, W]`
    /// - output `[batch, channels_out, H / stride, W / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let shortcut = match &self.projection {
            Some(p) => p.forward(x.clone()), // [batch, channels_out, H/stride, W/stride]
            None => x.clone(),
        };
        let y = self.second.forward(self.first.forward(x)); // [batch, channels_out, H/stride, W/stride]
        self.activation.forward(y + shortcut)
    }

    /// The block with every batch norm folded into its convolution ([`ConvBn::fused`]); inference only.
    pub fn fused(&self) -> BasicBlock {
        BasicBlock {
            first: self.first.fused(),
            second: self.second.fused(),
            projection: self.projection.as_ref().map(ConvBn::fused),
            activation: Relu::new(),
        }
    }
}

impl BackboneConfig {
    /// Builds the backbone.
    ///
    /// # Panics
    /// If `stage_channels` and `blocks_per_stage` differ in length or are empty (checked by
    /// [`crate::DetectorConfig::validate`]).
    pub fn init(&self, momentum: f64, conv_algorithm: ConvAlgorithm, device: &Device) -> Backbone {
        assert!(
            !self.stage_channels.is_empty() && self.stage_channels.len() == self.blocks_per_stage.len(),
            "BackboneConfig: stage_channels {:?} and blocks_per_stage {:?} must be non-empty and of equal length",
            self.stage_channels,
            self.blocks_per_stage
        );
        let stem = ConvBnConfig::new(3, self.stem_channels)
            .with_stride(2)
            .with_momentum(momentum)
            .with_conv_algorithm(conv_algorithm)
            .init(device);
        let mut stages = Vec::new();
        let mut cin = self.stem_channels;
        for (&cout, &blocks) in self.stage_channels.iter().zip(&self.blocks_per_stage) {
            let mut stage = Vec::new();
            for b in 0..blocks {
                let stride = if b == 0 { 2 } else { 1 };
                stage.push(
                    BasicBlockConfig::new(cin, cout)
                        .with_stride(stride)
                        .with_momentum(momentum)
                        .with_conv_algorithm(conv_algorithm)
                        .init(device),
                );
                cin = cout;
            }
            stages.push(Stage { blocks: stage });
        }
        Backbone { stem, stages }
    }
}

/// One resolution stage: its blocks in order.
#[derive(Module, Debug)]
pub struct Stage {
    blocks: Vec<BasicBlock>,
}

/// The backbone network.
#[derive(Module, Debug)]
pub struct Backbone {
    stem: ConvBn,
    stages: Vec<Stage>,
}

impl Backbone {
    /// The stem's convolution weight and batch-norm γ (tests read their gradients: they pass through every
    /// batch norm's backward).
    #[cfg(test)]
    pub(crate) fn stem_parameters(
        &self,
    ) -> (&burn::module::Param<Tensor<4>>, &burn::module::Param<Tensor<1>>) {
        (&self.stem.conv.weight, &self.stem.norm.gamma)
    }

    /// The backbone with every batch norm folded into its convolution ([`ConvBn::fused`]); inference only.
    pub fn fused(&self) -> Backbone {
        Backbone {
            stem: self.stem.fused(),
            stages: self
                .stages
                .iter()
                .map(|s| Stage {
                    blocks: s.blocks.iter().map(BasicBlock::fused).collect(),
                })
                .collect(),
        }
    }

    /// Features of every stage, shallowest first.
    ///
    /// # Shapes
    /// - input `[batch, 3, H, W]`
    /// - output `i`: `[batch, stage_channels[i], H / 2^(i+2), W / 2^(i+2)]`
    pub fn forward(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        let mut x = self.stem.forward(images); // [batch, stem_channels, H/2, W/2]
        let mut features = Vec::with_capacity(self.stages.len());
        for stage in &self.stages {
            for block in &stage.blocks {
                x = block.forward(x); // [batch, c_i, H/2^(i+2), W/2^(i+2)] after the first block
            }
            features.push(x.clone());
        }
        features
    }
}
