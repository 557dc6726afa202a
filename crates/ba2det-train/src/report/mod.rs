//! The figures of the demo report: detectors scored on held-out sequences, label sets scored against the
//! hidden ground truth of the training sequences, the overlay picture, and the markdown report itself.
//!
//! Detectors are scored exactly as per-epoch validation does (the same resizing and decoding, cars within the
//! configured distance, Waymo-style 3D AP@0.5 and LET-AP/APL/APH@0.5). Label sets are scored with
//! [`ba2det_eval::pseudo_label_quality`] at BEV IoU 0.5 ([`ba2det_eval::labels`], re-exported here).
//!
//! Split into the detector figures ([`metrics`]), the overlay picture ([`picture`]) and the report with its
//! markdown ([`tables`]).

pub mod metrics;
pub mod picture;
pub mod tables;

pub use ba2det_eval::labels::{
    LabelQuality, LabelScoring, label_quality, label_set_quality, read_ground_truth,
};
pub use metrics::{DetectorMetrics, HeldOutEvaluation, detector_metrics, evaluate_detector};
pub use picture::{OVERLAY_MIN_SCORE, OVERLAY_MIN_WIDTH, overlay_picture};
pub use tables::{DemoReport, DetectorRow, LabelRow, StepTiming};

/// The BEV / LET IoU threshold of every figure in the report.
pub const REPORT_IOU: f64 = ba2det_eval::labels::LABEL_BEV_IOU;
/// Below this LET-AP of the fully supervised detector the report says its comparisons are noise.
pub const NOISE_LET_AP: f64 = 0.05;

#[cfg(test)]
mod tests;
