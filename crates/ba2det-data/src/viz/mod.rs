//! Pictures for people: 2D boxes, projected 3D box wireframes, bird's-eye views and text labels on RGB images.
//!
//! Used by the synthetic generator's overview and by every later stage that shows its results. All functions
//! clip to the image and accept any coordinates (including points far outside or behind the camera) without
//! panicking.
//!
//! ```
//! use ba2det_data::viz::{self, BevCanvas};
//! use ba2det_geom::Box2d;
//! use image::{Rgb, RgbImage};
//!
//! let mut frame = RgbImage::new(200, 100);
//! viz::draw_box2d(&mut frame, &Box2d::new(20.0, 30.0, 80.0, 70.0), viz::GREEN);
//! let mut bev = BevCanvas::new((-20.0, 20.0), (0.0, 60.0), 4.0, viz::DARK).unwrap();
//! bev.draw_grid(10.0, viz::GRID);
//! let stacked = viz::hstack(&[frame, bev.into_image()], viz::DARK);
//! assert_eq!(stacked.height(), 240);
//! ```

mod bev;
mod detections;
mod draw;
mod layout;
mod text;

pub use bev::BevCanvas;
pub use detections::{ShownObject, detect_track_color, objects_bev, objects_overlay};
pub use draw::{blend_pixel, draw_box2d, draw_box3d, draw_line, draw_polyline, fill_rect};
pub use layout::{blit, hstack, vstack};
pub use text::{draw_label, draw_text, font_family, text_size};

use image::Rgb;

/// What can go wrong drawing.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// The embedded font could not be used.
    #[error("text rendering: {0}")]
    Font(String),
    /// A canvas of impossible size was requested.
    #[error("bird's-eye canvas: {0}")]
    Canvas(String),
}

/// Green, for 2D boxes.
pub const GREEN: Rgb<u8> = Rgb([40, 220, 60]);
/// Orange, for moving objects.
pub const ORANGE: Rgb<u8> = Rgb([255, 150, 20]);
/// Cyan, for static objects.
pub const CYAN: Rgb<u8> = Rgb([40, 200, 240]);
/// Magenta, for the ego vehicle and predictions.
pub const MAGENTA: Rgb<u8> = Rgb([230, 60, 220]);
/// White, for text.
pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
/// Grey, for secondary items.
pub const GREY: Rgb<u8> = Rgb([150, 150, 150]);
/// Dark background.
pub const DARK: Rgb<u8> = Rgb([24, 26, 30]);
/// Grid lines on a dark background.
pub const GRID: Rgb<u8> = Rgb([52, 56, 62]);

/// A distinct, stable colour per track id (for tracks and clusters).
pub fn track_color(track_id: i64) -> Rgb<u8> {
    const PALETTE: [[u8; 3]; 10] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
    ];
    Rgb(PALETTE[track_id.rem_euclid(PALETTE.len() as i64) as usize])
}
