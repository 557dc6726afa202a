//! KITTI raw drives, read where KITTI ships them.
//!
//! ```text
//! DATE/calib_cam_to_cam.txt                 P_rect_00 … P_rect_03, R_rect_00 (required)
//! DATE/calib_velo_to_cam.txt                R, T: Velodyne → unrectified camera 0 (required)
//! DATE/calib_imu_to_velo.txt                R, T: IMU/GPS → Velodyne (required)
//! DATE/DATE_drive_NNNN_sync/                the drive folder (`--data` points here)
//!   image_02/data/0000000000.png …          the left colour frames (the file number is the frame index)
//!   oxts/data/0000000000.txt …              one GPS/IMU packet per frame (optional: poses when present)
//!   label_02/NNNN.txt                       2D boxes, KITTI tracking label format (optional; not part of the
//!                                           KITTI release: `ba2det-cli import --out DRIVE` writes it)
//!   poses/NNNN.txt, meta/NNNN.json          optional, as in the tracking layout (poses/ wins over oxts/)
//! ```
//!
//! A drive reads as a tracking dataset with one sequence, named after the drive number `NNNN` (the folder's
//! whole name when it does not follow KITTI's naming). The three calibration files become one
//! [`TrackingCalib`] (`P_rect_0k` → `Pk`, `R_rect_00` → `R_rect`, `[R | T]` → `Tr_velo_to_cam` and
//! `Tr_imu_to_velo`), so the rest of the workspace sees no difference.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix3x4};

use super::{OxtsPacket, TrackingCalib};
use crate::DatasetError;

/// The camera-to-camera calibration file of a recording date.
pub const CAM_TO_CAM_FILE: &str = "calib_cam_to_cam.txt";
/// The Velodyne-to-camera calibration file of a recording date.
pub const VELO_TO_CAM_FILE: &str = "calib_velo_to_cam.txt";
/// The IMU-to-Velodyne calibration file of a recording date.
pub const IMU_TO_VELO_FILE: &str = "calib_imu_to_velo.txt";

/// Whether `dir` is a KITTI raw drive folder: it holds `image_02/data/`.
pub fn is_raw_drive(dir: &Path) -> bool {
    raw_image_dir(dir).is_dir()
}

/// The frame folder of a raw drive, `DRIVE/image_02/data`.
pub fn raw_image_dir(drive: &Path) -> PathBuf {
    drive.join("image_02").join("data")
}

/// The sequence name of a raw drive folder: `NNNN` of `DATE_drive_NNNN_sync` (or `…_extract`), else the
/// folder's name.
pub fn raw_sequence_name(drive: &Path) -> String {
    let folder = drive
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "drive".to_owned());
    folder
        .split_once("_drive_")
        .and_then(|(_, rest)| rest.split('_').next())
        .filter(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()))
        .map_or(folder.clone(), str::to_owned)
}

/// The folder of a drive's calibration files: its parent (`DATE/`).
///
/// # Errors
/// [`DatasetError::Invalid`] naming the drive when it has no parent folder.
pub fn raw_calib_dir(drive: &Path) -> Result<PathBuf, DatasetError> {
    let absolute = if drive.is_absolute() {
        drive.to_path_buf()
    } else {
        std::env::current_dir()
            .map_err(|e| DatasetError::io(drive, e))?
            .join(drive)
    };
    absolute.parent().map(Path::to_path_buf).ok_or_else(|| {
        DatasetError::invalid(
            drive,
            "a raw drive folder needs a parent folder with its calibration",
        )
    })
}

/// Reads the three calibration files of a raw drive (one level above `drive`) into one [`TrackingCalib`].
///
/// # Errors
/// [`DatasetError::Invalid`] naming a missing file or key; [`DatasetError::Parse`] naming the file, line and key
/// of a bad number or a wrong count; [`DatasetError::Io`] when a file cannot be read.
pub fn read_raw_calib(drive: &Path) -> Result<TrackingCalib, DatasetError> {
    let dir = raw_calib_dir(drive)?;
    let cam = read_keys(
        &dir.join(CAM_TO_CAM_FILE),
        &[
            ("P_rect_00", 12),
            ("P_rect_01", 12),
            ("P_rect_02", 12),
            ("P_rect_03", 12),
            ("R_rect_00", 9),
        ],
    )?;
    let velo = read_keys(&dir.join(VELO_TO_CAM_FILE), &[("R", 9), ("T", 3)])?;
    let imu = read_keys(&dir.join(IMU_TO_VELO_FILE), &[("R", 9), ("T", 3)])?;
    let rigid = |v: &[Vec<f64>]| {
        let mut m = Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::from_row_slice(&v[0]));
        for (row, t) in v[1].iter().enumerate() {
            m[(row, 3)] = *t;
        }
        m
    };
    Ok(TrackingCalib {
        p0: Matrix3x4::from_row_slice(&cam[0]),
        p1: Matrix3x4::from_row_slice(&cam[1]),
        p2: Matrix3x4::from_row_slice(&cam[2]),
        p3: Matrix3x4::from_row_slice(&cam[3]),
        r_rect: Matrix3::from_row_slice(&cam[4]),
        tr_velo_to_cam: rigid(&velo),
        tr_imu_to_velo: rigid(&imu),
    })
}

/// The numbers of `keys` (name, count) in a `key: numbers` file, in the order asked; other keys (such as
/// `calib_time: 09-Jan-2012 13:57:47`) are ignored.
fn read_keys(path: &Path, keys: &[(&str, usize)]) -> Result<Vec<Vec<f64>>, DatasetError> {
    if !path.is_file() {
        return Err(DatasetError::invalid(
            path,
            "missing: a KITTI raw drive reads its calibration one level above the drive folder",
        ));
    }
    let text = super::read_text(path)?;
    let mut values: Vec<Option<Vec<f64>>> = vec![None; keys.len()];
    for (line, content) in super::content_lines(&text) {
        let (key, rest) = super::calib::split_key(content);
        let Some(slot) = keys.iter().position(|(k, _)| *k == key) else {
            continue;
        };
        let numbers = super::parse_numbers(rest, path, line, key)?;
        if numbers.len() != keys[slot].1 {
            return Err(DatasetError::parse(
                path,
                line,
                key,
                format!("expected {} numbers, found {}", keys[slot].1, numbers.len()),
            ));
        }
        if values[slot].is_some() {
            return Err(DatasetError::parse(path, line, key, "given twice"));
        }
        values[slot] = Some(numbers);
    }
    let missing: Vec<&str> = keys
        .iter()
        .zip(&values)
        .filter(|(_, v)| v.is_none())
        .map(|((k, _), _)| *k)
        .collect();
    if !missing.is_empty() {
        return Err(DatasetError::invalid(
            path,
            format!("calibration lacks {}", missing.join(", ")),
        ));
    }
    Ok(values.into_iter().flatten().collect())
}

/// Reads a raw drive's `oxts/data/*.txt` (one packet per file, files sorted by name), or `None` when the drive
/// has no such folder or it is empty.
///
/// # Errors
/// [`DatasetError::Parse`] naming the file of a malformed packet; [`DatasetError::Invalid`] naming a file that
/// holds no packet or more than one; [`DatasetError::Io`] when the folder cannot be listed.
pub fn read_raw_oxts(drive: &Path) -> Result<Option<Vec<OxtsPacket>>, DatasetError> {
    let dir = drive.join("oxts").join("data");
    if !dir.is_dir() {
        return Ok(None);
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))? {
        let path = entry.map_err(|e| DatasetError::io(&dir, e))?.path();
        if path.is_file() && path.extension().is_some_and(|e| e == "txt") {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        return Ok(None);
    }
    let mut packets = Vec::with_capacity(files.len());
    for path in &files {
        let text = super::read_text(path)?;
        let mut lines = super::content_lines(&text);
        let Some((line, content)) = lines.next() else {
            return Err(DatasetError::invalid(path, "holds no OXTS packet"));
        };
        if let Some((extra, _)) = lines.next() {
            return Err(DatasetError::parse(
                path,
                extra,
                "packet",
                "a raw drive's OXTS file holds one packet",
            ));
        }
        packets.push(OxtsPacket::parse_line(content, path, line)?);
    }
    Ok(Some(packets))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kitti::TrackingDataset;

    /// KITTI's 2011_09_26 calibration (the first rows of the real files; P_rect_02 is the colour camera's).
    const CAM_TO_CAM: &str = "calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
";
    const VELO_TO_CAM: &str = "calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
";
    const IMU_TO_VELO: &str = "calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
";

    /// Writes `DATE/DATE_drive_0005_sync` with 3 frames (32×20 PNG), its calibration and, if `oxts`, 3 packets
    /// 1 m apart heading east; returns the drive folder.
    pub(crate) fn write_raw_drive(root: &Path, oxts: bool) -> PathBuf {
        let date = root.join("2011_09_26");
        let drive = date.join("2011_09_26_drive_0005_sync");
        let image = image::RgbImage::from_fn(32, 20, |x, y| image::Rgb([x as u8 * 8, y as u8 * 12, 7]));
        for i in 0..3 {
            crate::io::write_png_atomic(&raw_image_dir(&drive).join(format!("{i:010}.png")), &image).unwrap();
        }
        crate::io::write_atomic(&date.join(CAM_TO_CAM_FILE), CAM_TO_CAM.as_bytes()).unwrap();
        crate::io::write_atomic(&date.join(VELO_TO_CAM_FILE), VELO_TO_CAM.as_bytes()).unwrap();
        crate::io::write_atomic(&date.join(IMU_TO_VELO_FILE), IMU_TO_VELO.as_bytes()).unwrap();
        if oxts {
            for i in 0..3 {
                let lat = 49.0 + (i as f64 / crate::kitti::oxts::EARTH_RADIUS).to_degrees();
                let packet = OxtsPacket::at(lat, 8.4, 110.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
                let path = drive.join("oxts/data").join(format!("{i:010}.txt"));
                crate::io::write_atomic(&path, format!("{}\n", packet.to_line()).as_bytes()).unwrap();
            }
        }
        drive
    }

    #[test]
    fn a_raw_drive_opens_as_one_sequence_with_its_calibration_and_oxts_poses() {
        let dir = tempfile::tempdir().unwrap();
        let drive = write_raw_drive(dir.path(), true);
        assert!(is_raw_drive(&drive));
        let dataset = TrackingDataset::open(&drive).unwrap();
        assert_eq!(dataset.sequence_names(), vec!["0005".to_owned()]);
        assert_eq!(dataset.image_dir("0005"), raw_image_dir(&drive));
        let seq = dataset.load_sequence("0005").unwrap();
        assert_eq!((seq.camera.width, seq.camera.height), (32, 20));
        assert!(
            (seq.camera.intrinsics.fx - 721.5377).abs() < 1e-9,
            "{:?}",
            seq.camera.intrinsics
        );
        assert!((seq.calib.r_rect[(0, 1)] - 9.837760e-03).abs() < 1e-12);
        assert!((seq.calib.tr_velo_to_cam[(2, 3)] + 2.717806e-01).abs() < 1e-12);
        assert!((seq.calib.tr_imu_to_velo[(0, 3)] + 8.086759e-01).abs() < 1e-12);
        assert_eq!(
            seq.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert!(seq.labels.is_empty());
        // 1 m north per frame with the car heading north: 1 m forward (camera z), the IMU→camera lever arm
        // cancels in the relative motion.
        let poses = seq.poses.as_ref().unwrap();
        assert_eq!(poses.len(), 3);
        let step = poses[0].inverse() * poses[1];
        let forward = step.translation();
        assert!(
            (forward.norm() - 1.0).abs() < 1e-3 && forward.z > 0.99,
            "{forward}"
        );
    }

    #[test]
    fn a_raw_drive_reads_its_imported_boxes_and_works_without_oxts() {
        let dir = tempfile::tempdir().unwrap();
        let drive = write_raw_drive(dir.path(), false);
        let labels = "0 -1 Car 0 0 -10 1 2 10 12 -1 -1 -1 -1000 -1000 -1000 -10\n";
        crate::io::write_atomic(&drive.join("label_02/0005.txt"), labels.as_bytes()).unwrap();
        let seq = TrackingDataset::open(&drive)
            .unwrap()
            .load_sequence("0005")
            .unwrap();
        assert!(seq.poses.is_none());
        assert_eq!(seq.labels.len(), 1);
        assert_eq!(seq.labels_in_frame(0)[0].object.bbox.x2, 10.0);
    }

    #[test]
    fn a_raw_drive_names_its_missing_or_bad_calibration_and_oxts() {
        let dir = tempfile::tempdir().unwrap();
        let drive = write_raw_drive(dir.path(), true);
        let date = drive.parent().unwrap().to_path_buf();
        let dataset = TrackingDataset::open(&drive).unwrap();

        std::fs::write(drive.join("oxts/data/0000000001.txt"), "49.0 8.4 nan\n").unwrap();
        let err = dataset.load_sequence("0005").unwrap_err().to_string();
        assert!(err.contains("0000000001.txt:1"), "{err}");
        std::fs::remove_dir_all(drive.join("oxts")).unwrap();

        let text = CAM_TO_CAM.replace("P_rect_02: 7.215377e+02", "P_rect_02: x");
        std::fs::write(date.join(CAM_TO_CAM_FILE), text).unwrap();
        let err = dataset.load_sequence("0005").unwrap_err().to_string();
        assert!(
            err.contains("calib_cam_to_cam.txt:8") && err.contains("P_rect_02"),
            "{err}"
        );

        let text = CAM_TO_CAM.replace("R_rect_00", "R_rect_09");
        std::fs::write(date.join(CAM_TO_CAM_FILE), text).unwrap();
        let err = dataset.load_sequence("0005").unwrap_err().to_string();
        assert!(err.contains("lacks R_rect_00"), "{err}");

        std::fs::remove_file(date.join(IMU_TO_VELO_FILE)).unwrap();
        std::fs::write(date.join(CAM_TO_CAM_FILE), CAM_TO_CAM).unwrap();
        let err = dataset.load_sequence("0005").unwrap_err().to_string();
        assert!(
            err.contains("calib_imu_to_velo.txt") && err.contains("missing"),
            "{err}"
        );
    }

    #[test]
    fn the_drive_number_names_the_sequence() {
        assert_eq!(
            raw_sequence_name(Path::new("a/2011_09_26_drive_0093_sync")),
            "0093"
        );
        assert_eq!(
            raw_sequence_name(Path::new("2011_10_03_drive_0027_extract")),
            "0027"
        );
        assert_eq!(raw_sequence_name(Path::new("/data/my_drive")), "my_drive");
    }
}
