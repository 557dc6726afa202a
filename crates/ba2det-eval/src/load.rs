//! Reading label folders for evaluation, and checking that predictions and ground truth describe the same
//! frames.
//!
//! - **Tracking layout**: a `label_02` folder of `SSSS.txt` files (or a dataset root holding `label_02/`). Motion
//!   flags come from `meta/SSSS.json` beside `label_02` when present.
//! - **Object layout**: a folder of `NNNNNN.txt` files, one per image; the file stem becomes the sequence name
//!   and the frame is 0.
//!
//! Alignment rule ([`check_alignment`]): a prediction sequence (or object file) absent from the ground truth,
//! or a prediction frame past the last labelled frame of its GT sequence, is an error naming the prediction
//! file. A GT sequence (or file) absent from the predictions is scored as "no detections" — every GT object
//! there is a miss — and reported as a warning.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ba2det_data::kitti::{SequenceMeta, read_object_labels, read_tracking_labels};
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::frames::{FrameKey, Frames, GtObject};

/// The folder layout of a label set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// KITTI tracking: `label_02/SSSS.txt`, `frame track_id …` lines.
    #[default]
    Tracking,
    /// KITTI object: `NNNNNN.txt`, one per image.
    Object,
}

/// A label folder read into memory.
#[derive(Debug, Clone, Default)]
pub struct LabelSet {
    /// Objects by frame (frames without objects are absent).
    pub frames: Frames<GtObject>,
    /// Each sequence with its label file and its last labelled frame (`None` for an empty file).
    pub sequences: BTreeMap<String, (PathBuf, Option<u32>)>,
}

impl LabelSet {
    /// Number of objects.
    pub fn num_objects(&self) -> usize {
        self.frames.values().map(Vec::len).sum()
    }
}

/// The `.txt` files of a folder, sorted.
fn text_files(dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    let entries = std::fs::read_dir(dir).map_err(|e| EvalError::ListFolder {
        path: dir.into(),
        source: e,
    })?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| EvalError::ListFolder {
                path: dir.into(),
                source: e,
            })?
            .path();
        if path.is_file() && path.extension().is_some_and(|e| e == "txt") {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads a label folder of the given layout.
///
/// # Errors
/// [`EvalError::ListFolder`] when the folder cannot be listed, [`EvalError::NoLabels`] when it holds no `.txt`
/// file, [`EvalError::Dataset`] naming the file and line of the first malformed line (a type that is no class name, bad
/// number, wrong field count) or an unreadable `meta/SSSS.json`.
pub fn load_labels(dir: &Path, layout: Layout) -> Result<LabelSet, EvalError> {
    let dir = match layout {
        Layout::Tracking if dir.join("label_02").is_dir() => dir.join("label_02"),
        _ => dir.to_path_buf(),
    };
    let files = text_files(&dir)?;
    if files.is_empty() {
        let expected = match layout {
            Layout::Tracking => "KITTI tracking label files SSSS.txt",
            Layout::Object => "KITTI object label files NNNNNN.txt",
        };
        return Err(EvalError::NoLabels {
            path: dir,
            expected: expected.into(),
        });
    }
    let mut set = LabelSet::default();
    for file in files {
        let name = stem(&file);
        match layout {
            Layout::Tracking => {
                let meta_path = dir.parent().map(|p| p.join("meta").join(format!("{name}.json")));
                let meta: Option<SequenceMeta> = match meta_path.filter(|p| p.is_file()) {
                    Some(p) => Some(ba2det_data::io::read_json(&p)?),
                    None => None,
                };
                let objects = read_tracking_labels(&file)?;
                let last = objects.iter().map(|o| o.frame).max();
                for o in objects {
                    let moving = meta.as_ref().and_then(|m| m.is_moving(o.track_id));
                    set.frames
                        .entry(FrameKey::new(name.clone(), o.frame))
                        .or_default()
                        .push(GtObject {
                            object: o.object,
                            track_id: Some(o.track_id),
                            moving,
                        });
                }
                set.sequences.insert(name, (file, last));
            }
            Layout::Object => {
                let objects = read_object_labels(&file)?;
                let last = (!objects.is_empty()).then_some(0);
                let key = FrameKey::new(name.clone(), 0);
                set.frames
                    .entry(key)
                    .or_default()
                    .extend(objects.into_iter().map(GtObject::new));
                set.sequences.insert(name, (file, last));
            }
        }
    }
    Ok(set)
}

/// Checks that `pred` describes frames of `gt` (see the module docs for the rule); returns the warnings.
///
/// # Errors
/// [`EvalError::Mismatch`] naming the prediction file when it has a sequence the GT lacks or a frame past the
/// last labelled frame of its GT sequence.
pub fn check_alignment(gt: &LabelSet, pred: &LabelSet) -> Result<Vec<String>, EvalError> {
    for (name, (file, last)) in &pred.sequences {
        let Some((gt_file, gt_last)) = gt.sequences.get(name) else {
            return Err(EvalError::Mismatch {
                path: file.clone(),
                reason: format!(
                    "sequence {name:?} is not in the ground truth (its sequences: {})",
                    gt.sequences
                        .keys()
                        .take(30)
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        };
        if let Some(last) = last
            && gt_last.is_none_or(|g| *last > g)
        {
            return Err(EvalError::Mismatch {
                path: file.clone(),
                reason: format!(
                    "frame {last} of sequence {name:?} is past the last labelled ground-truth frame ({}) in {}",
                    gt_last.map_or("none".to_string(), |g| g.to_string()),
                    gt_file.display()
                ),
            });
        }
    }
    let missing: Vec<&String> = gt
        .sequences
        .keys()
        .filter(|k| !pred.sequences.contains_key(*k))
        .collect();
    let mut warnings = Vec::new();
    if !missing.is_empty() {
        warnings.push(format!(
            "{} ground-truth sequence(s) have no prediction file and are scored as no detections: {}",
            missing.len(),
            missing
                .iter()
                .take(30)
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAR: &str = "Car 0 0 -1.79 296.74 161.75 455.23 292.45 2.00 1.82 4.43 -4.55 1.86 13.41 -2.12";

    fn write(dir: &Path, name: &str, text: &str) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join(name), text).unwrap();
    }

    #[test]
    fn tracking_folders_load_with_motion_flags_from_meta() {
        let root = tempfile::tempdir().unwrap();
        write(
            &root.path().join("label_02"),
            "0003.txt",
            &format!("0 7 {CAR}\n2 7 {CAR}\n"),
        );
        write(
            &root.path().join("meta"),
            "0003.json",
            r#"{"tracks":[{"track_id":7,"class":"Car","moving":true}]}"#,
        );
        let set = load_labels(root.path(), Layout::Tracking).unwrap();
        assert_eq!(set.num_objects(), 2);
        assert_eq!(set.sequences["0003"].1, Some(2));
        let first = &set.frames[&FrameKey::new("0003", 0)][0];
        assert_eq!((first.track_id, first.moving), (Some(7), Some(true)));
    }

    #[test]
    fn malformed_lines_and_unknown_classes_name_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "0000.txt",
            &format!("0 1 {CAR}\n1 1 lorry 0 0 0 1 1 2 2 1 1 1 0 0 5 0\n"),
        );
        let err = load_labels(dir.path(), Layout::Tracking).unwrap_err().to_string();
        assert!(err.contains("0000.txt:2") && err.contains("lorry"), "{err}");
        write(dir.path(), "0000.txt", "0 1 Car 0 0 zero 1 1 2 2 1 1 1 0 0 5 0\n");
        let err = load_labels(dir.path(), Layout::Tracking).unwrap_err().to_string();
        assert!(err.contains("0000.txt:1") && err.contains("zero"), "{err}");
        let empty = tempfile::tempdir().unwrap();
        let err = load_labels(empty.path(), Layout::Object).unwrap_err().to_string();
        assert!(err.contains("no label files"), "{err}");
    }

    #[test]
    fn alignment_rejects_unknown_sequences_and_late_frames_and_warns_on_missing_ones() {
        let gt_dir = tempfile::tempdir().unwrap();
        write(gt_dir.path(), "0000.txt", &format!("0 1 {CAR}\n5 1 {CAR}\n"));
        write(gt_dir.path(), "0001.txt", &format!("0 1 {CAR}\n"));
        let gt = load_labels(gt_dir.path(), Layout::Tracking).unwrap();
        let pred_dir = tempfile::tempdir().unwrap();
        write(pred_dir.path(), "0000.txt", &format!("5 1 {CAR} 0.5\n"));
        let pred = load_labels(pred_dir.path(), Layout::Tracking).unwrap();
        let warnings = check_alignment(&gt, &pred).unwrap();
        assert!(
            warnings.len() == 1 && warnings[0].contains("0001"),
            "{warnings:?}"
        );
        write(pred_dir.path(), "0000.txt", &format!("6 1 {CAR} 0.5\n"));
        let pred = load_labels(pred_dir.path(), Layout::Tracking).unwrap();
        let err = check_alignment(&gt, &pred).unwrap_err().to_string();
        assert!(err.contains("0000.txt") && err.contains("frame 6"), "{err}");
        write(pred_dir.path(), "0000.txt", "");
        write(pred_dir.path(), "0009.txt", &format!("0 1 {CAR} 0.5\n"));
        let pred = load_labels(pred_dir.path(), Layout::Tracking).unwrap();
        let err = check_alignment(&gt, &pred).unwrap_err().to_string();
        assert!(
            err.contains("0009.txt") && err.contains("not in the ground truth"),
            "{err}"
        );
    }
}
