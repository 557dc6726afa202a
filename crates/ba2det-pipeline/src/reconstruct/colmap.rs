//! Writers of the reconstruction for other tools: the COLMAP text model (`cameras.txt`, `images.txt`,
//! `points3D.txt`) and an ASCII PLY point cloud.

use std::fmt::Write as _;
use std::path::Path;

use ba2det_data::io::write_atomic;
use ba2det_geom::{CameraFromCamera, PointStatus, Reconstruction};
use nalgebra::{Rotation3, UnitQuaternion};

use crate::PipelineError;

/// Colour of a point by status: grey value for static, green-tinted for ground, red for dynamic.
pub fn point_color(status: PointStatus, intensity: u8) -> [u8; 3] {
    match status {
        PointStatus::Static => [intensity, intensity, intensity],
        PointStatus::Ground => [intensity / 2, 160, intensity / 2],
        PointStatus::Dynamic => [230, 40, 40],
    }
}

/// Writes `cameras.txt`, `images.txt` and `points3D.txt` into `dir`. Image names are the file names of
/// `image_names` (one per frame). Poses are those of the physical camera (COLMAP's world-to-camera).
///
/// # Errors
/// [`PipelineError::Dataset`] when a file cannot be written.
pub fn write_colmap_text(
    dir: &Path,
    recon: &Reconstruction,
    image_names: &[String],
) -> Result<(), PipelineError> {
    let c = &recon.camera;
    let k = &c.intrinsics;
    let cameras = format!(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n1 PINHOLE {} {} {} {} {} {}\n",
        c.width, c.height, k.fx, k.fy, k.cx, k.cy
    );
    write_atomic(&dir.join("cameras.txt"), cameras.as_bytes())?;

    // Point2D indices per image.
    let n = recon.frames.len();
    let mut per_image: Vec<Vec<(f64, f64, usize)>> = vec![Vec::new(); n];
    let mut track_of_point: Vec<Vec<(usize, usize)>> = Vec::with_capacity(recon.points.len());
    for (j, p) in recon.points.iter().enumerate() {
        let mut track = Vec::with_capacity(p.observations.len());
        for o in &p.observations {
            if o.frame < n {
                track.push((o.frame + 1, per_image[o.frame].len()));
                per_image[o.frame].push((o.pixel.x, o.pixel.y, j + 1));
            }
        }
        track_of_point.push(track);
    }
    let phys_from_ref = CameraFromCamera::from_parts(Rotation3::identity(), c.offset);
    let registered = recon.registered_frames();
    let mean_obs = if registered > 0 {
        per_image.iter().map(Vec::len).sum::<usize>() as f64 / registered as f64
    } else {
        0.0
    };
    let mut images = String::new();
    let _ = writeln!(
        images,
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: {registered}, mean observations per image: {mean_obs:.1}"
    );
    for f in &recon.frames {
        let Some(pose) = f.camera_from_world else { continue };
        let phys = phys_from_ref * pose;
        let q: UnitQuaternion<f64> = phys.isometry().rotation;
        let t = phys.translation();
        let name = image_names
            .get(f.index)
            .cloned()
            .unwrap_or_else(|| format!("{:06}.png", f.index));
        let _ = writeln!(
            images,
            "{} {} {} {} {} {} {} {} 1 {}",
            f.index + 1,
            q.w,
            q.i,
            q.j,
            q.k,
            t.x,
            t.y,
            t.z,
            name
        );
        let line: Vec<String> = per_image[f.index]
            .iter()
            .map(|(x, y, id)| format!("{x:.3} {y:.3} {id}"))
            .collect();
        let _ = writeln!(images, "{}", line.join(" "));
    }
    write_atomic(&dir.join("images.txt"), images.as_bytes())?;

    let mut points = String::new();
    let _ = writeln!(
        points,
        "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n# Number of points: {}",
        recon.points.len()
    );
    for (j, p) in recon.points.iter().enumerate() {
        let [r, g, b] = point_color(p.status, p.intensity);
        let x = &p.position_in_world;
        let _ = write!(
            points,
            "{} {} {} {} {r} {g} {b} {}",
            j + 1,
            x.x,
            x.y,
            x.z,
            p.reprojection_rmse
        );
        for (img, idx) in &track_of_point[j] {
            let _ = write!(points, " {img} {idx}");
        }
        points.push('\n');
    }
    write_atomic(&dir.join("points3D.txt"), points.as_bytes())?;
    Ok(())
}

/// Writes the points (coloured by status) and the camera centres (blue) as an ASCII PLY file.
///
/// # Errors
/// [`PipelineError::Dataset`] when the file cannot be written.
pub fn write_ply(path: &Path, recon: &Reconstruction) -> Result<(), PipelineError> {
    let centres: Vec<_> = recon
        .frames
        .iter()
        .filter_map(|f| f.camera_from_world)
        .map(|p| p.inverse().translation())
        .collect();
    let count = recon.points.len() + centres.len();
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment ba2det reconstruction: points by status, then camera centres\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    );
    for p in &recon.points {
        let [r, g, b] = point_color(p.status, p.intensity);
        let x = &p.position_in_world;
        let _ = writeln!(s, "{:.4} {:.4} {:.4} {r} {g} {b}", x.x, x.y, x.z);
    }
    for c in centres {
        let _ = writeln!(s, "{:.4} {:.4} {:.4} 40 80 255", c.x, c.y, c.z);
    }
    write_atomic(path, s.as_bytes())?;
    Ok(())
}
