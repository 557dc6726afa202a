//! Bird's-eye-view canvases: the x–z ground plane of a frame (camera or world, y down) seen from above.
//!
//! ```text
//!        z (forward) ↑ image up
//!                    │
//!                    └──→ x (right) = image right
//! ```

use ba2det_geom::Box3d;
use image::{Rgb, RgbImage};
use nalgebra::Point2;

use super::VizError;
use super::draw::{draw_line, draw_polyline, fill_rect};

/// A top-down canvas with a fixed metric extent.
#[derive(Debug, Clone)]
pub struct BevCanvas {
    image: RgbImage,
    x_min: f64,
    z_max: f64,
    pixels_per_metre: f64,
}

impl BevCanvas {
    /// A canvas covering `x ∈ [x_min, x_max]`, `z ∈ [z_min, z_max]` metres at `pixels_per_metre`, filled with
    /// `background`.
    ///
    /// # Errors
    /// [`VizError::Canvas`] when the ranges are empty or not finite, or the canvas would exceed 8192 pixels a side.
    pub fn new(
        x_range: (f64, f64),
        z_range: (f64, f64),
        pixels_per_metre: f64,
        background: Rgb<u8>,
    ) -> Result<Self, VizError> {
        let (x_min, x_max) = x_range;
        let (z_min, z_max) = z_range;
        let w = (x_max - x_min) * pixels_per_metre;
        let h = (z_max - z_min) * pixels_per_metre;
        if !(w.is_finite() && h.is_finite() && w >= 1.0 && h >= 1.0 && w <= 8192.0 && h <= 8192.0) {
            return Err(VizError::Canvas(format!(
                "x {x_min}..{x_max}, z {z_min}..{z_max} m at {pixels_per_metre} px/m gives {w:.0}x{h:.0} pixels"
            )));
        }
        let image = RgbImage::from_pixel(w.ceil() as u32, h.ceil() as u32, background);
        Ok(Self {
            image,
            x_min,
            z_max,
            pixels_per_metre,
        })
    }

    /// A canvas `height` pixels high showing `x_range` × `z_range` (the scale follows from the z range).
    ///
    /// # Errors
    /// As [`BevCanvas::new`].
    pub fn with_height(
        x_range: (f64, f64),
        z_range: (f64, f64),
        height: u32,
        background: Rgb<u8>,
    ) -> Result<Self, VizError> {
        let span = z_range.1 - z_range.0;
        Self::new(x_range, z_range, height as f64 / span, background)
    }

    /// The pixel of ground point `(x, z)`.
    pub fn to_pixel(&self, x: f64, z: f64) -> Point2<f64> {
        Point2::new(
            (x - self.x_min) * self.pixels_per_metre,
            (self.z_max - z) * self.pixels_per_metre,
        )
    }

    /// Scale, pixels per metre.
    pub fn pixels_per_metre(&self) -> f64 {
        self.pixels_per_metre
    }

    /// Grid lines every `spacing` metres.
    pub fn draw_grid(&mut self, spacing: f64, color: Rgb<u8>) {
        if !(spacing.is_finite() && spacing > 0.0) {
            return;
        }
        let (w, h) = (self.image.width() as f64, self.image.height() as f64);
        let x_max = self.x_min + w / self.pixels_per_metre;
        let z_min = self.z_max - h / self.pixels_per_metre;
        let mut x = (self.x_min / spacing).ceil() * spacing;
        while x <= x_max {
            let p = self.to_pixel(x, 0.0);
            draw_line(
                &mut self.image,
                Point2::new(p.x, 0.0),
                Point2::new(p.x, h),
                color,
                1,
            );
            x += spacing;
        }
        let mut z = (z_min / spacing).ceil() * spacing;
        while z <= self.z_max {
            let p = self.to_pixel(0.0, z);
            draw_line(
                &mut self.image,
                Point2::new(0.0, p.y),
                Point2::new(w, p.y),
                color,
                1,
            );
            z += spacing;
        }
    }

    /// A filled square dot of `radius` pixels at ground point `(x, z)`.
    pub fn draw_point(&mut self, x: f64, z: f64, radius: u32, color: Rgb<u8>) {
        let p = self.to_pixel(x, z);
        let (px, py, r) = (p.x.round() as i64, p.y.round() as i64, radius as i64);
        fill_rect(&mut self.image, px - r, py - r, px + r, py + r, color, 1.0);
    }

    /// Many dots (e.g. a point cloud's `(x, z)`).
    pub fn draw_points(&mut self, points: &[Point2<f64>], radius: u32, color: Rgb<u8>) {
        for p in points {
            self.draw_point(p.x, p.y, radius, color);
        }
    }

    /// A polyline through ground points `(x, z)` (a trajectory).
    pub fn draw_polyline(&mut self, points: &[Point2<f64>], color: Rgb<u8>, thickness: u32) {
        let pixels: Vec<Point2<f64>> = points.iter().map(|p| self.to_pixel(p.x, p.y)).collect();
        draw_polyline(&mut self.image, &pixels, color, thickness);
    }

    /// The footprint of a 3D box (its x–z rectangle), with a line from its centre to its front.
    pub fn draw_footprint(&mut self, b: &Box3d, color: Rgb<u8>) {
        let poly = b.bev_polygon();
        let pixels: Vec<Point2<f64>> = poly.iter().map(|p| self.to_pixel(p.x, p.y)).collect();
        for i in 0..pixels.len() {
            draw_line(
                &mut self.image,
                pixels[i],
                pixels[(i + 1) % pixels.len()],
                color,
                2,
            );
        }
        let c = b.bottom_center;
        let front = c + b.heading() * (0.5 * b.dimensions.length);
        let (a, b) = (self.to_pixel(c.x, c.z), self.to_pixel(front.x, front.z));
        draw_line(&mut self.image, a, b, color, 1);
    }

    /// The canvas image (for text or further drawing).
    pub fn image_mut(&mut self) -> &mut RgbImage {
        &mut self.image
    }

    /// The finished image.
    pub fn into_image(self) -> RgbImage {
        self.image
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::Dimensions;
    use nalgebra::Point3;

    #[test]
    fn world_to_pixel_puts_forward_up_and_right_right() {
        let c = BevCanvas::new((-10.0, 10.0), (0.0, 40.0), 5.0, Rgb([0, 0, 0])).unwrap();
        assert_eq!(c.to_pixel(-10.0, 40.0), Point2::new(0.0, 0.0));
        assert_eq!(c.to_pixel(10.0, 0.0), Point2::new(100.0, 200.0));
        assert!(BevCanvas::new((0.0, 0.0), (0.0, 1.0), 5.0, Rgb([0, 0, 0])).is_err());
    }

    #[test]
    fn footprint_is_drawn_where_the_box_is() {
        let mut c = BevCanvas::new((-10.0, 10.0), (0.0, 40.0), 5.0, Rgb([0, 0, 0])).unwrap();
        let b = Box3d::new(Point3::new(2.0, 1.6, 20.0), Dimensions::new(1.5, 2.0, 4.0), 0.0);
        c.draw_footprint(&b, Rgb([255, 0, 0]));
        let img = c.into_image();
        // Left edge of the footprint (x = 0 m) at pixel column 50, rows for z in 19..21.
        assert_eq!(img.get_pixel(50, 100).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(70, 150).0, [0, 0, 0]);
    }
}
