//! # ba2det-eval
//!
//! The metrics every quality figure of ba2det is read from:
//!
//! - [`kitti`]: KITTI object AP for 2D boxes, BEV and 3D, and AOS, with R40 and R11 interpolation and the
//!   Easy/Moderate/Hard filters, computed as the official devkit does.
//! - [`waymo`]: Waymo-style 3D AP and APH (Hungarian matching per score cutoff) and the camera-only
//!   LET-AP / LET-APL / LET-APH, with depth-bin and moving/static breakdowns.
//! - [`pseudo`]: quality of pseudo labels on training videos (recall at BEV IoU thresholds, centre, depth,
//!   size and yaw errors).
//! - [`load`]: reading KITTI tracking / object label folders and checking that predictions and ground truth
//!   describe the same frames.
//! - [`report`]: [`EvalConfig`], [`evaluate`] and the printable [`EvalReport`].
//!
//! Inputs are objects grouped by [`FrameKey`] (sequence, frame) in the KITTI camera frame (x right, y down,
//! z forward). All figures are fractions in `[0, 1]`; tables print percentages.
//!
//! ```
//! use ba2det_data::kitti::{KittiObject, ObjectClass};
//! use ba2det_eval::{EvalConfig, FrameKey, Frames, GtObject, evaluate};
//! use ba2det_geom::{Box2d, Box3d, Dimensions};
//! use nalgebra::Point3;
//!
//! let car = Box3d::new(Point3::new(2.0, 1.6, 20.0), Dimensions::new(1.5, 1.6, 3.9), 0.3);
//! let object = KittiObject::new_3d(ObjectClass::Car, Box2d::new(600.0, 160.0, 700.0, 220.0), &car);
//! let mut gt: Frames<GtObject> = Frames::new();
//! let mut pred: Frames<KittiObject> = Frames::new();
//! for frame in 0..50 {
//!     gt.insert(FrameKey::new("0000", frame), vec![GtObject::new(object.clone())]);
//!     pred.insert(FrameKey::new("0000", frame), vec![object.clone()]);
//! }
//! let report = evaluate(&gt, &pred, &EvalConfig::default().for_class(ObjectClass::Car));
//! assert!(report.kitti.results.iter().all(|r| (r.ap_r40 - 1.0).abs() < 1e-12));
//! assert!(report.waymo.results.iter().all(|r| (r.ap - 1.0).abs() < 1e-9));
//! ```

#![deny(missing_docs)]

mod error;
pub mod frames;
pub mod kitti;
pub mod labels;
pub mod load;
pub mod matching;
pub mod pseudo;
pub mod report;
pub mod waymo;

pub use error::EvalError;
pub use frames::{DistanceMeasure, FrameKey, Frames, GtObject};
pub use kitti::{Difficulty, KittiConfig, KittiMetric, KittiReport, KittiResult, evaluate_kitti};
pub use load::{LabelSet, Layout, check_alignment, load_labels};
pub use pseudo::{MotionFilter, PseudoLabelConfig, PseudoLabelReport, pseudo_label_quality};
pub use report::{EvalConfig, EvalReport, EvalSummary, evaluate};
pub use waymo::{Breakdown, LetConfig, WaymoConfig, WaymoMatch, WaymoReport, WaymoResult, evaluate_waymo};
