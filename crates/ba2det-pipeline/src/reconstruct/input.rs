//! What a reconstruction reads: the sequences of a KITTI tracking dataset or one KITTI odometry folder.

use std::path::{Path, PathBuf};

use ba2det_data::kitti::{OdometrySequence, TrackingDataset};
use ba2det_geom::{Box2d, PinholeCamera, WorldFromCamera};

use crate::PipelineError;

/// One sequence, ready to reconstruct.
#[derive(Debug, Clone)]
pub struct SequenceInput {
    /// Name (the KITTI sequence number, or the folder name of an odometry sequence).
    pub name: String,
    /// The camera of the images.
    pub camera: PinholeCamera,
    /// Frame images, in order.
    pub image_paths: Vec<PathBuf>,
    /// Per frame, the 2D boxes of that frame: all labels of the frame in file order (DontCare included), so a
    /// [`ba2det_geom::PointObservation::box_index`] indexes `Sequence::labels_in_frame(frame)`.
    pub boxes: Vec<Vec<Box2d>>,
    /// Ego poses (reference camera to world) for the first `poses.len()` frames, when the dataset has them.
    pub poses: Option<Vec<WorldFromCamera>>,
}

impl SequenceInput {
    /// The ego pose of frame `index`, when known.
    pub fn pose(&self, index: usize) -> Option<WorldFromCamera> {
        self.poses.as_ref().and_then(|p| p.get(index)).copied()
    }
}

/// Whether `dir` looks like a KITTI odometry sequence folder (`calib.txt` and an image folder of frames).
pub fn is_odometry_dir(dir: &Path) -> bool {
    dir.join("calib.txt").is_file()
        && ["image_0", "image_l", "image_2"]
            .iter()
            .any(|f| dir.join(f).is_dir())
}

/// Opens a KITTI odometry sequence folder (no boxes).
///
/// # Errors
/// As [`OdometrySequence::open`].
pub fn open_odometry(dir: &Path) -> Result<SequenceInput, PipelineError> {
    let seq = OdometrySequence::open(dir)?;
    let name = dir
        .file_name()
        .map_or_else(|| "sequence".to_string(), |n| n.to_string_lossy().into_owned());
    let boxes = vec![Vec::new(); seq.image_paths.len()];
    Ok(SequenceInput {
        name,
        camera: seq.camera,
        image_paths: seq.image_paths,
        boxes,
        poses: seq.poses,
    })
}

/// Opens the sequences of `data`: a KITTI tracking dataset (all its sequences, or only `only`), or a single
/// KITTI odometry folder.
///
/// # Errors
/// [`PipelineError::Invalid`] when `only` names no sequence of the dataset; dataset errors as they come.
pub fn open_sequences(data: &Path, only: Option<&str>) -> Result<Vec<SequenceInput>, PipelineError> {
    if is_odometry_dir(data) {
        return Ok(vec![open_odometry(data)?]);
    }
    let dataset = TrackingDataset::open(data)?;
    let names: Vec<String> = match only {
        Some(s) => {
            if !dataset.sequence_names().iter().any(|n| n == s) {
                return Err(PipelineError::Invalid {
                    path: data.to_path_buf(),
                    reason: format!(
                        "no sequence {s:?}; the dataset has {:?}",
                        dataset.sequence_names()
                    ),
                });
            }
            vec![s.to_string()]
        }
        None => dataset.sequence_names(),
    };
    names
        .iter()
        .map(|name| {
            let seq = dataset.load_sequence(name)?;
            let boxes = seq
                .frames
                .iter()
                .map(|f| {
                    seq.labels_in_frame(f.index)
                        .iter()
                        .map(|l| l.object.bbox)
                        .collect()
                })
                .collect();
            // Poses are indexed by frame number; keep them aligned with the frame list.
            let poses = seq.poses.as_ref().map(|_| {
                seq.frames
                    .iter()
                    .map_while(|f| seq.pose(f.index).copied())
                    .collect::<Vec<_>>()
            });
            Ok(SequenceInput {
                name: seq.name.clone(),
                camera: seq.camera,
                image_paths: seq.frames.iter().map(|f| f.image_path.clone()).collect(),
                boxes,
                poses,
            })
        })
        .collect()
}
