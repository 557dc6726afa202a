//! What `detect` runs on: the frames of an image, of a folder of images or of a KITTI tracking folder.

use std::path::{Path, PathBuf};

use ba2det_data::DatasetError;
use ba2det_data::kitti::{TrackingDataset, read_calib};
use ba2det_geom::PinholeCamera;

use crate::TrainError;

/// One frame to run on.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// The sequence: the KITTI sequence name, or `images` for image and folder input.
    pub sequence: String,
    /// The output file stem: the 6-digit frame index in a sequence, else the image's file stem.
    pub name: String,
    /// The frame index in its sequence (the position in the sorted folder for folder input).
    pub frame: u32,
    /// The image.
    pub path: PathBuf,
    /// Its camera; `None` for an image without calibration (see [`super::default_camera`]).
    pub camera: Option<PinholeCamera>,
}

/// The frames to run on and whether `data` is a KITTI tracking folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Jobs {
    /// The frames, in sequence and frame order (or sorted by path).
    pub jobs: Vec<Job>,
    /// Whether the input is a KITTI tracking folder.
    pub tracking: bool,
}

/// Whether `data` is a KITTI tracking folder (has `image_02/`).
pub fn is_tracking_folder(data: &Path) -> bool {
    data.join("image_02").is_dir()
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn dimensions(path: &Path) -> Result<(u32, u32), TrainError> {
    image::image_dimensions(path).map_err(|e| TrainError::Image {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The sequences of a KITTI tracking folder, or only `only`.
///
/// # Errors
/// [`TrainError::Selection`] naming the folder's sequences when it has no sequence `only`.
pub fn sequence_names(dataset: &TrackingDataset, only: Option<&str>) -> Result<Vec<String>, TrainError> {
    let names = dataset.sequence_names();
    match only {
        None => Ok(names),
        Some(s) if names.iter().any(|n| n == s) => Ok(vec![s.to_string()]),
        Some(s) => Err(TrainError::Selection(format!(
            "no sequence {s:?} in {}; it has {names:?}",
            dataset.root().display()
        ))),
    }
}

/// The frames of `data`: an image, a folder of images (sorted by path; `.png`, `.jpg`, `.jpeg`) or a KITTI
/// tracking folder (every frame of every sequence, or of `sequence` only). Images get the camera of the KITTI
/// calibration file `calib` (P2) when it is given, else none; tracking frames their sequence's camera.
///
/// # Errors
/// [`TrainError::Selection`] when `data` is none of these or has no sequence `sequence`;
/// [`TrainError::Image`] naming an image whose size cannot be read; [`TrainError::Dataset`] for an unreadable
/// folder, calibration or sequence.
pub fn find_jobs(data: &Path, calib: Option<&Path>, sequence: Option<&str>) -> Result<Jobs, TrainError> {
    let calib_camera = |w: u32, h: u32| -> Result<Option<PinholeCamera>, TrainError> {
        match calib {
            Some(c) => Ok(Some(read_calib(c)?.camera(w, h)?)),
            None => Ok(None),
        }
    };
    if data.is_file() {
        let (w, h) = dimensions(data)?;
        let job = Job {
            sequence: "images".into(),
            name: stem(data),
            frame: 0,
            path: data.to_path_buf(),
            camera: calib_camera(w, h)?,
        };
        return Ok(Jobs {
            jobs: vec![job],
            tracking: false,
        });
    }
    if is_tracking_folder(data) {
        let dataset = TrackingDataset::open(data)?;
        let mut out = Vec::new();
        for name in sequence_names(&dataset, sequence)? {
            let seq = dataset.load_sequence(&name)?;
            for f in &seq.frames {
                out.push(Job {
                    sequence: name.clone(),
                    name: format!("{:06}", f.index),
                    frame: f.index,
                    path: f.image_path.clone(),
                    camera: Some(seq.camera),
                });
            }
        }
        return Ok(Jobs {
            jobs: out,
            tracking: true,
        });
    }
    if data.is_dir() {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(data)
            .map_err(|e| DatasetError::io(data, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        paths.sort();
        let mut out = Vec::new();
        for (i, p) in paths.into_iter().enumerate() {
            let (w, h) = dimensions(&p)?;
            out.push(Job {
                sequence: "images".into(),
                name: stem(&p),
                frame: i as u32,
                camera: calib_camera(w, h)?,
                path: p,
            });
        }
        return Ok(Jobs {
            jobs: out,
            tracking: false,
        });
    }
    Err(TrainError::Selection(format!(
        "{} is neither an image, a folder of images nor a KITTI tracking folder",
        data.display()
    )))
}
