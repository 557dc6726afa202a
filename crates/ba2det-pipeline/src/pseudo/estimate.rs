//! Size priors estimated from complete objects: the classes whose prior is `"estimate"`
//! ([`ba2det_geom::boxfit::PriorSetting::Estimate`]) are box-fitted with the broad
//! [`ba2det_geom::boxfit::PriorEstimateConfig::bounds`] on every video, their complete fits are pooled, and
//! [`ba2det_geom::boxfit::estimate_prior`] turns the sizes into the prior the real box fitting then uses.
//!
//! ```text
//! video 1 ─┐                                                        ┌▶ Van = { mean, min, max }
//! video 2 ─┼─ pseudo_label(bounds for the estimated classes) ─ complete fits' sizes ─ median ± robust σ ┤
//! video N ─┘                                                        └▶ Object = { … }
//! ```

use std::collections::BTreeMap;

use ba2det_geom::boxfit::{ClassPrior, PriorSetting, estimate_prior};
use ba2det_geom::{Dimensions, Reconstruction};
use serde::{Deserialize, Serialize};

use super::config::PseudoConfig;
use super::run::{FrameLabels, Provenance, pseudo_label};
use crate::PipelineError;

/// One estimated prior and what it was estimated from (`RUN/gba/priors.json` lists them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriorEstimate {
    /// The class.
    pub class: String,
    /// Complete fits pooled.
    pub objects: usize,
    /// Videos that gave at least one of them.
    pub sequences: usize,
    /// The prior box fitting then uses.
    pub prior: ClassPrior,
}

/// Pools the complete fits of the estimated classes video by video, then estimates their priors.
#[derive(Debug, Clone)]
pub struct PriorEstimator {
    /// The config the pooling fits with: the estimated classes at the bounds, the others as given, no contacts.
    bootstrap: PseudoConfig,
    /// Sizes of the complete fits per estimated class, with the number of videos that gave any.
    sizes: BTreeMap<String, (Vec<Dimensions>, usize)>,
    /// Videos added.
    videos: usize,
}

impl PriorEstimator {
    /// An estimator for the `"estimate"` classes of `config`; `None` when every prior is given.
    pub fn new(config: &PseudoConfig) -> Option<Self> {
        let estimated = config.boxfit.estimated_classes();
        if estimated.is_empty() {
            return None;
        }
        let mut bootstrap = config.clone();
        for c in &estimated {
            let bounds = PriorSetting::Given(config.boxfit.prior_estimate.bounds);
            bootstrap.boxfit.priors.insert(c.to_string(), bounds);
        }
        bootstrap.contact.enabled = false;
        let sizes = estimated
            .iter()
            .map(|c| (c.to_string(), (Vec::new(), 0)))
            .collect();
        Some(Self {
            bootstrap,
            sizes,
            videos: 0,
        })
    }

    /// The classes being estimated.
    pub fn classes(&self) -> Vec<&str> {
        self.sizes.keys().map(String::as_str).collect()
    }

    /// Adds the complete fits of one video (`frames` as [`pseudo_label`] takes them).
    ///
    /// # Errors
    /// As [`pseudo_label`].
    pub fn add(
        &mut self,
        name: &str,
        reconstruction: &Reconstruction,
        frames: &[FrameLabels],
    ) -> Result<(), PipelineError> {
        let result = pseudo_label(name, reconstruction, frames, &self.bootstrap)?;
        self.videos += 1;
        for (class, (sizes, videos)) in &mut self.sizes {
            let before = sizes.len();
            sizes.extend(
                result
                    .provenance
                    .objects
                    .iter()
                    .filter(|r| r.provenance == Provenance::Complete && &r.class == class)
                    .filter_map(|r| r.box_in_world.map(|b| b.dimensions)),
            );
            *videos += usize::from(sizes.len() > before);
        }
        Ok(())
    }

    /// `config` with every `"estimate"` prior replaced by its estimate, and the estimates.
    ///
    /// # Errors
    /// [`PipelineError::Invalid`] (path: the config section) naming the first class with too few complete fits,
    /// the count found over how many videos, and what to do about it.
    pub fn finish(self, config: &PseudoConfig) -> Result<(PseudoConfig, Vec<PriorEstimate>), PipelineError> {
        let settings = &config.boxfit.prior_estimate;
        let mut resolved = config.clone();
        let mut estimates = Vec::new();
        for (class, (sizes, videos)) in self.sizes {
            let prior = estimate_prior(&sizes, settings).map_err(|e| PipelineError::Invalid {
                path: format!("pseudo.boxfit.priors.{class}").into(),
                reason: format!(
                    "class {class} = \"estimate\": {} (found over {} training videos, {videos} with any); give its sizes \
                     instead, add videos, or lower pseudo.boxfit.prior_estimate.min_objects",
                    match e {
                        ba2det_geom::GeometryError::Degenerate { reason } => reason,
                        other => other.to_string(),
                    },
                    self.videos
                ),
            })?;
            resolved
                .boxfit
                .priors
                .insert(class.clone(), PriorSetting::Given(prior));
            estimates.push(PriorEstimate {
                class,
                objects: sizes.len(),
                sequences: videos,
                prior,
            });
        }
        Ok((resolved, estimates))
    }
}
