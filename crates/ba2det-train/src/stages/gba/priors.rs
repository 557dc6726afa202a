//! The prior step of the `gba` stage: classes whose size prior is `"estimate"` get it from their complete box
//! fits pooled over every pseudo-labelled training video ([`ba2det_pipeline::pseudo::PriorEstimator`]), before
//! the box fitting that uses it. The estimates go to `RUN/gba/priors.json` and into the resolved config the
//! stage writes (`RUN/config.toml`). Without pseudo-labelled videos (every one with 3D ground truth) nothing is
//! estimated.

use std::path::Path;

use ba2det_data::io::write_json_atomic;
use ba2det_data::kitti::TrackingDataset;
use ba2det_pipeline::pseudo::{PriorEstimate, PriorEstimator, frame_labels};

use super::reconstruction::reconstruction;
use crate::TrainError;
use crate::stages::{Ba2detConfig, RunLayout, StageOptions};

/// File of the estimated priors inside `RUN/gba`.
pub const PRIORS_FILE: &str = "priors.json";

/// `config` with its `"estimate"` priors estimated from the videos `names` (the pseudo-labelled training
/// videos), and the estimates; `None` when every prior is given or `names` is empty. Reconstructions are
/// computed or reused from the run folder as pass 1 of the stage does (and cached for it); videos that cannot be
/// loaded or reconstructed are left out here and reported by pass 1.
///
/// # Errors
/// [`TrainError::Pipeline`] naming the class when it has too few complete fits; dataset and reconstruction
/// errors as pass 1 (without `options.skip_bad`); [`TrainError::Io`] when `RUN/gba/priors.json` cannot be
/// written.
pub(super) fn with_estimated_priors(
    layout: &RunLayout,
    data: &Path,
    dataset: &TrackingDataset,
    names: &[String],
    config: &Ba2detConfig,
    options: &StageOptions,
) -> Result<Option<(Ba2detConfig, Vec<PriorEstimate>)>, TrainError> {
    let Some(mut estimator) = PriorEstimator::new(&config.pseudo) else {
        return Ok(None);
    };
    if names.is_empty() {
        // Every training video has its 3D ground truth (gt_fraction 1): no box is fitted, no prior is needed.
        tracing::info!(
            "no pseudo-labelled video: the size priors of {} are not estimated",
            estimator.classes().join(", ")
        );
        return Ok(None);
    }
    tracing::info!(
        "estimating the size priors of {} from {} videos",
        estimator.classes().join(", "),
        names.len()
    );
    for name in names {
        let sequence = match dataset.load_sequence(name) {
            Ok(s) => s,
            Err(_) if options.skip_bad => continue,
            Err(e) => return Err(e.into()),
        };
        let recon = match reconstruction(layout, data, name, config, options) {
            Ok((Ok(r), _)) => r,
            Ok((Err(_), _)) => continue,
            Err(_) if options.skip_bad => continue,
            Err(e) => return Err(e),
        };
        estimator.add(name, &recon, &frame_labels(&sequence))?;
    }
    let (pseudo, estimates) = estimator.finish(&config.pseudo)?;
    for e in &estimates {
        tracing::info!(
            "prior of {} from {} complete fits in {} videos: mean {:.2} × {:.2} × {:.2} m (h × w × l)",
            e.class,
            e.objects,
            e.sequences,
            e.prior.mean.height,
            e.prior.mean.width,
            e.prior.mean.length
        );
    }
    write_json_atomic(&layout.gba_dir().join(PRIORS_FILE), &estimates)?;
    let resolved = Ba2detConfig {
        pseudo,
        ..config.clone()
    };
    Ok(Some((resolved, estimates)))
}
