//! KITTI odometry pose files (`poses/SSSS.txt`, `poses.txt`): one camera-to-world pose per line.
//!
//! Each line holds the 12 numbers of a row-major 3×4 matrix `[R | t]` that maps points in the camera frame of
//! that image to the world frame (the camera frame of the first image in KITTI's ground truth), i.e. a
//! [`WorldFromCamera`]. Line *i* (0-based, blank lines skipped) is the pose of frame *i*. The writer uses 12
//! significant decimals.

use std::path::Path;

use ba2det_geom::WorldFromCamera;
use nalgebra::Matrix3x4;

use crate::DatasetError;

/// Reads a pose file.
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] naming the line and field
/// (`r00` … `t2`) for a bad number, a wrong count or a rotation block that is not a rotation.
pub fn read_poses(path: &Path) -> Result<Vec<WorldFromCamera>, DatasetError> {
    let text = super::read_text(path)?;
    parse_poses(&text, path)
}

/// Names of the 12 numbers of a pose row.
const POSE_COLUMNS: [&str; 12] = [
    "r00", "r01", "r02", "t0", "r10", "r11", "r12", "t1", "r20", "r21", "r22", "t2",
];

/// Parses the text of a pose file; `path` only labels errors.
///
/// # Errors
/// As [`read_poses`], without the I/O case.
pub fn parse_poses(text: &str, path: &Path) -> Result<Vec<WorldFromCamera>, DatasetError> {
    super::content_lines(text)
        .map(|(line, content)| {
            let fields: Vec<&str> = content.split_whitespace().collect();
            if fields.len() != 12 {
                let field = POSE_COLUMNS.get(fields.len()).copied().unwrap_or("field count");
                return Err(DatasetError::parse(
                    path,
                    line,
                    field,
                    format!("a pose row has 12 numbers, this line has {}", fields.len()),
                ));
            }
            let mut values = [0.0; 12];
            for (i, (value, text)) in values.iter_mut().zip(&fields).enumerate() {
                *value = super::label::parse_finite(text, path, line, POSE_COLUMNS[i])?;
            }
            WorldFromCamera::from_matrix3x4(&Matrix3x4::from_row_slice(&values))
                .map_err(|e| DatasetError::parse(path, line, "rotation", e.to_string()))
        })
        .collect()
}

/// The text of a pose file for `poses`.
pub fn format_poses(poses: &[WorldFromCamera]) -> String {
    let mut text = String::with_capacity(poses.len() * 12 * 20);
    for pose in poses {
        let m = pose.to_matrix3x4();
        let row: Vec<String> = (0..12)
            .map(|i| super::format_scientific(m[(i / 4, i % 4)], 12))
            .collect();
        text.push_str(&row.join(" "));
        text.push('\n');
    }
    text
}

/// Writes a pose file atomically (folders are created).
///
/// # Errors
/// [`DatasetError::Io`] naming the path when it cannot be written.
pub fn write_poses(path: &Path, poses: &[WorldFromCamera]) -> Result<(), DatasetError> {
    crate::io::write_atomic(path, format_poses(poses).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ba2det_geom::pose::rotation_about_y;
    use nalgebra::Vector3;

    const ODOMETRY: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-odometry-seq1/poses.txt"
    );

    #[test]
    fn shared_odometry_poses_parse() {
        let path = Path::new(ODOMETRY);
        if !path.is_file() {
            eprintln!("skipped: {} is absent", path.display());
            return;
        }
        let poses = read_poses(path).unwrap();
        // 51 rows (the last without a newline, so `wc -l` says 50): one per image of image_l/.
        assert_eq!(poses.len(), 51);
        assert_relative_eq!(poses[0].translation(), Vector3::zeros(), epsilon = 1e-9);
        // Second row: t = (-1.401751e-02, -2.820321e-02, 1.198998e+00), the car drives forward along +z.
        assert_relative_eq!(
            poses[1].translation(),
            Vector3::new(-1.401751e-02, -2.820321e-02, 1.198998),
            epsilon = 1e-12
        );
        let path_length: f64 = poses
            .windows(2)
            .map(|w| (w[1].translation() - w[0].translation()).norm())
            .sum();
        assert!((55.0..65.0).contains(&path_length), "path length {path_length} m");
    }

    #[test]
    fn poses_round_trip_through_a_file() {
        let poses: Vec<WorldFromCamera> = (0..5)
            .map(|i| {
                let yaw = 0.8 * i as f64 - 1.5; // up to ±1.7 rad: far from the identity
                WorldFromCamera::from_parts(
                    rotation_about_y(yaw),
                    Vector3::new(i as f64 * 1.25, -0.5, 300.0 * i as f64),
                )
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses/0000.txt");
        write_poses(&path, &poses).unwrap();
        let back = read_poses(&path).unwrap();
        assert_eq!(back.len(), poses.len());
        for (a, b) in poses.iter().zip(&back) {
            assert_relative_eq!(a.to_matrix3x4(), b.to_matrix3x4(), epsilon = 1e-9);
        }
    }

    #[test]
    fn a_camera_turned_half_way_round_keeps_its_rotation() {
        // Rotation about y by π (driving back the way the sequence started) and a generic near-π rotation.
        for text in [
            "-1 0 0 5 0 1 0 0 0 0 -1 -3",
            "-0.999999 0 0.001414 0 0 1 0 0 -0.001414 0 -0.999999 0",
        ] {
            let pose = &parse_poses(text, Path::new("p.txt")).unwrap()[0];
            let expected = Matrix3x4::from_row_slice(
                &text
                    .split_whitespace()
                    .map(|t| t.parse::<f64>().unwrap())
                    .collect::<Vec<_>>(),
            );
            assert_relative_eq!(pose.to_matrix3x4(), expected, epsilon = 1e-5);
        }
    }

    #[test]
    fn malformed_pose_rows_name_line_and_field() {
        let identity = "1 0 0 0 0 1 0 0 0 0 1 0";
        let err = parse_poses(&format!("{identity}\n1 0 0 0 0 1 0 0 0 0 1"), Path::new("p.txt")).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 2, field, .. } if field == "t2"),
            "{err}"
        );
        let err = parse_poses(&identity.replacen("1", "one", 1), Path::new("p.txt")).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 1, field, .. } if field == "r00"),
            "{err}"
        );
        let err = parse_poses("2 0 0 0 0 1 0 0 0 0 1 0", Path::new("p.txt")).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 1, field, .. } if field == "rotation"),
            "{err}"
        );
    }
}
