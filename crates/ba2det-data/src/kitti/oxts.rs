//! KITTI GPS/IMU packets (`oxts/SSSS.txt`, one line per frame) and their conversion to camera poses.
//!
//! A line holds 30 fields (see [`OXTS_COLUMNS`]): latitude and longitude (degrees), altitude (m), roll, pitch
//! and yaw (rad; yaw 0 = east, counter-clockwise positive), velocities, accelerations, angular rates, accuracies
//! and five integer status fields. The IMU frame is x forward, y left, z up.
//!
//! [`poses_from_oxts`] follows the KITTI raw devkit (`convertOxtsToPose.m`): a Mercator projection whose scale
//! is set by the first latitude, rotation `Rz(yaw) · Ry(pitch) · Rx(roll)`, everything relative to the first
//! packet; then the IMU poses are moved into the rectified camera-0 frame with
//! `cam_from_imu = R_rect · Tr_velo_to_cam · Tr_imu_to_velo`:
//!
//! ```text
//! world_from_camera_i = cam_from_imu · imu0_from_imu_i · cam_from_imu⁻¹      (world = camera frame of frame 0)
//! ```

use std::path::Path;

use ba2det_geom::WorldFromCamera;
use nalgebra::{Isometry3, Matrix3, Matrix3x4, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::TrackingCalib;
use crate::DatasetError;

/// Earth radius used by the KITTI devkit's Mercator projection, metres.
pub const EARTH_RADIUS: f64 = 6_378_137.0;

/// The column names of an OXTS line, in order (errors name these).
pub const OXTS_COLUMNS: [&str; 30] = [
    "lat",
    "lon",
    "alt",
    "roll",
    "pitch",
    "yaw",
    "vn",
    "ve",
    "vf",
    "vl",
    "vu",
    "ax",
    "ay",
    "az",
    "af",
    "al",
    "au",
    "wx",
    "wy",
    "wz",
    "wf",
    "wl",
    "wu",
    "pos_accuracy",
    "vel_accuracy",
    "navstat",
    "numsats",
    "posmode",
    "velmode",
    "orimode",
];

/// One GPS/IMU packet (one line of an OXTS file). Units as in the KITTI raw devkit's `dataformat.txt`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OxtsPacket {
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Altitude, metres.
    pub alt: f64,
    /// Roll, rad (0 = level, positive = left side up).
    pub roll: f64,
    /// Pitch, rad (0 = level, positive = front down).
    pub pitch: f64,
    /// Heading, rad (0 = east, positive = counter-clockwise).
    pub yaw: f64,
    /// The remaining 19 real fields, `vn` … `vel_accuracy` (velocities m/s, accelerations m/s², angular rates
    /// rad/s, accuracies), in [`OXTS_COLUMNS`] order.
    pub motion: [f64; 19],
    /// The five status fields `navstat numsats posmode velmode orimode`.
    pub status: [i32; 5],
}

impl OxtsPacket {
    /// A packet at a position and attitude, with zero motion and status fields.
    pub fn at(lat: f64, lon: f64, alt: f64, roll: f64, pitch: f64, yaw: f64) -> Self {
        Self {
            lat,
            lon,
            alt,
            roll,
            pitch,
            yaw,
            ..Self::default()
        }
    }

    /// Parses one OXTS line (30 whitespace-separated fields).
    ///
    /// # Errors
    /// [`DatasetError::Parse`] naming the column ([`OXTS_COLUMNS`]) for a wrong count or a bad number.
    pub fn parse_line(text: &str, path: &Path, line: usize) -> Result<Self, DatasetError> {
        let fields: Vec<&str> = text.split_whitespace().collect();
        if fields.len() != OXTS_COLUMNS.len() {
            let field = OXTS_COLUMNS.get(fields.len()).copied().unwrap_or("field count");
            return Err(DatasetError::parse(
                path,
                line,
                field,
                format!("an OXTS line has 30 fields, this one has {}", fields.len()),
            ));
        }
        let mut real = [0.0; 25];
        for (i, value) in real.iter_mut().enumerate() {
            *value = super::label::parse_finite(fields[i], path, line, OXTS_COLUMNS[i])?;
        }
        let mut status = [0; 5];
        for (i, value) in status.iter_mut().enumerate() {
            let text = fields[25 + i];
            // Some exports write the integer fields as floats (`4.000000`); accept those when integral.
            *value = match text.parse::<i32>() {
                Ok(v) => v,
                Err(_) => match text.parse::<f64>() {
                    Ok(v) if v.fract() == 0.0 && v.abs() < i32::MAX as f64 => v as i32,
                    _ => {
                        return Err(DatasetError::parse(
                            path,
                            line,
                            OXTS_COLUMNS[25 + i],
                            format!("{text:?} is not an integer"),
                        ));
                    }
                },
            };
        }
        let mut motion = [0.0; 19];
        motion.copy_from_slice(&real[6..]);
        Ok(Self {
            lat: real[0],
            lon: real[1],
            alt: real[2],
            roll: real[3],
            pitch: real[4],
            yaw: real[5],
            motion,
            status,
        })
    }

    /// The OXTS line for this packet (reals with 12 significant decimals, so that positions survive to
    /// millimetres).
    pub fn to_line(&self) -> String {
        let reals = [self.lat, self.lon, self.alt, self.roll, self.pitch, self.yaw];
        let mut fields: Vec<String> = reals
            .iter()
            .chain(&self.motion)
            .map(|v| super::format_scientific(*v, 12))
            .collect();
        fields.extend(self.status.iter().map(|s| s.to_string()));
        fields.join(" ")
    }

    /// The IMU pose in the devkit's Mercator frame (x east, y north, z up), with Mercator `scale`.
    fn mercator_from_imu(&self, scale: f64) -> Isometry3<f64> {
        let tx = scale * self.lon.to_radians() * EARTH_RADIUS;
        let ty = scale * EARTH_RADIUS * ((90.0 + self.lat).to_radians() / 2.0).tan().ln();
        let rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.pitch)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll);
        Isometry3::from_parts(
            Translation3::new(tx, ty, self.alt),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }
}

/// Reads an OXTS file (one packet per non-blank line).
///
/// # Errors
/// [`DatasetError::Io`] when the file cannot be read; [`DatasetError::Parse`] for the first malformed line.
pub fn read_oxts(path: &Path) -> Result<Vec<OxtsPacket>, DatasetError> {
    let text = super::read_text(path)?;
    super::content_lines(&text)
        .map(|(line, content)| OxtsPacket::parse_line(content, path, line))
        .collect()
}

/// Writes an OXTS file atomically (folders are created).
///
/// # Errors
/// [`DatasetError::Io`] naming the path when it cannot be written.
pub fn write_oxts(path: &Path, packets: &[OxtsPacket]) -> Result<(), DatasetError> {
    let mut text = String::new();
    for packet in packets {
        text.push_str(&packet.to_line());
        text.push('\n');
    }
    crate::io::write_atomic(path, text.as_bytes())
}

/// The rigid transform closest to a `[R | t]` block (the rotation re-orthonormalised; never fails).
fn rigid_from_matrix3x4(m: &Matrix3x4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    rigid(&r, &Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]))
}

/// The rigid transform with the rotation nearest to `r` (`U Vᵀ` of its SVD, determinant forced to +1; the
/// identity when the SVD fails, which only non-finite input can cause) and translation `t`.
fn rigid(r: &Matrix3<f64>, t: &Vector3<f64>) -> Isometry3<f64> {
    let svd = r.svd(true, true);
    let rotation = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut u = u;
            if (u * v_t).determinant() < 0.0 {
                u.column_mut(2).neg_mut();
            }
            Rotation3::from_matrix_unchecked(u * v_t)
        }
        _ => Rotation3::identity(),
    };
    Isometry3::from_parts(
        Translation3::from(*t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// The rigid transform from the IMU frame to the rectified camera-0 frame:
/// `R_rect · Tr_velo_to_cam · Tr_imu_to_velo` (each block re-orthonormalised).
pub fn camera_from_imu(calib: &TrackingCalib) -> Isometry3<f64> {
    let rect = rigid(&calib.r_rect, &Vector3::zeros());
    rect * rigid_from_matrix3x4(&calib.tr_velo_to_cam) * rigid_from_matrix3x4(&calib.tr_imu_to_velo)
}

/// Camera poses from OXTS packets, as the KITTI devkit converts them (see the module docs): the result maps the
/// rectified camera-0 frame of frame *i* into the one of frame 0 (so the first pose is the identity).
///
/// An empty slice gives an empty vector.
pub fn poses_from_oxts(packets: &[OxtsPacket], calib: &TrackingCalib) -> Vec<WorldFromCamera> {
    let Some(first) = packets.first() else {
        return Vec::new();
    };
    let scale = first.lat.to_radians().cos();
    let mercator_from_imu0 = first.mercator_from_imu(scale);
    let imu0_from_mercator = mercator_from_imu0.inverse();
    let cam_from_imu = camera_from_imu(calib);
    let imu_from_cam = cam_from_imu.inverse();
    packets
        .iter()
        .map(|p| {
            let imu0_from_imu = imu0_from_mercator * p.mercator_from_imu(scale);
            WorldFromCamera::from_isometry(cam_from_imu * imu0_from_imu * imu_from_cam)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ba2det_geom::{Intrinsics, PinholeCamera};
    use std::f64::consts::FRAC_PI_2;

    const CALIB_0000: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/kitti-tracking-labels/calib/0000.txt"
    );

    /// Karlsruhe, where KITTI was recorded.
    const LAT0: f64 = 49.011;
    const LON0: f64 = 8.4236;

    fn ideal_calib() -> TrackingCalib {
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 721.5,
                fy: 721.5,
                cx: 609.5,
                cy: 172.8,
            },
            1242,
            375,
        );
        TrackingCalib::from_camera(&camera)
    }

    /// Packets of a car driving `step` metres per frame due north (yaw π/2), climbing `climb` metres per frame.
    fn drive_north(frames: usize, step: f64, climb: f64) -> Vec<OxtsPacket> {
        (0..frames)
            .map(|i| {
                let lat = LAT0 + (i as f64 * step / EARTH_RADIUS).to_degrees();
                OxtsPacket::at(lat, LON0, 110.0 + climb * i as f64, 0.0, 0.0, FRAC_PI_2)
            })
            .collect()
    }

    #[test]
    fn driving_north_moves_the_camera_along_its_optical_axis() {
        let poses = poses_from_oxts(&drive_north(11, 1.0, 0.0), &ideal_calib());
        assert_eq!(poses.len(), 11);
        assert_relative_eq!(poses[0].to_matrix3x4(), Matrix3x4::identity(), epsilon = 1e-9);
        for (i, pose) in poses.iter().enumerate() {
            let t = pose.translation();
            // Over 10 m the Mercator scale error is below 1e-5 relative.
            assert_relative_eq!(t, Vector3::new(0.0, 0.0, i as f64), epsilon = 1e-4);
            assert_relative_eq!(pose.rotation().matrix(), &Matrix3::identity(), epsilon = 1e-9);
        }
    }

    #[test]
    fn climbing_moves_the_camera_up_which_is_minus_y() {
        let poses = poses_from_oxts(&drive_north(3, 0.0, 0.5), &ideal_calib());
        assert_relative_eq!(
            poses[2].translation(),
            Vector3::new(0.0, -1.0, 0.0),
            epsilon = 1e-9
        );
    }

    #[test]
    fn turning_left_turns_the_optical_axis_towards_minus_x() {
        let turn = 0.3;
        let mut packets = drive_north(2, 0.0, 0.0);
        packets[1].yaw += turn; // counter-clockwise seen from above = a left turn
        let poses = poses_from_oxts(&packets, &ideal_calib());
        let axis = poses[1].transform_vector(&Vector3::z());
        assert_relative_eq!(axis, Vector3::new(-turn.sin(), 0.0, turn.cos()), epsilon = 1e-12);
    }

    #[test]
    fn driving_east_with_heading_east_is_also_forward() {
        let step = 2.0;
        let packets: Vec<OxtsPacket> = (0..3)
            .map(|i| {
                let scale = LAT0.to_radians().cos();
                let lon = LON0 + (i as f64 * step / (EARTH_RADIUS * scale)).to_degrees();
                OxtsPacket::at(LAT0, lon, 110.0, 0.0, 0.0, 0.0)
            })
            .collect();
        let poses = poses_from_oxts(&packets, &ideal_calib());
        assert_relative_eq!(
            poses[2].translation(),
            Vector3::new(0.0, 0.0, 4.0),
            epsilon = 1e-6
        );
    }

    #[test]
    fn real_kitti_calibration_keeps_the_motion_forward() {
        let path = Path::new(CALIB_0000);
        if !path.is_file() {
            eprintln!("skipped: {} is absent", path.display());
            return;
        }
        let calib = super::super::read_calib(path).unwrap();
        let poses = poses_from_oxts(&drive_north(11, 1.0, 0.0), &calib);
        let t = poses[10].translation();
        assert_relative_eq!(t.norm(), 10.0, epsilon = 1e-3);
        // The IMU and the camera are mounted within ~1.5° of each other.
        let angle = (t.z / t.norm()).acos().to_degrees();
        assert!(
            angle < 2.0,
            "camera motion {t} is {angle:.2}° off the optical axis"
        );
    }

    #[test]
    fn oxts_lines_round_trip_and_malformed_ones_name_the_field() {
        let mut packet = OxtsPacket::at(LAT0, LON0, 112.5, 0.01, -0.02, 1.2);
        packet.motion[0] = 3.5;
        packet.status = [4, 10, 4, 4, 0];
        let line = packet.to_line();
        assert_eq!(
            OxtsPacket::parse_line(&line, Path::new("o.txt"), 1).unwrap(),
            packet
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("oxts/0000.txt");
        write_oxts(&path, &[packet, packet]).unwrap();
        assert_eq!(read_oxts(&path).unwrap(), vec![packet, packet]);

        let floats = line.replace(" 4 10 4 4 0", " 4.000000 10 4 4 0");
        assert_eq!(
            OxtsPacket::parse_line(&floats, Path::new("o.txt"), 1).unwrap(),
            packet
        );
        let fields: Vec<&str> = line.split_whitespace().collect();
        let err = OxtsPacket::parse_line(&fields[..29].join(" "), Path::new("o.txt"), 7).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 7, field, .. } if field == "orimode"),
            "{err}"
        );
        let mut bad = fields.clone();
        bad[5] = "north";
        let err = OxtsPacket::parse_line(&bad.join(" "), Path::new("o.txt"), 2).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Parse { line: 2, field, .. } if field == "yaw"),
            "{err}"
        );
        assert!(poses_from_oxts(&[], &ideal_calib()).is_empty());
    }
}
