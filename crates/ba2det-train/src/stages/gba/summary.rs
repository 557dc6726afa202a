//! What the `gba` stage reports (`RUN/gba/metrics.json`): the sequences, the label counts by provenance, what
//! became of the learner and the wall times.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::learner::TrainReport;
use super::output::ProvenanceCounts;

/// What became of the learner in this run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LearnerStatus {
    /// Trained in this invocation.
    Trained,
    /// Loaded from `RUN/gba/learners/CLASS` (a resumed run whose reconstructions, box fits and config are unchanged).
    Cached,
    /// [`GbaMode::BoxFitOnly`](super::GbaMode::BoxFitOnly) (or not run yet).
    #[default]
    Disabled,
    /// Too few complete objects: the labels are box-fit only.
    TooFewCompleteObjects {
        /// Complete objects found.
        found: usize,
        /// [`GbaConfig::min_complete_objects`](super::GbaConfig::min_complete_objects).
        needed: usize,
    },
}

/// What became of one class's G_θ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerSummary {
    /// The class (one of [`GbaConfig::classes`](super::GbaConfig::classes)).
    pub class: String,
    /// Trained, cached or why not (`learner` in the JSON, as before one learner per class: what an invocation
    /// reused, which the kill tests leave out of the comparison).
    #[serde(rename = "learner")]
    pub status: LearnerStatus,
    /// Its training, when trained now or cached with the run.
    pub training: Option<TrainReport>,
    /// Incomplete objects of the class G_θ was asked to complete, and how many it was confident about.
    #[serde(default)]
    pub completion: (usize, usize),
}

/// Wall times of the stage's parts, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GbaTimings {
    /// Estimating the `"estimate"` size priors (with the reconstructions it computed; 0 without such classes).
    #[serde(default)]
    pub prior_estimate_s: f64,
    /// Reconstructions (0 when all were cached).
    pub reconstruction_s: f64,
    /// Clustering and box fitting.
    pub pseudo_s: f64,
    /// G_θ training.
    pub training_s: f64,
    /// G_θ prediction and writing the label sets.
    pub completion_s: f64,
    /// The whole stage.
    pub total_s: f64,
}

/// What the `gba` stage reports (also `RUN/gba/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct GbaSummary {
    /// Training sequences labelled.
    pub sequences: Vec<String>,
    /// Those labelled with their 3D ground truth.
    pub gt_sequences: Vec<String>,
    /// Sequences whose reconstruction was reused from the run folder.
    pub cached_reconstructions: Vec<String>,
    /// Sequences that could not be reconstructed (all their labels 2D-only), with the reason.
    pub skipped: Vec<(String, String)>,
    /// Objects by provenance in `RUN/pseudo-boxfit`.
    pub boxfit_counts: ProvenanceCounts,
    /// Objects by provenance in `RUN/pseudo`.
    pub final_counts: ProvenanceCounts,
    /// Label lines with 3D fields in `RUN/pseudo-boxfit` and `RUN/pseudo`.
    pub labels_3d: (usize, usize),
    /// What became of each class's learner ([`GbaConfig::classes`](super::GbaConfig::classes) in order; empty
    /// with box fit only).
    pub learners: Vec<LearnerSummary>,
    /// Incomplete objects G_θ was asked to complete, and how many it was confident about (all classes).
    pub completion: (usize, usize),
    /// Timings.
    pub timings: GbaTimings,
    /// `RUN/pseudo`.
    pub labels: PathBuf,
    /// The label funnel against the hidden 3D ground truth, when the dataset has it (`RUN/gba/funnel.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub funnel: Option<super::funnel::FunnelReport>,
    /// The size priors estimated from complete objects (`RUN/gba/priors.json`), for the classes that asked.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub priors: Vec<ba2det_pipeline::pseudo::PriorEstimate>,
}

impl GbaSummary {
    /// What became of `class`'s learner; [`LearnerStatus::Disabled`] for a class G_θ does not complete.
    pub fn learner(&self, class: &str) -> LearnerStatus {
        self.learners
            .iter()
            .find(|l| l.class == class)
            .map_or(LearnerStatus::Disabled, |l| l.status.clone())
    }
}

impl std::fmt::Display for GbaSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "stage gba: {} sequences ({} with 3D ground truth, {} reconstructions cached, {} skipped) → {}",
            self.sequences.len(),
            self.gt_sequences.len(),
            self.cached_reconstructions.len(),
            self.skipped.len(),
            self.labels.display()
        )?;
        writeln!(
            f,
            "  box fit: {}; {} 3D label lines",
            self.boxfit_counts, self.labels_3d.0
        )?;
        for e in &self.priors {
            let (m, lo, hi) = (&e.prior.mean, &e.prior.min, &e.prior.max);
            writeln!(
                f,
                "  prior of {} estimated from {} complete fits in {} videos: h {:.2} [{:.2}, {:.2}], w {:.2} [{:.2}, \
                 {:.2}], l {:.2} [{:.2}, {:.2}] m",
                e.class,
                e.objects,
                e.sequences,
                m.height,
                lo.height,
                hi.height,
                m.width,
                lo.width,
                hi.width,
                m.length,
                lo.length,
                hi.length
            )?;
        }
        if self.learners.is_empty() {
            writeln!(f, "  G_θ off (box fit only)")?;
        }
        for l in &self.learners {
            let status = match &l.status {
                LearnerStatus::Trained => "trained".to_string(),
                LearnerStatus::Cached => "loaded from the run folder".to_string(),
                LearnerStatus::Disabled => "off (box fit only)".to_string(),
                LearnerStatus::TooFewCompleteObjects { found, needed } => {
                    format!(
                        "not trained: {found} complete objects < {needed} needed; labels are box fit only"
                    )
                }
            };
            write!(f, "  G_θ of {} {status}", l.class)?;
            if let Some(t) = &l.training {
                write!(
                    f,
                    " on {} objects ({} samples/epoch, {} epochs, {} steps, {:.0} s): loss {:.3} → {:.3}, {:.0} % \
                     right",
                    t.objects,
                    t.samples_per_epoch,
                    t.epochs,
                    t.steps,
                    t.seconds,
                    t.first_epoch_loss[0],
                    t.last_epoch_loss[0],
                    100.0 * t.last_epoch_correct
                )?;
            }
            writeln!(
                f,
                "; {} of {} incomplete objects confident",
                l.completion.1, l.completion.0
            )?;
        }
        writeln!(
            f,
            "  completion: {} of {} incomplete objects confident; final: {}; {} 3D label lines",
            self.completion.1, self.completion.0, self.final_counts, self.labels_3d.1
        )?;
        if let Some(funnel) = &self.funnel {
            write!(f, "{funnel}")?;
        }
        write!(
            f,
            "  time: reconstruction {:.0} s, clustering {:.1} s, training {:.0} s, completion {:.1} s, total {:.0} s",
            self.timings.reconstruction_s,
            self.timings.pseudo_s,
            self.timings.training_s,
            self.timings.completion_s,
            self.timings.total_s
        )
    }
}
