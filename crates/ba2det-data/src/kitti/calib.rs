//! KITTI tracking calibration files, `calib/SSSS.txt`.
//!
//! One matrix per line, `key: v0 v1 …` in row-major order:
//!
//! ```text
//! P0: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.728540e+02 0 0 0 1 0      (3×4, camera 0, grey left)
//! P1: …                                                                         (3×4, camera 1, grey right)
//! P2: …                                                                         (3×4, camera 2, colour left)
//! P3: …                                                                         (3×4, camera 3, colour right)
//! R0_rect: …          (3×3; the tracking release spells it `R_rect`)
//! Tr_velo_to_cam: …   (3×4, Velodyne → unrectified camera 0; also `Tr_velo_cam`)
//! Tr_imu_to_velo: …   (3×4, IMU/GPS → Velodyne; also `Tr_imu_velo`)
//! ```
//!
//! The colon after the key is optional (the official tracking files omit it for `R_rect`, `Tr_velo_cam` and
//! `Tr_imu_velo`). Every `P` maps points in the rectified camera-0 frame (the label frame) to pixels of its
//! image. The writer uses the object-benchmark spelling shown above, with 12 significant decimals.

use std::path::Path;

use ba2det_geom::PinholeCamera;
use nalgebra::{Matrix3, Matrix3x4, Vector3};

use crate::DatasetError;

/// Stereo baseline (metres) used by [`TrackingCalib::from_camera`] for the right cameras, KITTI's ≈ 0.54 m.
pub const KITTI_BASELINE: f64 = 0.54;

/// The content of a KITTI tracking calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingCalib {
    /// Projection matrix of camera 0 (grey left): rectified camera-0 point → pixel.
    pub p0: Matrix3x4<f64>,
    /// Projection matrix of camera 1 (grey right).
    pub p1: Matrix3x4<f64>,
    /// Projection matrix of camera 2 (colour left, `image_02`).
    pub p2: Matrix3x4<f64>,
    /// Projection matrix of camera 3 (colour right, `image_03`).
    pub p3: Matrix3x4<f64>,
    /// Rectifying rotation: unrectified camera 0 → rectified camera 0.
    pub r_rect: Matrix3<f64>,
    /// Velodyne → unrectified camera 0, `[R | t]`.
    pub tr_velo_to_cam: Matrix3x4<f64>,
    /// IMU/GPS → Velodyne, `[R | t]`.
    pub tr_imu_to_velo: Matrix3x4<f64>,
}

/// One key of the file: its accepted spellings and how many numbers it holds.
struct Key {
    names: &'static [&'static str],
    len: usize,
}

const KEYS: [Key; 7] = [
    Key {
        names: &["P0"],
        len: 12,
    },
    Key {
        names: &["P1"],
        len: 12,
    },
    Key {
        names: &["P2"],
        len: 12,
    },
    Key {
        names: &["P3"],
        len: 12,
    },
    Key {
        names: &["R0_rect", "R_rect"],
        len: 9,
    },
    Key {
        names: &["Tr_velo_to_cam", "Tr_velo_cam"],
        len: 12,
    },
    Key {
        names: &["Tr_imu_to_velo", "Tr_imu_velo"],
        len: 12,
    },
];

impl TrackingCalib {
    /// The camera of `image_02` (from [`TrackingCalib::p2`]) for images of `width` × `height` pixels.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] when P2 is not of the form `K [I | t]` (see
    /// [`PinholeCamera::from_projection_matrix`]).
    pub fn camera(&self, width: u32, height: u32) -> Result<PinholeCamera, DatasetError> {
        PinholeCamera::from_projection_matrix(&self.p2, width, height)
            .map_err(|e| DatasetError::invalid("calib P2", e.to_string()))
    }

    /// A calibration for a camera that is the `image_02` camera: `P2` is `camera`'s projection matrix, `P0` the
    /// same intrinsics without offset, `P1`/`P3` the same shifted by [`KITTI_BASELINE`] to the right, `R_rect`
    /// the identity, `Tr_velo_to_cam` the axis permutation from a Velodyne frame (x forward, y left, z up) at
    /// the camera origin to the camera frame (x right, y down, z forward), and `Tr_imu_to_velo` the identity.
    ///
    /// Used by writers of data that has no real calibration (the synthetic generator, manifest conversion).
    pub fn from_camera(camera: &PinholeCamera) -> Self {
        let k = camera.intrinsics.matrix();
        let with_offset = |t: Vector3<f64>| {
            let mut p = Matrix3x4::zeros();
            p.fixed_view_mut::<3, 3>(0, 0).copy_from(&k);
            p.set_column(3, &(k * t));
            p
        };
        let right = Vector3::new(-KITTI_BASELINE, 0.0, 0.0);
        #[rustfmt::skip]
        let tr_velo_to_cam = Matrix3x4::new(
            0.0, -1.0, 0.0, 0.0,
            0.0, 0.0, -1.0, 0.0,
            1.0, 0.0, 0.0, 0.0,
        );
        Self {
            p0: with_offset(Vector3::zeros()),
            p1: with_offset(right),
            p2: camera.projection_matrix(),
            p3: with_offset(camera.offset + right),
            r_rect: Matrix3::identity(),
            tr_velo_to_cam,
            tr_imu_to_velo: Matrix3x4::identity(),
        }
    }
}

/// Reads a tracking calibration file (both key spellings, colon optional).
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] naming the line and key for a
/// bad number or a wrong count; [`DatasetError::Invalid`] naming the missing keys.
pub fn read_calib(path: &Path) -> Result<TrackingCalib, DatasetError> {
    let text = super::read_text(path)?;
    parse_calib(&text, path)
}

/// Parses the text of a tracking calibration file; `path` only labels errors.
///
/// Unknown keys are ignored; a key given twice is an error.
///
/// # Errors
/// As [`read_calib`], without the I/O case.
pub fn parse_calib(text: &str, path: &Path) -> Result<TrackingCalib, DatasetError> {
    let mut values: [Option<Vec<f64>>; 7] = Default::default();
    for (line, content) in super::content_lines(text) {
        let (key, rest) = split_key(content);
        let Some(slot) = KEYS.iter().position(|k| k.names.contains(&key)) else {
            continue;
        };
        let numbers = super::parse_numbers(rest, path, line, key)?;
        if numbers.len() != KEYS[slot].len {
            return Err(DatasetError::parse(
                path,
                line,
                key,
                format!("expected {} numbers, found {}", KEYS[slot].len, numbers.len()),
            ));
        }
        if values[slot].is_some() {
            return Err(DatasetError::parse(path, line, key, "given twice"));
        }
        values[slot] = Some(numbers);
    }
    let missing: Vec<&str> = KEYS
        .iter()
        .zip(&values)
        .filter(|(_, v)| v.is_none())
        .map(|(k, _)| k.names[0])
        .collect();
    if !missing.is_empty() {
        return Err(DatasetError::invalid(
            path,
            format!("calibration lacks {}", missing.join(", ")),
        ));
    }
    let m34 = |i: usize| Matrix3x4::from_row_slice(values[i].as_deref().unwrap_or(&[0.0; 12]));
    Ok(TrackingCalib {
        p0: m34(0),
        p1: m34(1),
        p2: m34(2),
        p3: m34(3),
        r_rect: Matrix3::from_row_slice(values[4].as_deref().unwrap_or(&[0.0; 9])),
        tr_velo_to_cam: m34(5),
        tr_imu_to_velo: m34(6),
    })
}

/// Splits `key: numbers` or `key numbers` into the key (without colon) and the rest.
pub(crate) fn split_key(content: &str) -> (&str, &str) {
    let content = content.trim_start();
    let end = content
        .find(|c: char| c.is_whitespace() || c == ':')
        .unwrap_or(content.len());
    let key = &content[..end];
    let rest = content[end..].trim_start();
    (key, rest.strip_prefix(':').unwrap_or(rest))
}

/// The text of a calibration file for `calib`.
pub fn format_calib(calib: &TrackingCalib) -> String {
    let mut text = String::new();
    let mut row = |key: &str, values: &mut dyn Iterator<Item = f64>| {
        text.push_str(key);
        text.push(':');
        for v in values {
            text.push(' ');
            text.push_str(&super::format_scientific(v, 12));
        }
        text.push('\n');
    };
    let rows34 = |m: &Matrix3x4<f64>| -> Vec<f64> { (0..12).map(|i| m[(i / 4, i % 4)]).collect() };
    row("P0", &mut rows34(&calib.p0).into_iter());
    row("P1", &mut rows34(&calib.p1).into_iter());
    row("P2", &mut rows34(&calib.p2).into_iter());
    row("P3", &mut rows34(&calib.p3).into_iter());
    row("R0_rect", &mut (0..9).map(|i| calib.r_rect[(i / 3, i % 3)]));
    row("Tr_velo_to_cam", &mut rows34(&calib.tr_velo_to_cam).into_iter());
    row("Tr_imu_to_velo", &mut rows34(&calib.tr_imu_to_velo).into_iter());
    text
}

/// Writes a calibration file atomically (folders are created).
///
/// # Errors
/// [`DatasetError::Io`] naming the path when it cannot be written.
pub fn write_calib(path: &Path, calib: &TrackingCalib) -> Result<(), DatasetError> {
    crate::io::write_atomic(path, format_calib(calib).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ba2det_geom::Intrinsics;

    const DATA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels/calib"
    );

    /// Sequence 0000 of the tracking release in its official spelling (no colons after three keys).
    const OFFICIAL: &str = "\
P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R_rect 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_cam 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_velo 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
";

    #[test]
    fn official_tracking_spelling_parses() {
        let calib = parse_calib(OFFICIAL, Path::new("c.txt")).unwrap();
        assert_eq!(calib.p2[(0, 3)], 44.85728);
        assert_eq!(calib.r_rect[(2, 2)], 0.9999631);
        assert_eq!(calib.tr_velo_to_cam[(2, 3)], -0.2717806);
        assert_eq!(calib.tr_imu_to_velo[(0, 3)], -0.8086759);
        let camera = calib.camera(1242, 375).unwrap();
        assert_eq!(camera.intrinsics.fx, 721.5377);
        assert_relative_eq!(
            camera.offset.x,
            (44.85728 - 609.5593 * 2.745884e-3) / 721.5377,
            epsilon = 1e-12
        );
    }

    #[test]
    fn every_shared_calibration_parses_and_round_trips() {
        let dir = Path::new(DATA);
        if !dir.is_dir() {
            eprintln!("skipped: {} is absent", dir.display());
            return;
        }
        let mut count = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let calib = read_calib(&path).unwrap();
            let camera = calib.camera(1242, 375).unwrap();
            assert!(
                (700.0..730.0).contains(&camera.intrinsics.fx),
                "{}: fx {}",
                path.display(),
                camera.intrinsics.fx
            );
            assert_eq!(
                parse_calib(&format_calib(&calib), &path).unwrap(),
                calib,
                "{}",
                path.display()
            );
            count += 1;
        }
        assert_eq!(count, 21);
    }

    #[test]
    fn written_calibration_uses_kitti_notation() {
        let calib = parse_calib(OFFICIAL, Path::new("c.txt")).unwrap();
        let text = format_calib(&calib);
        assert!(
            text.starts_with("P0: 7.215377000000e+02 0.000000000000e+00"),
            "{text}"
        );
        assert!(text.contains("\nR0_rect: 9.999239000000e-01"), "{text}");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("calib/0000.txt");
        write_calib(&path, &calib).unwrap();
        assert_eq!(read_calib(&path).unwrap(), calib);
    }

    #[test]
    fn missing_keys_and_bad_rows_are_named() {
        let without_p3: String = OFFICIAL
            .lines()
            .filter(|l| !l.starts_with("P3"))
            .map(|l| format!("{l}\n"))
            .collect();
        let err = parse_calib(&without_p3, Path::new("c.txt")).unwrap_err();
        assert!(err.to_string().contains("lacks P3"), "{err}");
        let short = OFFICIAL.replace("R_rect 9.999239e-01 ", "R_rect ");
        match parse_calib(&short, Path::new("c.txt")).unwrap_err() {
            DatasetError::Parse {
                line, field, reason, ..
            } => {
                assert_eq!((line, field.as_str()), (5, "R_rect"), "{reason}");
                assert!(reason.contains("expected 9 numbers, found 8"), "{reason}");
            }
            other => panic!("{other}"),
        }
        let bad = OFFICIAL.replace("4.485728e+01", "4.48e+0x");
        match parse_calib(&bad, Path::new("c.txt")).unwrap_err() {
            DatasetError::Parse { line, field, .. } => assert_eq!((line, field.as_str()), (3, "P2[3]")),
            other => panic!("{other}"),
        }
    }

    #[test]
    fn calibration_from_a_camera_gives_that_camera_back() {
        let mut camera = PinholeCamera::new(
            Intrinsics {
                fx: 721.5,
                fy: 721.5,
                cx: 609.5,
                cy: 172.8,
            },
            1242,
            375,
        );
        camera.offset = Vector3::new(0.06, 0.0, 0.0);
        let calib = TrackingCalib::from_camera(&camera);
        let back = calib.camera(1242, 375).unwrap();
        assert_relative_eq!(back.offset, camera.offset, epsilon = 1e-12);
        assert_eq!(back.intrinsics, camera.intrinsics);
        let p3 = PinholeCamera::from_projection_matrix(&calib.p3, 1242, 375).unwrap();
        assert_relative_eq!(p3.offset.x, 0.06 - KITTI_BASELINE, epsilon = 1e-12);
        // Velodyne forward (x) is camera forward (z); Velodyne left (y) is camera −x.
        assert_eq!(
            calib.tr_velo_to_cam * nalgebra::Vector4::new(1.0, 2.0, 3.0, 1.0),
            Vector3::new(-2.0, -3.0, 1.0)
        );
    }
}
