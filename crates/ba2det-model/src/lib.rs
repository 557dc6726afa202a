//! # ba2det-model
//!
//! The CenterNet-style monocular 3D detector of ba2det in burn 0.22: its network, target encoding with
//! 2D-guided label assignment, losses (with the orientation-flip loss for headings known modulo π), decoding
//! to camera-frame 3D boxes, and SafeTensors checkpoints.
//!
//! ```text
//! image [B,3,H,W] ─ backbone (stride 2^(i+2) stages) ─ neck (top-down to stride 4) ─┬ heatmap   [B,C,H/4,W/4]
//!                                                                                 ├ box2d     [B,4,…]
//!                                                                                 ├ offset    [B,2,…]
//!                                                                                 ├ depth+σ   [B,2,…]
//!                                                                                 ├ dims      [B,3,…]
//!                                                                                 └ orient.   [B,12,…]
//! ```
//! Conventions: KITTI camera frame (x right, y down, z forward); the orientation head predicts the
//! observation angle α, turned into the yaw `ry` with the ray angle at decoding. Geometry is f64
//! (`ba2det-geom`); tensors are f32 and only [`targets`] and [`mod@decode`] cross between them. No backend
//! generic: the caller picks the `Device`. The default `flex` feature adds our CPU kernels for burn's flex
//! backend ([`gemm_conv`], [`fused_norm`], wired in as a backend extension), which the default
//! [`ConvAlgorithm::Gemm`] uses on a flex device; other devices run burn's own kernels.

#![deny(missing_docs)]

pub mod backbone;
pub mod checkpoint;
pub mod config;
pub mod conv;
pub mod decode;
pub mod detector;
mod error;
#[cfg(feature = "flex")]
pub mod flex_conv;
pub mod fused_norm;
pub mod gba_learner;
pub mod gemm_conv;
pub mod head;
pub mod input;
pub mod loss;
pub mod neck;
pub mod targets;

pub use checkpoint::{load_checkpoint, load_checkpoint_config, save_checkpoint};
pub use config::{BackboneConfig, ClassSpec, DetectorConfig, HeadBatching, LossWeights, OUTPUT_STRIDE};
pub use conv::ConvAlgorithm;
pub use decode::{DecodeConfig, Detection, decode};
pub use detector::Detector;
pub use error::ModelError;
pub use gba_learner::{
    GbaBatch, GbaEvidence, GbaLearner, GbaLearnerConfig, GbaLoss, GbaOutput, GbaPrediction, GbaTarget,
    GbaTargets, load_gba_checkpoint, save_gba_checkpoint,
};
pub use head::DetectorOutput;
pub use loss::{DetectionLoss, DetectionTargets, LOSS_NAMES};
pub use targets::{Assignment, Heading, ImageTargets, ObjectLabel, encode_targets};

#[cfg(test)]
mod overfit_tests;
