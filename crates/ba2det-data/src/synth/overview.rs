//! The overview picture of a sequence: frames with ground-truth 2D and projected 3D boxes, and a bird's-eye view
//! of the ego trajectory and the vehicles.

use image::RgbImage;
use nalgebra::Point2;

use crate::viz::{self, BevCanvas};

use super::SynthError;
use super::frame::SequenceGenerator;

/// Renders frame `frame` of `generator` with its labels drawn: 2D boxes green, 3D boxes orange (moving) or cyan
/// (parked), a `track class` tag per object and a title.
///
/// # Errors
/// [`SynthError::InvalidConfig`] for a frame beyond the sequence; [`SynthError::Viz`] when text cannot be drawn.
pub fn annotated_frame(generator: &SequenceGenerator, frame: usize) -> Result<RgbImage, SynthError> {
    let camera = *generator.camera();
    let text = (14.0 * camera.height as f64 / 375.0).round().max(9.0) as u32;
    let rendered = generator.render_frame(frame)?;
    let mut image = rendered.image.clone();
    for o in &rendered.objects {
        let color = if o.moving { viz::ORANGE } else { viz::CYAN };
        viz::draw_box3d(&mut image, &o.box3d, &camera, color);
        viz::draw_box2d(&mut image, &o.box2d, viz::GREEN);
    }
    for o in &rendered.objects {
        let tag = format!("{} {}", o.track_id, o.class);
        viz::draw_label(
            &mut image,
            &tag,
            o.box2d.x1 as i32,
            o.box2d.y1 as i32 - text as i32 - 2,
            text,
            viz::WHITE,
            viz::DARK,
        )?;
    }
    let title = format!(
        "sequence {} frame {:06}: {} labelled objects",
        generator.name(),
        frame,
        rendered.objects.len()
    );
    viz::draw_label(&mut image, &title, 4, 4, text + 2, viz::WHITE, viz::DARK)?;
    Ok(image)
}

/// Renders `frames` of `generator` with their labels drawn (2D boxes green; 3D boxes orange for moving and cyan
/// for parked vehicles, with track ids), stacked, beside a bird's-eye view in the world frame: the ego trajectory
/// (magenta), the vehicles at the middle listed frame, and the paths of the moving ones.
///
/// # Errors
/// [`SynthError::InvalidConfig`] for a frame beyond the sequence; [`SynthError::Viz`] when text cannot be drawn.
pub fn overview_image(generator: &SequenceGenerator, frames: &[usize]) -> Result<RgbImage, SynthError> {
    let camera = *generator.camera();
    let text = (14.0 * camera.height as f64 / 375.0).round().max(9.0) as u32;
    let mut panels = Vec::new();
    for &i in frames {
        panels.push(annotated_frame(generator, i)?);
    }
    let left = viz::vstack(&panels, viz::DARK);

    // Bird's-eye view of the world frame.
    let n = generator.frames();
    let ego: Vec<Point2<f64>> = (0..n)
        .map(|i| {
            let t = generator.world_from_camera(i).translation();
            Point2::new(t.x, t.z)
        })
        .collect();
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &ego {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        z0 = z0.min(p.y);
        z1 = z1.max(p.y);
    }
    let (x0, x1, z0, z1) = (x0 - 25.0, x1 + 25.0, z0 - 10.0, z1 + 50.0);
    let mut bev = BevCanvas::with_height((x0, x1), (z0, z1), left.height(), viz::DARK)?;
    bev.draw_grid(10.0, viz::GRID);
    let middle = frames
        .get(frames.len() / 2)
        .copied()
        .unwrap_or(0)
        .min(n.saturating_sub(1));
    let inside = |x: f64, z: f64| x > x0 && x < x1 && z > z0 && z < z1;
    for track in generator.tracks() {
        let Some(b) = generator.box_in_world(track.track_id, middle) else {
            continue;
        };
        if track.moving {
            let path: Vec<Point2<f64>> = (0..n)
                .filter_map(|i| generator.box_in_world(track.track_id, i))
                .map(|b| Point2::new(b.bottom_center.x, b.bottom_center.z))
                .filter(|p| inside(p.x, p.y))
                .collect();
            bev.draw_polyline(&path, viz::GREY, 1);
        }
        if inside(b.bottom_center.x, b.bottom_center.z) {
            bev.draw_footprint(&b, if track.moving { viz::ORANGE } else { viz::CYAN });
        }
    }
    bev.draw_polyline(&ego, viz::MAGENTA, 2);
    if let Some(p) = ego.get(middle) {
        bev.draw_point(p.x, p.y, 3, viz::MAGENTA);
    }
    viz::draw_label(
        bev.image_mut(),
        "bird's-eye view (world, 10 m grid)",
        4,
        4,
        text,
        viz::WHITE,
        viz::DARK,
    )?;
    Ok(viz::hstack(&[left, bev.into_image()], viz::DARK))
}
