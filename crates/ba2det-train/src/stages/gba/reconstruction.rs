//! The reconstruction step of the `gba` stage: each training video's structure from motion and global BA,
//! cached in `RUN/reconstruction/SSSS` (a cached failure is reused too).

use std::path::Path;

use ba2det_data::io::read_json;
use ba2det_geom::Reconstruction;
use ba2det_geom::sfm::PoseMode;
use ba2det_pipeline::progress;
use ba2det_pipeline::reconstruct::{SequenceReport, open_sequences, reconstruct_sequence};

use crate::TrainError;
use crate::stages::{Ba2detConfig, RunLayout, StageOptions};

/// The sequence's reconstruction: the cached `reconstruction.json` unless `fresh`, else SfM with the dataset's
/// poses when it has them for every frame. `Ok(None)` with the reason when it cannot be reconstructed.
pub(super) fn reconstruction(
    layout: &RunLayout,
    data: &Path,
    name: &str,
    config: &Ba2detConfig,
    options: &StageOptions,
) -> Result<(Result<Reconstruction, String>, bool), TrainError> {
    let dir = layout.reconstruction_dir(name);
    let cached = layout.reconstruction_file(name);
    let report_path = dir.join("report.json");
    if !options.fresh {
        if cached.is_file() {
            return Ok((Ok(read_json(&cached)?), true));
        }
        if report_path.is_file() {
            let report: SequenceReport = read_json(&report_path)?;
            if let Some(reason) = report.skipped {
                return Ok((Err(reason), true));
            }
        }
    }
    let input = open_sequences(data, Some(name))?
        .into_iter()
        .next()
        .ok_or_else(|| TrainError::Selection(format!("no sequence {name} in {}", data.display())))?;
    let mut sfm = config.sfm.clone();
    sfm.pose_mode = match &input.poses {
        Some(p) if p.len() >= input.image_paths.len() => PoseMode::Given,
        _ => PoseMode::Estimate,
    };
    let bar = progress::bar(
        options.progress,
        input.image_paths.len() as u64,
        &format!("reconstruct {name}"),
        "frames",
        false,
    );
    let report = reconstruct_sequence(&input, &sfm, &dir, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    if let Some(reason) = report.skipped {
        return Ok((Err(reason), false));
    }
    Ok((Ok(read_json(&cached)?), false))
}
