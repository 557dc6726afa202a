//! KITTI object label files (`label_2/NNNNNN.txt` of the object benchmark, and detection outputs): one
//! [`KittiObject`] per line.
//!
//! ```text
//! type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]
//! Car  0.00      0        -1.58 587.0 173.3 614.1 200.1 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59 [0.97]
//! ```
//!
//! Ground truth has 15 fields, detections a 16th, the score. The writer uses KITTI's 2 decimals for the fields
//! and 6 for the score ([`KittiObject::to_object_line`]).

use std::path::Path;

use super::KittiObject;
use crate::DatasetError;

/// Reads an object label file.
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] with the 1-based line number and
/// column for the first malformed line.
pub fn read_object_labels(path: &Path) -> Result<Vec<KittiObject>, DatasetError> {
    let text = super::read_text(path)?;
    parse_object_labels(&text, path)
}

/// Parses the text of an object label file; `path` only labels errors.
///
/// # Errors
/// As [`read_object_labels`], without the I/O case.
pub fn parse_object_labels(text: &str, path: &Path) -> Result<Vec<KittiObject>, DatasetError> {
    super::content_lines(text)
        .map(|(line, content)| KittiObject::parse_object_line(content, path, line))
        .collect()
}

/// The text of an object label file for `objects`.
pub fn format_object_labels(objects: &[KittiObject]) -> String {
    let mut text = String::with_capacity(objects.len() * 100);
    for object in objects {
        text.push_str(&object.to_object_line());
        text.push('\n');
    }
    text
}

/// Writes an object label file atomically (folders are created).
///
/// # Errors
/// [`DatasetError::Io`] naming the path when it cannot be written.
pub fn write_object_labels(path: &Path, objects: &[KittiObject]) -> Result<(), DatasetError> {
    crate::io::write_atomic(path, format_object_labels(objects).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::ObjectClass;

    const CAR: &str = "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59";

    fn parse_err(text: &str) -> (usize, String, String) {
        match parse_object_labels(text, Path::new("o.txt")).unwrap_err() {
            DatasetError::Parse {
                line, field, reason, ..
            } => (line, field, reason),
            other => panic!("expected a parse error, got {other}"),
        }
    }

    #[test]
    fn object_line_parses_and_writes_back_identically() {
        let objects = parse_object_labels(CAR, Path::new("o.txt")).unwrap();
        assert_eq!(objects.len(), 1);
        assert_eq!(objects[0].class, ObjectClass::Car);
        assert_eq!(objects[0].location.z, 46.70);
        assert_eq!(objects[0].to_object_line(), CAR);
    }

    #[test]
    fn detections_round_trip_with_their_score() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pred/000001.txt");
        let mut objects =
            parse_object_labels(&format!("{CAR} 0.931250\n{CAR} 0.5"), Path::new("o.txt")).unwrap();
        assert_eq!(objects[0].score, Some(0.93125));
        objects[1].class = ObjectClass::PersonSitting;
        write_object_labels(&path, &objects).unwrap();
        assert_eq!(read_object_labels(&path).unwrap(), objects);
        assert!(std::fs::read_to_string(&path).unwrap().contains("Person_sitting"));
    }

    #[test]
    fn malformed_object_lines_name_line_and_field() {
        let (line, field, _) = parse_err(&format!("{CAR}\n{}", CAR.replace(" -1.59", "")));
        assert_eq!((line, field.as_str()), (2, "rotation_y"));
        let (line, field, reason) = parse_err(&format!("{CAR}\n\n{}", CAR.replace("1.67", "1,67")));
        assert_eq!((line, field.as_str()), (3, "width"));
        assert!(reason.contains("\"1,67\""), "{reason}");
        let (_, field, reason) = parse_err(&CAR.replace("Car", "car"));
        assert_eq!(field, "type");
        assert!(reason.contains("\"car\""), "{reason}");
        let (_, field, reason) = parse_err(&format!("{CAR} 0.5 0.5"));
        assert_eq!(field, "field count");
        assert!(reason.contains("17 fields"), "{reason}");
    }
}
