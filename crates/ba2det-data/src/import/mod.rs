//! Importing a user's video: a folder of frames plus 2D boxes from an annotation tool or a 2D detector /
//! tracker become a dataset every stage reads.
//!
//! ```text
//! IMAGES/*.png|*.jpg   the frames, in file-name order (frame 0 is the first name)
//! BOXES                MOT Challenge text ([`mot`]) or COCO-style JSON ([`coco`])
//! camera               a KITTI tracking calibration file (P2), a KITTI raw calib_cam_to_cam.txt (P_rect_02),
//!                      or fx, fy, cx, cy
//!        │
//!        ▼
//! OUT/image_02/0000/NNNNNN.png|jpg   the frames, copied byte for byte and numbered from 0
//! OUT/calib/0000.txt                 the camera as a KITTI tracking calibration (TrackingCalib::from_camera)
//! OUT/label_02/0000.txt              the boxes as KITTI tracking labels (3D fields unknown)
//! ```
//!
//! The output is built in a temporary folder beside `OUT` and renamed into place at the end, so a failed import
//! leaves nothing. An existing `OUT` is refused, except a KITTI raw drive folder: then only its box file
//! `DRIVE/label_02/NNNN.txt` is written (atomically), because a raw drive's frames, calibration and poses are
//! read where KITTI put them ([`crate::kitti::raw`]).

pub mod coco;
pub mod mot;

use std::path::{Path, PathBuf};

use ba2det_geom::{Box2d, Intrinsics, PinholeCamera};

use crate::DatasetError;
use crate::kitti::dataset::IMAGE_EXTENSIONS;
use crate::kitti::{KittiObject, ObjectClass, TrackedObject, TrackingCalib, raw};

pub use coco::{CocoBoxes, class_of_category, read_coco};
pub use mot::read_mot;

/// The name under which [`ImportReport::skipped`] counts boxes of no area inside the image.
pub const EMPTY_BOXES: &str = "empty or outside the image";

/// The sequence name of an imported video.
pub const IMPORTED_SEQUENCE: &str = "0000";

/// One 2D box read from a box file.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedBox {
    /// Frame index, 0-based, into the image folder sorted by name.
    pub frame: u32,
    /// Track id, or −1 when the box has none.
    pub track_id: i64,
    /// The box, pixels.
    pub bbox: Box2d,
    /// The box's class when the file says (COCO categories), else `None`.
    pub class: Option<ObjectClass>,
    /// The 1-based line of the file it came from (for messages).
    pub line: usize,
}

/// The format of a box file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxFormat {
    /// MOT Challenge text.
    Mot,
    /// COCO-style JSON.
    Coco,
}

impl BoxFormat {
    /// The format a file name suggests: `.json` is COCO, anything else MOT.
    pub fn from_path(path: &Path) -> Self {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
            Self::Coco
        } else {
            Self::Mot
        }
    }
}

/// Where the camera of an imported video comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// A KITTI tracking calibration file (`P2`) or a KITTI raw `calib_cam_to_cam.txt` (`P_rect_02`).
    Calib(PathBuf),
    /// Pinhole intrinsics, pixels.
    Intrinsics(Intrinsics),
}

/// What to import.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// The folder of frames (PNG or JPEG), in file-name order.
    pub images: PathBuf,
    /// The box file.
    pub boxes: PathBuf,
    /// Its format.
    pub format: BoxFormat,
    /// The camera; `None` is allowed only when `out` is a KITTI raw drive.
    pub camera: Option<CameraSource>,
    /// The dataset folder to create (or a KITTI raw drive folder to add boxes to).
    pub out: PathBuf,
    /// With MOT boxes, the class of every box (default `Car`); with COCO boxes, keep only this class.
    pub class: Option<ObjectClass>,
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The dataset (or raw drive) folder.
    pub out: PathBuf,
    /// The label file written.
    pub label_file: PathBuf,
    /// Frames in the image folder.
    pub frames: usize,
    /// Boxes written.
    pub boxes: usize,
    /// Distinct track ids among them (−1 not counted).
    pub tracks: usize,
    /// Boxes left out, by reason: COCO categories without a KITTI class or not the asked class (by name), and
    /// boxes of no area once clipped to the image ([`EMPTY_BOXES`]).
    pub skipped: Vec<(String, usize)>,
}

impl std::fmt::Display for ImportReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames, {} boxes in {} tracks → {}",
            self.frames,
            self.boxes,
            self.tracks,
            self.label_file.display()
        )?;
        for (name, count) in &self.skipped {
            write!(f, "; skipped {count} boxes of {name:?}")?;
        }
        Ok(())
    }
}

/// The frames of an image folder: its PNG and JPEG files sorted by name.
///
/// # Errors
/// [`DatasetError::Invalid`] naming the folder when it is missing or holds no such image; [`DatasetError::Io`]
/// when it cannot be listed.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::invalid(dir, "image folder missing"));
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let path = entry.map_err(|e| DatasetError::io(dir, e))?.path();
        let image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if path.is_file() && image {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(DatasetError::invalid(
            dir,
            "image folder holds no PNG or JPEG image",
        ));
    }
    Ok(files)
}

/// Reads the camera of `source` for images of `width` × `height`.
///
/// # Errors
/// The calibration readers' errors naming the file.
pub fn camera_of(source: &CameraSource, width: u32, height: u32) -> Result<PinholeCamera, DatasetError> {
    match source {
        CameraSource::Intrinsics(k) => {
            let valid = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) && k.fx > 0.0 && k.fy > 0.0;
            if !valid {
                return Err(DatasetError::invalid(
                    "--intrinsics",
                    format!("fx, fy must be positive and all finite, got {k:?}"),
                ));
            }
            Ok(PinholeCamera::new(*k, width, height))
        }
        CameraSource::Calib(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
            let raw = text.lines().any(|l| l.trim_start().starts_with("P_rect_02"));
            // A new dataset keeps only the camera (its calibration file is written from it), so a raw
            // `calib_cam_to_cam.txt` needs no velo / IMU files beside it.
            let calib = if raw {
                raw_camera_only(&text, path)?
            } else {
                crate::kitti::calib::parse_calib(&text, path)?
            };
            calib
                .camera(width, height)
                .map_err(|e| DatasetError::invalid(path, e.to_string()))
        }
    }
}

/// A calibration from a lone `calib_cam_to_cam.txt`: its `P_rect_02` as the camera, the rest as
/// [`TrackingCalib::from_camera`] makes it.
fn raw_camera_only(text: &str, path: &Path) -> Result<TrackingCalib, DatasetError> {
    for (i, line) in text.lines().enumerate() {
        let (key, rest) = crate::kitti::calib::split_key(line);
        if key != "P_rect_02" {
            continue;
        }
        let numbers = crate::kitti::parse_numbers(rest, path, i + 1, key)?;
        if numbers.len() != 12 {
            return Err(DatasetError::parse(
                path,
                i + 1,
                key,
                format!("expected 12 numbers, found {}", numbers.len()),
            ));
        }
        let p2 = nalgebra::Matrix3x4::from_row_slice(&numbers);
        let camera = PinholeCamera::from_projection_matrix(&p2, 1, 1)
            .map_err(|e| DatasetError::invalid(path, e.to_string()))?;
        return Ok(TrackingCalib::from_camera(&camera));
    }
    Err(DatasetError::invalid(path, "calibration lacks P_rect_02"))
}

/// Imports a video (see the module docs).
///
/// # Errors
/// [`DatasetError::Invalid`] when `out` exists (and is no raw drive), the image folder is empty, images differ
/// in size, or a camera is missing; [`DatasetError::Parse`] naming the line of a box on a frame beyond the folder; the box readers' errors naming the
/// file and line; [`DatasetError::Io`] when writing fails (nothing is left behind).
pub fn import(options: &ImportOptions) -> Result<ImportReport, DatasetError> {
    let frames = image_files(&options.images)?;
    let names: Vec<String> = frames
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    let (boxes, mut skipped) = match options.format {
        BoxFormat::Mot => (read_mot(&options.boxes)?, Vec::new()),
        BoxFormat::Coco => {
            let c = read_coco(&options.boxes, &names)?;
            (c.boxes, c.skipped)
        }
    };
    let (width, height) = image_size(&frames[0])?;
    let mut labels = Vec::with_capacity(boxes.len());
    let mut empty = 0;
    for b in boxes {
        if b.frame as usize >= frames.len() {
            return Err(DatasetError::parse(
                &options.boxes,
                b.line,
                "frame",
                format!(
                    "box on frame {} (0-based) but {} holds {} images",
                    b.frame,
                    options.images.display(),
                    frames.len()
                ),
            ));
        }
        let class = match (options.format, b.class, options.class.clone()) {
            (BoxFormat::Mot, _, asked) => asked.unwrap_or(ObjectClass::Car),
            (BoxFormat::Coco, Some(c), Some(asked)) if c != asked => {
                match skipped.iter_mut().find(|(n, _)| n == c.as_str()) {
                    Some((_, count)) => *count += 1,
                    None => skipped.push((c.as_str().to_owned(), 1)),
                }
                continue;
            }
            (BoxFormat::Coco, found, asked) => found.or(asked).unwrap_or(ObjectClass::Car),
        };
        // KITTI's boxes lie inside the image; so do the ones written here.
        let bbox = Box2d::new(
            b.bbox.x1.clamp(0.0, f64::from(width) - 1.0),
            b.bbox.y1.clamp(0.0, f64::from(height) - 1.0),
            b.bbox.x2.clamp(0.0, f64::from(width) - 1.0),
            b.bbox.y2.clamp(0.0, f64::from(height) - 1.0),
        );
        // Trackers report boxes of no area and boxes that left the image; neither is an object in the frame.
        if bbox.x2 <= bbox.x1 || bbox.y2 <= bbox.y1 {
            empty += 1;
            continue;
        }
        labels.push(TrackedObject {
            frame: b.frame,
            track_id: b.track_id,
            object: KittiObject::new_2d(class, bbox),
        });
    }
    if empty > 0 {
        skipped.push((EMPTY_BOXES.to_owned(), empty));
    }
    labels.sort_by_key(|l| l.frame);
    let mut tracks: Vec<i64> = labels.iter().map(|l| l.track_id).filter(|t| *t >= 0).collect();
    tracks.sort_unstable();
    tracks.dedup();
    let text = crate::kitti::tracking::format_tracking_labels(&labels);

    if raw::is_raw_drive(&options.out) {
        let label_file = options
            .out
            .join("label_02")
            .join(format!("{}.txt", raw::raw_sequence_name(&options.out)));
        crate::io::write_atomic(&label_file, text.as_bytes())?;
        return Ok(ImportReport {
            out: options.out.clone(),
            label_file,
            frames: frames.len(),
            boxes: labels.len(),
            tracks: tracks.len(),
            skipped,
        });
    }
    if options.out.exists() {
        return Err(DatasetError::invalid(
            &options.out,
            "already exists; import writes a new dataset (or the boxes of a KITTI raw drive folder)",
        ));
    }
    let camera_source = options.camera.as_ref().ok_or_else(|| {
        DatasetError::invalid(
            &options.out,
            "a new dataset needs a camera: a calibration file or intrinsics",
        )
    })?;
    let camera = camera_of(camera_source, width, height)?;
    for path in &frames[1..] {
        let size = image_size(path)?;
        if size != (width, height) {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "{}×{} pixels, but the first image {} is {width}×{height}",
                    size.0,
                    size.1,
                    frames[0].display()
                ),
            ));
        }
    }

    let tmp = temp_dir(&options.out);
    let result = write_dataset(&tmp, &frames, &camera, &text);
    let result = result
        .and_then(|()| std::fs::rename(&tmp, &options.out).map_err(|e| DatasetError::io(&options.out, e)));
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(ImportReport {
        out: options.out.clone(),
        label_file: options
            .out
            .join("label_02")
            .join(format!("{IMPORTED_SEQUENCE}.txt")),
        frames: frames.len(),
        boxes: labels.len(),
        tracks: tracks.len(),
        skipped,
    })
}

fn image_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    image::image_dimensions(path).map_err(|e| DatasetError::Image {
        path: path.to_path_buf(),
        source: e,
    })
}

/// The temporary folder an import into `out` is built in (beside it, so the final rename is atomic).
fn temp_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".import-{}.tmp", std::process::id()));
    out.with_file_name(name)
}

fn write_dataset(
    root: &Path,
    frames: &[PathBuf],
    camera: &PinholeCamera,
    labels: &str,
) -> Result<(), DatasetError> {
    let image_dir = root.join("image_02").join(IMPORTED_SEQUENCE);
    std::fs::create_dir_all(&image_dir).map_err(|e| DatasetError::io(&image_dir, e))?;
    for (i, src) in frames.iter().enumerate() {
        let ext = match src
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
        {
            Some(e) if e == "png" => "png",
            _ => "jpg",
        };
        let dst = image_dir.join(format!("{i:06}.{ext}"));
        std::fs::copy(src, &dst).map_err(|e| DatasetError::io(src, e))?;
    }
    crate::kitti::write_calib(
        &root.join("calib").join(format!("{IMPORTED_SEQUENCE}.txt")),
        &TrackingCalib::from_camera(camera),
    )?;
    crate::io::write_atomic(
        &root.join("label_02").join(format!("{IMPORTED_SEQUENCE}.txt")),
        labels.as_bytes(),
    )
}

#[cfg(test)]
mod tests;
