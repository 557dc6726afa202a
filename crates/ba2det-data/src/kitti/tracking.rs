//! KITTI tracking label files, `label_02/SSSS.txt`: one [`TrackedObject`] per line.
//!
//! ```text
//! frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]
//! 0     0        Van  0         0        -1.79 296.7 161.8 455.2 292.4 2.00 1.82 4.43 -4.55 1.86 13.41 -2.12
//! ```
//!
//! `DontCare` regions carry track id −1, truncation −1 and occlusion −1. Blank lines are skipped (line numbers in
//! errors still count them). The writer uses 6 decimals ([`TrackedObject::to_tracking_line`]), one object per
//! line, `\n`-terminated, and writes atomically.

use std::path::Path;

use super::TrackedObject;
use crate::DatasetError;

/// Reads a tracking label file.
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] with the 1-based line number and
/// column for the first malformed line.
pub fn read_tracking_labels(path: &Path) -> Result<Vec<TrackedObject>, DatasetError> {
    let text = super::read_text(path)?;
    parse_tracking_labels(&text, path)
}

/// Parses the text of a tracking label file; `path` only labels errors.
///
/// # Errors
/// As [`read_tracking_labels`], without the I/O case.
pub fn parse_tracking_labels(text: &str, path: &Path) -> Result<Vec<TrackedObject>, DatasetError> {
    super::content_lines(text)
        .map(|(line, content)| TrackedObject::parse_tracking_line(content, path, line))
        .collect()
}

/// Reads a tracking label file with the 1-based line number of each object (for checks that name the line).
///
/// # Errors
/// As [`read_tracking_labels`].
pub(crate) fn read_numbered_tracking_labels(
    path: &Path,
) -> Result<Vec<(usize, TrackedObject)>, DatasetError> {
    let text = super::read_text(path)?;
    super::content_lines(&text)
        .map(|(line, content)| Ok((line, TrackedObject::parse_tracking_line(content, path, line)?)))
        .collect()
}

/// The text of a tracking label file for `objects` (one line each, in the given order).
pub fn format_tracking_labels(objects: &[TrackedObject]) -> String {
    let mut text = String::with_capacity(objects.len() * 120);
    for object in objects {
        text.push_str(&object.to_tracking_line());
        text.push('\n');
    }
    text
}

/// Writes a tracking label file atomically (folders are created).
///
/// # Errors
/// [`DatasetError::Io`] naming the path when it cannot be written.
pub fn write_tracking_labels(path: &Path, objects: &[TrackedObject]) -> Result<(), DatasetError> {
    crate::io::write_atomic(path, format_tracking_labels(objects).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::{KittiObject, ObjectClass};
    use ba2det_geom::{Box2d, Box3d, Dimensions};
    use nalgebra::Point3;
    use proptest::prelude::*;

    const DATA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels"
    );

    const VAN: &str = "0 0 Van 0 0 -1.793451 296.744956 161.752147 455.226042 292.372804 2.000000 1.823255 \
                       4.433886 -4.552284 1.858523 13.410495 -2.115488";

    fn parse_err(text: &str) -> (usize, String, String) {
        match parse_tracking_labels(text, Path::new("t.txt")).unwrap_err() {
            DatasetError::Parse {
                line, field, reason, ..
            } => (line, field, reason),
            other => panic!("expected a parse error, got {other}"),
        }
    }

    #[test]
    fn kitti_line_parses_into_its_fields() {
        let objects = parse_tracking_labels(VAN, Path::new("t.txt")).unwrap();
        assert_eq!(objects.len(), 1);
        let o = &objects[0];
        assert_eq!(
            (o.frame, o.track_id, o.object.class.clone()),
            (0, 0, ObjectClass::Van)
        );
        assert_eq!(
            o.object.bbox,
            Box2d::new(296.744956, 161.752147, 455.226042, 292.372804)
        );
        assert_eq!(o.object.dimensions, Dimensions::new(2.0, 1.823255, 4.433886));
        assert_eq!(o.object.location, Point3::new(-4.552284, 1.858523, 13.410495));
        assert_eq!(o.object.rotation_y, -2.115488);
        assert_eq!(o.object.score, None);
        assert_eq!(
            o.to_tracking_line(),
            VAN.split_whitespace().collect::<Vec<_>>().join(" ")
        );
    }

    #[test]
    fn optional_score_column_is_read() {
        let objects = parse_tracking_labels(&format!("{VAN} 0.875"), Path::new("t.txt")).unwrap();
        assert_eq!(objects[0].object.score, Some(0.875));
    }

    #[test]
    fn blank_lines_are_skipped_but_counted() {
        let text = format!("\n{VAN}\n\n{VAN} 0.5\n\n");
        assert_eq!(parse_tracking_labels(&text, Path::new("t.txt")).unwrap().len(), 2);
        let (line, _, _) = parse_err(&format!("\n{VAN}\n\n0 0 Van\n"));
        assert_eq!(line, 4);
    }

    #[test]
    fn too_few_fields_name_the_first_missing_column() {
        let short: Vec<&str> = VAN.split_whitespace().take(16).collect();
        let (line, field, reason) = parse_err(&format!("{VAN}\n{}", short.join(" ")));
        assert_eq!((line, field.as_str()), (2, "rotation_y"), "{reason}");
        assert!(reason.contains("16 fields"), "{reason}");
        let (_, field, _) = parse_err("0");
        assert_eq!(field, "track_id");
    }

    #[test]
    fn too_many_fields_are_an_error() {
        let (line, field, reason) = parse_err(&format!("{VAN} 0.5 7"));
        assert_eq!((line, field.as_str()), (1, "field count"), "{reason}");
        assert!(
            reason.contains("19 fields") && reason.contains("\"7\""),
            "{reason}"
        );
    }

    #[test]
    fn bad_float_names_the_column_and_the_text() {
        let bad = VAN.replace("-2.115488", "-2.1x5");
        let (line, field, reason) = parse_err(&format!("{VAN}\n{VAN}\n{bad}"));
        assert_eq!((line, field.as_str()), (3, "rotation_y"));
        assert!(reason.contains("\"-2.1x5\""), "{reason}");
        let (_, field, reason) = parse_err(&VAN.replace("13.410495", "nan"));
        assert_eq!(field, "z");
        assert!(reason.contains("finite"), "{reason}");
        let (_, field, _) = parse_err(&VAN.replacen("0 0 Van", "x 0 Van", 1));
        assert_eq!(field, "frame");
        let (_, field, _) = parse_err(&VAN.replacen("0 0 Van 0 0", "0 0 Van 0 0.5", 1));
        assert_eq!(field, "occluded");
    }

    #[test]
    fn unknown_class_is_named() {
        let (line, field, reason) = parse_err(&VAN.replace("Van", "bus"));
        assert_eq!((line, field.as_str()), (1, "type"));
        assert!(reason.contains("\"bus\""), "{reason}");
    }

    #[test]
    fn error_message_carries_file_line_and_field() {
        let err =
            parse_tracking_labels(&VAN.replace("Van", "bus"), Path::new("label_02/0003.txt")).unwrap_err();
        let message = err.to_string();
        assert!(
            message.starts_with("label_02/0003.txt:1: field `type`"),
            "{message}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let err = read_tracking_labels(Path::new("/nonexistent/label.txt")).unwrap_err();
        assert!(
            matches!(err, DatasetError::Io { .. }) && err.to_string().contains("/nonexistent/label.txt"),
            "{err}"
        );
    }

    #[test]
    fn write_then_read_gives_the_same_objects() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("label_02/0000.txt");
        let box3d = Box3d::new(
            Point3::new(1.5, 1.6, 20.25),
            Dimensions::new(1.5, 1.625, 3.875),
            0.5,
        );
        let mut with_score = TrackedObject {
            frame: 3,
            track_id: 7,
            object: KittiObject::new_3d(ObjectClass::Car, Box2d::new(10.5, 20.25, 100.0, 80.0), &box3d),
        };
        with_score.object.alpha = -0.25;
        with_score.object.score = Some(0.5);
        let dont_care = TrackedObject {
            frame: 4,
            track_id: -1,
            object: KittiObject {
                truncated: -1.0,
                occluded: -1,
                ..KittiObject::new_2d(ObjectClass::DontCare, Box2d::new(1.0, 2.0, 3.0, 4.0))
            },
        };
        let objects = vec![with_score, dont_care];
        write_tracking_labels(&path, &objects).unwrap();
        assert_eq!(read_tracking_labels(&path).unwrap(), objects);
        write_tracking_labels(&path, &[]).unwrap();
        assert!(read_tracking_labels(&path).unwrap().is_empty());
    }

    #[test]
    fn every_shared_kitti_tracking_label_file_parses_and_round_trips() {
        let dir = Path::new(DATA).join("label_02");
        if !dir.is_dir() {
            eprintln!("skipped: {} is absent", dir.display());
            return;
        }
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        let (mut lines, mut cars, mut with_3d) = (0, 0, 0);
        for path in &files {
            let objects = read_tracking_labels(path).unwrap();
            lines += objects.len();
            cars += objects
                .iter()
                .filter(|o| o.object.class == ObjectClass::Car)
                .count();
            with_3d += objects.iter().filter(|o| o.object.has_3d()).count();
            let again = parse_tracking_labels(&format_tracking_labels(&objects), path).unwrap();
            assert_eq!(again, objects, "{} does not round-trip", path.display());
        }
        assert_eq!(files.len(), 21);
        assert_eq!(lines, 65_301, "label lines in all files");
        assert_eq!(cars, 27_300, "Car lines");
        // Every line but DontCare carries a 3D box.
        assert_eq!(with_3d, 65_301 - 18_039, "lines with a 3D box");
    }

    fn object_strategy() -> impl Strategy<Value = TrackedObject> {
        let class = prop::sample::select(ObjectClass::ALL.to_vec());
        let micro = |lo: i64, hi: i64| (lo..hi).prop_map(|v| v as f64 * 1e-6);
        (
            (
                0u32..10_000,
                -1i64..1000,
                class,
                0i32..4,
                prop::option::of(micro(0, 1_000_000)),
            ),
            (
                micro(-3_141_593, 3_141_593),
                micro(0, 1_242_000_000),
                micro(0, 375_000_000),
            ),
            (micro(0, 5_000_000), micro(0, 5_000_000), micro(0, 15_000_000)),
            (
                micro(-50_000_000, 50_000_000),
                micro(-5_000_000, 5_000_000),
                micro(0, 100_000_000),
                micro(-3_141_593, 3_141_593),
            ),
            prop::bool::ANY,
        )
            .prop_map(
                |(
                    (frame, track_id, class, occluded, score),
                    (alpha, u, v),
                    (h, w, l),
                    (x, y, z, ry),
                    trunc_level,
                )| {
                    TrackedObject {
                        frame,
                        track_id,
                        object: KittiObject {
                            class,
                            truncated: if trunc_level { occluded as f64 } else { 0.0 },
                            occluded,
                            alpha,
                            bbox: Box2d::new(u, v, u + 10.0, v + 20.0),
                            dimensions: Dimensions::new(h, w, l),
                            location: Point3::new(x, y, z),
                            rotation_y: ry,
                            score,
                        },
                    }
                },
            )
    }

    proptest! {
        #[test]
        fn tracking_line_round_trip(object in object_strategy()) {
            let line = object.to_tracking_line();
            let back = TrackedObject::parse_tracking_line(&line, Path::new("p.txt"), 1).unwrap();
            // Values on a 1e-6 grid print exactly with 6 decimals; the parse returns the nearest f64.
            let o = &object.object;
            let b = &back.object;
            prop_assert_eq!((back.frame, back.track_id, &b.class, b.occluded), (object.frame, object.track_id, &o.class, o.occluded));
            let pairs = [
                (o.truncated, b.truncated), (o.alpha, b.alpha), (o.bbox.x1, b.bbox.x1), (o.bbox.y2, b.bbox.y2),
                (o.dimensions.length, b.dimensions.length), (o.location.z, b.location.z), (o.rotation_y, b.rotation_y),
            ];
            for (a, c) in pairs {
                prop_assert!((a - c).abs() <= 1e-9, "{} vs {} in {}", a, c, line);
            }
            prop_assert_eq!(o.score.is_some(), b.score.is_some());
            if let (Some(a), Some(c)) = (o.score, b.score) {
                prop_assert!((a - c).abs() <= 1e-9, "score {} vs {}", a, c);
            }
            // And a second write is byte-identical.
            prop_assert_eq!(back.to_tracking_line(), line);
        }
    }
}
