//! Text labels, rendered with the embedded DejaVu Sans Mono font through plotters (no system font needed).

use std::sync::OnceLock;

use image::{Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use super::VizError;
use super::draw::fill_rect;

/// The embedded font (DejaVu Sans Mono; licence in `assets/DejaVu-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../../../../assets/DejaVuSansMono.ttf");
/// The family name the font is registered under.
const FAMILY: &str = "ba2det-mono";

fn ensure_font() -> Result<(), VizError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    if *REGISTERED.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok()) {
        Ok(())
    } else {
        Err(VizError::Font(
            "the embedded DejaVuSansMono.ttf could not be loaded".into(),
        ))
    }
}

/// The family name under which the embedded font is registered with plotters, for charts drawn elsewhere
/// (`TextStyle::from((family, size).into_font())`).
///
/// # Errors
/// [`VizError::Font`] when the embedded font cannot be loaded.
pub fn font_family() -> Result<&'static str, VizError> {
    ensure_font()?;
    Ok(FAMILY)
}

/// Draws `text` with its top-left corner at `(x, y)`, `size` pixels high.
///
/// # Errors
/// [`VizError::Font`] when the embedded font cannot be loaded or plotters fails to draw.
pub fn draw_text(
    image: &mut RgbImage,
    text: &str,
    x: i32,
    y: i32,
    size: u32,
    color: Rgb<u8>,
) -> Result<(), VizError> {
    ensure_font()?;
    let (w, h) = image.dimensions();
    let root = BitMapBackend::with_buffer(image.as_mut(), (w, h)).into_drawing_area();
    let rgb = RGBColor(color.0[0], color.0[1], color.0[2]);
    let style = TextStyle::from((FAMILY, size as f64).into_font()).color(&rgb);
    root.draw_text(text, &style, (x, y))
        .map_err(|e| VizError::Font(e.to_string()))?;
    root.present().map_err(|e| VizError::Font(e.to_string()))
}

/// The width and height in pixels that `text` takes at `size`.
///
/// # Errors
/// [`VizError::Font`] when the embedded font cannot be loaded.
pub fn text_size(text: &str, size: u32) -> Result<(u32, u32), VizError> {
    ensure_font()?;
    let mut scratch = [0u8; 3];
    let root = BitMapBackend::with_buffer(&mut scratch, (1, 1)).into_drawing_area();
    let style = TextStyle::from((FAMILY, size as f64).into_font());
    root.estimate_text_size(text, &style)
        .map_err(|e| VizError::Font(e.to_string()))
}

/// Draws `text` on a filled background box whose top-left corner is at `(x, y)` (a tag for a box or a title).
///
/// # Errors
/// [`VizError::Font`] as [`draw_text`].
pub fn draw_label(
    image: &mut RgbImage,
    text: &str,
    x: i32,
    y: i32,
    size: u32,
    color: Rgb<u8>,
    background: Rgb<u8>,
) -> Result<(), VizError> {
    let (tw, th) = text_size(text, size)?;
    let (x0, y0) = (x as i64, y as i64);
    fill_rect(
        image,
        x0,
        y0,
        x0 + tw as i64 + 3,
        y0 + th as i64 + 1,
        background,
        0.75,
    );
    draw_text(image, text, x + 2, y, size, color)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_marks_pixels_inside_its_box() {
        let mut img = RgbImage::new(120, 30);
        draw_text(&mut img, "Car 12", 4, 4, 16, Rgb([255, 255, 255])).unwrap();
        let (w, h) = text_size("Car 12", 16).unwrap();
        assert!(w > 20 && h > 8, "{w}x{h}");
        let lit: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] > 128)
            .map(|(x, y, _)| (x, y))
            .collect();
        assert!(lit.len() > 20, "only {} pixels drawn", lit.len());
        assert!(
            lit.iter()
                .all(|&(x, y)| x >= 3 && x <= 4 + w + 1 && y <= 4 + h + 2),
            "text outside its box"
        );
    }
}
