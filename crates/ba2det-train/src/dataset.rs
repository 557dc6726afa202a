//! Training items from the KITTI tracking layout: one item per frame, holding the image path, the camera and
//! the label lines with how well each heading is known. Images are not read here; the [`crate::batcher`]
//! decodes them.
//!
//! The labels come from the dataset's own `label_02` ([`DetectionDataset::from_tracking`], ground truth: every
//! heading known) or from a label set folder ([`DetectionDataset::from_label_set`], pseudo labels: the label
//! set's heading file says which tracks have their heading known only modulo π). Images, calibration and poses
//! always come from the dataset folder.

use std::path::{Path, PathBuf};

use ba2det_data::kitti::{KittiObject, Sequence, TrackedObject, TrackingDataset};
use ba2det_geom::PinholeCamera;
use ba2det_model::Heading;
use ba2det_pipeline::labels::{HeadingFile, read_label_set};

use crate::TrainError;

/// One frame with its labels, as stored on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionItem {
    /// Sequence name.
    pub sequence: String,
    /// Frame index.
    pub frame: u32,
    /// The image file.
    pub image_path: PathBuf,
    /// The camera of the full-size image.
    pub camera: PinholeCamera,
    /// The labels of the frame (every class, `DontCare` included). Objects without 3D fields train as 2D-only
    /// objects (2D-guided assignment).
    pub objects: Vec<KittiObject>,
    /// `headings[i]` is how well the heading of `objects[i]` is known; an object without an entry counts as
    /// [`Heading::Known`] (so an empty list means ground truth).
    pub headings: Vec<Heading>,
}

impl DetectionItem {
    /// The heading knowledge of object `i` ([`Heading::Known`] when the item lists none for it).
    pub fn heading(&self, i: usize) -> Heading {
        self.headings.get(i).copied().unwrap_or_default()
    }
}

/// The frames of some sequences of a KITTI tracking folder.
#[derive(Debug, Clone, Default)]
pub struct DetectionDataset {
    items: Vec<DetectionItem>,
}

impl DetectionDataset {
    /// Collects every `frame_step`-th frame of `sequences`.
    ///
    /// With `skip_bad`, a sequence whose files cannot be read is skipped with a warning; otherwise the first
    /// such error stops, naming the file.
    ///
    /// # Errors
    /// The dataset's error naming the file (calibration, labels, image folder).
    pub fn from_tracking(
        dataset: &TrackingDataset,
        sequences: &[String],
        frame_step: usize,
        skip_bad: bool,
    ) -> Result<Self, TrainError> {
        let mut items = Vec::new();
        for name in sequences {
            let sequence = match dataset.load_sequence(name) {
                Ok(s) => s,
                Err(e) if skip_bad => {
                    tracing::warn!("skipping sequence {name}: {e}");
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            let no_heading_file = HeadingFile::default();
            push_frames(
                &mut items,
                &sequence,
                &sequence.labels,
                &no_heading_file,
                frame_step,
            );
        }
        Ok(Self { items })
    }

    /// Collects every `frame_step`-th frame of `sequences` with the labels of the label set folder `labels`
    /// (`labels/label_02/SSSS.txt`, `labels/heading/SSSS.json`, see [`ba2det_pipeline::labels`]) instead of
    /// the dataset's own. A label whose track id the heading file lists gets [`Heading::ModuloPi`].
    ///
    /// With `skip_bad`, a sequence whose dataset files or label-set files cannot be read is skipped with a
    /// warning; otherwise the first such error stops, naming the file.
    ///
    /// # Errors
    /// The dataset's error naming the file; [`TrainError::LabelSet`] naming the label-set file that is missing or
    /// malformed.
    pub fn from_label_set(
        dataset: &TrackingDataset,
        labels: &Path,
        sequences: &[String],
        frame_step: usize,
        skip_bad: bool,
    ) -> Result<Self, TrainError> {
        let mut items = Vec::new();
        for name in sequences {
            let loaded = dataset
                .load_sequence(name)
                .map_err(TrainError::from)
                .and_then(|sequence| {
                    let (lines, heading) =
                        read_label_set(labels, name).map_err(|source| TrainError::LabelSet {
                            action: "reading",
                            dir: labels.to_path_buf(),
                            sequence: name.clone(),
                            source: Box::new(source),
                        })?;
                    Ok((sequence, lines, heading))
                });
            let (sequence, lines, heading) = match loaded {
                Ok(l) => l,
                Err(e) if skip_bad => {
                    tracing::warn!("skipping sequence {name}: {e}");
                    continue;
                }
                Err(e) => return Err(e),
            };
            push_frames(&mut items, &sequence, &lines, &heading, frame_step);
        }
        Ok(Self { items })
    }

    /// Builds a dataset from items.
    pub fn from_items(items: Vec<DetectionItem>) -> Self {
        Self { items }
    }

    /// The items.
    pub fn items(&self) -> &[DetectionItem] {
        &self.items
    }
}

impl burn::data::dataset::Dataset<DetectionItem, TrainError> for DetectionDataset {
    fn get(&self, index: usize) -> Result<DetectionItem, TrainError> {
        self.items
            .get(index)
            .cloned()
            .ok_or_else(|| TrainError::Selection(format!("item {index} of {} requested", self.items.len())))
    }

    fn len(&self) -> usize {
        self.items.len()
    }
}

/// Appends one item per `frame_step`-th frame of `sequence` with the labels `lines` of that frame.
fn push_frames(
    items: &mut Vec<DetectionItem>,
    sequence: &Sequence,
    lines: &[TrackedObject],
    heading: &HeadingFile,
    frame_step: usize,
) {
    for frame in sequence.frames.iter().step_by(frame_step.max(1)) {
        let in_frame: Vec<&TrackedObject> = lines.iter().filter(|l| l.frame == frame.index).collect();
        items.push(DetectionItem {
            sequence: sequence.name.clone(),
            frame: frame.index,
            image_path: frame.image_path.clone(),
            camera: sequence.camera,
            objects: in_frame.iter().map(|t| t.object.clone()).collect(),
            headings: in_frame
                .iter()
                .map(|t| {
                    if heading.is_modulo_pi(t.track_id) {
                        Heading::ModuloPi
                    } else {
                        Heading::Known
                    }
                })
                .collect(),
        });
    }
}

/// Splits the dataset's sequences into training and validation names as [`crate::DataConfig`] says.
///
/// # Errors
/// [`TrainError::Selection`] when a named sequence does not exist or the training split is empty.
pub fn split_sequences(
    available: &[String],
    train: &[String],
    val: &[String],
) -> Result<(Vec<String>, Vec<String>), TrainError> {
    for name in train.iter().chain(val) {
        if !available.contains(name) {
            return Err(TrainError::Selection(format!(
                "no sequence {name:?}; the dataset has {available:?}"
            )));
        }
    }
    let val: Vec<String> = if val.is_empty() && available.len() >= 2 && train.is_empty() {
        available.last().cloned().into_iter().collect()
    } else {
        val.to_vec()
    };
    let train: Vec<String> = if train.is_empty() {
        available.iter().filter(|n| !val.contains(n)).cloned().collect()
    } else {
        train.to_vec()
    };
    if train.is_empty() {
        return Err(TrainError::Selection(format!(
            "no training sequence among {available:?}"
        )));
    }
    Ok((train, val))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// A synthetic sequence whose frame-0 cars get a label set: the first 3D car's track modulo π, the second
    /// stripped to a 2D-only line, the others known.
    #[test]
    fn a_label_set_carries_modulo_pi_headings_and_2d_only_lines_into_the_loss_targets() {
        use ba2det_data::synth::render_and_open;
        use ba2det_model::{Assignment, DetectionTargets, DetectorConfig};
        use ba2det_pipeline::labels::write_label_set;
        use std::collections::BTreeSet;

        let dir = tempfile::tempdir().unwrap();
        let (data, labels_dir) = (dir.path().join("data"), dir.path().join("labels"));
        let dataset = render_and_open(&data, 1, 1, 2, 0.25).unwrap();
        let name = dataset.sequence_names()[0].clone();
        let sequence = dataset.load_sequence(&name).unwrap();
        let model = DetectorConfig {
            input_width: 128,
            input_height: 64,
            neck_channels: 16,
            head_channels: 16,
            ..DetectorConfig::default()
        };
        // Cars of frame 0 whose 3D centre projects into the image, nearer than 60 m.
        let cars: Vec<TrackedObject> = sequence
            .labels_in_frame(0)
            .into_iter()
            .filter(|l| {
                l.object.class == ba2det_data::kitti::ObjectClass::Car
                    && l.object.box3d().is_some_and(|b| {
                        sequence.camera.project(&b.center()).is_some_and(|p| {
                            p.x >= 0.0
                                && p.y >= 0.0
                                && p.x < sequence.camera.width as f64
                                && p.y < sequence.camera.height as f64
                        }) && b.center().z < 60.0
                    })
            })
            .cloned()
            .collect();
        assert!(
            cars.len() >= 3,
            "need 3 cars in view in frame 0, got {}",
            cars.len()
        );
        // The three largest, so each keeps its own cell on the small output map.
        let mut lines = cars.clone();
        lines.sort_by(|a, b| b.object.bbox.area().total_cmp(&a.object.bbox.area()));
        lines.truncate(3);
        lines[1].object =
            ba2det_data::kitti::KittiObject::new_2d(lines[1].object.class.clone(), lines[1].object.bbox);
        let modulo_pi: BTreeSet<i64> = [lines[0].track_id].into_iter().collect();
        write_label_set(&labels_dir, &name, &lines, &modulo_pi).unwrap();

        let set =
            DetectionDataset::from_label_set(&dataset, &labels_dir, std::slice::from_ref(&name), 1, false)
                .unwrap();
        let item = &set.items()[0];
        assert_eq!(item.objects.len(), lines.len());
        assert_eq!(item.heading(0), Heading::ModuloPi);
        assert!(
            (1..lines.len()).all(|i| item.heading(i) == Heading::Known),
            "{:?}",
            item.headings
        );
        assert!(!item.objects[1].has_3d());
        // The other frame has no label lines: none of frame 0's leak into it.
        assert!(set.items()[1].objects.is_empty());

        let batcher = crate::batcher::DetectionBatcher::new(model.clone(), crate::DataConfig::default());
        let loaded = batcher.load(item, None).unwrap();
        let objects = &loaded.targets.objects;
        let center3d = objects
            .iter()
            .filter(|o| o.assignment == Assignment::Center3d)
            .count();
        let center2d = objects
            .iter()
            .filter(|o| o.assignment == Assignment::Center2d)
            .count();
        let modulo = objects
            .iter()
            .filter(|o| o.assignment == Assignment::Center3d && o.heading == Heading::ModuloPi)
            .count();
        // Every object keeps its own cell unless two share one; the counts below hold when they don't.
        assert_eq!(objects.len(), lines.len(), "cars share a cell: {objects:?}");
        assert_eq!(
            (center3d, center2d, modulo),
            (lines.len() - 1, 1, 1),
            "{objects:?}"
        );
        let o2d = objects
            .iter()
            .find(|o| o.assignment == Assignment::Center2d)
            .unwrap();
        assert_eq!(
            (o2d.depth, o2d.alpha, o2d.offset),
            (0.0, 0.0, [0.0, 0.0]),
            "{o2d:?}"
        );

        // In the loss targets: the modulo-π flag is set for exactly that object, the 2D-only one is masked out
        // of every 3D term but still supervises the 2D box.
        let device = burn::prelude::Device::default();
        let t = DetectionTargets::from_images(std::slice::from_ref(&loaded.targets), &device);
        let values = |x: burn::prelude::Tensor<2>| x.into_data().try_into_vec_as::<f32>().unwrap();
        let (mask_2d, mask_3d, flip) = (values(t.mask_2d), values(t.mask_3d), values(t.modulo_pi));
        let i2d = objects
            .iter()
            .position(|o| o.assignment == Assignment::Center2d)
            .unwrap();
        let imod = objects
            .iter()
            .position(|o| o.heading == Heading::ModuloPi)
            .unwrap();
        assert_eq!((mask_2d[i2d], mask_3d[i2d], flip[i2d]), (1.0, 0.0, 0.0));
        assert_eq!((mask_3d[imod], flip[imod]), (1.0, 1.0));
        assert_eq!(flip.iter().sum::<f32>(), 1.0, "{flip:?}");
        assert_eq!(
            mask_3d.iter().sum::<f32>(),
            (lines.len() - 1) as f32,
            "{mask_3d:?}"
        );
    }

    #[test]
    fn a_missing_label_set_file_is_named_or_the_sequence_skipped() {
        use ba2det_data::synth::render_and_open;
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let dataset = render_and_open(&data, 1, 1, 1, 0.25).unwrap();
        let names = dataset.sequence_names();
        let empty = dir.path().join("labels");
        let err = DetectionDataset::from_label_set(&dataset, &empty, &names, 1, false).unwrap_err();
        let expected = format!("labels/label_02/{}.txt", names[0]);
        assert!(err.to_string().contains(&expected), "{err}");
        let skipped = DetectionDataset::from_label_set(&dataset, &empty, &names, 1, true).unwrap();
        assert!(skipped.items().is_empty());
    }

    #[test]
    fn by_default_the_last_sequence_is_held_out() {
        let (t, v) = split_sequences(&names(&["0000", "0001", "0002"]), &[], &[]).unwrap();
        assert_eq!(t, names(&["0000", "0001"]));
        assert_eq!(v, names(&["0002"]));
    }

    #[test]
    fn an_unknown_sequence_is_named() {
        let err = split_sequences(&names(&["0000"]), &names(&["0009"]), &[]).unwrap_err();
        assert!(err.to_string().contains("0009"), "{err}");
    }
}
