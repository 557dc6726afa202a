//! The overlay picture of the demo report: a held-out frame with the ground-truth 2D boxes and the predicted
//! 3D boxes, beside a bird's-eye view of both.

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_data::viz::{self, BevCanvas};
use image::RgbImage;

use crate::TrainError;
use crate::batcher::{load_rgb, resized_camera};
use crate::dataset::DetectionItem;

/// Overlays are drawn on the frame enlarged to at least this width, pixels (small synthetic frames stay
/// readable).
pub const OVERLAY_MIN_WIDTH: u32 = 900;
/// Predictions whose heatmap score is below this are not drawn. It is compared with the heatmap score, not
/// with the depth-confidence-weighted score, whose scale depends on how sure the depth head is: a weakly trained
/// detector's weighted scores can all lie below any fixed threshold.
pub const OVERLAY_MIN_SCORE: f64 = 0.3;

/// A held-out frame with its ground-truth 2D boxes (green) and the predicted 3D boxes with heatmap score ≥
/// [`OVERLAY_MIN_SCORE`] (magenta), beside a bird's-eye view of both (GT footprints green, predictions
/// magenta), titled `title`. `heatmap_scores[i]` is the heatmap score of `predictions[i]`.
///
/// # Errors
/// [`TrainError::Image`] naming the frame when it cannot be read; [`TrainError::Picture`] naming it when drawing
/// fails.
pub fn overlay_picture(
    item: &DetectionItem,
    predictions: &[KittiObject],
    heatmap_scores: &[f64],
    title: &str,
) -> Result<RgbImage, TrainError> {
    let draw_error = |e: viz::VizError| TrainError::Picture {
        path: item.image_path.clone(),
        reason: e.to_string(),
    };
    let original = load_rgb(&item.image_path)?;
    let factor = (OVERLAY_MIN_WIDTH as f64 / original.width().max(1) as f64).max(1.0);
    let (w, h) = (
        (original.width() as f64 * factor).round() as u32,
        (original.height() as f64 * factor).round() as u32,
    );
    let mut frame = if factor > 1.0 {
        image::imageops::resize(&original, w, h, image::imageops::FilterType::Triangle)
    } else {
        original.clone()
    };
    let camera = resized_camera(
        &ba2det_geom::PinholeCamera {
            width: original.width(),
            height: original.height(),
            ..item.camera
        },
        w,
        h,
    );
    let (sx, sy) = (
        w as f64 / original.width().max(1) as f64,
        h as f64 / original.height().max(1) as f64,
    );
    for o in item.objects.iter().filter(|o| o.class != ObjectClass::DontCare) {
        viz::draw_box2d(&mut frame, &o.bbox.scaled(sx, sy), viz::GREEN);
    }
    let shown: Vec<&KittiObject> = predictions
        .iter()
        .zip(heatmap_scores)
        .filter(|(_, heat)| **heat >= OVERLAY_MIN_SCORE)
        .map(|(p, _)| p)
        .collect();
    for p in &shown {
        if let Some(b) = p.box3d() {
            viz::draw_box3d(&mut frame, &b, &camera, viz::MAGENTA);
        }
    }
    viz::draw_label(&mut frame, title, 4, 4, 14, viz::WHITE, viz::DARK).map_err(draw_error)?;
    let mut bev = BevCanvas::with_height((-25.0, 25.0), (0.0, 60.0), frame.height().max(300), viz::DARK)
        .map_err(draw_error)?;
    bev.draw_grid(10.0, viz::GRID);
    for b in item.objects.iter().filter_map(KittiObject::box3d) {
        bev.draw_footprint(&b, viz::GREEN);
    }
    for b in shown.iter().filter_map(|p| p.box3d()) {
        bev.draw_footprint(&b, viz::MAGENTA);
    }
    Ok(viz::hstack(&[frame, bev.into_image()], viz::DARK))
}
