//! The KITTI tracking folder layout as a whole.
//!
//! ```text
//! ROOT/
//!   image_02/SSSS/NNNNNN.png   frames of sequence SSSS (the file number is the frame index)
//!   label_02/SSSS.txt          tracking labels (optional: a video without labels loads with none)
//!   calib/SSSS.txt             calibration (required)
//!   poses/SSSS.txt             camera-to-world poses, one per frame index from 0 (optional) …
//!   oxts/SSSS.txt              … or GPS/IMU packets converted to such poses (used when poses/ has none)
//!   meta/SSSS.json             optional per-track facts (SequenceMeta)
//! ```
//!
//! A KITTI raw drive folder (`DATE/DATE_drive_NNNN_sync`, see [`super::raw`]) opens through the same type as a
//! dataset of one sequence `NNNN`: its frames come from `image_02/data/`, its calibration from the three files
//! one level up, its poses from `oxts/data/`, and its 2D boxes, labels and meta from `label_02/NNNN.txt`,
//! `poses/NNNN.txt` and `meta/NNNN.json` inside the drive folder, as above.
//!
//! The image size is read from the header of the first image of a sequence; a sequence without images is an
//! error naming its folder (no default size is guessed: KITTI sequences differ, 1224–1242 × 370–376).
//! Frames may be a subset of the indices the labels mention (the shared test data holds 3 frames of 0001).

use std::path::{Path, PathBuf};

use ba2det_geom::{PinholeCamera, WorldFromCamera};

use super::{SequenceMeta, TrackedObject, TrackingCalib};
use crate::DatasetError;

/// Image extensions a frame may have (the workspace decodes PNG and JPEG).
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// One frame of a sequence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Frame index (the number in the file name).
    pub index: u32,
    /// The image file.
    pub image_path: PathBuf,
}

/// One loaded sequence: frames, calibration, labels and, when available, ego poses and meta data.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Sequence name (`SSSS`).
    pub name: String,
    /// The `image_02` camera, sized by the first image.
    pub camera: PinholeCamera,
    /// The full calibration.
    pub calib: TrackingCalib,
    /// Frames, sorted by index.
    pub frames: Vec<Frame>,
    /// All label lines, in file order.
    pub labels: Vec<TrackedObject>,
    /// Camera poses (`poses[i]` is the pose of frame index `i`), from `poses/` or else `oxts/`.
    pub poses: Option<Vec<WorldFromCamera>>,
    /// `meta/SSSS.json`, when present.
    pub meta: Option<SequenceMeta>,
}

impl Sequence {
    /// The labels of frame `index`, in file order.
    pub fn labels_in_frame(&self, index: u32) -> Vec<&TrackedObject> {
        self.labels.iter().filter(|l| l.frame == index).collect()
    }

    /// The pose of frame `index`, when poses are known for it.
    pub fn pose(&self, index: u32) -> Option<&WorldFromCamera> {
        self.poses.as_ref()?.get(index as usize)
    }
}

/// Which folder layout a [`TrackingDataset`] was opened from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DatasetLayout {
    /// The KITTI tracking layout (`image_02/SSSS/`, `calib/SSSS.txt`, …).
    Tracking,
    /// A KITTI raw drive folder: one sequence, calibration one level up (see [`super::raw`]).
    RawDrive,
}

/// A KITTI tracking dataset folder, or a KITTI raw drive read as one (see the module docs).
#[derive(Debug, Clone)]
pub struct TrackingDataset {
    root: PathBuf,
    names: Vec<String>,
    layout: DatasetLayout,
}

impl TrackingDataset {
    /// Opens `root` and lists its sequences: the stems of `label_02/*.txt` and the folders `image_02/*/`; a
    /// KITTI raw drive folder (with `image_02/data/`) has the one sequence named after its drive number.
    ///
    /// # Errors
    /// [`DatasetError::Io`] when `root` or one of those folders cannot be listed; [`DatasetError::Invalid`] when
    /// no sequence is found.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        if !root.is_dir() {
            return Err(DatasetError::invalid(
                root,
                "not a folder (expected a KITTI tracking layout or a KITTI raw drive)",
            ));
        }
        if super::raw::is_raw_drive(root) {
            return Ok(Self {
                root: root.to_path_buf(),
                names: vec![super::raw::raw_sequence_name(root)],
                layout: DatasetLayout::RawDrive,
            });
        }
        let mut names = Vec::new();
        let labels = root.join("label_02");
        if labels.is_dir() {
            for entry in list_dir(&labels)? {
                if entry.is_file() && entry.extension().is_some_and(|e| e == "txt") {
                    names.extend(entry.file_stem().and_then(|s| s.to_str()).map(str::to_owned));
                }
            }
        }
        let images = root.join("image_02");
        if images.is_dir() {
            for entry in list_dir(&images)? {
                if entry.is_dir() {
                    names.extend(entry.file_name().and_then(|s| s.to_str()).map(str::to_owned));
                }
            }
        }
        names.sort();
        names.dedup();
        if names.is_empty() {
            return Err(DatasetError::invalid(
                root,
                "no sequence found: no label_02/*.txt and no image_02/*/ folder",
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
            names,
            layout: DatasetLayout::Tracking,
        })
    }

    /// The layout the dataset was opened from.
    pub fn layout(&self) -> &DatasetLayout {
        &self.layout
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Sequence names, sorted.
    pub fn sequence_names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// The path of `folder/name.ext` in this dataset (for example `("label_02", "0001", "txt")`).
    pub fn file(&self, folder: &str, name: &str, ext: &str) -> PathBuf {
        self.root.join(folder).join(format!("{name}.{ext}"))
    }

    /// The image folder of sequence `name` (`image_02/data` in a raw drive).
    pub fn image_dir(&self, name: &str) -> PathBuf {
        match self.layout {
            DatasetLayout::Tracking => self.root.join("image_02").join(name),
            DatasetLayout::RawDrive => super::raw::raw_image_dir(&self.root),
        }
    }

    /// The calibration of sequence `name`: `calib/SSSS.txt`, or a raw drive's three files one level up.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] naming a missing file; the readers' errors for malformed ones.
    pub fn calib(&self, name: &str) -> Result<(TrackingCalib, PathBuf), DatasetError> {
        if self.layout == DatasetLayout::RawDrive {
            let dir = super::raw::raw_calib_dir(&self.root)?;
            return Ok((
                super::raw::read_raw_calib(&self.root)?,
                dir.join(super::raw::CAM_TO_CAM_FILE),
            ));
        }
        let calib_path = self.file("calib", name, "txt");
        if !calib_path.is_file() {
            return Err(DatasetError::invalid(
                &calib_path,
                format!("sequence {name} has no calibration file"),
            ));
        }
        Ok((super::read_calib(&calib_path)?, calib_path))
    }

    /// Loads sequence `name` (see the module docs for what is required).
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] for an unknown name, a missing or empty image folder, a missing calibration, an
    /// image whose file name is not a frame number, or a P2 that is not `K [I | t]`; [`DatasetError::Image`]
    /// when the first image's header cannot be read; the readers' errors for malformed files.
    pub fn load_sequence(&self, name: &str) -> Result<Sequence, DatasetError> {
        if !self.names.iter().any(|n| n == name) {
            return Err(DatasetError::invalid(
                &self.root,
                format!("no sequence {name:?}; known: {}", self.names.join(", ")),
            ));
        }
        let (calib, calib_path) = self.calib(name)?;
        let frames = list_frames(&self.image_dir(name))?;
        let (width, height) = check_image_sizes(&frames)?;
        let camera = calib
            .camera(width, height)
            .map_err(|e| DatasetError::invalid(&calib_path, e.to_string()))?;
        let label_path = self.file("label_02", name, "txt");
        let labels = if label_path.is_file() {
            let numbered = super::tracking::read_numbered_tracking_labels(&label_path)?;
            check_labels(&numbered, &label_path, &frames, width, height)?;
            numbered.into_iter().map(|(_, label)| label).collect()
        } else {
            Vec::new()
        };
        let poses_path = self.file("poses", name, "txt");
        let oxts_path = self.file("oxts", name, "txt");
        let raw_oxts = match self.layout {
            DatasetLayout::RawDrive => super::raw::read_raw_oxts(&self.root)?,
            DatasetLayout::Tracking => None,
        };
        let poses = if poses_path.is_file() {
            let poses = super::read_poses(&poses_path)?;
            check_pose_rows(poses.len(), &poses_path, &frames, "pose")?;
            Some(poses)
        } else if let Some(packets) = raw_oxts {
            Some(super::poses_from_oxts(&packets, &calib))
        } else if oxts_path.is_file() {
            let packets = super::read_oxts(&oxts_path)?;
            check_pose_rows(packets.len(), &oxts_path, &frames, "OXTS packet")?;
            let poses = super::poses_from_oxts(&packets, &calib);
            if let Some(i) = poses
                .iter()
                .position(|p| !p.to_matrix3x4().iter().all(|v| v.is_finite()))
            {
                return Err(DatasetError::invalid(
                    &oxts_path,
                    format!(
                        "the pose of frame {i} from these packets and {} is not finite",
                        calib_path.display()
                    ),
                ));
            }
            Some(poses)
        } else {
            None
        };
        let meta_path = self.file("meta", name, "json");
        let meta = if meta_path.is_file() {
            Some(crate::io::read_json(&meta_path)?)
        } else {
            None
        };
        Ok(Sequence {
            name: name.to_owned(),
            camera,
            calib,
            frames,
            labels,
            poses,
            meta,
        })
    }
}

/// The size of the sequence's images, read from every image's header: all must have the size of the first.
///
/// # Errors
/// [`DatasetError::Image`] naming an image whose header cannot be read (empty, not an image, truncated before
/// its size); [`DatasetError::Invalid`] naming the first image of another size, with both sizes.
fn check_image_sizes(frames: &[Frame]) -> Result<(u32, u32), DatasetError> {
    let size_of = |path: &Path| {
        image::image_dimensions(path).map_err(|e| DatasetError::Image {
            path: path.into(),
            source: e,
        })
    };
    let Some(first) = frames.first() else {
        return Err(DatasetError::invalid("", "a sequence without frames"));
    };
    let size = size_of(&first.image_path)?;
    for frame in &frames[1..] {
        let other = size_of(&frame.image_path)?;
        if other != size {
            return Err(DatasetError::invalid(
                &frame.image_path,
                format!(
                    "frame {} is {}×{} pixels, but the sequence's first image {} is {}×{} (every frame of a \
                     sequence must have one size)",
                    frame.index,
                    other.0,
                    other.1,
                    first.image_path.display(),
                    size.0,
                    size.1
                ),
            ));
        }
    }
    Ok(size)
}

/// Checks the labels of a sequence against its images: every 2D box has a positive width and height and
/// overlaps the `width` × `height` image, known 3D sizes are positive, and — when the image folder holds the
/// whole video (frames `0..=N` without a gap) — no label names a frame past the last image. A folder with gaps
/// is a sample of the video (as the shared test data is), whose labels may go on past its last image.
///
/// # Errors
/// [`DatasetError::Parse`] naming the file, the line and the field.
fn check_labels(
    labels: &[(usize, TrackedObject)],
    path: &Path,
    frames: &[Frame],
    width: u32,
    height: u32,
) -> Result<(), DatasetError> {
    let last = frames.last().map_or(0, |f| f.index);
    let whole_video = frames.iter().enumerate().all(|(i, f)| f.index as usize == i);
    let (w, h) = (f64::from(width), f64::from(height));
    for (line, label) in labels {
        let line = *line;
        let b = &label.object.bbox;
        let corners = format!("[{}, {}, {}, {}]", b.x1, b.y1, b.x2, b.y2);
        if b.x2 < b.x1 || b.y2 < b.y1 {
            let field = if b.x2 < b.x1 { "bbox_right" } else { "bbox_bottom" };
            return Err(DatasetError::parse(
                path,
                line,
                field,
                format!("negative size: box {corners} has its right/bottom edge before its left/top edge"),
            ));
        }
        if b.x2 == b.x1 || b.y2 == b.y1 {
            return Err(DatasetError::parse(
                path,
                line,
                if b.x2 == b.x1 { "bbox_right" } else { "bbox_bottom" },
                format!(
                    "zero area: box {corners} is {} × {} pixels",
                    b.x2 - b.x1,
                    b.y2 - b.y1
                ),
            ));
        }
        if b.x2 <= 0.0 || b.y2 <= 0.0 || b.x1 >= w || b.y1 >= h {
            return Err(DatasetError::parse(
                path,
                line,
                "bbox_left",
                format!("box {corners} lies outside the {width}×{height} image"),
            ));
        }
        let d = &label.object.dimensions;
        for (field, value) in [("height", d.height), ("width", d.width), ("length", d.length)] {
            // KITTI's own files write -1000 for an unknown size, its 2D detection results -1.
            let unknown = (value - super::UNKNOWN_3D).abs() < 1e-6 || value == -1.0;
            if value <= 0.0 && !unknown {
                return Err(DatasetError::parse(
                    path,
                    line,
                    field,
                    format!(
                        "3D size {value} m is not positive (KITTI writes {} or -1 for unknown)",
                        super::UNKNOWN_3D
                    ),
                ));
            }
        }
        if whole_video && label.frame > last {
            return Err(DatasetError::parse(
                path,
                line,
                "frame",
                format!(
                    "frame {} is past the last image (frame {last}) of the sequence's image folder",
                    label.frame
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that a pose source (`poses/SSSS.txt` or `oxts/SSSS.txt`) has a row for every frame of the sequence.
///
/// # Errors
/// [`DatasetError::Invalid`] naming the file, its row count and the first frame without a row.
fn check_pose_rows(rows: usize, path: &Path, frames: &[Frame], what: &str) -> Result<(), DatasetError> {
    match frames.iter().find(|f| f.index as usize >= rows) {
        Some(frame) => Err(DatasetError::invalid(
            path,
            format!(
                "{rows} {what} rows, but the image folder has frame {} (one row per frame index from 0 is needed)",
                frame.index
            ),
        )),
        None => Ok(()),
    }
}

/// The entries of a folder, sorted.
fn list_dir(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut entries = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        entries.push(entry.map_err(|e| DatasetError::io(dir, e))?.path());
    }
    entries.sort();
    Ok(entries)
}

/// The frames of an image folder (`NNNNNN.png`), sorted by index; an error when there are none.
///
/// # Errors
/// [`DatasetError::Invalid`] naming the folder when it is missing or holds no image, or naming an image whose
/// stem is not a frame number; [`DatasetError::Io`] when it cannot be listed.
pub fn list_frames(dir: &Path) -> Result<Vec<Frame>, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::invalid(
            dir,
            "image folder missing (the image size is read from the first image)",
        ));
    }
    let mut frames = Vec::new();
    for path in list_dir(dir)? {
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if !path.is_file() || !is_image {
            continue;
        }
        let index = path
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse::<u32>().ok())
            .ok_or_else(|| {
                DatasetError::invalid(
                    &path,
                    "image file name is not a frame number (expected NNNNNN.png or NNNNNN.jpg)",
                )
            })?;
        frames.push(Frame {
            index,
            image_path: path,
        });
    }
    if frames.is_empty() {
        return Err(DatasetError::invalid(
            dir,
            "image folder holds no PNG or JPEG image (the image size is read from the first image)",
        ));
    }
    frames.sort_by_key(|f| f.index);
    if let Some(pair) = frames.windows(2).find(|w| w[0].index == w[1].index) {
        return Err(DatasetError::invalid(
            dir,
            format!(
                "two images for frame {}: {:?} and {:?}",
                pair[0].index, pair[0].image_path, pair[1].image_path
            ),
        ));
    }
    Ok(frames)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kitti::{KittiObject, ObjectClass, TrackMeta};
    use ba2det_geom::{Box2d, Intrinsics};
    use nalgebra::Vector3;

    const DATA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels"
    );

    /// The camera of the tiny test layout.
    pub(crate) fn tiny_camera() -> PinholeCamera {
        let mut camera = PinholeCamera::new(
            Intrinsics {
                fx: 50.0,
                fy: 50.0,
                cx: 15.5,
                cy: 9.5,
            },
            32,
            20,
        );
        camera.offset = Vector3::new(0.06, 0.0, 0.0);
        camera
    }

    /// Writes a 3-frame sequence `0007` (frames 0–2, 32×20 images) with labels, poses and meta into `root`.
    pub(crate) fn write_tiny_layout(root: &Path) -> Vec<TrackedObject> {
        let image = image::RgbImage::from_fn(32, 20, |x, y| image::Rgb([x as u8 * 8, y as u8 * 12, 99]));
        for i in 0..3 {
            crate::io::write_png_atomic(&root.join(format!("image_02/0007/{i:06}.png")), &image).unwrap();
        }
        let labels: Vec<TrackedObject> = (0..3)
            .map(|i| TrackedObject {
                frame: i,
                track_id: 4,
                object: KittiObject::new_2d(ObjectClass::Car, Box2d::new(2.0 + i as f64, 3.0, 12.0, 15.0)),
            })
            .collect();
        crate::kitti::write_tracking_labels(&root.join("label_02/0007.txt"), &labels).unwrap();
        crate::kitti::write_calib(
            &root.join("calib/0007.txt"),
            &TrackingCalib::from_camera(&tiny_camera()),
        )
        .unwrap();
        let poses: Vec<WorldFromCamera> = (0..3)
            .map(|i| {
                WorldFromCamera::from_parts(nalgebra::Rotation3::identity(), Vector3::new(0.0, 0.0, i as f64))
            })
            .collect();
        crate::kitti::write_poses(&root.join("poses/0007.txt"), &poses).unwrap();
        let meta = SequenceMeta {
            tracks: vec![TrackMeta {
                track_id: 4,
                class: ObjectClass::Car,
                moving: true,
            }],
        };
        crate::io::write_json_atomic(&root.join("meta/0007.json"), &meta).unwrap();
        labels
    }

    #[test]
    fn tiny_layout_loads_with_everything() {
        let dir = tempfile::tempdir().unwrap();
        let labels = write_tiny_layout(dir.path());
        let dataset = TrackingDataset::open(dir.path()).unwrap();
        assert_eq!(dataset.sequence_names(), vec!["0007".to_owned()]);
        let seq = dataset.load_sequence("0007").unwrap();
        assert_eq!((seq.camera.width, seq.camera.height), (32, 20));
        assert_eq!(seq.camera.intrinsics, tiny_camera().intrinsics);
        assert!(
            (seq.camera.offset - tiny_camera().offset).norm() < 1e-12,
            "{:?}",
            seq.camera.offset
        );
        assert_eq!(
            seq.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert_eq!(seq.labels, labels);
        assert_eq!(seq.labels_in_frame(1), vec![&labels[1]]);
        assert!(seq.labels_in_frame(9).is_empty());
        let poses = seq.poses.as_ref().unwrap();
        assert_eq!(poses.len(), 3);
        assert!((seq.pose(2).unwrap().translation().z - 2.0).abs() < 1e-12);
        assert_eq!(seq.meta.as_ref().unwrap().is_moving(4), Some(true));
    }

    #[test]
    fn oxts_are_used_when_there_is_no_pose_file() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        std::fs::remove_file(dir.path().join("poses/0007.txt")).unwrap();
        let dataset = TrackingDataset::open(dir.path()).unwrap();
        assert!(dataset.load_sequence("0007").unwrap().poses.is_none());
        let packets: Vec<_> = (0..3)
            .map(|i| {
                let lat = 49.0 + (i as f64 / crate::kitti::oxts::EARTH_RADIUS).to_degrees();
                crate::kitti::OxtsPacket::at(lat, 8.4, 110.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2)
            })
            .collect();
        crate::kitti::oxts::write_oxts(&dir.path().join("oxts/0007.txt"), &packets).unwrap();
        let seq = dataset.load_sequence("0007").unwrap();
        let t = seq.pose(2).unwrap().translation();
        assert!((t - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-4, "{t}");
    }

    #[test]
    fn missing_pieces_give_errors_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        assert!(
            TrackingDataset::open(dir.path())
                .unwrap_err()
                .to_string()
                .contains("no sequence found")
        );
        write_tiny_layout(dir.path());
        let dataset = TrackingDataset::open(dir.path()).unwrap();
        let err = dataset.load_sequence("0008").unwrap_err();
        assert!(
            err.to_string().contains("no sequence \"0008\"; known: 0007"),
            "{err}"
        );

        std::fs::write(dir.path().join("image_02/0007/notes.png"), b"x").unwrap();
        let err = dataset.load_sequence("0007").unwrap_err();
        assert!(
            err.to_string().contains("notes.png") && err.to_string().contains("frame number"),
            "{err}"
        );
        std::fs::remove_file(dir.path().join("image_02/0007/notes.png")).unwrap();

        std::fs::write(dir.path().join("image_02/0007/000000.png"), b"not a png").unwrap();
        let err = dataset.load_sequence("0007").unwrap_err();
        assert!(
            matches!(err, DatasetError::Image { .. }) && err.to_string().contains("000000.png"),
            "{err}"
        );

        std::fs::remove_dir_all(dir.path().join("image_02")).unwrap();
        let err = dataset.load_sequence("0007").unwrap_err();
        assert!(
            err.to_string().contains("image_02/0007") && err.to_string().contains("missing"),
            "{err}"
        );

        std::fs::remove_file(dir.path().join("calib/0007.txt")).unwrap();
        let err = dataset.load_sequence("0007").unwrap_err();
        assert!(err.to_string().contains("calib/0007.txt"), "{err}");
    }

    #[test]
    fn a_frame_of_another_size_is_named_with_both_sizes() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        let other = image::RgbImage::new(30, 20);
        crate::io::write_png_atomic(&dir.path().join("image_02/0007/000002.png"), &other).unwrap();
        let err = TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0007")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("000002.png")
                && err.contains("frame 2 is 30×20")
                && err.contains("000000.png is 32×20"),
            "{err}"
        );
    }

    /// The parse error of loading the tiny layout with label line 2 replaced by `line`.
    fn label_error(line: &str) -> (usize, String, String) {
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        let path = dir.path().join("label_02/0007.txt");
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines[1] = line;
        std::fs::write(&path, lines.join("\n")).unwrap();
        match TrackingDataset::open(dir.path()).unwrap().load_sequence("0007") {
            Err(DatasetError::Parse {
                line, field, reason, ..
            }) => (line, field, reason),
            other => panic!("expected a parse error for {line:?}, got {other:?}"),
        }
    }

    #[test]
    fn boxes_without_area_outside_the_image_or_past_the_last_frame_are_named_with_their_line() {
        let label = |frame: u32, b: Box2d, hwl: [f64; 3]| {
            let mut object = KittiObject::new_2d(ObjectClass::Car, b);
            object.dimensions = ba2det_geom::Dimensions::new(hwl[0], hwl[1], hwl[2]);
            TrackedObject {
                frame,
                track_id: 4,
                object,
            }
            .to_tracking_line()
        };
        let unknown = [super::super::UNKNOWN_3D; 3];
        let cases = [
            (
                label(1, Box2d::new(5.0, 3.0, 4.0, 9.0), unknown),
                "bbox_right",
                "negative size",
            ),
            (
                label(1, Box2d::new(5.0, 9.0, 8.0, 9.0), unknown),
                "bbox_bottom",
                "zero area",
            ),
            (
                label(1, Box2d::new(40.0, 3.0, 50.0, 9.0), unknown),
                "bbox_left",
                "outside the 32×20 image",
            ),
            (
                label(1, Box2d::new(2.0, -9.0, 8.0, -1.0), unknown),
                "bbox_left",
                "outside",
            ),
            (
                label(1, Box2d::new(2.0, 3.0, 8.0, 9.0), [1.5, -1.6, 3.9]),
                "width",
                "not positive",
            ),
            (
                label(3, Box2d::new(2.0, 3.0, 8.0, 9.0), unknown),
                "frame",
                "past the last image (frame 2)",
            ),
        ];
        for (line, field, reason) in cases {
            let (at, f, r) = label_error(&line);
            assert_eq!((at, f.as_str()), (2, field), "{line}: {r}");
            assert!(r.contains(reason), "{line}: {r}");
        }
        // A box across the image edge is a truncated object, not an error.
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        let path = dir.path().join("label_02/0007.txt");
        std::fs::write(&path, label(1, Box2d::new(-3.0, 2.0, 10.0, 25.0), unknown)).unwrap();
        TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0007")
            .unwrap();
    }

    #[test]
    fn labels_past_the_last_image_of_a_sampled_folder_are_kept() {
        // Frames 0 and 2 only: a sample of the video, whose labels may go on (as in the shared KITTI data).
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        std::fs::remove_file(dir.path().join("image_02/0007/000001.png")).unwrap();
        let path = dir.path().join("label_02/0007.txt");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("9 4 Car 0 0 -10 2 3 8 9 -1000 -1000 -1000 -1000 -1000 -1000 -10\n");
        std::fs::write(&path, text).unwrap();
        let seq = TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0007")
            .unwrap();
        assert_eq!(seq.labels_in_frame(9).len(), 1);
    }

    #[test]
    fn a_pose_file_without_a_row_for_every_frame_is_named() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        let path = dir.path().join("poses/0007.txt");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.lines().take(2).collect::<Vec<_>>().join("\n")).unwrap();
        let err = TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0007")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("poses/0007.txt") && err.contains("2 pose rows") && err.contains("frame 2"),
            "{err}"
        );
    }

    #[test]
    fn malformed_label_file_fails_the_load_with_its_line() {
        let dir = tempfile::tempdir().unwrap();
        write_tiny_layout(dir.path());
        let path = dir.path().join("label_02/0007.txt");
        let text = std::fs::read_to_string(&path).unwrap().replacen("Car", "car", 2);
        std::fs::write(&path, text).unwrap();
        let err = TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0007")
            .unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 1, field, .. } if field == "type"),
            "{err}"
        );
    }

    #[test]
    fn shared_kitti_sequence_0001_loads_its_three_frames() {
        let root = Path::new(DATA);
        if !root.is_dir() {
            eprintln!("skipped: {} is absent", root.display());
            return;
        }
        let dataset = TrackingDataset::open(root).unwrap();
        let names = dataset.sequence_names();
        assert_eq!(names.len(), 21, "{names:?}");
        let seq = dataset.load_sequence("0001").unwrap();
        assert_eq!((seq.camera.width, seq.camera.height), (1242, 375));
        assert_eq!(
            seq.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![10, 15, 20]
        );
        assert_eq!(seq.labels_in_frame(10).len(), 16);
        assert_eq!(
            seq.labels_in_frame(10)
                .iter()
                .filter(|o| o.object.class == ObjectClass::Car)
                .count(),
            9
        );
        assert!(seq.poses.is_none() && seq.meta.is_none());
        // Every labelled 3D box in frame 10 projects inside (or across the edge of) the image, near its 2D box.
        for label in seq.labels_in_frame(10) {
            let Some(box3d) = label.object.box3d() else {
                continue;
            };
            let projected = box3d.project_to_image(&seq.camera).unwrap();
            let iou = projected.iou(&label.object.bbox);
            assert!(
                iou > 0.5,
                "track {}: projected {projected:?} vs label {:?}: IoU {iou:.3}",
                label.track_id,
                label.object.bbox
            );
        }
        let seq16 = dataset.load_sequence("0016").unwrap();
        assert_eq!((seq16.camera.width, seq16.camera.height), (1224, 370));
        // Sequence 0000 has labels but no images here: the loader says which folder is missing.
        let err = dataset.load_sequence("0000").unwrap_err();
        assert!(err.to_string().contains("image_02/0000"), "{err}");
    }
}
