//! Oriented rectangles around bird's-eye-view points.

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use super::RectangleCriterion;

/// An oriented rectangle in a bird's-eye-view plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BevRectangle {
    /// Centre.
    pub center: Point2<f64>,
    /// Angle of the first axis from the plane's first coordinate axis, radians in `[0, π/2)`.
    pub angle: f64,
    /// Extent along the first and the second axis, metres.
    pub extent: [f64; 2],
}

impl BevRectangle {
    /// The two unit axes.
    pub fn axes(&self) -> [Vector2<f64>; 2] {
        let (s, c) = self.angle.sin_cos();
        [Vector2::new(c, s), Vector2::new(-s, c)]
    }

    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [Point2<f64>; 4] {
        let [e1, e2] = self.axes();
        let (h1, h2) = (0.5 * self.extent[0], 0.5 * self.extent[1]);
        [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .map(|(a, b)| self.center + e1 * (a * h1) + e2 * (b * h2))
    }
}

/// The `q`-quantile of sorted values (linear interpolation).
pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let position = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let low = position.floor() as usize;
    let high = position.ceil() as usize;
    sorted[low] + (sorted[high] - sorted[low]) * (position - low as f64)
}

/// Fits a rectangle to `points` by searching orientations in `[0°, 90°)` every `angle_step_deg` degrees.
///
/// Extents ignore the `trim` fraction of points at each end along each axis; `closeness_floor` (metres) bounds
/// the distances in the closeness criterion from below. `None` for fewer than 2 finite points or a non-positive
/// step.
pub fn fit_rectangle(
    points: &[Point2<f64>],
    criterion: RectangleCriterion,
    angle_step_deg: f64,
    trim: f64,
    closeness_floor: f64,
) -> Option<BevRectangle> {
    let points: Vec<Point2<f64>> = points
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    if points.len() < 2 || angle_step_deg.is_nan() || angle_step_deg <= 0.0 {
        return None;
    }
    let steps = (90.0 / angle_step_deg).ceil().max(1.0) as usize;
    let mut best: Option<(f64, BevRectangle)> = None;
    let mut first = Vec::with_capacity(points.len());
    let mut second = Vec::with_capacity(points.len());
    for k in 0..steps {
        let angle = (k as f64 * angle_step_deg).to_radians();
        let (s, c) = angle.sin_cos();
        first.clear();
        second.clear();
        first.extend(points.iter().map(|p| c * p.x + s * p.y));
        second.extend(points.iter().map(|p| -s * p.x + c * p.y));
        let bounds = |values: &[f64]| {
            let mut sorted = values.to_vec();
            sorted.sort_by(f64::total_cmp);
            (quantile(&sorted, trim), quantile(&sorted, 1.0 - trim))
        };
        let (lo1, hi1) = bounds(&first);
        let (lo2, hi2) = bounds(&second);
        let cost = match criterion {
            RectangleCriterion::MinArea => (hi1 - lo1) * (hi2 - lo2),
            RectangleCriterion::Closeness => {
                let closeness: f64 = first
                    .iter()
                    .zip(&second)
                    .map(|(&a, &b)| {
                        let d1 = (hi1 - a).abs().min((a - lo1).abs());
                        let d2 = (hi2 - b).abs().min((b - lo2).abs());
                        1.0 / d1.min(d2).max(closeness_floor.max(1e-6))
                    })
                    .sum();
                -closeness
            }
        };
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            let (m1, m2) = (0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2));
            let center = Point2::new(c * m1 - s * m2, s * m1 + c * m2);
            best = Some((
                cost,
                BevRectangle {
                    center,
                    angle,
                    extent: [hi1 - lo1, hi2 - lo2],
                },
            ));
        }
    }
    best.map(|(_, r)| r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Points on the outline of a `length` × `width` rectangle at `angle`, only on the sides listed (0: +first
    /// axis end, 1: +second, 2: −first, 3: −second), with uniform noise of ±`noise`.
    fn outline(
        angle: f64,
        length: f64,
        width: f64,
        sides: &[usize],
        noise: f64,
        seed: u64,
    ) -> Vec<Point2<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (s, c) = angle.sin_cos();
        let (e1, e2) = (Vector2::new(c, s), Vector2::new(-s, c));
        let center = Point2::new(4.0, 20.0);
        let mut points = Vec::new();
        for _ in 0..200 {
            let side = sides[rng.random_range(0..sides.len())];
            let t: f64 = rng.random_range(-0.5..0.5);
            let (a, b) = match side {
                0 => (0.5 * length, t * width),
                1 => (t * length, 0.5 * width),
                2 => (-0.5 * length, t * width),
                _ => (t * length, -0.5 * width),
            };
            let jitter = Vector2::new(rng.random_range(-noise..noise), rng.random_range(-noise..noise));
            points.push(center + e1 * a + e2 * b + jitter);
        }
        points
    }

    fn axis_error(rectangle: &BevRectangle, angle: f64) -> f64 {
        // Rectangles are symmetric under 90° turns: compare modulo π/2.
        let d = (rectangle.angle - angle).rem_euclid(std::f64::consts::FRAC_PI_2);
        d.min(std::f64::consts::FRAC_PI_2 - d)
    }

    #[test]
    fn both_criteria_recover_a_fully_seen_outline() {
        let angle = 0.6;
        let points = outline(angle, 4.0, 1.7, &[0, 1, 2, 3], 0.05, 1);
        for criterion in [RectangleCriterion::MinArea, RectangleCriterion::Closeness] {
            let r = fit_rectangle(&points, criterion, 0.5, 0.0, 0.05).unwrap();
            let error = axis_error(&r, angle);
            assert!(
                error < 2f64.to_radians(),
                "{criterion:?}: axis off by {:.2}°",
                error.to_degrees()
            );
            let (long, short) = (r.extent[0].max(r.extent[1]), r.extent[0].min(r.extent[1]));
            assert!(
                (long - 4.0).abs() < 0.15 && (short - 1.7).abs() < 0.15,
                "{criterion:?}: {long} × {short}"
            );
            assert!(
                (r.center - Point2::new(4.0, 20.0)).norm() < 0.1,
                "{criterion:?}: centre {}",
                r.center
            );
        }
    }

    #[test]
    fn closeness_recovers_an_l_shape_where_min_area_may_not() {
        // Only two faces seen, with 10 cm noise: the L-shape search finds the orientation.
        for (seed, angle) in [(2, 0.3), (3, 1.1), (4, 0.05)] {
            let points = outline(angle, 4.2, 1.8, &[0, 1], 0.1, seed);
            let r = fit_rectangle(&points, RectangleCriterion::Closeness, 1.0, 0.0, 0.1).unwrap();
            let error = axis_error(&r, angle);
            assert!(
                error < 3f64.to_radians(),
                "seed {seed}: L-shape axis off by {:.2}°",
                error.to_degrees()
            );
        }
    }

    #[test]
    fn degenerate_inputs_give_none() {
        assert!(fit_rectangle(&[], RectangleCriterion::MinArea, 1.0, 0.0, 0.1).is_none());
        assert!(
            fit_rectangle(
                &[Point2::new(0.0, 0.0)],
                RectangleCriterion::MinArea,
                1.0,
                0.0,
                0.1
            )
            .is_none()
        );
        let two = [Point2::new(0.0, 0.0), Point2::new(1.0, 1.0)];
        assert!(fit_rectangle(&two, RectangleCriterion::MinArea, 0.0, 0.0, 0.1).is_none());
        assert!(fit_rectangle(&two, RectangleCriterion::MinArea, 1.0, 0.0, 0.1).is_some());
    }

    #[test]
    fn corners_span_the_extents() {
        let r = BevRectangle {
            center: Point2::new(1.0, 2.0),
            angle: 0.4,
            extent: [4.0, 2.0],
        };
        let c = r.corners();
        assert!(((c[0] - c[1]).norm() - 4.0).abs() < 1e-12);
        assert!(((c[1] - c[2]).norm() - 2.0).abs() < 1e-12);
        assert!(crate::polygon::signed_area(&c) > 0.0);
    }
}
