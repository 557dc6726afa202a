//! Composing pictures: copying one image into another, stacking images side by side or on top of each other.

use image::{Rgb, RgbImage};

/// Copies `src` into `dst` with its top-left corner at `(x, y)`, clipped to `dst`.
pub fn blit(dst: &mut RgbImage, src: &RgbImage, x: i64, y: i64) {
    for (sx, sy, p) in src.enumerate_pixels() {
        let (dx, dy) = (x + sx as i64, y + sy as i64);
        if dx >= 0 && dy >= 0 && dx < dst.width() as i64 && dy < dst.height() as i64 {
            dst.put_pixel(dx as u32, dy as u32, *p);
        }
    }
}

/// Images side by side, top-aligned, on `background`.
pub fn hstack(images: &[RgbImage], background: Rgb<u8>) -> RgbImage {
    let w = images.iter().map(|i| i.width()).sum::<u32>().max(1);
    let h = images.iter().map(|i| i.height()).max().unwrap_or(1).max(1);
    let mut out = RgbImage::from_pixel(w, h, background);
    let mut x = 0i64;
    for i in images {
        blit(&mut out, i, x, 0);
        x += i.width() as i64;
    }
    out
}

/// Images one above the other, left-aligned, on `background`.
pub fn vstack(images: &[RgbImage], background: Rgb<u8>) -> RgbImage {
    let w = images.iter().map(|i| i.width()).max().unwrap_or(1).max(1);
    let h = images.iter().map(|i| i.height()).sum::<u32>().max(1);
    let mut out = RgbImage::from_pixel(w, h, background);
    let mut y = 0i64;
    for i in images {
        blit(&mut out, i, 0, y);
        y += i.height() as i64;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stacking_adds_sizes_and_keeps_pixels() {
        let a = RgbImage::from_pixel(3, 2, Rgb([1, 1, 1]));
        let b = RgbImage::from_pixel(4, 5, Rgb([2, 2, 2]));
        let h = hstack(&[a.clone(), b.clone()], Rgb([0, 0, 0]));
        assert_eq!(h.dimensions(), (7, 5));
        assert_eq!(h.get_pixel(3, 0).0, [2, 2, 2]);
        assert_eq!(h.get_pixel(0, 4).0, [0, 0, 0]);
        let v = vstack(&[a, b], Rgb([0, 0, 0]));
        assert_eq!(v.dimensions(), (4, 7));
        assert_eq!(v.get_pixel(0, 1).0, [1, 1, 1]);
    }
}
