//! The bird's-eye-view picture of one sequence's pseudo labels.

use std::path::{Path, PathBuf};

use ba2det_data::viz::{self, BevCanvas};
use ba2det_geom::reconstruction::PointStatus;
use ba2det_geom::{Box3d, Reconstruction};
use image::{Rgb, RgbImage};
use nalgebra::Point2;

use super::run::{FrameLabels, Provenance, PseudoLabels};
use crate::PipelineError;

/// Colour of the static ground-contact candidates.
const YELLOW: Rgb<u8> = Rgb([240, 220, 40]);

/// Largest side of the picture, pixels.
const MAX_SIDE_PX: f64 = 1400.0;

/// Draws, in the world x–z plane: all points (dim grey; ground green), each object's cluster in its own colour,
/// the labels by source (white: complete box fit, grey: incomplete box fit, cyan: G_θ, yellow: static
/// ground-contact candidate, orange: a moving object's trajectory, every 5th frame), the ground-truth boxes
/// where given (green, every 5th frame of each track; for the picture only), and the camera trajectory
/// (magenta).
///
/// # Errors
/// [`PipelineError::Picture`] when the reconstruction has no registered frame or the canvas cannot be made.
pub fn draw_bev(
    path: &Path,
    reconstruction: &Reconstruction,
    result: &PseudoLabels,
    ground_truth: &[FrameLabels],
) -> Result<RgbImage, PipelineError> {
    let picture_error = |reason: String| PipelineError::Picture {
        path: PathBuf::from(path),
        reason,
    };
    let centres: Vec<Point2<f64>> = reconstruction
        .frames
        .iter()
        .filter_map(|f| f.camera_from_world)
        .map(|p| {
            let c = p.inverse().translation();
            Point2::new(c.x, c.z)
        })
        .collect();
    if centres.is_empty() {
        return Err(picture_error("no registered frame".into()));
    }
    let mut ground_truth_in_world: Vec<(i64, Box3d)> = Vec::new();
    for (i, frame) in ground_truth.iter().enumerate() {
        let Some(camera_from_world) = reconstruction.camera_from_world(i) else {
            continue;
        };
        let world_from_camera = camera_from_world.inverse().relabel(); // the world is a y-down camera-style frame
        for label in &frame.labels {
            if let Some(b) = label.object.box3d()
                && (i % 5 == 0 || label.track_id < 0)
            {
                ground_truth_in_world.push((label.track_id, b.transformed(&world_from_camera)));
            }
        }
    }
    let mut fitted: Vec<(&Box3d, Provenance)> = result
        .provenance
        .objects
        .iter()
        .filter(|o| o.provenance != Provenance::Tracked)
        .filter_map(|o| o.box_in_world.as_ref().map(|b| (b, o.provenance)))
        .collect();
    for (record, contact) in result.provenance.objects.iter().zip(&result.contacts) {
        if let (Provenance::Tracked, Some(c)) = (record.provenance, contact) {
            fitted.extend(
                c.boxes_in_world
                    .iter()
                    .step_by(5)
                    .map(|(_, b)| (b, Provenance::Tracked)),
            );
        }
    }
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut extend = |x: f64, z: f64| {
        x0 = x0.min(x);
        x1 = x1.max(x);
        z0 = z0.min(z);
        z1 = z1.max(z);
    };
    for c in &centres {
        extend(c.x, c.y);
    }
    for (b, _) in &fitted {
        extend(b.bottom_center.x, b.bottom_center.z);
    }
    let (x0, x1, z0, z1) = (x0 - 15.0, x1 + 15.0, z0 - 5.0, z1 + 10.0);
    let ppm = (MAX_SIDE_PX / (x1 - x0).max(z1 - z0)).clamp(2.0, 30.0);
    let mut canvas =
        BevCanvas::new((x0, x1), (z0, z1), ppm, viz::DARK).map_err(|e| picture_error(e.to_string()))?;
    canvas.draw_grid(10.0, viz::GRID);
    let dim = Rgb([90, 92, 98]);
    let ground = Rgb([40, 90, 50]);
    for p in &reconstruction.points {
        let q = p.position_in_world;
        let color = match p.status {
            PointStatus::Ground => ground,
            PointStatus::Dynamic => viz::ORANGE,
            PointStatus::Static => dim,
        };
        canvas.draw_point(q.x, q.z, 0, color);
    }
    for object in &result.objects {
        let color = viz::track_color(object.id as i64);
        for &i in &object.points {
            let q = reconstruction.points[i].position_in_world;
            canvas.draw_point(q.x, q.z, 1, color);
        }
    }
    for (_, b) in &ground_truth_in_world {
        canvas.draw_footprint(b, viz::GREEN);
    }
    for (b, provenance) in &fitted {
        let color = match provenance {
            Provenance::Complete | Provenance::GroundTruth => viz::WHITE,
            Provenance::Learned => viz::CYAN,
            Provenance::Contact => YELLOW,
            Provenance::Tracked => viz::ORANGE,
            _ => viz::GREY,
        };
        canvas.draw_footprint(b, color);
    }
    canvas.draw_polyline(&centres, viz::MAGENTA, 2);
    let mut image = canvas.into_image();
    let counts = result.provenance.counts;
    let count = |p: Provenance| {
        result
            .provenance
            .objects
            .iter()
            .filter(|o| o.provenance == p)
            .count()
    };
    let legend = format!(
        "{}: complete {} (white)  incomplete {} (grey)  2D-only {}  moving {}  rejected {}  | G_θ {} (cyan)  \
         contact {} (yellow)  tracked {} (orange)  | GT green",
        result.provenance.sequence,
        counts[0],
        counts[1],
        counts[2],
        counts[3],
        counts[4],
        count(Provenance::Learned),
        count(Provenance::Contact),
        count(Provenance::Tracked)
    );
    viz::draw_label(&mut image, &legend, 6, 6, 14, viz::WHITE, viz::DARK)
        .map_err(|e| picture_error(e.to_string()))?;
    Ok(image)
}
