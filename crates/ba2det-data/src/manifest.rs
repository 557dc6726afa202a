//! A JSON manifest for any video: the format other datasets convert to.
//!
//! One file describes one video: its frames (image paths), the camera, per-frame 2D boxes with class and
//! optional track id, and optionally ego poses, 3D ground-truth boxes and per-track facts. [`Manifest::read`]
//! validates what it reads; [`Manifest::to_tracking_layout`] turns a manifest into the KITTI tracking layout
//! that the rest of ba2det reads ([`crate::kitti::dataset`]), and [`Manifest::from_sequence`] goes the other
//! way.
//!
//! # Schema (version 1)
//!
//! ```
//! # use ba2det_data::manifest::Manifest;
//! # let json = r#"
//! {
//!   "version": 1,
//!   "name": "drive_0001",
//!   "camera": {
//!     "intrinsics": { "fx": 721.5377, "fy": 721.5377, "cx": 609.5593, "cy": 172.854 },
//!     "offset": [0.0599, 0.0003, 0.0027],
//!     "width": 1242,
//!     "height": 375
//!   },
//!   "frames": [
//!     {
//!       "index": 0,
//!       "image": "frames/000000.png",
//!       "pose": [1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0],
//!       "boxes": [
//!         {
//!           "class": "Car",
//!           "track_id": 3,
//!           "bbox": { "x1": 296.7, "y1": 161.8, "x2": 455.2, "y2": 292.4 },
//!           "box3d": {
//!             "bottom_center": [-4.55, 1.86, 13.41],
//!             "dimensions": { "height": 2.0, "width": 1.82, "length": 4.43 },
//!             "yaw": -2.12
//!           },
//!           "occluded": 0
//!         },
//!         { "class": "DontCare", "bbox": { "x1": 219.3, "y1": 188.5, "x2": 245.5, "y2": 218.6 } }
//!       ]
//!     },
//!     {
//!       "index": 1,
//!       "image": "frames/000001.png",
//!       "pose": [1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 1.2],
//!       "boxes": [ { "class": "Car", "track_id": 3, "bbox": { "x1": 290.0, "y1": 160.0, "x2": 452.0, "y2": 295.0 } } ]
//!     }
//!   ],
//!   "meta": { "tracks": [ { "track_id": 3, "class": "Car", "moving": false } ] }
//! }
//! # "#;
//! let manifest: Manifest = serde_json::from_str(json).unwrap();
//! manifest.validate(std::path::Path::new("drive_0001.json")).unwrap();
//! assert_eq!(manifest.frames[1].boxes[0].track_id, Some(3));
//! assert!((manifest.frames[1].pose.unwrap().translation().z - 1.2).abs() < 1e-12);
//! ```
//!
//! - `camera`: a [`PinholeCamera`]: intrinsics in pixels, `offset` = `t` of `P = K [I | t]` in metres (zeros
//!   unless the boxes live in another camera's frame, as KITTI's do), image size in pixels.
//! - `frames[].index`: frame numbers, strictly increasing (gaps allowed). `image`: on disk relative to the
//!   manifest's folder (or absolute); in memory, after [`Manifest::read`], usable from the current directory.
//! - `frames[].pose` (optional, all frames or none): camera-to-world, a [`WorldFromCamera`] as a row-major 3×4
//!   matrix, KITTI odometry style.
//! - `boxes[]`: `class` is an [`ObjectClass`] variant name (`Car`, `Van`, `Truck`, `Pedestrian`,
//!   `PersonSitting`, `Cyclist`, `Tram`, `Misc`, `DontCare`); `bbox` in pixels (pixel centres on integers);
//!   optional `track_id` (≥ 0, unique within a frame, one class per track), `box3d` ([`Box3d`], KITTI camera
//!   convention, in the camera frame of that frame), `alpha` (observation angle; derived from `box3d` when
//!   absent), `truncated`, `occluded`, `score`. Unknown 3D fields are absent, not KITTI's −1000 placeholders.
//! - `meta` (optional): [`SequenceMeta`], per-track facts such as `moving`.
//!
//! Unknown keys are rejected, so a misspelt optional field is an error rather than silently absent.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use ba2det_geom::{Box2d, Box3d, PinholeCamera, WorldFromCamera};
use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::kitti::{
    KittiObject, ObjectClass, Sequence, SequenceMeta, TrackedObject, TrackingCalib, UNKNOWN_ANGLE,
};

/// The schema version this code reads and writes.
pub const MANIFEST_VERSION: u32 = 1;

/// How far (pixels) a 2D box may reach beyond the image extent `[−0.5, width − 0.5]` before validation rejects
/// it. KITTI boxes run to `width` and `height` (edge convention), half a pixel past the extent.
pub const BOX_MARGIN_PX: f64 = 1.0;

/// One video (see the module docs for the schema).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Schema version, [`MANIFEST_VERSION`].
    pub version: u32,
    /// Sequence name; used as the file name in converted layouts (no `/`, no whitespace).
    pub name: String,
    /// The camera of every frame.
    pub camera: PinholeCamera,
    /// Frames, by increasing index.
    pub frames: Vec<ManifestFrame>,
    /// Per-track facts, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meta: Option<SequenceMeta>,
}

/// One frame of a [`Manifest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestFrame {
    /// Frame number.
    pub index: u32,
    /// The image file (see the module docs for how relative paths resolve).
    pub image: PathBuf,
    /// Camera-to-world pose, when ego poses are known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<WorldFromCamera>,
    /// The objects of this frame.
    #[serde(default)]
    pub boxes: Vec<ManifestBox>,
}

/// One object in one frame of a [`Manifest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestBox {
    /// Class.
    pub class: ObjectClass,
    /// Track id (≥ 0), when the video is tracked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<i64>,
    /// 2D box, pixels.
    pub bbox: Box2d,
    /// 3D ground truth in the camera frame of this frame, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box3d: Option<Box3d>,
    /// Observation angle (radians), when known; otherwise derived from `box3d` where there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// KITTI truncation (fraction or level), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truncated: Option<f64>,
    /// KITTI occlusion level (0–3), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluded: Option<i32>,
    /// Detection score, for predictions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

impl ManifestBox {
    /// The KITTI record of this box (unknown 3D fields for a 2D-only box; `alpha` from the 3D box).
    pub fn to_kitti_object(&self) -> KittiObject {
        let mut object = match &self.box3d {
            Some(b) => KittiObject::new_3d(self.class.clone(), self.bbox, b),
            None => KittiObject::new_2d(self.class.clone(), self.bbox),
        };
        let dont_care = self.class == ObjectClass::DontCare;
        object.truncated = self.truncated.unwrap_or(if dont_care { -1.0 } else { 0.0 });
        object.occluded = self.occluded.unwrap_or(if dont_care { -1 } else { 0 });
        object.score = self.score;
        if let Some(alpha) = self.alpha {
            object.alpha = alpha;
        }
        object
    }

    /// The manifest box of a KITTI record (track ids below 0, KITTI's `DontCare` −1, become `None`).
    pub fn from_kitti_object(object: &KittiObject, track_id: i64) -> Self {
        Self {
            class: object.class.clone(),
            track_id: (track_id >= 0).then_some(track_id),
            bbox: object.bbox,
            box3d: object.box3d(),
            alpha: ((object.alpha - UNKNOWN_ANGLE).abs() > 1e-9).then_some(object.alpha),
            truncated: Some(object.truncated),
            occluded: Some(object.occluded),
            score: object.score,
        }
    }
}

impl Manifest {
    /// Reads and validates a manifest; relative image paths are resolved against the manifest's folder.
    ///
    /// # Errors
    /// [`DatasetError::Io`] or [`DatasetError::Json`] (with serde's line and column) naming the file;
    /// [`DatasetError::Invalid`] for a manifest that fails [`Manifest::validate`].
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let mut manifest: Self = crate::io::read_json(path)?;
        let base = path.parent().unwrap_or(Path::new(""));
        for frame in &mut manifest.frames {
            frame.image = base.join(&frame.image);
        }
        manifest.validate(path)?;
        Ok(manifest)
    }

    /// Validates and writes the manifest atomically, with image paths made relative to `path`'s folder.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] when the manifest fails [`Manifest::validate`] or an image path is not UTF-8;
    /// [`DatasetError::Io`] when the file cannot be written.
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        self.validate(path)?;
        let base = path.parent().unwrap_or(Path::new(""));
        let mut on_disk = self.clone();
        for frame in &mut on_disk.frames {
            frame.image = relative_path(&frame.image, base).map_err(|e| DatasetError::io(&frame.image, e))?;
            if frame.image.to_str().is_none() {
                return Err(DatasetError::invalid(&frame.image, "image path is not UTF-8"));
            }
        }
        crate::io::write_json_atomic(path, &on_disk)
    }

    /// Checks the manifest's consistency; `path` only labels the error.
    ///
    /// Checks: the version; a usable name; a camera with positive size and focal lengths and finite entries;
    /// at least one frame, indices strictly increasing, non-empty image paths; poses on all frames or none;
    /// boxes with finite coordinates, `x1 ≤ x2`, `y1 ≤ y2`, inside the image up to [`BOX_MARGIN_PX`]; track ids
    /// ≥ 0, unique within a frame and of one class along the video; 3D boxes with positive finite size and
    /// finite location and yaw; finite truncation and score.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] naming the first problem, with frame, box and values.
    pub fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        let fail = |reason: String| Err(DatasetError::invalid(path, reason));
        if self.version != MANIFEST_VERSION {
            return fail(format!(
                "version {} is not supported (this reader knows {MANIFEST_VERSION})",
                self.version
            ));
        }
        if self.name.is_empty()
            || self
                .name
                .contains(|c: char| c == '/' || c == '\\' || c.is_whitespace())
        {
            return fail(format!(
                "name {:?} must be non-empty, without slashes or whitespace",
                self.name
            ));
        }
        let cam = &self.camera;
        let k = &cam.intrinsics;
        let finite = [k.fx, k.fy, k.cx, k.cy, cam.offset.x, cam.offset.y, cam.offset.z]
            .iter()
            .all(|v| v.is_finite());
        if cam.width == 0 || cam.height == 0 || !finite || k.fx <= 0.0 || k.fy <= 0.0 {
            return fail(format!("camera is unusable: {cam:?}"));
        }
        if self.frames.is_empty() {
            return fail("no frames".into());
        }
        let with_pose = self.frames.iter().filter(|f| f.pose.is_some()).count();
        if with_pose != 0 && with_pose != self.frames.len() {
            let missing = self
                .frames
                .iter()
                .find(|f| f.pose.is_none())
                .map(|f| f.index)
                .unwrap_or_default();
            return fail(format!(
                "{with_pose} of {} frames have a pose; all or none must (frame {missing} has none)",
                self.frames.len()
            ));
        }
        let (w, h) = (cam.width as f64, cam.height as f64);
        let mut track_classes: HashMap<i64, (&ObjectClass, u32)> = HashMap::new();
        for (i, frame) in self.frames.iter().enumerate() {
            if i > 0 && frame.index <= self.frames[i - 1].index {
                return fail(format!(
                    "frame indices must increase: frame {} follows frame {}",
                    frame.index,
                    self.frames[i - 1].index
                ));
            }
            if frame.image.as_os_str().is_empty() {
                return fail(format!("frame {}: empty image path", frame.index));
            }
            let mut ids_here: Vec<i64> = Vec::new();
            for (j, b) in frame.boxes.iter().enumerate() {
                let at = format!("frame {} box {j} ({})", frame.index, b.class);
                let r = &b.bbox;
                if ![r.x1, r.y1, r.x2, r.y2].iter().all(|v| v.is_finite()) || r.x1 > r.x2 || r.y1 > r.y2 {
                    return fail(format!(
                        "{at}: bbox {r:?} is not a box (finite, x1 ≤ x2, y1 ≤ y2)"
                    ));
                }
                let (lo_x, lo_y) = (-0.5 - BOX_MARGIN_PX, -0.5 - BOX_MARGIN_PX);
                let (hi_x, hi_y) = (w - 0.5 + BOX_MARGIN_PX, h - 0.5 + BOX_MARGIN_PX);
                if r.x1 < lo_x || r.y1 < lo_y || r.x2 > hi_x || r.y2 > hi_y {
                    return fail(format!(
                        "{at}: bbox {r:?} reaches outside the {}x{} image",
                        cam.width, cam.height
                    ));
                }
                if let Some(id) = b.track_id {
                    if id < 0 {
                        return fail(format!("{at}: track id {id} is negative (omit it instead)"));
                    }
                    if ids_here.contains(&id) {
                        return fail(format!("{at}: track id {id} appears twice in this frame"));
                    }
                    ids_here.push(id);
                    let (class, first) = *track_classes.entry(id).or_insert((&b.class, frame.index));
                    if *class != b.class {
                        return fail(format!(
                            "{at}: track {id} is {class} in frame {first} but {} here",
                            b.class
                        ));
                    }
                }
                if let Some(b3) = &b.box3d {
                    let d = &b3.dimensions;
                    let c = &b3.bottom_center;
                    let size_ok = [d.height, d.width, d.length]
                        .iter()
                        .all(|v| v.is_finite() && *v > 0.0);
                    if !size_ok || ![c.x, c.y, c.z, b3.yaw].iter().all(|v| v.is_finite()) {
                        return fail(format!(
                            "{at}: box3d {b3:?} needs a positive finite size and a finite pose"
                        ));
                    }
                }
                let finite = |v: Option<f64>| v.is_none_or(f64::is_finite);
                if !(finite(b.truncated) && finite(b.score) && finite(b.alpha)) {
                    return fail(format!(
                        "{at}: alpha {:?} / truncated {:?} / score {:?} must be finite",
                        b.alpha, b.truncated, b.score
                    ));
                }
            }
        }
        Ok(())
    }

    /// The manifest of a loaded KITTI tracking sequence: its frames (those with images), their labels, poses
    /// and meta data. Image paths are the sequence's; labels of frames without an image are left out.
    pub fn from_sequence(sequence: &Sequence) -> Self {
        let mut by_frame: HashMap<u32, Vec<ManifestBox>> = HashMap::new();
        for label in &sequence.labels {
            by_frame
                .entry(label.frame)
                .or_default()
                .push(ManifestBox::from_kitti_object(&label.object, label.track_id));
        }
        let frames = sequence
            .frames
            .iter()
            .map(|f| ManifestFrame {
                index: f.index,
                image: f.image_path.clone(),
                pose: sequence.pose(f.index).copied(),
                boxes: by_frame.remove(&f.index).unwrap_or_default(),
            })
            .collect();
        Self {
            version: MANIFEST_VERSION,
            name: sequence.name.clone(),
            camera: sequence.camera,
            frames,
            meta: sequence.meta.clone(),
        }
    }

    /// The boxes as KITTI tracking label lines (track id −1 where the box has none), frame by frame.
    pub fn tracked_objects(&self) -> Vec<TrackedObject> {
        self.frames
            .iter()
            .flat_map(|f| {
                f.boxes.iter().map(|b| TrackedObject {
                    frame: f.index,
                    track_id: b.track_id.unwrap_or(-1),
                    object: b.to_kitti_object(),
                })
            })
            .collect()
    }

    /// The poses of all frames, when every frame has one.
    pub fn poses(&self) -> Option<Vec<WorldFromCamera>> {
        self.frames.iter().map(|f| f.pose).collect()
    }

    /// Writes the video as sequence [`Manifest::name`] of a KITTI tracking layout under `root` (see
    /// [`crate::kitti::dataset`]): images copied to `image_02/NAME/NNNNNN.png`, labels, a calibration made by
    /// [`TrackingCalib::from_camera`], `poses/NAME.txt` when there are poses, `meta/NAME.json` when there is
    /// meta data. [`crate::kitti::TrackingDataset::load_sequence`] reads it back.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] when the manifest fails [`Manifest::validate`], an image is not a PNG or its
    /// size differs from the camera's, or there are poses but the frame indices are not `0, 1, …, N−1` (a pose
    /// file has one row per index); [`DatasetError::Image`] when an image header cannot be read;
    /// [`DatasetError::Io`] when reading or writing fails.
    pub fn to_tracking_layout(&self, root: &Path) -> Result<(), DatasetError> {
        self.validate(root)?;
        let poses = self.poses();
        let gap = self
            .frames
            .iter()
            .enumerate()
            .find(|(i, f)| f.index as usize != *i);
        if let (Some(_), Some((i, f))) = (&poses, gap) {
            return Err(DatasetError::invalid(
                root,
                format!(
                    "poses need frame indices 0, 1, …; frame {i} of the manifest has index {}",
                    f.index
                ),
            ));
        }
        for frame in &self.frames {
            let source = &frame.image;
            if !source
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("png"))
            {
                return Err(DatasetError::invalid(
                    source,
                    "only PNG frames can be copied into the layout",
                ));
            }
            let (width, height) = image::image_dimensions(source).map_err(|e| DatasetError::Image {
                path: source.clone(),
                source: e,
            })?;
            if (width, height) != (self.camera.width, self.camera.height) {
                return Err(DatasetError::invalid(
                    source,
                    format!(
                        "image is {width}x{height}, the manifest's camera {}x{}",
                        self.camera.width, self.camera.height
                    ),
                ));
            }
            let bytes = std::fs::read(source).map_err(|e| DatasetError::io(source, e))?;
            let target = root
                .join("image_02")
                .join(&self.name)
                .join(format!("{:06}.png", frame.index));
            crate::io::write_atomic(&target, &bytes)?;
        }
        let file = |folder: &str, ext: &str| root.join(folder).join(format!("{}.{ext}", self.name));
        crate::kitti::write_tracking_labels(&file("label_02", "txt"), &self.tracked_objects())?;
        crate::kitti::write_calib(&file("calib", "txt"), &TrackingCalib::from_camera(&self.camera))?;
        if let Some(poses) = poses {
            crate::kitti::write_poses(&file("poses", "txt"), &poses)?;
        }
        if let Some(meta) = &self.meta {
            crate::io::write_json_atomic(&file("meta", "json"), meta)?;
        }
        Ok(())
    }
}

/// `path` relative to the folder `base` (lexically, after making both absolute; `..` where needed).
fn relative_path(path: &Path, base: &Path) -> std::io::Result<PathBuf> {
    let path = normalise(&std::path::absolute(path)?);
    let base = normalise(&std::path::absolute(if base.as_os_str().is_empty() {
        Path::new(".")
    } else {
        base
    })?);
    let (p, b): (Vec<Component>, Vec<Component>) = (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return Ok(path); // different roots (another drive): keep it absolute
    }
    let mut relative = PathBuf::new();
    for _ in common..b.len() {
        relative.push("..");
    }
    for c in &p[common..] {
        relative.push(c.as_os_str());
    }
    Ok(relative)
}

/// Removes `.` and resolves `..` lexically.
fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::TrackingDataset;
    use crate::kitti::dataset::tests::{tiny_camera, write_tiny_layout};

    const DATA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels"
    );

    fn tiny_manifest(root: &Path) -> Manifest {
        write_tiny_layout(root);
        let seq = TrackingDataset::open(root)
            .unwrap()
            .load_sequence("0007")
            .unwrap();
        Manifest::from_sequence(&seq)
    }

    fn invalid_reason(manifest: &Manifest) -> String {
        match manifest.validate(Path::new("m.json")).unwrap_err() {
            DatasetError::Invalid { reason, .. } => reason,
            other => panic!("expected Invalid, got {other}"),
        }
    }

    #[test]
    fn sequence_to_manifest_to_layout_and_back_preserves_everything() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        let manifest = tiny_manifest(&src);
        manifest.validate(Path::new("m.json")).unwrap();
        assert_eq!(manifest.frames.len(), 3);
        assert_eq!(manifest.frames[2].boxes[0].track_id, Some(4));

        let out = dir.path().join("out");
        manifest.to_tracking_layout(&out).unwrap();
        let original = TrackingDataset::open(&src)
            .unwrap()
            .load_sequence("0007")
            .unwrap();
        let converted = TrackingDataset::open(&out)
            .unwrap()
            .load_sequence("0007")
            .unwrap();
        assert_eq!(converted.labels, original.labels);
        assert_eq!(converted.camera.intrinsics, original.camera.intrinsics);
        assert!((converted.camera.offset - tiny_camera().offset).norm() < 1e-12);
        assert_eq!(converted.frames.len(), 3);
        assert_eq!(
            std::fs::read(&converted.frames[1].image_path).unwrap(),
            std::fs::read(&original.frames[1].image_path).unwrap()
        );
        for (a, b) in converted
            .poses
            .unwrap()
            .iter()
            .zip(original.poses.as_ref().unwrap())
        {
            assert!((a.to_matrix3x4() - b.to_matrix3x4()).abs().max() < 1e-12);
        }
        assert_eq!(converted.meta, original.meta);
    }

    #[test]
    fn written_manifest_has_relative_paths_and_reads_back_equal() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = tiny_manifest(&dir.path().join("kitti"));
        let path = dir.path().join("manifests/0007.json");
        manifest.write(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.contains("\"image\": \"../kitti/image_02/0007/000000.png\""),
            "{text}"
        );
        let back = Manifest::read(&path).unwrap();
        assert_eq!(back.frames.len(), manifest.frames.len());
        for (a, b) in back.frames.iter().zip(&manifest.frames) {
            assert_eq!(normalise(&a.image), normalise(&b.image));
            assert_eq!(a.boxes, b.boxes);
        }
        assert_eq!(back.camera, manifest.camera);
        // Its images are found from the current directory.
        assert!(back.frames.iter().all(|f| f.image.is_file()));
    }

    #[test]
    fn validation_names_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let good = tiny_manifest(dir.path());

        let mut m = good.clone();
        m.frames[1].boxes[0].bbox.x2 = 40.0;
        let reason = invalid_reason(&m);
        assert!(
            reason.contains("frame 1 box 0 (Car)") && reason.contains("outside the 32x20 image"),
            "{reason}"
        );

        let mut m = good.clone();
        m.frames[2].index = 1;
        assert!(invalid_reason(&m).contains("frame 1 follows frame 1"));

        let mut m = good.clone();
        m.frames[1].pose = None;
        assert!(invalid_reason(&m).contains("2 of 3 frames have a pose"));

        let mut m = good.clone();
        let mut twin = m.frames[0].boxes[0].clone();
        m.frames[0].boxes.push(twin.clone());
        assert!(invalid_reason(&m).contains("track id 4 appears twice"));
        m.frames[0].boxes.pop();
        twin.class = ObjectClass::Van;
        m.frames[2].boxes[0] = twin;
        let reason = invalid_reason(&m);
        assert!(
            reason.contains("track 4 is Car in frame 0 but Van here"),
            "{reason}"
        );

        let mut m = good.clone();
        m.frames[0].boxes[0].bbox.y1 = f64::NAN;
        assert!(invalid_reason(&m).contains("not a box"));

        let mut m = good.clone();
        m.version = 2;
        assert!(invalid_reason(&m).contains("version 2"));

        let mut m = good.clone();
        m.frames.clear();
        assert!(invalid_reason(&m).contains("no frames"));
    }

    #[test]
    fn unknown_keys_and_bad_json_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = tiny_manifest(&dir.path().join("kitti"));
        let path = dir.path().join("m.json");
        manifest.write(&path).unwrap();
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replacen("\"track_id\"", "\"trackid\"", 1);
        std::fs::write(&path, text).unwrap();
        let err = Manifest::read(&path).unwrap_err();
        assert!(matches!(err, DatasetError::Json { .. }), "{err}");
        assert!(
            err.to_string().contains("m.json") && err.to_string().contains("trackid"),
            "{err}"
        );
    }

    #[test]
    fn layout_conversion_rejects_wrong_images_and_gapped_poses() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = tiny_manifest(&dir.path().join("kitti"));
        let wrong = dir.path().join("wrong.png");
        crate::io::write_png_atomic(&wrong, &image::RgbImage::new(31, 20)).unwrap();
        let saved = std::mem::replace(&mut m.frames[1].image, wrong);
        let err = m.to_tracking_layout(&dir.path().join("out")).unwrap_err();
        assert!(
            err.to_string().contains("31x20") && err.to_string().contains("32x20"),
            "{err}"
        );
        m.frames[1].image = saved;
        m.frames[2].index = 5;
        let err = m.to_tracking_layout(&dir.path().join("out")).unwrap_err();
        assert!(err.to_string().contains("has index 5"), "{err}");
        for f in &mut m.frames {
            f.pose = None;
        }
        m.to_tracking_layout(&dir.path().join("out")).unwrap();
        let seq = TrackingDataset::open(&dir.path().join("out"))
            .unwrap()
            .load_sequence("0007")
            .unwrap();
        assert_eq!(
            seq.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 1, 5]
        );
        assert!(seq.poses.is_none());
    }

    #[test]
    fn shared_kitti_sequence_0001_converts_through_a_manifest() {
        let root = Path::new(DATA);
        if !root.is_dir() {
            eprintln!("skipped: {} is absent", root.display());
            return;
        }
        let seq = TrackingDataset::open(root)
            .unwrap()
            .load_sequence("0001")
            .unwrap();
        let manifest = Manifest::from_sequence(&seq);
        manifest.validate(Path::new("0001.json")).unwrap();
        let boxes: usize = manifest.frames.iter().map(|f| f.boxes.len()).sum();
        let expected: usize = [10, 15, 20].iter().map(|i| seq.labels_in_frame(*i).len()).sum();
        assert_eq!(boxes, expected);
        let dir = tempfile::tempdir().unwrap();
        manifest.to_tracking_layout(dir.path()).unwrap();
        let back = TrackingDataset::open(dir.path())
            .unwrap()
            .load_sequence("0001")
            .unwrap();
        let in_frames: Vec<_> = seq
            .labels
            .iter()
            .filter(|l| [10, 15, 20].contains(&l.frame))
            .collect();
        assert_eq!(back.labels.len(), in_frames.len());
        // Everything KITTI knows survives; only the placeholders of unknown 3D fields are normalised.
        for (b, a) in back.labels.iter().zip(in_frames) {
            let (x, y) = (&b.object, &a.object);
            assert_eq!(
                (b.frame, b.track_id, &x.class, x.bbox),
                (a.frame, a.track_id, &y.class, y.bbox)
            );
            assert_eq!(
                (x.truncated, x.occluded, x.alpha, x.box3d()),
                (y.truncated, y.occluded, y.alpha, y.box3d())
            );
        }
        assert_eq!(back.camera.intrinsics, seq.camera.intrinsics);
        assert!((back.camera.offset - seq.camera.offset).norm() < 1e-12);
    }
}
