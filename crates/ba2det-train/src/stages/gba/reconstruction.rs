//! The reconstruction step of the `gba` stage: each training video's structure from motion and global BA,
//! cached in `RUN/reconstruction/SSSS` (a cached failure is reused too).
//!
//! The cache is reused only under the fingerprint recorded beside it (`inputs.fingerprint`): the crate version,
//! the SfM settings as run (pose mode resolved), the camera, the dataset's poses and the bytes of every frame
//! image. A changed SfM setting, pose or image recomputes the reconstruction; a cache without a fingerprint (an
//! older run folder, or one killed while reconstructing) is recomputed as well.
//!
//! The 2D boxes are left out on purpose, for now: a label edit keeps the cached reconstruction (the stage's test
//! `changed_box_fits_retrain_the_cached_learner_under_the_same_config` relies on it), although the boxes mask
//! the tracks inside them and each point's `box_index` refers to its frame's boxes in file order.

use std::path::Path;

use ba2det_data::io::read_json;
use ba2det_geom::Reconstruction;
use ba2det_geom::sfm::{PoseMode, SfmConfig};
use ba2det_pipeline::progress;
use ba2det_pipeline::reconstruct::{SequenceInput, SequenceReport, open_sequences, reconstruct_sequence};

use crate::TrainError;
use crate::stages::fingerprint::{FINGERPRINT_FILE, Fingerprint, forget, record, recorded};
use crate::stages::{Ba2detConfig, RunLayout, StageOptions};

/// The fingerprint of what a reconstruction is computed from (see the module docs: the 2D boxes are not in it).
///
/// # Errors
/// [`TrainError::Io`] naming an image that exists but cannot be read; [`TrainError::Fingerprint`] when a value
/// cannot be serialised.
pub(crate) fn reconstruction_inputs(input: &SequenceInput, sfm: &SfmConfig) -> Result<String, TrainError> {
    let mut fingerprint = Fingerprint::new();
    fingerprint
        .bytes(env!("CARGO_PKG_VERSION").as_bytes())
        .json(sfm)?
        .json(&input.camera)?
        // The 2D boxes mask the tracks and give each point its box: changed boxes are another reconstruction.
        .json(&input.boxes)?;
    let poses: Option<Vec<Vec<f64>>> = input.poses.as_ref().map(|poses| {
        poses
            .iter()
            .map(|p| p.to_matrix3x4().iter().copied().collect())
            .collect()
    });
    fingerprint.json(&poses)?;
    for path in &input.image_paths {
        // The file name, not the path: a dataset moved or copied elsewhere keeps its reconstructions.
        let name = path.file_name().unwrap_or(path.as_os_str());
        fingerprint.bytes(name.as_encoded_bytes()).file(path)?;
    }
    Ok(fingerprint.hex())
}

/// The sequence's reconstruction: the cached `reconstruction.json` when its fingerprint matches and not
/// `fresh`, else SfM with the dataset's poses when it has them for every frame. `Ok(None)` with the reason when
/// it cannot be reconstructed.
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
    let fingerprint_file = dir.join(FINGERPRINT_FILE);
    let input = open_sequences(data, Some(name))?
        .into_iter()
        .next()
        .ok_or_else(|| TrainError::Selection(format!("no sequence {name} in {}", data.display())))?;
    let mut sfm = config.sfm.clone();
    sfm.pose_mode = match &input.poses {
        Some(p) if p.len() >= input.image_paths.len() => PoseMode::Given,
        _ => PoseMode::Estimate,
    };
    let inputs = reconstruction_inputs(&input, &sfm)?;
    if !options.fresh && recorded(&fingerprint_file).as_deref() == Some(inputs.as_str()) {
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
    // Before anything is rewritten, so that a killed run never pairs the fingerprint with other contents. An
    // old result must not outlive a new failure either.
    forget(&fingerprint_file)?;
    forget(&cached)?;
    let bar = progress::bar(
        options.progress,
        input.image_paths.len() as u64,
        &format!("reconstruct {name}"),
        "frames",
        false,
    );
    let report = reconstruct_sequence(&input, &sfm, &dir, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    record(&fingerprint_file, &inputs)?;
    if let Some(reason) = report.skipped {
        return Ok((Err(reason), false));
    }
    Ok((Ok(read_json(&cached)?), false))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cached_reconstruction_is_reused_until_an_sfm_setting_or_an_image_changes() {
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("data"), dir.path().join("run"));
        ba2det_data::synth::render_and_open(&data, 3, 1, 8, 0.25).unwrap();
        let layout = RunLayout::new(&run);
        let name = "0000";
        let options = StageOptions::default();
        let mut config = Ba2detConfig::default();
        let (first, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(!cached);
        let (again, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(cached, "an unchanged input is reused");
        assert_eq!(format!("{first:?}"), format!("{again:?}"));

        config.sfm.essential_threshold_px *= 2.0;
        let (_, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(!cached, "a changed SfM setting recomputes");
        let (_, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(cached);

        // The same image size, other pixels.
        let frame = data.join("image_02/0000/000003.png");
        let mut image = image::open(&frame).unwrap().to_rgb8();
        image.get_pixel_mut(0, 0).0 = [1, 2, 3];
        image.save(&frame).unwrap();
        let (_, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(!cached, "a changed frame recomputes");

        // A cache without its fingerprint (an older run folder, a killed run) is recomputed.
        std::fs::remove_file(layout.reconstruction_dir(name).join(FINGERPRINT_FILE)).unwrap();
        let (_, cached) = reconstruction(&layout, &data, name, &config, &options).unwrap();
        assert!(!cached);
    }
}
