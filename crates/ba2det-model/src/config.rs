//! The detector's configuration: network sizes, classes with their size priors, and loss weights.
//!
//! A [`DetectorConfig`] is saved beside every checkpoint (`model.json`), so a checkpoint folder alone is enough
//! to rebuild the network and decode its outputs.

use serde::{Deserialize, Serialize};

use crate::ModelError;
use crate::conv::ConvAlgorithm;

/// How the separate heads' 3×3 convolutions are computed; the network, its weights and its outputs are the
/// same either way (to rounding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadBatching {
    /// Their weights stacked into one convolution to `6 · head_channels` channels, whose output is split
    /// back into the heads: the input is unpacked once instead of six times, and the matrix multiplies are
    /// six times wider.
    #[default]
    Stacked,
    /// Each head runs its own convolution (the path before stacking).
    PerHead,
}

/// One detected class and its mean 3D size, the prior the dimension head predicts a log-residual to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassSpec {
    /// Class name as KITTI writes it (`Car`, `Pedestrian`, …).
    pub name: String,
    /// Mean (height, width, length) in metres.
    pub prior_hwl: [f64; 3],
}

impl ClassSpec {
    /// KITTI's Car with its mean size over the KITTI tracking training labels (1.53, 1.63, 3.88 m).
    pub fn car() -> Self {
        Self {
            name: "Car".into(),
            prior_hwl: [1.53, 1.63, 3.88],
        }
    }
}

/// The ResNet-like backbone: a stride-2 stem, then stages that each halve the resolution.
///
/// With `n` stages the deepest features are at stride `2^(n+1)`; the neck brings them back to stride 4.
///
/// `Default`: 16-channel stem, stages of 32/64/128 channels with one block each (~0.3 M parameters), sized so
/// that the CPU benchmark trains on 2 cores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackboneConfig {
    /// Channels of the stride-2 stem convolution.
    pub stem_channels: usize,
    /// Output channels of each stage (stage `i` has stride `2^(i+2)`).
    pub stage_channels: Vec<usize>,
    /// Residual basic blocks in each stage (same length as `stage_channels`).
    pub blocks_per_stage: Vec<usize>,
}

impl Default for BackboneConfig {
    fn default() -> Self {
        Self {
            stem_channels: 16,
            stage_channels: vec![32, 64, 128],
            blocks_per_stage: vec![1, 1, 1],
        }
    }
}

impl BackboneConfig {
    /// The stride of the deepest stage.
    pub fn total_stride(&self) -> usize {
        1 << (self.stage_channels.len() + 1)
    }
}

/// Weights of the loss terms in [`crate::DetectionLoss::total`].
///
/// `Default`: MonoFlex-like weights, with the 2D side distances (in stride units, so numerically large) and
/// depth (metres) scaled down so every term starts within a factor of a few of the heatmap loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossWeights {
    /// Focal loss on the class heatmap.
    pub heatmap: f64,
    /// L1 on the 2D box side distances (in output-stride units).
    pub box2d: f64,
    /// L1 on the sub-cell offset to the projected 3D centre.
    pub offset: f64,
    /// Laplacian (uncertainty-weighted L1) loss on depth, metres.
    pub depth: f64,
    /// L1 on the log-ratio of dimensions to the class prior.
    pub dimensions: f64,
    /// Multi-bin orientation loss (bin cross-entropy + residual L1 on sin/cos).
    pub orientation: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            heatmap: 1.0,
            box2d: 0.2,
            offset: 1.0,
            depth: 0.5,
            dimensions: 1.0,
            orientation: 1.0,
        }
    }
}

/// Configuration of the whole detector: input size, classes, backbone, neck, heads and losses.
///
/// Defaults are the CPU benchmark size (384×128 input, a 3-stage backbone of ~0.4 M parameters) that trains
/// on 2 cores; [`DetectorConfig::dla34_sized`] is the GPU size. Missing TOML/JSON fields take these defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Network input width in pixels (images are resized to it); a multiple of the backbone's total stride.
    pub input_width: usize,
    /// Network input height in pixels; a multiple of the backbone's total stride.
    pub input_height: usize,
    /// Detected classes, one heatmap channel each.
    pub classes: Vec<ClassSpec>,
    /// Backbone sizes.
    pub backbone: BackboneConfig,
    /// Channels of the stride-4 aggregated feature map.
    pub neck_channels: usize,
    /// Hidden channels of each head (of the shared trunk with [`Self::shared_head`]).
    pub head_channels: usize,
    /// One 3×3 convolution (+ ReLU) shared by every head, each head then a 1×1 convolution, instead of a 3×3
    /// convolution per head. Off by default (and for every config or checkpoint without the field): on the
    /// CPU benchmark detector it cuts the forward FLOPs from 1.29 to 0.70 G per image and ran 1.2–1.6× the
    /// training step's and 1.4–1.8× the inference images/s (`ba2det-train`'s `throughput` example,
    /// 2026-12-17, a loaded machine), but it learned less per step: trained side by side on 14 synthetic
    /// sequences (every 4th frame, batch 8), validation LET-AP@0.5 on 0008–0009 was 0.006 against 0.070 for
    /// separate heads after 132 steps and 0.144 against 0.231 after 264.
    pub shared_head: bool,
    /// How the separate heads' 3×3 convolutions are computed (no effect with [`Self::shared_head`]).
    pub head_batching: HeadBatching,
    /// How every convolution of the backbone, neck and heads is computed ([`ConvAlgorithm`]); the same
    /// values either way (to rounding).
    pub conv_algorithm: ConvAlgorithm,
    /// Give the heads each output cell's viewing ray (`(u − cx) / fx`, `(v − cy) / fy` of the cell centre, from
    /// the image's intrinsics) as two extra input channels. The observation angle α the orientation head
    /// predicts is `ry − azimuth`; without the ray a translation-invariant network must read the azimuth from
    /// the car's appearance alone, and on the CPU benchmark it did not learn to: α stayed at its bin centres,
    /// with a yaw error that grew with the azimuth.
    pub ray_input: bool,
    /// Give truncated objects — a 3D label whose projected 3D centre lies outside the image — every 3D target,
    /// assigned at their 2D box centre with the offset reaching out of the image
    /// ([`crate::targets::Assignment::Truncated3d`]). Off: they train the heatmap and 2D box only, and the
    /// detector cannot place the nearby cars cut by the image border.
    pub truncated_3d: bool,
    /// Reference depth in metres: the depth head predicts `ln(depth / depth_reference)`.
    pub depth_reference: f64,
    /// Most objects per image taken into the regression targets (the rest only paint the heatmap).
    pub max_objects: usize,
    /// Momentum of the batch-norm running statistics.
    pub batch_norm_momentum: f64,
    /// Overlap of the orientation bins, radians. `0`: four disjoint bins (quarters of the circle) with a
    /// softmax over the bins and the residual trained for the bin containing α only. `> 0` (MonoFlex uses
    /// π/6): each bin covers its quarter widened by this margin on both sides, is classified on its own
    /// (sigmoid), and its residual is trained for every α in its range — so an α near a bin boundary decodes
    /// right from either neighbour. At most π/4.
    pub orientation_bin_margin: f64,
    /// Loss weights.
    pub loss_weights: LossWeights,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            input_width: 384,
            input_height: 128,
            classes: vec![ClassSpec::car()],
            backbone: BackboneConfig::default(),
            neck_channels: 64,
            head_channels: 64,
            shared_head: false,
            head_batching: HeadBatching::default(),
            conv_algorithm: ConvAlgorithm::default(),
            ray_input: true,
            truncated_3d: true,
            depth_reference: 20.0,
            max_objects: 64,
            batch_norm_momentum: 0.1,
            orientation_bin_margin: 0.0,
            loss_weights: LossWeights::default(),
        }
    }
}

/// The output stride of every head.
pub const OUTPUT_STRIDE: usize = 4;

impl DetectorConfig {
    /// A GPU-sized configuration: a 4-stage ResNet-style backbone of about DLA-34's size (64–512 channels,
    /// [2, 3, 4, 2] blocks, ~19 M parameters) at the KITTI input size 1280×384.
    pub fn dla34_sized() -> Self {
        Self {
            input_width: 1280,
            input_height: 384,
            backbone: BackboneConfig {
                stem_channels: 32,
                stage_channels: vec![64, 128, 256, 512],
                blocks_per_stage: vec![2, 3, 4, 2],
            },
            neck_channels: 128,
            head_channels: 128,
            ..Self::default()
        }
    }

    /// Output (heatmap) width.
    pub fn output_width(&self) -> usize {
        self.input_width / OUTPUT_STRIDE
    }

    /// Output (heatmap) height.
    pub fn output_height(&self) -> usize {
        self.input_height / OUTPUT_STRIDE
    }

    /// Number of classes (heatmap channels).
    pub fn num_classes(&self) -> usize {
        self.classes.len()
    }

    /// Index of the class named `name`, if detected.
    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c.name == name)
    }

    /// Floating-point operations of one image's forward pass through the network's convolutions, counted from
    /// the layer shapes as `2 · output elements · input channels · kernel area` per convolution (a multiply
    /// and an add per weight use; biases, batch norm, ReLU, upsampling and the loss are not counted). This is
    /// the count `../shared/tools/torch_peer.py` takes with its forward hooks, so both throughputs convert to
    /// GFLOP/s the same way. Training costs about three times this (the backward pass computes the gradients
    /// of both the inputs and the weights).
    pub fn forward_flops(&self) -> u64 {
        let conv =
            |cin: usize, cout: usize, k: usize, h: usize, w: usize| (2 * h * w * cout * cin * k * k) as u64;
        let (h, w) = (self.input_height, self.input_width);
        let b = &self.backbone;
        let mut flops = conv(3, b.stem_channels, 3, h / 2, w / 2);
        let mut cin = b.stem_channels;
        let mut stage_sizes = Vec::new();
        for (i, (&cout, &blocks)) in b.stage_channels.iter().zip(&b.blocks_per_stage).enumerate() {
            let (sh, sw) = (h >> (i + 2), w >> (i + 2));
            for block in 0..blocks {
                flops += conv(cin, cout, 3, sh, sw) + conv(cout, cout, 3, sh, sw);
                if block == 0 {
                    // The first block halves the resolution, so it always has a projection shortcut.
                    flops += conv(cin, cout, 1, sh, sw);
                }
                cin = cout;
            }
            stage_sizes.push((cout, sh, sw));
        }
        for (i, &(c, sh, sw)) in stage_sizes.iter().enumerate() {
            flops += conv(c, self.neck_channels, 1, sh, sw);
            if i + 1 < stage_sizes.len() {
                flops += conv(self.neck_channels, self.neck_channels, 3, sh, sw);
            }
        }
        let (oh, ow) = (self.output_height(), self.output_width());
        let head_in = self.neck_channels
            + if self.ray_input {
                crate::input::RAY_CHANNELS
            } else {
                0
            };
        let outputs = crate::head::head_output_channels(self.num_classes());
        let hidden = conv(head_in, self.head_channels, 3, oh, ow);
        flops += if self.shared_head {
            hidden
        } else {
            hidden * outputs.len() as u64
        };
        flops += outputs
            .iter()
            .map(|&c| conv(self.head_channels, c, 1, oh, ow))
            .sum::<u64>();
        flops
    }

    /// Checks the contracts `init` relies on.
    ///
    /// # Errors
    /// [`ModelError::Config`] naming the field and value when a size is zero, the input is not a multiple of the
    /// backbone stride, stage lists differ in length, or a prior is not positive.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &'static str, value: String| Err(ModelError::Config { field, value });
        let b = &self.backbone;
        if b.stage_channels.is_empty() || b.stage_channels.len() != b.blocks_per_stage.len() {
            return bad(
                "backbone.stage_channels/blocks_per_stage",
                format!("{:?} / {:?}", b.stage_channels, b.blocks_per_stage),
            );
        }
        if b.stem_channels == 0 || b.stage_channels.contains(&0) || b.blocks_per_stage.contains(&0) {
            return bad("backbone", format!("{b:?} has a zero size"));
        }
        let stride = b.total_stride();
        if self.input_width == 0
            || self.input_height == 0
            || !self.input_width.is_multiple_of(stride)
            || !self.input_height.is_multiple_of(stride)
        {
            return bad(
                "input_width/input_height",
                format!(
                    "{}x{} is not a positive multiple of the backbone stride {stride}",
                    self.input_width, self.input_height
                ),
            );
        }
        if self.classes.is_empty() {
            return bad("classes", "[]".into());
        }
        for c in &self.classes {
            if c.prior_hwl.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return bad("classes.prior_hwl", format!("{}: {:?}", c.name, c.prior_hwl));
            }
        }
        if self.neck_channels == 0 || self.head_channels == 0 || self.max_objects == 0 {
            return bad(
                "neck_channels/head_channels/max_objects",
                format!(
                    "{}/{}/{}",
                    self.neck_channels, self.head_channels, self.max_objects
                ),
            );
        }
        if !(self.depth_reference.is_finite() && self.depth_reference > 0.0) {
            return bad("depth_reference", format!("{}", self.depth_reference));
        }
        if !(0.0..=std::f64::consts::FRAC_PI_4).contains(&self.orientation_bin_margin) {
            return bad(
                "orientation_bin_margin",
                format!("{} (must lie in [0, π/4])", self.orientation_bin_margin),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_and_gpu_configs_are_valid() {
        DetectorConfig::default().validate().unwrap();
        DetectorConfig::dla34_sized().validate().unwrap();
    }

    #[test]
    fn input_not_a_multiple_of_the_stride_is_rejected_with_the_sizes() {
        let err = DetectorConfig {
            input_width: 390,
            ..DetectorConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("390x128"), "{err}");
    }

    #[test]
    fn an_orientation_bin_margin_outside_zero_to_a_quarter_pi_is_rejected() {
        for margin in [-0.1, 0.8, f64::NAN] {
            let err = DetectorConfig {
                orientation_bin_margin: margin,
                ..DetectorConfig::default()
            }
            .validate()
            .unwrap_err();
            assert!(
                err.to_string().contains("orientation_bin_margin"),
                "{margin}: {err}"
            );
        }
        DetectorConfig {
            orientation_bin_margin: std::f64::consts::PI / 6.0,
            ..DetectorConfig::default()
        }
        .validate()
        .unwrap();
    }

    #[test]
    fn a_partial_toml_takes_the_defaults() {
        let c: DetectorConfig = toml::from_str("input_width = 512\n[backbone]\nstem_channels = 8\n").unwrap();
        assert_eq!(c.input_width, 512);
        assert_eq!(c.backbone.stem_channels, 8);
        assert_eq!(
            c.backbone.stage_channels,
            BackboneConfig::default().stage_channels
        );
        assert_eq!(c.neck_channels, DetectorConfig::default().neck_channels);
    }

    #[test]
    fn forward_flops_count_every_convolution_from_the_layer_shapes() {
        // The CPU benchmark detector (configs/detector_cpu_synth.toml): 1,285,423,104 FLOPs, the count
        // ../shared/tools/torch_peer.py's hooks take of the same layer shapes (1.29 GFLOP).
        let benchmark = DetectorConfig {
            head_channels: 32,
            ..DetectorConfig::default()
        };
        assert_eq!(benchmark.forward_flops(), 1_285_423_104);
        // By hand: a 1-stage backbone at 32×16 (stem 3→4 at 16×8, block 4→8 at 8×4 with its projection),
        // the neck's lateral 8→8 at 8×4 (no smoothing with one stage), one class, no ray input, 8 hidden
        // head channels on 8×4 cells.
        let tiny = DetectorConfig {
            input_width: 32,
            input_height: 16,
            backbone: BackboneConfig {
                stem_channels: 4,
                stage_channels: vec![8],
                blocks_per_stage: vec![1],
            },
            neck_channels: 8,
            head_channels: 8,
            ray_input: false,
            ..DetectorConfig::default()
        };
        let cells = 8 * 4;
        let stem = 2 * 16 * 8 * 4 * 3 * 9;
        let block = 2 * cells * (8 * 4 * 9 + 8 * 8 * 9 + 8 * 4);
        let lateral = 2 * cells * 8 * 8;
        let outputs = 1 + 4 + 2 + 2 + 3 + 12;
        let heads = 6 * 2 * cells * 8 * 8 * 9 + 2 * cells * 8 * outputs;
        assert_eq!(tiny.forward_flops(), (stem + block + lateral + heads) as u64);
        let shared = DetectorConfig {
            shared_head: true,
            ..tiny.clone()
        };
        assert_eq!(
            tiny.forward_flops() - shared.forward_flops(),
            5 * 2 * cells as u64 * 8 * 8 * 9
        );
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = DetectorConfig::dla34_sized();
        let json = serde_json::to_string(&c).unwrap();
        let back: DetectorConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
    }
}
