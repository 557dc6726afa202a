//! MOT Challenge text: `frame,id,left,top,width,height,conf,…` per line, frames counted from 1.
//!
//! The columns after `conf` (MOT's class, visibility or the unused 3D columns) are ignored. A `conf` of 0 marks a
//! box the MOT ground truth tells evaluators to ignore; such lines are skipped. An `id` of −1 (detections
//! without tracks) stays −1: the stages link such boxes with their IoU tracker. Fields may be separated by
//! commas or by whitespace; blank lines and lines starting with `#` are skipped.

use std::path::Path;

use ba2det_geom::Box2d;

use super::ImportedBox;
use crate::DatasetError;

/// The named columns of a MOT line.
const COLUMNS: [&str; 7] = ["frame", "id", "left", "top", "width", "height", "conf"];

/// Reads a MOT text file; frames become 0-based.
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] naming the line and column of a
/// missing or malformed field, a frame below 1, or a box whose width or height is negative (an empty box, of
/// width or height 0, is kept: [`super::import`] skips and counts it).
pub fn read_mot(path: &Path) -> Result<Vec<ImportedBox>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    parse_mot(&text, path)
}

/// Parses the text of a MOT file; `path` only labels errors.
///
/// # Errors
/// As [`read_mot`], without the I/O case.
pub fn parse_mot(text: &str, path: &Path) -> Result<Vec<ImportedBox>, DatasetError> {
    let mut boxes = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = content
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        if fields.len() < COLUMNS.len() {
            return Err(DatasetError::parse(
                path,
                line,
                COLUMNS[fields.len()],
                format!(
                    "missing: a MOT line has at least 7 fields (frame,id,left,top,width,height,conf), this one has {}",
                    fields.len()
                ),
            ));
        }
        let number = |k: usize| -> Result<f64, DatasetError> {
            match fields[k].parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(DatasetError::parse(
                    path,
                    line,
                    COLUMNS[k],
                    format!("{:?} is not a finite number", fields[k]),
                )),
            }
        };
        let integer = |k: usize| -> Result<i64, DatasetError> {
            let v = number(k)?;
            if v.fract() != 0.0 {
                return Err(DatasetError::parse(
                    path,
                    line,
                    COLUMNS[k],
                    format!("{:?} is not an integer", fields[k]),
                ));
            }
            Ok(v as i64)
        };
        let frame = integer(0)?;
        if frame < 1 || frame > i64::from(u32::MAX) {
            return Err(DatasetError::parse(
                path,
                line,
                "frame",
                format!("{frame} is not a MOT frame number (they count from 1)"),
            ));
        }
        let id = integer(1)?;
        let (left, top, width, height, conf) = (number(2)?, number(3)?, number(4)?, number(5)?, number(6)?);
        for (k, v) in [(4, width), (5, height)] {
            if v < 0.0 {
                return Err(DatasetError::parse(
                    path,
                    line,
                    COLUMNS[k],
                    format!("{v} is negative"),
                ));
            }
        }
        if conf == 0.0 {
            continue;
        }
        boxes.push(ImportedBox {
            frame: (frame - 1) as u32,
            track_id: if id < 0 { -1 } else { id },
            bbox: Box2d::new(left, top, left + width, top + height),
            class: None,
            line,
        });
    }
    Ok(boxes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mot_lines_become_zero_based_boxes_and_ignored_lines_are_skipped() {
        let text = "# MOT17 gt\n1,3,10.5,20,30,40,1,1,1.0\n\n2 -1 5 6 7 8 0.9\n3,4,1,1,2,2,0,1,1\n";
        let boxes = parse_mot(text, Path::new("gt.txt")).unwrap();
        assert_eq!(boxes.len(), 2, "{boxes:?}");
        assert_eq!((boxes[0].frame, boxes[0].track_id, boxes[0].line), (0, 3, 2));
        assert_eq!(boxes[0].bbox, Box2d::new(10.5, 20.0, 40.5, 60.0));
        assert_eq!((boxes[1].frame, boxes[1].track_id), (1, -1));
    }

    #[test]
    fn bad_mot_lines_are_named_with_file_line_and_column() {
        let cases = [
            ("1,3,10,20,30\n", "gt.txt:1: field `height`"),
            (
                "1,3,10,20,30,40,1\n0,3,10,20,30,40,1\n",
                "gt.txt:2: field `frame`",
            ),
            ("1,3,10,x,30,40,1\n", "gt.txt:1: field `top`: \"x\""),
            ("1,3.5,10,20,30,40,1\n", "gt.txt:1: field `id`"),
            ("1,3,10,20,-30,40,1\n", "gt.txt:1: field `width`"),
            ("1,3,10,20,30,inf,1\n", "gt.txt:1: field `height`"),
        ];
        for (text, expected) in cases {
            let err = parse_mot(text, Path::new("gt.txt")).unwrap_err().to_string();
            assert!(err.starts_with(expected), "{text:?}: {err}");
            assert!(!err.contains('\n'), "{err}");
        }
    }
}
