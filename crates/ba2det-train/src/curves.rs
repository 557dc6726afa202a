//! Training curves: the per-step log and per-epoch validation as CSV, and a PNG with one panel per series, drawn
//! with plotters (axes, ticks, tick labels, axis descriptions; text in the embedded font of [`viz`]).

use std::path::Path;

use ba2det_data::io::{write_atomic, write_png_atomic};
use ba2det_data::viz;
use image::{Rgb, RgbImage};
use plotters::prelude::*;

use crate::TrainError;

/// A named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Title of the panel.
    pub name: String,
    /// What the x axis counts (`step`, `epoch`).
    pub x_label: String,
    /// What the y axis shows.
    pub y_label: String,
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
const PANEL_H: u32 = 240;
/// Height of the tick labels and axis descriptions, pixels.
const LABEL_PX: u32 = 12;
/// Height of a panel's title, pixels.
const TITLE_PX: u32 = 13;

fn rgb(c: Rgb<u8>) -> RGBColor {
    RGBColor(c.0[0], c.0[1], c.0[2])
}

/// An axis range, `(lo, hi)`.
type Span = (f64, f64);

/// The finite points of `series`, and their x and y ranges widened so that a constant series still spans an
/// axis (plotters needs `lo < hi`).
fn ranges(points: &[(f64, f64)]) -> (Vec<(f64, f64)>, Span, Span) {
    let finite: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let span = |values: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            let pad = (lo.abs() * 0.05).max(0.5);
            (lo - pad, hi + pad)
        } else {
            let pad = (hi - lo) * 0.05;
            (lo - pad, hi + pad)
        }
    };
    let x = span(&mut finite.iter().map(|p| p.0));
    let y = span(&mut finite.iter().map(|p| p.1));
    (finite, x, y)
}

/// One panel: the series on axes with ticks, tick labels, axis descriptions and a title (plotters).
fn panel(series: &Series) -> Result<RgbImage, String> {
    let family = viz::font_family().map_err(|e| e.to_string())?;
    let mut img = RgbImage::from_pixel(PANEL_W, PANEL_H, viz::DARK);
    let (finite, (x0, x1), (y0, y1)) = ranges(&series.points);
    let title = match finite.last() {
        None => format!("{} (no data)", series.name),
        Some(&(_, last)) => format!("{}  last {last:.4}", series.name),
    };
    {
        let root = BitMapBackend::with_buffer(img.as_mut(), (PANEL_W, PANEL_H)).into_drawing_area();
        const WHITE: RGBColor = RGBColor(255, 255, 255);
        let text = |size: u32| TextStyle::from((family, f64::from(size)).into_font()).color(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, text(TITLE_PX))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(58)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(series.x_label.as_str())
            .y_desc(series.y_label.as_str())
            .x_labels(6)
            .y_labels(5)
            .x_label_formatter(&|v| format_tick(*v, x1 - x0))
            .y_label_formatter(&|v| format_tick(*v, y1 - y0))
            .label_style(text(LABEL_PX))
            .axis_desc_style(text(LABEL_PX))
            .axis_style(rgb(viz::GREY))
            .bold_line_style(rgb(viz::GRID))
            .light_line_style(rgb(viz::DARK))
            .draw()
            .map_err(|e| e.to_string())?;
        let line = RGBColor(90, 200, 255);
        if finite.len() >= 2 {
            chart
                .draw_series(LineSeries::new(finite.iter().copied(), &line))
                .map_err(|e| e.to_string())?;
        } else if let Some(&point) = finite.first() {
            chart
                .draw_series(std::iter::once(Circle::new(point, 3, rgb(viz::ORANGE).filled())))
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(img)
}

/// A tick label on an axis spanning `span`: integers without decimals, otherwise as many decimals as ticks a
/// fifth of the span apart need to read differently; very large or small values in scientific notation.
fn format_tick(v: f64, span: f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if a >= 1e5 || (a < 1e-3 && span < 1e-2) {
        format!("{v:.1e}")
    } else if (v - v.round()).abs() < 1e-9 && span >= 5.0 {
        format!("{v:.0}")
    } else {
        let decimals = (-(span / 5.0).log10()).ceil().clamp(0.0, 6.0) as usize;
        format!("{v:.decimals$}")
    }
}

/// Writes a PNG with one panel per series, two panels a row.
///
/// # Errors
/// [`TrainError::Picture`] naming the file when plotters fails to draw; [`TrainError::Dataset`] naming the file
/// when it cannot be written.
pub fn write_curves_png(path: &Path, series: &[Series]) -> Result<(), TrainError> {
    let panels: Vec<RgbImage> = series
        .iter()
        .map(panel)
        .collect::<Result<_, _>>()
        .map_err(|reason| TrainError::Picture {
            path: path.to_path_buf(),
            reason,
        })?;
    let rows: Vec<RgbImage> = panels
        .chunks(2)
        .map(|pair| viz::hstack(pair, viz::DARK))
        .collect();
    let image = viz::vstack(&rows, viz::DARK);
    write_png_atomic(path, &image).map_err(TrainError::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_have_axes_with_tick_labels_and_survive_constant_empty_and_single_point_series() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.png");
        let series = vec![
            Series {
                name: "loss total".into(),
                x_label: "step".into(),
                y_label: "loss".into(),
                points: (0..50).map(|i| (i as f64, 3.0 / (1.0 + i as f64))).collect(),
            },
            Series {
                name: "constant".into(),
                x_label: "step".into(),
                y_label: "value".into(),
                points: vec![(0.0, 2.0), (1.0, 2.0), (2.0, f64::NAN)],
            },
            Series {
                name: "val".into(),
                x_label: "epoch".into(),
                y_label: "AP".into(),
                points: vec![(1.0, 0.5)],
            },
            Series {
                name: "empty".into(),
                x_label: "epoch".into(),
                y_label: "AP".into(),
                points: Vec::new(),
            },
        ];
        write_curves_png(&path, &series).unwrap();
        let image = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (2 * PANEL_W, 2 * PANEL_H));
        // The tick labels and axis descriptions are drawn left of and below the plot: light pixels in the
        // label areas of the first panel (the old panels had none there).
        let light = |x0: u32, x1: u32, y0: u32, y1: u32| {
            (x0..x1)
                .flat_map(|x| (y0..y1).map(move |y| (x, y)))
                .filter(|&(x, y)| image.get_pixel(x, y).0.iter().all(|&c| c > 150))
                .count()
        };
        let below = light(60, PANEL_W - 10, PANEL_H - 34, PANEL_H - 2);
        let left = light(2, 56, 30, PANEL_H - 40);
        assert!(below > 50 && left > 50, "x labels {below} px, y labels {left} px");
        // The curve itself is drawn in its colour.
        let curve = image.pixels().filter(|p| p.0 == [90, 200, 255]).count();
        assert!(curve > 100, "{curve}");
    }

    #[test]
    fn ticks_read_as_numbers() {
        assert_eq!(format_tick(0.0, 1.0), "0");
        assert_eq!(format_tick(200.0, 1000.0), "200");
        assert_eq!(format_tick(0.4, 1.0), "0.4");
        // Ticks 0.05 apart on a loss near 20.8 keep two decimals (one decimal printed 20.85 and 20.75 alike).
        assert_eq!(format_tick(20.85, 0.3), "20.85");
        assert_eq!(format_tick(20.75, 0.3), "20.75");
        assert_eq!(format_tick(3.0, 10.0), "3");
        assert_eq!(format_tick(0.00001, 0.0001), "1.0e-5");
    }
}
