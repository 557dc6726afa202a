//! Training curves: the per-step log and per-epoch validation as CSV, and a PNG with one panel per series.

use std::path::Path;

use ba2det_data::io::{write_atomic, write_png_atomic};
use ba2det_data::viz;
use image::{Rgb, RgbImage};
use nalgebra::Point2;

use crate::TrainError;

/// A named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Title of the panel.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// Writes `header` and `rows` as CSV atomically.
///
/// # Errors
/// [`TrainError::Dataset`] naming the file.
pub fn write_csv(path: &Path, header: &str, rows: &[String]) -> Result<(), TrainError> {
    let mut text = String::with_capacity(rows.len() * 64 + header.len() + 1);
    text.push_str(header);
    text.push('\n');
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    write_atomic(path, text.as_bytes()).map_err(TrainError::from)
}

/// Reads the data rows (without the header) of a CSV written by [`write_csv`]; none when it is absent.
pub fn read_csv_rows(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .map(|t| t.lines().skip(1).map(str::to_owned).collect())
        .unwrap_or_default()
}

const PANEL_W: u32 = 520;
const PANEL_H: u32 = 220;
const MARGIN: f64 = 30.0;

fn panel(series: &Series) -> RgbImage {
    let mut img = RgbImage::from_pixel(PANEL_W, PANEL_H, viz::DARK);
    let finite: Vec<(f64, f64)> = series
        .points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let (x0, x1) = finite
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let (y0, y1) = finite
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    let title = if finite.is_empty() {
        format!("{} (no data)", series.name)
    } else {
        let last = finite.last().map_or(0.0, |p| p.1);
        format!("{}  last {last:.4}  range [{y0:.4}, {y1:.4}]", series.name)
    };
    let _ = viz::draw_text(&mut img, &title, 6, 4, 13, viz::WHITE);
    let (w, h) = (PANEL_W as f64 - 2.0 * MARGIN, PANEL_H as f64 - 2.0 * MARGIN);
    let frame = [
        (MARGIN, MARGIN),
        (MARGIN + w, MARGIN),
        (MARGIN + w, MARGIN + h),
        (MARGIN, MARGIN + h),
        (MARGIN, MARGIN),
    ];
    let frame: Vec<Point2<f64>> = frame.iter().map(|&(x, y)| Point2::new(x, y)).collect();
    viz::draw_polyline(&mut img, &frame, viz::GRID, 1);
    if finite.len() >= 2 {
        let sx = if x1 > x0 { w / (x1 - x0) } else { 0.0 };
        let sy = if y1 > y0 { h / (y1 - y0) } else { 0.0 };
        let pts: Vec<Point2<f64>> = finite
            .iter()
            .map(|&(x, y)| Point2::new(MARGIN + (x - x0) * sx, MARGIN + h - (y - y0) * sy))
            .collect();
        viz::draw_polyline(&mut img, &pts, Rgb([90, 200, 255]), 1);
    } else if let Some(&(_, _)) = finite.first() {
        viz::fill_rect(
            &mut img,
            (MARGIN + w / 2.0) as i64 - 2,
            (MARGIN + h / 2.0) as i64 - 2,
            (MARGIN + w / 2.0) as i64 + 2,
            (MARGIN + h / 2.0) as i64 + 2,
            viz::ORANGE,
            1.0,
        );
    }
    img
}

/// Writes a PNG with one panel per series, two panels a row.
///
/// # Errors
/// [`TrainError::Dataset`] naming the file.
pub fn write_curves_png(path: &Path, series: &[Series]) -> Result<(), TrainError> {
    let panels: Vec<RgbImage> = series.iter().map(panel).collect();
    let rows: Vec<RgbImage> = panels
        .chunks(2)
        .map(|pair| viz::hstack(pair, viz::DARK))
        .collect();
    let image = viz::vstack(&rows, viz::DARK);
    write_png_atomic(path, &image).map_err(TrainError::from)
}
