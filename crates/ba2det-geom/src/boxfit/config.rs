//! Settings of box fitting: the rectangle search, class priors and the completeness criterion.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::agreement::{AgreementConfig, RefineConfig};
use super::prior::{PriorEstimateConfig, PriorSetting};
use crate::Dimensions;

/// How the bird's-eye-view rectangle is chosen among the orientations searched.
///
/// In TOML: `"min_area"` or `"closeness"` (snake_case; the earlier `"MinArea"` / `"Closeness"` are still read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RectangleCriterion {
    /// The rectangle of least area around the points: right when the whole outline is seen.
    #[serde(alias = "MinArea")]
    MinArea,
    /// L-shape search: the orientation whose rectangle edges the points hug most closely (the closeness criterion
    /// of Zhang et al., "Efficient L-shape fitting for vehicle detection using laser scanners", 2017); right also
    /// when only two faces (or one) of a car are seen.
    #[serde(alias = "Closeness")]
    Closeness,
}

/// The plausible sizes of one class, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassPrior {
    /// Typical size, used to complete the unseen side of an incomplete cluster.
    pub mean: Dimensions,
    /// Smallest plausible size.
    pub min: Dimensions,
    /// Largest plausible size.
    pub max: Dimensions,
}

/// Size priors by class name (the label files' `type` string: KITTI's classes or any other), each given or to be
/// estimated ([`PriorSetting`]).
pub type ClassPriors = BTreeMap<String, PriorSetting>;

/// When a cluster counts as complete: its extent observed rather than guessed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompletenessConfig {
    /// Minimum span of the bearings from the object to the cameras that saw it, degrees.
    pub min_view_span_deg: f64,
    /// Minimum number of points.
    pub min_points: usize,
    /// Both observed bird's-eye-view extents must reach this fraction of the class prior's minimum size.
    pub min_extent_fraction: f64,
    /// The (refined) box must agree with the object's 2D boxes at least this well: trimmed mean 2D IoU of its
    /// projections ([`super::agreement`]); 0 switches the check off.
    pub min_agreement: f64,
}

impl CompletenessConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`crate::GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), crate::GeometryError> {
        let checks = [
            (
                "completeness min_view_span_deg (in [0, 180])",
                self.min_view_span_deg,
                (0.0..=180.0).contains(&self.min_view_span_deg),
            ),
            (
                "completeness min_extent_fraction (≥ 0)",
                self.min_extent_fraction,
                self.min_extent_fraction >= 0.0,
            ),
            (
                "completeness min_agreement (in [0, 1])",
                self.min_agreement,
                (0.0..=1.0).contains(&self.min_agreement),
            ),
        ];
        super::agreement::first_invalid(&checks)
    }
}

impl Default for CompletenessConfig {
    /// 30° of viewing directions, ≥ 30 points, both sides ≥ 80 % of the prior minimum, and agreement ≥ 0.6 with
    /// the 2D boxes. The agreement gate rejects complete fits that pass everything else but sit metres off
    /// (drifted points trailing behind the car agree clearly less with their 2D boxes than good fits do); looser
    /// span/point/extent limits admitted wrong boxes on seeds they were not chosen on. Chosen with
    /// ba2det-pipeline's `examples/pseudo_synth` (rendered 40-frame videos, static cars ≤ 50 m); the
    /// measurements are in the README ("How the defaults were chosen").
    fn default() -> Self {
        Self {
            min_view_span_deg: 30.0,
            min_points: 30,
            min_extent_fraction: 0.8,
            min_agreement: 0.6,
        }
    }
}

/// Settings of [`super::fit_box`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxFitConfig {
    /// Rectangle criterion.
    pub criterion: RectangleCriterion,
    /// Step of the orientation search, degrees.
    pub angle_step_deg: f64,
    /// Fraction of points ignored at each end of an extent (robustness to stray points).
    pub extent_quantile: f64,
    /// Distances below this count as this in the closeness criterion, metres (about the point noise).
    pub closeness_floor: f64,
    /// The box top is at this quantile of the points' heights from the top, fraction.
    pub top_quantile: f64,
    /// Size priors per class name, any name: sizes, or `"estimate"` for a prior estimated from the class's
    /// complete fits ([`super::prior`]; the `gba` stage estimates it before box fitting). Classes not listed, and
    /// estimated ones not estimated yet, get no 3D box.
    pub priors: ClassPriors,
    /// How `"estimate"` priors are estimated.
    pub prior_estimate: PriorEstimateConfig,
    /// Completeness criterion.
    pub completeness: CompletenessConfig,
    /// How a 3D box is compared with the object's 2D boxes.
    pub agreement: AgreementConfig,
    /// Moving the side faces to where the 2D boxes put them.
    pub refine: RefineConfig,
}

impl BoxFitConfig {
    /// The sizes of `class`'s prior: `None` when the class has none, or one still to be estimated.
    pub fn prior(&self, class: &str) -> Option<&ClassPrior> {
        self.priors.get(class).and_then(PriorSetting::sizes)
    }

    /// The classes whose prior is to be estimated, in name order.
    pub fn estimated_classes(&self) -> Vec<&str> {
        self.priors
            .iter()
            .filter(|(_, p)| **p == PriorSetting::Estimate)
            .map(|(c, _)| c.as_str())
            .collect()
    }
}

impl Default for BoxFitConfig {
    /// Closeness criterion on a 1° grid, 2 % trimmed extents, 0.1 m floor (SfM noise σ ≈ 5–10 cm), box top at the
    /// 3 % height quantile; priors from the KITTI training-label statistics (mean size per class, min / max about
    /// the 1st / 99th percentiles).
    fn default() -> Self {
        let prior = |mean: [f64; 3], min: [f64; 3], max: [f64; 3]| ClassPrior {
            mean: Dimensions::new(mean[0], mean[1], mean[2]),
            min: Dimensions::new(min[0], min[1], min[2]),
            max: Dimensions::new(max[0], max[1], max[2]),
        };
        let priors = [
            ("Car", prior([1.53, 1.63, 3.88], [1.3, 1.4, 3.2], [2.0, 2.0, 5.2])),
            ("Van", prior([2.21, 1.90, 5.08], [1.7, 1.6, 4.0], [2.8, 2.3, 6.2])),
            (
                "Truck",
                prior([3.25, 2.59, 10.1], [2.4, 2.0, 5.0], [4.2, 3.0, 17.0]),
            ),
            (
                "Pedestrian",
                prior([1.76, 0.66, 0.84], [1.3, 0.4, 0.3], [2.0, 1.0, 1.2]),
            ),
            (
                "Cyclist",
                prior([1.74, 0.60, 1.76], [1.3, 0.4, 1.2], [2.0, 1.0, 2.2]),
            ),
        ]
        .into_iter()
        .map(|(c, p)| (c.to_string(), PriorSetting::Given(p)))
        .collect();
        Self {
            criterion: RectangleCriterion::Closeness,
            angle_step_deg: 1.0,
            extent_quantile: 0.02,
            closeness_floor: 0.1,
            top_quantile: 0.03,
            priors,
            prior_estimate: PriorEstimateConfig::default(),
            completeness: CompletenessConfig::default(),
            agreement: AgreementConfig::default(),
            refine: RefineConfig::default(),
        }
    }
}
