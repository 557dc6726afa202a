//! One KITTI odometry sequence.
//!
//! ```text
//! DIR/
//!   image_0/NNNNNN.png  or image_l/NNNNNN.png   grey left images (camera P0)
//!   image_2/NNNNNN.png                          colour left images (camera P2; used when no grey folder exists)
//!   calib.txt                                   P0: … P3: [Tr: …]; or bare rows of 12 numbers, P0 first
//!   poses.txt                                   optional camera-to-world poses, one per frame from 0
//! ```
//!
//! `poses.txt` may have fewer rows than there are images: the poses then cover the first frames only. More rows
//! than images is an error. (The shared `kitti-odometry-seq1` has 51 images and 51 pose rows; its last row has
//! no trailing newline, so `wc -l` counts 50.)

use std::path::{Path, PathBuf};

use ba2det_geom::{PinholeCamera, WorldFromCamera};
use nalgebra::Matrix3x4;

use crate::DatasetError;

/// Image folders tried in order, with the index of the projection matrix of their camera.
const IMAGE_FOLDERS: [(&str, usize); 3] = [("image_0", 0), ("image_l", 0), ("image_2", 2)];

/// One KITTI odometry sequence (see the module docs).
#[derive(Debug, Clone)]
pub struct OdometrySequence {
    /// The camera of the images, sized by the first image.
    pub camera: PinholeCamera,
    /// The image files, sorted by frame number (index *i* is frame *i*).
    pub image_paths: Vec<PathBuf>,
    /// Ground-truth poses for the first `poses.len()` frames, when `poses.txt` exists.
    pub poses: Option<Vec<WorldFromCamera>>,
    /// The projection matrices of `calib.txt` in file order (`P0`, `P1`, …).
    pub projections: Vec<Matrix3x4<f64>>,
}

impl OdometrySequence {
    /// Opens an odometry sequence folder.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] when no image folder or no image is found, the frame numbers are not
    /// `0, 1, 2, …`, the calibration lacks the camera's matrix, or there are more poses than images;
    /// [`DatasetError::Parse`] for malformed `calib.txt`/`poses.txt`; [`DatasetError::Image`] when the first
    /// image's header cannot be read.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let Some((image_dir, p_index)) = IMAGE_FOLDERS
            .iter()
            .map(|(f, i)| (dir.join(f), *i))
            .find(|(d, _)| d.is_dir())
        else {
            return Err(DatasetError::invalid(
                dir,
                "no image folder (image_0/, image_l/ or image_2/)",
            ));
        };
        let frames = super::dataset::list_frames(&image_dir)?;
        if let Some((i, f)) = frames.iter().enumerate().find(|(i, f)| f.index as usize != *i) {
            return Err(DatasetError::invalid(
                &f.image_path,
                format!(
                    "frame numbers must run 0, 1, 2, …; image {i} is numbered {}",
                    f.index
                ),
            ));
        }
        let image_paths: Vec<PathBuf> = frames.into_iter().map(|f| f.image_path).collect();
        let calib_path = dir.join("calib.txt");
        let projections = read_odometry_calib(&calib_path)?;
        let p = projections.get(p_index).ok_or_else(|| {
            DatasetError::invalid(
                &calib_path,
                format!(
                    "no P{p_index} for {:?}",
                    image_dir.file_name().unwrap_or_default()
                ),
            )
        })?;
        let first = &image_paths[0];
        let (width, height) = image::image_dimensions(first).map_err(|e| DatasetError::Image {
            path: first.clone(),
            source: e,
        })?;
        let camera = PinholeCamera::from_projection_matrix(p, width, height)
            .map_err(|e| DatasetError::invalid(&calib_path, format!("P{p_index}: {e}")))?;
        let poses_path = dir.join("poses.txt");
        let poses = if poses_path.is_file() {
            let poses = super::read_poses(&poses_path)?;
            if poses.len() > image_paths.len() {
                return Err(DatasetError::invalid(
                    &poses_path,
                    format!("{} poses for {} images", poses.len(), image_paths.len()),
                ));
            }
            Some(poses)
        } else {
            None
        };
        Ok(Self {
            camera,
            image_paths,
            poses,
            projections,
        })
    }

    /// The pose of frame `index`, when known.
    pub fn pose(&self, index: usize) -> Option<&WorldFromCamera> {
        self.poses.as_ref()?.get(index)
    }
}

/// Reads an odometry `calib.txt`: the projection matrices `P0`, `P1`, … in file order. Lines are `Pk: …` (other
/// keys such as `Tr:` are skipped) or bare rows of 12 numbers, taken as `P0`, `P1`, … in order.
///
/// # Errors
/// [`DatasetError::Io`] when it cannot be read; [`DatasetError::Parse`] for a bad number or a row that is not
/// 12 numbers; [`DatasetError::Invalid`] when it holds no projection matrix.
pub fn read_odometry_calib(path: &Path) -> Result<Vec<Matrix3x4<f64>>, DatasetError> {
    let text = super::read_text(path)?;
    let mut projections = Vec::new();
    for (line, content) in super::content_lines(&text) {
        let starts_with_number =
            content.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '+' || c == '.');
        let (field, numbers) = if starts_with_number {
            (format!("P{}", projections.len()), content)
        } else {
            let (key, rest) = super::calib::split_key(content);
            if key != format!("P{}", projections.len()) {
                continue;
            }
            (key.to_owned(), rest)
        };
        let values = super::parse_numbers(numbers, path, line, &field)?;
        if values.len() != 12 {
            return Err(DatasetError::parse(
                path,
                line,
                field,
                format!("expected 12 numbers, found {}", values.len()),
            ));
        }
        projections.push(Matrix3x4::from_row_slice(&values));
    }
    if projections.is_empty() {
        return Err(DatasetError::invalid(
            path,
            "no projection matrix (P0: … or a row of 12 numbers)",
        ));
    }
    Ok(projections)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DATA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-odometry-seq1"
    );

    #[test]
    fn shared_odometry_sequence_opens() {
        let dir = Path::new(DATA);
        if !dir.is_dir() {
            eprintln!("skipped: {} is absent", dir.display());
            return;
        }
        let seq = OdometrySequence::open(dir).unwrap();
        assert_eq!(seq.image_paths.len(), 51);
        assert_eq!((seq.camera.width, seq.camera.height), (1226, 370));
        let k = seq.camera.intrinsics;
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (707.0912, 707.0912, 601.8873, 183.1104));
        assert_eq!(seq.camera.offset.norm(), 0.0, "P0 is the reference camera");
        assert_eq!(seq.projections.len(), 2);
        // P1 = K [I | (−b, 0, 0)] with a 0.537 m baseline.
        let baseline = -seq.projections[1][(0, 3)] / k.fx;
        assert!((baseline - 0.5372).abs() < 1e-3, "baseline {baseline} m");
        assert_eq!(seq.poses.as_ref().unwrap().len(), 51);
        assert!(seq.pose(50).unwrap().translation().z > 50.0);
        assert!(seq.pose(51).is_none());
    }

    fn write_layout(dir: &Path, images: usize, poses: usize, calib: &str) {
        let image = image::RgbImage::new(8, 6);
        for i in 0..images {
            crate::io::write_png_atomic(&dir.join(format!("image_2/{i:06}.png")), &image).unwrap();
        }
        std::fs::write(dir.join("calib.txt"), calib).unwrap();
        let identity = WorldFromCamera::identity();
        crate::kitti::write_poses(&dir.join("poses.txt"), &vec![identity; poses]).unwrap();
    }

    const NAMED: &str = "P0: 7 0 4 0 0 7 3 0 0 0 1 0\nP1: 7 0 4 -3.5 0 7 3 0 0 0 1 0\nP2: 7 0 4 0.7 0 7 3 0 0 0 1 0\n\
                         P3: 7 0 4 -2.8 0 7 3 0 0 0 1 0\nTr: 1 0 0 0 0 1 0 0 0 0 1 0\n";

    #[test]
    fn named_calibration_and_fewer_poses_than_images_are_accepted() {
        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), 3, 2, NAMED);
        let seq = OdometrySequence::open(dir.path()).unwrap();
        assert_eq!(seq.projections.len(), 4, "Tr is not a projection");
        assert!(
            (seq.camera.offset.x - 0.1).abs() < 1e-12,
            "image_2 uses P2: offset {}",
            seq.camera.offset
        );
        assert_eq!(seq.poses.as_ref().unwrap().len(), 2);
        assert!(seq.pose(2).is_none());
    }

    #[test]
    fn inconsistent_odometry_folders_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), 2, 3, NAMED);
        let err = OdometrySequence::open(dir.path()).unwrap_err();
        assert!(err.to_string().contains("3 poses for 2 images"), "{err}");

        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), 2, 2, "P0: 7 0 4 0 0 7 3 0 0 0 1 0\n");
        let err = OdometrySequence::open(dir.path()).unwrap_err();
        assert!(err.to_string().contains("no P2"), "{err}");

        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), 2, 2, "7 0 4 0 0 7 3 0 0 0 1\n");
        let err = OdometrySequence::open(dir.path()).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 1, field, .. } if field == "P0"),
            "{err}"
        );

        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), 2, 0, NAMED);
        std::fs::rename(
            dir.path().join("image_2/000001.png"),
            dir.path().join("image_2/000005.png"),
        )
        .unwrap();
        let err = OdometrySequence::open(dir.path()).unwrap_err();
        assert!(err.to_string().contains("numbered 5"), "{err}");

        let dir = tempfile::tempdir().unwrap();
        let err = OdometrySequence::open(dir.path()).unwrap_err();
        assert!(err.to_string().contains("no image folder"), "{err}");
    }
}
