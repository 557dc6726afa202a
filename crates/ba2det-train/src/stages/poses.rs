//! The ego poses the `lba` and `retrain` stages track in: the run's reconstruction of a video when there is
//! one, else the dataset's poses.

use ba2det_data::io::read_json;
use ba2det_data::kitti::Sequence;
use ba2det_geom::{Reconstruction, WorldFromCamera};

use super::RunLayout;
use crate::TrainError;

/// The ego poses of every frame of `sequence` (`poses[i]` for `sequence.frames[i]`): from the run's
/// reconstruction when there is one (frames it did not register take the nearest registered frame's pose),
/// else the dataset's poses.
///
/// # Errors
/// [`TrainError::Dataset`] naming the reconstruction when it cannot be read; [`TrainError::MissingPoses`] when
/// no poses are known.
pub fn ego_poses(layout: &RunLayout, sequence: &Sequence) -> Result<Vec<WorldFromCamera>, TrainError> {
    let recon_path = layout.reconstruction_file(&sequence.name);
    if recon_path.is_file() {
        let recon: Reconstruction = read_json(&recon_path)?;
        let registered: Vec<(usize, WorldFromCamera)> = (0..sequence.frames.len())
            .filter_map(|i| recon.camera_from_world(i).map(|p| (i, p.inverse())))
            .collect();
        if !registered.is_empty() {
            return Ok((0..sequence.frames.len())
                .map(|i| {
                    registered
                        .iter()
                        .min_by_key(|(j, _)| j.abs_diff(i))
                        .map_or(registered[0].1, |(_, p)| *p)
                })
                .collect());
        }
    }
    sequence
        .frames
        .iter()
        .map(|f| sequence.pose(f.index).copied())
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| TrainError::MissingPoses {
            sequence: sequence.name.clone(),
            reconstruction: recon_path,
        })
}
