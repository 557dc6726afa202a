//! Feature tracks through a video: FAST corners bucketed on a grid, followed frame to frame by pyramidal
//! Lucas–Kanade (kornia-imgproc) with a forward–backward check, re-detected in empty cells every frame.
//!
//! Chosen over ORB matching for driving video because tracks stay sub-pixel and long under forward motion
//! (see ARCHITECTURE.md for the measurement).

use kornia_image::{Image, ImageSize};
use kornia_imgproc::features::{FastDetector, Rect, fast_detect_rect_u8};
use kornia_imgproc::optical_flow_pyr_lk::{
    BorderMode, PyrLKParams, PyrLKPrecomputed, build_lk_precomputed,
    calc_optical_flow_pyr_lk_with_precomputed,
};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::{Box2d, GeometryError};

/// A borrowed 8-bit grayscale image, row-major.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width · height` intensities, row-major.
    pub data: &'a [u8],
}

impl<'a> GrayImage<'a> {
    /// Wraps a buffer.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when the buffer length is not `width · height` or the image is smaller than
    /// 32 × 32.
    pub fn new(width: u32, height: u32, data: &'a [u8]) -> Result<Self, GeometryError> {
        if data.len() != width as usize * height as usize {
            return Err(GeometryError::Invalid {
                what: "grayscale buffer length",
                value: format!("{} for {width}x{height}", data.len()),
            });
        }
        if width < 32 || height < 32 {
            return Err(GeometryError::Invalid {
                what: "image size",
                value: format!("{width}x{height}"),
            });
        }
        Ok(Self { width, height, data })
    }

    /// Intensity at integer coordinates (clamped to the image).
    pub fn at(&self, x: i64, y: i64) -> u8 {
        let x = x.clamp(0, self.width as i64 - 1) as usize;
        let y = y.clamp(0, self.height as i64 - 1) as usize;
        self.data[y * self.width as usize + x]
    }
}

/// Settings of the KLT tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KltConfig {
    /// Side of the detection grid cells, pixels; at most one new corner per empty cell.
    pub cell_size: u32,
    /// FAST intensity threshold (0–255).
    pub fast_threshold: f32,
    /// Pyramid levels above the base image for Lucas–Kanade.
    pub pyramid_levels: usize,
    /// Lucas–Kanade iterations per level.
    pub lk_iterations: usize,
    /// Largest forward–backward disagreement accepted, pixels.
    pub max_forward_backward_px: f64,
    /// Largest mean absolute patch difference accepted (intensity units 0–255).
    pub max_patch_error: f32,
    /// Margin kept free of detections at the image border, pixels.
    pub border: u32,
    /// Side of the finer detection grid inside the frame's 2D boxes, pixels (0: no extra detection in boxes).
    /// Objects need dense points for clustering and box fitting, while the coarse grid gives a few per car.
    pub box_cell_size: u32,
    /// FAST threshold inside boxes (0–255): lower than [`KltConfig::fast_threshold`], car paint is smooth.
    pub box_fast_threshold: f32,
    /// Least Shi–Tomasi score (smaller eigenvalue of the mean 7 × 7 structure tensor, (grey levels / px)²) of a
    /// corner detected inside a box: rejects FAST responses on straight edges and sensor noise, which Lucas–Kanade
    /// cannot follow reliably.
    pub box_min_eigenvalue: f32,
    /// A frame whose 2D boxes leave less than this share of its detection grid's cells free (their centres in no
    /// box) counts as masked: its corners are detected on the grid of [`KltConfig::masked_cell_size`] with
    /// [`KltConfig::masked_fast_threshold`] instead (the whole frame; the box grid adds its corners inside the
    /// boxes as in any frame). In dense traffic the static scene left visible is a few patches of road and
    /// background, and the default grid finds too few road points in them for the camera-height scale (0: never).
    /// Keeping the finer grid out of the boxes measured worse for the reconstruction (README, "How the defaults
    /// were chosen").
    pub masked_free_fraction: f64,
    /// Side of the detection grid cells of a masked frame, pixels.
    pub masked_cell_size: u32,
    /// FAST threshold of a masked frame (0–255).
    pub masked_fast_threshold: f32,
}

impl Default for KltConfig {
    /// Tuned on KITTI 1226 × 370 grayscale frames (about 1 500 live tracks).
    fn default() -> Self {
        Self {
            cell_size: 20,
            fast_threshold: 15.0,
            pyramid_levels: 3,
            lk_iterations: 15,
            max_forward_backward_px: 0.5,
            max_patch_error: 25.0,
            border: 12,
            box_cell_size: 5,
            box_fast_threshold: 8.0,
            box_min_eigenvalue: 12.0,
            masked_free_fraction: 0.7,
            masked_cell_size: 12,
            masked_fast_threshold: 10.0,
        }
    }
}

/// One tracked feature: where it was seen, frame by frame (consecutive frames).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The frame of the first observation.
    pub first_frame: usize,
    /// Pixel per frame from `first_frame` on.
    pub pixels: Vec<Point2<f64>>,
    /// Grey value at the first observation.
    pub intensity: u8,
}

impl Track {
    /// The last frame the track was seen in.
    pub fn last_frame(&self) -> usize {
        self.first_frame + self.pixels.len() - 1
    }

    /// The pixel in `frame`, if the track was seen there.
    pub fn pixel(&self, frame: usize) -> Option<Point2<f64>> {
        frame
            .checked_sub(self.first_frame)
            .and_then(|i| self.pixels.get(i))
            .copied()
    }

    /// Frames the track covers.
    pub fn frames(&self) -> std::ops::RangeInclusive<usize> {
        self.first_frame..=self.last_frame()
    }
}

/// Follows features through consecutive frames.
pub struct KltTracker {
    config: KltConfig,
    size: Option<ImageSize>,
    previous: Option<Image<f32, 1>>,
    /// Indices into `tracks` of the live tracks.
    live: Vec<usize>,
    tracks: Vec<Track>,
    frames: usize,
}

/// Lucas–Kanade output: new positions, success flags, patch errors.
type LkOutput = (Vec<[f32; 2]>, Vec<bool>, Vec<f32>);

/// The image as `f32` with `pad` pixels of edge replication on every side.
fn padded(image: &GrayImage<'_>, pad: usize) -> Result<Image<f32, 1>, GeometryError> {
    let (w, h) = (image.width as usize, image.height as usize);
    let (pw, ph) = (w + 2 * pad, h + 2 * pad);
    let mut data = Vec::with_capacity(pw * ph);
    for y in 0..ph {
        let row = &image.data[y.saturating_sub(pad).min(h - 1) * w..][..w];
        let left = f32::from(row[0]);
        let right = f32::from(row[w - 1]);
        data.extend(std::iter::repeat_n(left, pad));
        data.extend(row.iter().map(|&v| f32::from(v)));
        data.extend(std::iter::repeat_n(right, pad));
    }
    Image::new(
        ImageSize {
            width: pw,
            height: ph,
        },
        data,
    )
    .map_err(kornia_error)
}

fn kornia_error(e: impl std::fmt::Display) -> GeometryError {
    GeometryError::Degenerate {
        reason: format!("kornia image operation failed: {e}"),
    }
}

impl KltTracker {
    /// A tracker with no frames yet.
    pub fn new(config: KltConfig) -> Self {
        Self {
            config,
            size: None,
            previous: None,
            live: Vec::new(),
            tracks: Vec::new(),
            frames: 0,
        }
    }

    /// Number of frames pushed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Number of tracks alive after the last frame.
    pub fn live_tracks(&self) -> usize {
        self.live.len()
    }

    /// Tracks the live features into `image` (the next frame), drops the ones that fail, and detects new
    /// corners in empty grid cells.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when the image size changes within a sequence; [`GeometryError::Degenerate`]
    /// when a kornia operation fails.
    pub fn push(&mut self, image: GrayImage<'_>) -> Result<(), GeometryError> {
        self.push_with_boxes(image, &[])
    }

    /// As [`KltTracker::push`], and detects corners on the finer grid of
    /// [`KltConfig::box_cell_size`] inside `boxes` (the frame's 2D object boxes).
    ///
    /// # Errors
    /// As [`KltTracker::push`].
    pub fn push_with_boxes(&mut self, image: GrayImage<'_>, boxes: &[Box2d]) -> Result<(), GeometryError> {
        let size = ImageSize {
            width: image.width as usize,
            height: image.height as usize,
        };
        match self.size {
            Some(s) if s != size => {
                return Err(GeometryError::Invalid {
                    what: "frame size",
                    value: format!("{}x{} after {}x{}", size.width, size.height, s.width, s.height),
                });
            }
            _ => self.size = Some(size),
        }
        let frame = self.frames;
        let current = padded(&image, self.padding())?;
        let t0 = std::time::Instant::now();
        if let Some(previous) = self.previous.take() {
            self.track_into(&previous, &current, frame)?;
        }
        let t1 = std::time::Instant::now();
        self.detect(&image, frame, boxes)?;
        tracing::trace!(
            "frame {frame}: tracking {:.1} ms, detection {:.1} ms, {} live tracks",
            (t1 - t0).as_secs_f64() * 1e3,
            t1.elapsed().as_secs_f64() * 1e3,
            self.live.len()
        );
        self.previous = Some(current);
        self.frames += 1;
        Ok(())
    }

    /// Lucas–Kanade with kornia's fast `Reject` border mode on padded images (see [`KltTracker::padding`]; its
    /// `Clamp` mode is several times slower).
    fn lk(
        &self,
        pre: &PyrLKPrecomputed,
        points: &[[f32; 2]],
        initial: &[[f32; 2]],
    ) -> Result<LkOutput, GeometryError> {
        let params = |border_mode| PyrLKParams {
            max_level: self.config.pyramid_levels,
            max_iter: self.config.lk_iterations,
            use_initial_flow: true,
            border_mode,
            ..PyrLKParams::default()
        };
        let r = calc_optical_flow_pyr_lk_with_precomputed(
            pre,
            points,
            Some(initial),
            &params(BorderMode::Reject),
        )
        .map_err(kornia_error)?;
        let (next, ok, error) = (r.next_pts, r.status.iter().map(|&s| s == 1).collect(), r.error);
        Ok((next, ok, error))
    }

    /// Border added around each image so that kornia's fast `Reject` border mode keeps points near the edge:
    /// half a window at the coarsest pyramid level.
    fn padding(&self) -> usize {
        (11usize << self.config.pyramid_levels.min(5)) + 2
    }

    fn track_into(
        &mut self,
        previous: &Image<f32, 1>,
        current: &Image<f32, 1>,
        frame: usize,
    ) -> Result<(), GeometryError> {
        if self.live.is_empty() {
            return Ok(());
        }
        let levels = self.config.pyramid_levels;
        let pad = self.padding() as f64;
        let points: Vec<[f32; 2]> = self
            .live
            .iter()
            .filter_map(|&t| self.tracks[t].pixels.last())
            .map(|p| [(p.x + pad) as f32, (p.y + pad) as f32])
            .collect();
        // Predict with each track's last motion (helps under fast forward motion near the image border).
        let predicted: Vec<[f32; 2]> = self
            .live
            .iter()
            .zip(&points)
            .map(|(&t, p)| {
                let px = &self.tracks[t].pixels;
                if px.len() >= 2 {
                    let d = px[px.len() - 1] - px[px.len() - 2];
                    [p[0] + d.x as f32, p[1] + d.y as f32]
                } else {
                    *p
                }
            })
            .collect();
        let forward_pre = build_lk_precomputed(previous, current, levels).map_err(kornia_error)?;
        let (forward_pts, forward_ok, forward_error) = self.lk(&forward_pre, &points, &predicted)?;
        // Backward check only for the points that tracked forward.
        let good: Vec<usize> = (0..points.len()).filter(|&i| forward_ok[i]).collect();
        let back_from: Vec<[f32; 2]> = good.iter().map(|&i| forward_pts[i]).collect();
        let back_init: Vec<[f32; 2]> = good.iter().map(|&i| points[i]).collect();
        let backward_pre = build_lk_precomputed(current, previous, levels).map_err(kornia_error)?;
        let (back_pts, back_ok, _) = self.lk(&backward_pre, &back_from, &back_init)?;
        let mut backward_pts = vec![[f32::NAN; 2]; points.len()];
        let mut backward_ok = vec![false; points.len()];
        for (k, &i) in good.iter().enumerate() {
            backward_pts[i] = back_pts[k];
            backward_ok[i] = back_ok[k];
        }
        let (w, h) = (
            current.width() as f64 - 2.0 * pad,
            current.height() as f64 - 2.0 * pad,
        );
        let border = f64::from(self.config.border.min(4));
        let mut live = Vec::with_capacity(self.live.len());
        for (i, &t) in self.live.iter().enumerate() {
            let ok = forward_ok[i] && backward_ok[i] && forward_error[i] <= self.config.max_patch_error;
            if !ok {
                continue;
            }
            let fb = ((backward_pts[i][0] - points[i][0]) as f64)
                .hypot((backward_pts[i][1] - points[i][1]) as f64);
            let p = Point2::new(forward_pts[i][0] as f64 - pad, forward_pts[i][1] as f64 - pad);
            let inside = p.x >= border && p.y >= border && p.x < w - border && p.y < h - border;
            if fb <= self.config.max_forward_backward_px && inside && p.x.is_finite() && p.y.is_finite() {
                debug_assert_eq!(self.tracks[t].last_frame() + 1, frame);
                self.tracks[t].pixels.push(p);
                live.push(t);
            }
        }
        self.live = live;
        Ok(())
    }

    fn detect(&mut self, image: &GrayImage<'_>, frame: usize, boxes: &[Box2d]) -> Result<(), GeometryError> {
        let (w, h) = (image.width as usize, image.height as usize);
        let masked = self.is_masked(w, h, boxes);
        let (cell, threshold) = if masked {
            (self.config.masked_cell_size, self.config.masked_fast_threshold)
        } else {
            (self.config.cell_size, self.config.fast_threshold)
        };
        let cell = cell.max(4) as usize;
        let (cols, rows) = (w.div_ceil(cell), h.div_ceil(cell));
        let mut occupied = vec![false; cols * rows];
        for &t in &self.live {
            if let Some(p) = self.tracks[t].pixels.last() {
                let (cx, cy) = ((p.x.max(0.0) as usize) / cell, (p.y.max(0.0) as usize) / cell);
                if cx < cols && cy < rows {
                    occupied[cy * cols + cx] = true;
                }
            }
        }
        let size = ImageSize { width: w, height: h };
        let u8_image = Image::<u8, 1>::new(size, image.data.to_vec()).map_err(kornia_error)?;
        // kornia's FAST threshold is a fraction of the 0–255 range.
        let detector = FastDetector::new(size, threshold / 255.0, 9, 1).map_err(kornia_error)?;
        let corners = detector.detect_direct_u8(&u8_image, self.config.border as usize);
        let mut best: Vec<Option<([usize; 2], f32)>> = vec![None; cols * rows];
        for ([y, x], response) in corners {
            let c = (y / cell) * cols + x / cell;
            if occupied[c] {
                continue;
            }
            if best[c].is_none_or(|(_, r)| response > r) {
                best[c] = Some(([y, x], response));
            }
        }
        for ([y, x], _) in best.into_iter().flatten() {
            self.start_track(image, frame, x, y);
        }
        if self.config.box_cell_size > 0 && !boxes.is_empty() {
            self.detect_in_boxes(image, &u8_image, frame, boxes);
        }
        Ok(())
    }

    /// Whether `boxes` leave less than [`KltConfig::masked_free_fraction`] of the `w × h` frame's detection
    /// cells free (a cell is masked when its centre lies in a box).
    fn is_masked(&self, w: usize, h: usize, boxes: &[Box2d]) -> bool {
        if boxes.is_empty() || self.config.masked_free_fraction <= 0.0 {
            return false;
        }
        let cell = self.config.cell_size.max(4) as usize;
        let (cols, rows) = (w.div_ceil(cell), h.div_ceil(cell));
        let free = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (c, r)))
            .filter(|&(c, r)| {
                let centre = Point2::new((c as f64 + 0.5) * cell as f64, (r as f64 + 0.5) * cell as f64);
                !boxes.iter().any(|b| b.contains(&centre))
            })
            .count();
        (free as f64) < self.config.masked_free_fraction * (cols * rows) as f64
    }

    fn start_track(&mut self, image: &GrayImage<'_>, frame: usize, x: usize, y: usize) {
        self.live.push(self.tracks.len());
        self.tracks.push(Track {
            first_frame: frame,
            pixels: vec![Point2::new(x as f64, y as f64)],
            intensity: image.at(x as i64, y as i64),
        });
    }

    /// New corners inside the boxes, at most one per empty cell of the fine grid, with the lower threshold and the
    /// Shi–Tomasi test.
    fn detect_in_boxes(
        &mut self,
        image: &GrayImage<'_>,
        u8_image: &Image<u8, 1>,
        frame: usize,
        boxes: &[Box2d],
    ) {
        let cell = self.config.box_cell_size.max(2) as usize;
        let (w, h) = (image.width as usize, image.height as usize);
        let (cols, rows) = (w.div_ceil(cell), h.div_ceil(cell));
        let cell_of = |x: f64, y: f64| -> Option<usize> {
            let (cx, cy) = ((x.max(0.0) as usize) / cell, (y.max(0.0) as usize) / cell);
            (cx < cols && cy < rows).then_some(cy * cols + cx)
        };
        let mut occupied = vec![false; cols * rows];
        for &t in &self.live {
            if let Some(c) = self.tracks[t].pixels.last().and_then(|p| cell_of(p.x, p.y)) {
                occupied[c] = true;
            }
        }
        let border = self.config.border as f64;
        let mut best: std::collections::HashMap<usize, ([usize; 2], f32)> = std::collections::HashMap::new();
        for b in boxes {
            let x0 = b.x1.max(border).floor();
            let y0 = b.y1.max(border).floor();
            let x1 = b.x2.min(w as f64 - border).ceil();
            let y1 = b.y2.min(h as f64 - border).ceil();
            if x1 - x0 < 4.0 || y1 - y0 < 4.0 {
                continue;
            }
            let rect = Rect {
                x: x0 as usize,
                y: y0 as usize,
                w: (x1 - x0) as usize,
                h: (y1 - y0) as usize,
            };
            let corners = fast_detect_rect_u8(
                u8_image,
                rect,
                self.config.box_fast_threshold,
                9,
                self.config.border as usize,
            );
            for c in corners {
                let (x, y) = (c.xy[0] as usize, c.xy[1] as usize);
                let Some(k) = cell_of(x as f64, y as f64) else {
                    continue;
                };
                if occupied[k] {
                    continue;
                }
                let score = min_eigenvalue(image, x, y);
                if score < self.config.box_min_eigenvalue {
                    continue;
                }
                let e = best.entry(k).or_insert(([x, y], score));
                if score > e.1 {
                    *e = ([x, y], score);
                }
            }
        }
        let mut chosen: Vec<(usize, [usize; 2])> = best.into_iter().map(|(k, (p, _))| (k, p)).collect();
        chosen.sort_unstable();
        for (_, [x, y]) in chosen {
            self.start_track(image, frame, x, y);
        }
    }

    /// Ends tracking and returns every track (including single-frame ones).
    pub fn finish(self) -> Vec<Track> {
        self.tracks
    }

    /// Live tracks seen in the last two frames: `(track, pixel before, pixel now)`.
    pub fn live_pairs(&self) -> Vec<(usize, Point2<f64>, Point2<f64>)> {
        self.live
            .iter()
            .filter_map(|&t| {
                let px = &self.tracks[t].pixels;
                (px.len() >= 2).then(|| (t, px[px.len() - 2], px[px.len() - 1]))
            })
            .collect()
    }

    /// Removes the newest pixel of the live tracks in `rejected` (it failed a geometric check) and ends them.
    pub fn reject_latest(&mut self, rejected: &[usize]) {
        if rejected.is_empty() {
            return;
        }
        let mut drop = vec![false; self.tracks.len()];
        for &t in rejected {
            if let Some(d) = drop.get_mut(t) {
                *d = true;
            }
        }
        for &t in rejected {
            if let Some(track) = self.tracks.get_mut(t)
                && track.pixels.len() >= 2
            {
                track.pixels.pop();
            }
        }
        self.live.retain(|&t| !drop[t]);
    }

    /// The live tracks and their pixels in the latest frame.
    pub fn live(&self) -> impl Iterator<Item = (usize, Point2<f64>)> + '_ {
        self.live
            .iter()
            .filter_map(|&t| self.tracks[t].pixels.last().map(|p| (t, *p)))
    }
}

/// Smaller eigenvalue of the structure tensor (central-difference gradients) averaged over the 7 × 7 window at
/// `(x, y)`, (grey levels / pixel)².
fn min_eigenvalue(image: &GrayImage<'_>, x: usize, y: usize) -> f32 {
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for dy in -3i64..=3 {
        for dx in -3i64..=3 {
            let (u, v) = (x as i64 + dx, y as i64 + dy);
            let gx = 0.5 * (f32::from(image.at(u + 1, v)) - f32::from(image.at(u - 1, v)));
            let gy = 0.5 * (f32::from(image.at(u, v + 1)) - f32::from(image.at(u, v - 1)));
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    let (a, b, c) = (a / 49.0, b / 49.0, c / 49.0);
    0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random texture (sum of blobs) shifted by `(dx, dy)` pixels.
    fn texture(width: u32, height: u32, dx: f64, dy: f64) -> Vec<u8> {
        let mut out = vec![0u8; (width * height) as usize];
        for y in 0..height {
            for x in 0..width {
                let (u, v) = (x as f64 - dx, y as f64 - dy);
                let cell = ((u / 16.0).floor() as i64 * 7919 + (v / 16.0).floor() as i64 * 104_729) & 0xff;
                let s = (u * 0.31).sin() * (v * 0.23).cos() * 40.0 + cell as f64 * 0.6;
                out[(y * width + x) as usize] = (s + 100.0).clamp(0.0, 255.0) as u8;
            }
        }
        out
    }

    #[test]
    fn tracks_follow_a_translated_texture_to_a_tenth_of_a_pixel() {
        let (w, h) = (320, 200);
        let a = texture(w, h, 0.0, 0.0);
        let b = texture(w, h, 3.0, -2.0);
        let mut tracker = KltTracker::new(KltConfig::default());
        tracker.push(GrayImage::new(w, h, &a).unwrap()).unwrap();
        let started = tracker.live_tracks();
        tracker.push(GrayImage::new(w, h, &b).unwrap()).unwrap();
        let tracks = tracker.finish();
        let two: Vec<&Track> = tracks.iter().filter(|t| t.pixels.len() == 2).collect();
        assert!(started > 50, "only {started} corners detected");
        assert!(
            two.len() * 2 > started,
            "{} of {started} tracks survived",
            two.len()
        );
        let mut errors: Vec<f64> = two
            .iter()
            .map(|t| {
                let d = t.pixels[1] - t.pixels[0];
                (d.x - 3.0).hypot(d.y + 2.0)
            })
            .collect();
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(median < 0.1, "median flow error {median} px");
    }

    #[test]
    fn boxes_get_corners_on_the_fine_grid_and_the_rest_of_the_image_does_not() {
        let (w, h) = (320, 200);
        let a = texture(w, h, 0.0, 0.0);
        let image = GrayImage::new(w, h, &a).unwrap();
        let object = Box2d::new(100.0, 60.0, 200.0, 140.0);
        let count = |tracker: &KltTracker, b: &Box2d| {
            tracker
                .live()
                .filter(|(_, p)| p.x >= b.x1 && p.x <= b.x2 && p.y >= b.y1 && p.y <= b.y2)
                .count()
        };
        let mut coarse = KltTracker::new(KltConfig::default());
        coarse.push(image).unwrap();
        let mut fine = KltTracker::new(KltConfig::default());
        fine.push_with_boxes(image, &[object]).unwrap();
        let (in_coarse, in_fine) = (count(&coarse, &object), count(&fine, &object));
        // 100 × 80 px: 20 cells of 20 px, 320 of 5 px.
        assert!(
            in_fine >= 3 * in_coarse && in_fine >= 60,
            "{in_fine} corners in the box with box detection, {in_coarse} without"
        );
        let outside = Box2d::new(220.0, 60.0, 300.0, 140.0);
        assert_eq!(
            count(&coarse, &outside),
            count(&fine, &outside),
            "detection outside the boxes changed"
        );
    }

    #[test]
    fn the_shi_tomasi_score_is_high_on_a_corner_and_low_on_an_edge_and_flat_paint() {
        let (w, h) = (64u32, 64u32);
        let mut data = vec![50u8; (w * h) as usize];
        for y in 32..h {
            for x in 0..w {
                data[(y * w + x) as usize] = if x >= 32 { 200 } else { 120 };
            }
        }
        let image = GrayImage::new(w, h, &data).unwrap();
        let corner = min_eigenvalue(&image, 32, 32);
        let edge = min_eigenvalue(&image, 10, 32);
        let flat = min_eigenvalue(&image, 10, 10);
        assert!(corner > 100.0, "corner {corner}");
        assert!(edge < 1e-3 && flat < 1e-3, "edge {edge}, flat {flat}");
    }

    #[test]
    fn a_buffer_of_the_wrong_length_is_rejected() {
        let data = vec![0u8; 10];
        assert!(matches!(
            GrayImage::new(64, 64, &data),
            Err(GeometryError::Invalid { .. })
        ));
    }
}
