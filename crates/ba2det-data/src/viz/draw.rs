//! Lines, rectangles, 2D boxes and projected 3D box wireframes on RGB images.

use ba2det_geom::{Box2d, Box3d, PinholeCamera};
use image::{Rgb, RgbImage};
use nalgebra::Point2;

/// Blends `color` into pixel `(x, y)` with opacity `alpha` (0–1); pixels outside the image are ignored.
pub fn blend_pixel(image: &mut RgbImage, x: i64, y: i64, color: Rgb<u8>, alpha: f32) {
    if x < 0 || y < 0 || x >= image.width() as i64 || y >= image.height() as i64 {
        return;
    }
    let p = image.get_pixel_mut(x as u32, y as u32);
    for c in 0..3 {
        p.0[c] = (p.0[c] as f32 + (color.0[c] as f32 - p.0[c] as f32) * alpha)
            .round()
            .clamp(0.0, 255.0) as u8;
    }
}

/// Fills the axis-aligned rectangle `[x0, x1] × [y0, y1]` (inclusive, clipped to the image) with `color` at
/// opacity `alpha`.
pub fn fill_rect(image: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, color: Rgb<u8>, alpha: f32) {
    let (xa, xb) = (x0.max(0), x1.min(image.width() as i64 - 1));
    let (ya, yb) = (y0.max(0), y1.min(image.height() as i64 - 1));
    for y in ya..=yb {
        for x in xa..=xb {
            blend_pixel(image, x, y, color, alpha);
        }
    }
}

/// Clips the segment `a → b` to the rectangle `[lo, hi]` (Liang–Barsky); `None` when it misses it.
fn clip_segment(
    a: Point2<f64>,
    b: Point2<f64>,
    lo: Point2<f64>,
    hi: Point2<f64>,
) -> Option<(Point2<f64>, Point2<f64>)> {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-d.x, a.x - lo.x),
        (d.x, hi.x - a.x),
        (-d.y, a.y - lo.y),
        (d.y, hi.y - a.y),
    ] {
        if p.abs() < 1e-12 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then(|| (a + d * t0, a + d * t1))
}

/// Draws a line from `a` to `b` (pixel coordinates, any values: clipped to the image), `thickness` pixels wide.
pub fn draw_line(image: &mut RgbImage, a: Point2<f64>, b: Point2<f64>, color: Rgb<u8>, thickness: u32) {
    if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
        return;
    }
    let pad = thickness as f64;
    let lo = Point2::new(-pad, -pad);
    let hi = Point2::new(
        image.width() as f64 - 1.0 + pad,
        image.height() as f64 - 1.0 + pad,
    );
    let Some((a, b)) = clip_segment(a, b, lo, hi) else {
        return;
    };
    let steps = (b - a).abs().max().ceil().max(1.0) as usize;
    let r = thickness.max(1) as i64;
    let (off0, off1) = (-(r - 1) / 2, r / 2);
    for i in 0..=steps {
        let p = a + (b - a) * (i as f64 / steps as f64);
        let (x, y) = (p.x.round() as i64, p.y.round() as i64);
        for dy in off0..=off1 {
            for dx in off0..=off1 {
                blend_pixel(image, x + dx, y + dy, color, 1.0);
            }
        }
    }
}

/// Draws a polyline through `points`.
pub fn draw_polyline(image: &mut RgbImage, points: &[Point2<f64>], color: Rgb<u8>, thickness: u32) {
    for w in points.windows(2) {
        draw_line(image, w[0], w[1], color, thickness);
    }
}

/// Draws the outline of a 2D box (inclusive pixel edges), 2 pixels wide.
pub fn draw_box2d(image: &mut RgbImage, b: &Box2d, color: Rgb<u8>) {
    let c = [
        Point2::new(b.x1, b.y1),
        Point2::new(b.x2, b.y1),
        Point2::new(b.x2, b.y2),
        Point2::new(b.x1, b.y2),
    ];
    for i in 0..4 {
        draw_line(image, c[i], c[(i + 1) % 4], color, 2);
    }
}

/// Draws the wireframe of a 3D box (in `camera`'s reference frame) projected into the image, with a cross on
/// its front face. Edges are clipped at the near plane, so boxes beside or behind the camera draw correctly.
pub fn draw_box3d(image: &mut RgbImage, b: &Box3d, camera: &PinholeCamera, color: Rgb<u8>) {
    // Corners 0, 1, 4, 5 are the front (+x, heading) face in the KITTI devkit order.
    const FRONT: [(usize, usize); 2] = [(0, 5), (1, 4)];
    let near = 0.05 - camera.offset.z;
    let corners = b.corners();
    for &(i, j) in Box3d::EDGES.iter().chain(FRONT.iter()) {
        let (mut p, mut q) = (corners[i], corners[j]);
        if p.z < near && q.z < near {
            continue;
        }
        if p.z < near {
            p = p + (q - p) * ((near - p.z) / (q.z - p.z));
        } else if q.z < near {
            q = q + (p - q) * ((near - q.z) / (p.z - q.z));
        }
        if let (Some(a), Some(c)) = (camera.project(&p), camera.project(&q)) {
            draw_line(image, a, c, color, if FRONT.contains(&(i, j)) { 1 } else { 2 });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ba2det_geom::{Dimensions, Intrinsics};
    use nalgebra::Point3;

    #[test]
    fn box2d_outline_lands_on_its_edges_only() {
        let mut img = RgbImage::new(40, 30);
        draw_box2d(&mut img, &Box2d::new(5.0, 6.0, 20.0, 18.0), Rgb([255, 0, 0]));
        assert_eq!(img.get_pixel(5, 10).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(12, 18).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(12, 12).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(30, 25).0, [0, 0, 0]);
    }

    #[test]
    fn lines_far_outside_the_image_are_clipped_without_panicking() {
        let mut img = RgbImage::new(20, 10);
        draw_line(
            &mut img,
            Point2::new(-1e9, 5.0),
            Point2::new(1e9, 5.0),
            Rgb([9, 9, 9]),
            1,
        );
        assert_eq!(img.get_pixel(0, 5).0, [9, 9, 9]);
        assert_eq!(img.get_pixel(19, 5).0, [9, 9, 9]);
        draw_line(
            &mut img,
            Point2::new(f64::NAN, 0.0),
            Point2::new(3.0, 3.0),
            Rgb([1, 1, 1]),
            3,
        );
    }

    #[test]
    fn a_box_around_the_camera_draws_without_panicking() {
        let cam = PinholeCamera::new(
            Intrinsics {
                fx: 50.0,
                fy: 50.0,
                cx: 20.0,
                cy: 15.0,
            },
            40,
            30,
        );
        let mut img = RgbImage::new(40, 30);
        draw_box3d(
            &mut img,
            &Box3d::new(Point3::new(0.0, 1.0, 0.0), Dimensions::new(2.0, 2.0, 4.0), 0.3),
            &cam,
            Rgb([0, 255, 0]),
        );
        draw_box3d(
            &mut img,
            &Box3d::new(Point3::new(0.0, 1.0, 10.0), Dimensions::new(1.5, 1.6, 3.9), 0.3),
            &cam,
            Rgb([0, 255, 0]),
        );
        assert!(img.pixels().any(|p| p.0 == [0, 255, 0]));
    }
}
