//! Pictures of a detector's output, as `ba2det-cli detect` writes them: an overlay of the boxes on the image and
//! a bird's-eye view of their footprints.
//!
//! Each object is drawn as a [`ShownObject`]: its KITTI object, the colour of its 3D box and the tag written
//! above its 2D box. [`ShownObject::detection`] tags a detection with its score and depth (3D box magenta),
//! [`ShownObject::tracked`] a tracked box with its track id too (3D box in its track's colour).

use ba2det_geom::PinholeCamera;
use image::{Rgb, RgbImage};

use super::{BevCanvas, VizError};
use crate::kitti::{KittiObject, TrackedObject};

/// Font size of the tags, pixels.
const TAG_SIZE: u32 = 11;
/// Height above the 2D box's top edge at which a tag starts, pixels (clamped to the image's top row).
const TAG_RAISE: i32 = 14;
/// The bird's-eye view's lateral range (camera x), metres.
const BEV_X_RANGE_M: (f64, f64) = (-20.0, 20.0);
/// The bird's-eye view's range ahead (camera z), metres.
const BEV_Z_RANGE_M: (f64, f64) = (0.0, 80.0);
/// The bird's-eye view's scale, pixels per metre.
const BEV_PIXELS_PER_M: f64 = 6.0;
/// The bird's-eye view's grid spacing, metres.
const BEV_GRID_M: f64 = 10.0;
/// Radius of the camera's dot at the bird's-eye view's origin, pixels.
const BEV_EGO_RADIUS: u32 = 4;

/// One object to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct ShownObject<'a> {
    /// The object: its 2D box (drawn green), its 3D box (drawn in `color`, when it has one).
    pub object: &'a KittiObject,
    /// Colour of the 3D box and of the bird's-eye footprint.
    pub color: Rgb<u8>,
    /// Text written above the 2D box's top-left corner.
    pub tag: String,
}

impl<'a> ShownObject<'a> {
    /// A detection: magenta, tagged `"{score:.2} {depth:.0}m"` (score 0 when it has none; depth is the camera z
    /// of its box).
    pub fn detection(object: &'a KittiObject) -> Self {
        Self {
            object,
            color: super::MAGENTA,
            tag: format!("{:.2} {:.0}m", object.score.unwrap_or(0.0), object.location.z),
        }
    }

    /// A tracked box: in its track's colour ([`detect_track_color`]), tagged `"#{track id} {score:.2}
    /// {depth:.0}m"`.
    pub fn tracked(line: &'a TrackedObject) -> Self {
        Self {
            object: &line.object,
            color: detect_track_color(line.track_id),
            tag: format!(
                "#{} {:.2} {:.0}m",
                line.track_id,
                line.object.score.unwrap_or(0.0),
                line.object.location.z
            ),
        }
    }
}

/// A stable colour per track id from a small palette of the detection colours (magenta, cyan, orange, white),
/// for the tracked boxes of `ba2det-cli detect --video` (the ten-colour [`super::track_color`] is for tracks and
/// clusters elsewhere).
pub fn detect_track_color(track_id: i64) -> Rgb<u8> {
    const PALETTE: [Rgb<u8>; 4] = [super::MAGENTA, super::CYAN, super::ORANGE, super::WHITE];
    PALETTE[track_id.rem_euclid(PALETTE.len() as i64) as usize]
}

/// `image` with `objects` drawn on it in order: each one's 2D box green, its 3D box projected through `camera`
/// in its colour, and its tag (white on dark, 11 px) above the 2D box. A tag that cannot be drawn is left out.
pub fn objects_overlay(image: &RgbImage, camera: &PinholeCamera, objects: &[ShownObject]) -> RgbImage {
    let mut out = image.clone();
    for shown in objects {
        let o = shown.object;
        super::draw_box2d(&mut out, &o.bbox, super::GREEN);
        if let Some(b) = o.box3d() {
            super::draw_box3d(&mut out, &b, camera, shown.color);
        }
        let _ = super::draw_label(
            &mut out,
            &shown.tag,
            o.bbox.x1 as i32,
            (o.bbox.y1 as i32 - TAG_RAISE).max(0),
            TAG_SIZE,
            super::WHITE,
            super::DARK,
        );
    }
    out
}

/// A bird's-eye view of `objects`' footprints (those with a 3D box) in their colours: 40 m wide (camera x from
/// −20 to 20 m), 0–80 m ahead, 6 px per metre, a 10 m grid, and the camera as a white dot at the bottom centre.
///
/// # Errors
/// [`VizError::Canvas`] when the canvas cannot be made (it can for these fixed sizes).
pub fn objects_bev(objects: &[ShownObject]) -> Result<RgbImage, VizError> {
    let mut canvas = BevCanvas::new(BEV_X_RANGE_M, BEV_Z_RANGE_M, BEV_PIXELS_PER_M, super::DARK)?;
    canvas.draw_grid(BEV_GRID_M, super::GRID);
    canvas.draw_point(0.0, 0.0, BEV_EGO_RADIUS, super::WHITE);
    for shown in objects {
        if let Some(b) = shown.object.box3d() {
            canvas.draw_footprint(&b, shown.color);
        }
    }
    Ok(canvas.into_image())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::ObjectClass;
    use crate::viz::{GREEN, MAGENTA};
    use ba2det_geom::{Box2d, Box3d, Dimensions, Intrinsics};
    use nalgebra::Point3;

    fn camera() -> PinholeCamera {
        let k = Intrinsics {
            fx: 200.0,
            fy: 200.0,
            cx: 159.5,
            cy: 99.5,
        };
        PinholeCamera::new(k, 320, 200)
    }

    /// A car 10 m ahead with its 2D box the bounds of its projected corners.
    fn car() -> KittiObject {
        let b = Box3d::new(Point3::new(1.0, 1.5, 10.0), Dimensions::new(1.5, 1.6, 3.9), 0.3);
        let cam = camera();
        let pixels: Vec<_> = b.corners().iter().filter_map(|c| cam.project(c)).collect();
        let x1 = pixels.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
        let x2 = pixels.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
        let y1 = pixels.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        let y2 = pixels.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
        let mut o = KittiObject::new_3d(ObjectClass::Car, Box2d::new(x1, y1, x2, y2), &b);
        o.score = Some(0.8);
        o
    }

    #[test]
    fn the_overlay_draws_the_3d_box_where_its_corners_project_and_the_2d_box_on_its_edges() {
        let o = car();
        let picture = objects_overlay(&RgbImage::new(320, 200), &camera(), &[ShownObject::detection(&o)]);
        let b = o.box3d().unwrap();
        let near = |p: (u32, u32), color: Rgb<u8>| {
            (p.0.saturating_sub(1)..=p.0 + 1)
                .any(|x| (p.1.saturating_sub(1)..=p.1 + 1).any(|y| *picture.get_pixel(x, y) == color))
        };
        for c in b.corners() {
            let p = camera().project(&c).unwrap();
            assert!(
                near((p.x.round() as u32, p.y.round() as u32), MAGENTA),
                "no magenta at corner {p:?}"
            );
        }
        // The bottom edge of the 2D box (the top edge carries the tag).
        let y = o.bbox.y2.round() as u32;
        let x = ((o.bbox.x1 + o.bbox.x2) / 2.0).round() as u32;
        assert!(near((x, y), GREEN), "no green at ({x}, {y})");
        // Nothing is drawn far from the object.
        assert_eq!(*picture.get_pixel(5, 195), Rgb([0, 0, 0]));
    }

    #[test]
    fn the_bev_draws_the_footprint_in_its_colour_and_a_tracked_box_in_its_tracks() {
        let o = car();
        let line = TrackedObject {
            frame: 0,
            track_id: 1,
            object: o.clone(),
        };
        let count = |picture: &RgbImage, color: Rgb<u8>| picture.pixels().filter(|p| **p == color).count();
        let detections = objects_bev(&[ShownObject::detection(&o)]).unwrap();
        assert!(count(&detections, MAGENTA) > 0);
        let tracked = objects_bev(&[ShownObject::tracked(&line)]).unwrap();
        assert_eq!(count(&tracked, MAGENTA), 0);
        assert!(count(&tracked, detect_track_color(1)) > 0);
        assert_eq!(ShownObject::tracked(&line).tag, "#1 0.80 10m");
        assert_eq!(detect_track_color(-1), detect_track_color(3));
    }
}
