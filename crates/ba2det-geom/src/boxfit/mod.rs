//! 3D boxes from object point clusters: the bird's-eye-view rectangle (minimum-area or L-shape search) gives the
//! footprint and the yaw modulo π, the ground plane and the top points give the height, class priors clamp the
//! size and complete the unseen sides, and a view-span criterion says whether the extent was observed.
//!
//! ```text
//!   level frame (ground normal = −y), top view:      cameras ●──●──●──●──▶ travel
//!                                                             ╲   │   ╱   bearings span the view angle
//!        seen faces stay in place ─▶  ┌──────────┐ ◀─ unseen side grows to the prior's mean when incomplete
//!                                     └──────────┘
//! ```
//!
//! Split into the rectangle search ([`rectangle`]), the box fit ([`fit`]), its settings ([`config`]), the class
//! priors as configured and their estimate from complete fits ([`prior`]) and the agreement of a 3D box with the
//! object's 2D boxes ([`agreement`]).

pub mod agreement;
pub mod config;
pub mod fit;
pub mod prior;
pub mod rectangle;

pub(crate) use agreement::silhouette_box;
pub use agreement::{AgreementConfig, BoxAgreement, RefineConfig, box_agreement, refine_to_boxes};
pub use config::{BoxFitConfig, ClassPrior, ClassPriors, CompletenessConfig, RectangleCriterion};
pub use fit::{FittedBox, fit_box, fit_objects, refine_with_prior};
pub use prior::{ESTIMATE, PriorEstimateConfig, PriorSetting, estimate_prior};
pub use rectangle::{BevRectangle, fit_rectangle};
