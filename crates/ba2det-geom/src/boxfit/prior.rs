//! Class size priors as the config gives them, given sizes or `"estimate"`, and the estimate itself: robust
//! statistics of a class's complete box fits.
//!
//! ```toml
//! [pseudo.boxfit.priors]
//! Car = { mean = { height = 1.53, width = 1.63, length = 3.88 }, min = { … }, max = { … } }
//! Van = "estimate"      # from the complete Van fits of every training video
//! ```
//!
//! An estimated class is first fitted with the broad [`PriorEstimateConfig::bounds`] (the completeness gate
//! then rests on the view span, the point count and the agreement with the 2D boxes, not on a size), its
//! complete fits are pooled over the videos, and [`estimate_prior`] turns their sizes into a [`ClassPrior`].

use serde::{Deserialize, Serialize};

use super::config::ClassPrior;
use crate::{Dimensions, GeometryError};

/// The string that asks for an estimated prior in the config.
pub const ESTIMATE: &str = "estimate";

/// One class's prior as configured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PriorSetting {
    /// Sizes given in the config (or already estimated).
    Given(ClassPrior),
    /// To be estimated from the class's complete objects (`"estimate"` in TOML).
    Estimate,
}

impl PriorSetting {
    /// The sizes, when given (`None` for a prior still to be estimated).
    pub fn sizes(&self) -> Option<&ClassPrior> {
        match self {
            Self::Given(p) => Some(p),
            Self::Estimate => None,
        }
    }
}

impl From<ClassPrior> for PriorSetting {
    fn from(prior: ClassPrior) -> Self {
        Self::Given(prior)
    }
}

impl Serialize for PriorSetting {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Given(p) => p.serialize(serializer),
            Self::Estimate => serializer.serialize_str(ESTIMATE),
        }
    }
}

impl<'de> Deserialize<'de> for PriorSetting {
    /// A table `{ mean, min, max }` of sizes, or the string `"estimate"`.
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = PriorSetting;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(
                    f,
                    "a table of sizes {{ mean, min, max }} or the string \"{ESTIMATE}\""
                )
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<PriorSetting, E> {
                if s == ESTIMATE {
                    Ok(PriorSetting::Estimate)
                } else {
                    Err(E::custom(format!(
                        "{s:?}: a class prior is a table of sizes {{ mean, min, max }} or the string \"{ESTIMATE}\""
                    )))
                }
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<PriorSetting, A::Error> {
                ClassPrior::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(PriorSetting::Given)
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// How [`estimate_prior`] turns complete fits into a prior, and the range the estimate's fits search in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorEstimateConfig {
    /// Fewest complete fits of a class, pooled over every training video, to estimate its prior from; with
    /// fewer the stage stops with an error naming the class and the count.
    pub min_objects: usize,
    /// The limits are the median ± this many robust standard deviations (1.4826 × the median absolute
    /// deviation) per size, widened to the sample quantiles of [`Self::quantile`] when those lie outside.
    pub sigmas: f64,
    /// The limits reach at least the `quantile` and `1 − quantile` sample quantiles, so a class of several
    /// sizes (class-agnostic boxes: cars, vans and trucks alike) keeps its large and small members, fraction.
    /// The price: a share of gross fits above `quantile` widens the limits to them.
    pub quantile: f64,
    /// The limits are at least this fraction of the median away from it (a class of near-equal fits still gets
    /// room for the fit noise), fraction.
    pub min_relative_spread: f64,
    /// The broad prior the estimated classes are fitted with before their own is known; the estimate stays
    /// inside its `min`/`max` (`mean` is the typical size used while estimating).
    pub bounds: ClassPrior,
}

impl Default for PriorEstimateConfig {
    /// At least 8 complete fits; median ± 3 robust σ, widened to the 5 % / 95 % quantiles and to ± 15 % of the
    /// median (about the ± 15–35 % of KITTI's per-class 1st / 99th percentiles around their means, see
    /// [`super::BoxFitConfig::default`]); bounds from 0.3 m (a child, a bollard) to 4.5 × 3.5 × 20 m (an
    /// articulated truck), typical size a car's.
    fn default() -> Self {
        Self {
            min_objects: 8,
            sigmas: 3.0,
            quantile: 0.05,
            min_relative_spread: 0.15,
            bounds: ClassPrior {
                mean: Dimensions::new(1.53, 1.63, 3.88),
                min: Dimensions::new(0.3, 0.3, 0.3),
                max: Dimensions::new(4.5, 3.5, 20.0),
            },
        }
    }
}

impl PriorEstimateConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let b = &self.bounds;
        let sizes_ok = [
            (b.min.height, b.mean.height, b.max.height),
            (b.min.width, b.mean.width, b.max.width),
            (b.min.length, b.mean.length, b.max.length),
        ]
        .iter()
        .all(|&(lo, mid, hi)| lo > 0.0 && lo <= mid && mid <= hi && hi.is_finite());
        let checks = [
            (
                "prior_estimate min_objects (≥ 2)",
                self.min_objects as f64,
                self.min_objects >= 2,
            ),
            ("prior_estimate sigmas (> 0)", self.sigmas, self.sigmas > 0.0),
            (
                "prior_estimate quantile (in [0, 0.5))",
                self.quantile,
                (0.0..0.5).contains(&self.quantile),
            ),
            (
                "prior_estimate min_relative_spread (in [0, 1))",
                self.min_relative_spread,
                (0.0..1.0).contains(&self.min_relative_spread),
            ),
            (
                "prior_estimate bounds (0 < min ≤ mean ≤ max, finite; first height)",
                b.min.height,
                sizes_ok,
            ),
        ];
        super::agreement::first_invalid(&checks)
    }
}

/// The prior of a class from the sizes of its complete fits: per size (height, width, length) the median is the
/// typical size, and the limits are the median ∓ [`PriorEstimateConfig::sigmas`] robust standard deviations,
/// widened to the sample quantiles and to [`PriorEstimateConfig::min_relative_spread`], all inside
/// [`PriorEstimateConfig::bounds`].
///
/// # Errors
/// [`GeometryError::Degenerate`] with fewer sizes than [`PriorEstimateConfig::min_objects`] (the message gives
/// both counts) or a size that is not finite and positive.
pub fn estimate_prior(
    sizes: &[Dimensions],
    config: &PriorEstimateConfig,
) -> Result<ClassPrior, GeometryError> {
    if sizes.len() < config.min_objects {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "{} complete fits, at least {} needed to estimate a size prior",
                sizes.len(),
                config.min_objects
            ),
        });
    }
    if let Some(bad) = sizes.iter().find(|d| {
        ![d.height, d.width, d.length]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }) {
        return Err(GeometryError::Degenerate {
            reason: format!("a complete fit has the size {bad:?}"),
        });
    }
    let axis = |get: fn(&Dimensions) -> f64, lo: f64, hi: f64| -> (f64, f64, f64) {
        let mut v: Vec<f64> = sizes.iter().map(get).collect();
        v.sort_by(f64::total_cmp);
        let median = quantile_sorted(&v, 0.5);
        let mut deviations: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
        deviations.sort_by(f64::total_cmp);
        let sigma = 1.4826 * quantile_sorted(&deviations, 0.5);
        let spread = (config.sigmas * sigma).max(config.min_relative_spread * median);
        let min = (median - spread).min(quantile_sorted(&v, config.quantile));
        let max = (median + spread).max(quantile_sorted(&v, 1.0 - config.quantile));
        (median.clamp(lo, hi), min.clamp(lo, hi), max.clamp(lo, hi))
    };
    let b = &config.bounds;
    let (h, w, l) = (
        axis(|d| d.height, b.min.height, b.max.height),
        axis(|d| d.width, b.min.width, b.max.width),
        axis(|d| d.length, b.min.length, b.max.length),
    );
    Ok(ClassPrior {
        mean: Dimensions::new(h.0, w.0, l.0),
        min: Dimensions::new(h.1, w.1, l.1),
        max: Dimensions::new(h.2, w.2, l.2),
    })
}

/// The `q` quantile of sorted values, linearly interpolated between ranks; `values` is not empty.
fn quantile_sorted(values: &[f64], q: f64) -> f64 {
    let position = q.clamp(0.0, 1.0) * (values.len() - 1) as f64;
    let (below, above) = (position.floor() as usize, position.ceil() as usize);
    let t = position - below as f64;
    values[below] * (1.0 - t) + values[above] * t
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Deterministic pseudo-normal sizes around `mean` with relative spread `rel` (sum of uniforms).
    fn sample(mean: [f64; 3], rel: f64, n: usize, seed: u64) -> Vec<Dimensions> {
        let mut state = seed;
        let mut uniform = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let mut g = || (0..12).map(|_| uniform()).sum::<f64>() - 6.0;
                Dimensions::new(
                    mean[0] * (1.0 + rel * g()),
                    mean[1] * (1.0 + rel * g()),
                    mean[2] * (1.0 + rel * g()),
                )
            })
            .collect()
    }

    #[test]
    fn estimated_prior_recovers_the_size_distribution_and_resists_outliers() {
        let van = [2.21, 1.90, 5.08];
        let mut sizes = sample(van, 0.05, 60, 1);
        // Three gross fits (4.8 %, under the 5 % quantile): merged clusters four times too long.
        sizes.extend((0..3).map(|_| Dimensions::new(2.2, 3.4, 19.0)));
        let prior = estimate_prior(&sizes, &PriorEstimateConfig::default()).unwrap();
        for (got, want) in [
            (prior.mean.height, van[0]),
            (prior.mean.width, van[1]),
            (prior.mean.length, van[2]),
        ] {
            assert_relative_eq!(got, want, max_relative = 0.04);
        }
        // Limits: about ± 3σ = ± 15 % (the relative floor) around the truth, the outliers left out.
        assert!(
            prior.max.length < 1.3 * van[2] && prior.min.length > 0.7 * van[2],
            "{prior:?}"
        );
        assert!(
            prior.min.height < 0.9 * van[0] && prior.max.height > 1.1 * van[0],
            "{prior:?}"
        );
    }

    #[test]
    fn a_class_of_several_sizes_keeps_its_large_members_inside_the_limits() {
        // Class-agnostic boxes: 70 % cars, 20 % vans, 10 % trucks.
        let mut sizes = sample([1.53, 1.63, 3.88], 0.05, 70, 2);
        sizes.extend(sample([2.21, 1.90, 5.08], 0.05, 20, 3));
        sizes.extend(sample([3.25, 2.59, 10.1], 0.05, 10, 4));
        let prior = estimate_prior(&sizes, &PriorEstimateConfig::default()).unwrap();
        assert!(prior.max.length > 9.0, "{prior:?}");
        assert!(prior.min.length < 3.7, "{prior:?}");
        assert_relative_eq!(prior.mean.length, 3.9, max_relative = 0.1);
    }

    #[test]
    fn too_few_fits_or_bad_sizes_are_refused_with_the_counts() {
        let sizes = sample([1.5, 1.6, 3.9], 0.05, 5, 5);
        let err = estimate_prior(&sizes, &PriorEstimateConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("5 complete fits") && err.contains("at least 8"),
            "{err}"
        );
        let mut sizes = sample([1.5, 1.6, 3.9], 0.05, 9, 6);
        sizes[3].width = f64::NAN;
        let err = estimate_prior(&sizes, &PriorEstimateConfig::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("NaN"), "{err}");
    }

    #[test]
    fn the_estimate_stays_inside_the_bounds() {
        let sizes = sample([5.0, 4.0, 30.0], 0.05, 20, 7);
        let config = PriorEstimateConfig::default();
        let prior = estimate_prior(&sizes, &config).unwrap();
        assert_eq!(
            (prior.mean.length, prior.max.length, prior.max.height),
            (20.0, 20.0, 4.5)
        );
    }

    #[test]
    fn prior_settings_read_sizes_or_estimate_and_name_a_bad_string() {
        #[derive(Deserialize, Serialize)]
        struct Priors {
            priors: std::collections::BTreeMap<String, PriorSetting>,
        }
        let text = r#"{"priors": {"Van": "estimate", "Bus": {
            "mean": {"height": 3.0, "width": 2.5, "length": 12.0},
            "min": {"height": 2.5, "width": 2.3, "length": 8.0},
            "max": {"height": 3.5, "width": 2.6, "length": 18.5}}}}"#;
        let read: Priors = serde_json::from_str(text).unwrap();
        assert_eq!(read.priors["Van"], PriorSetting::Estimate);
        assert_eq!(read.priors["Bus"].sizes().unwrap().max.length, 18.5);
        let again: Priors = serde_json::from_str(&serde_json::to_string(&read).unwrap()).unwrap();
        assert_eq!(again.priors, read.priors);
        let err = serde_json::from_str::<Priors>(r#"{"priors": {"Van": "estimated"}}"#)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("\"estimated\"") && err.contains("\"estimate\""),
            "{err}"
        );
        assert!(PriorEstimateConfig::default().validate().is_ok());
        let bad = PriorEstimateConfig {
            quantile: 0.5,
            ..PriorEstimateConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("quantile"));
    }
}
