//! Convex polygons in the plane: area and exact intersection.
//!
//! Used for the bird's-eye-view footprints of rotated boxes. Vertices are `(x, z)` pairs stored as
//! [`Point2`] (`p.x = x`, `p.y = z`); any orientation is accepted and normalised to counter-clockwise.

use nalgebra::Point2;

/// Signed area (positive for counter-clockwise vertex order).
pub fn signed_area(polygon: &[Point2<f64>]) -> f64 {
    let n = polygon.len();
    if n < 3 {
        return 0.0;
    }
    let mut twice = 0.0;
    for i in 0..n {
        let a = polygon[i];
        let b = polygon[(i + 1) % n];
        twice += a.x * b.y - b.x * a.y;
    }
    0.5 * twice
}

/// Unsigned area.
pub fn area(polygon: &[Point2<f64>]) -> f64 {
    signed_area(polygon).abs()
}

fn counter_clockwise(polygon: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p = polygon.to_vec();
    if signed_area(&p) < 0.0 {
        p.reverse();
    }
    p
}

/// Cross product of `(b − a) × (p − a)`: positive when `p` is left of the directed line `a → b`.
fn side(a: &Point2<f64>, b: &Point2<f64>, p: &Point2<f64>) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// The intersection of two convex polygons (Sutherland–Hodgman clipping), counter-clockwise; empty when they
/// do not overlap. Exact up to floating-point rounding.
pub fn convex_intersection(subject: &[Point2<f64>], clip: &[Point2<f64>]) -> Vec<Point2<f64>> {
    if subject.len() < 3 || clip.len() < 3 {
        return Vec::new();
    }
    let clip = counter_clockwise(clip);
    let mut output = counter_clockwise(subject);
    for i in 0..clip.len() {
        if output.is_empty() {
            break;
        }
        let a = clip[i];
        let b = clip[(i + 1) % clip.len()];
        let input = std::mem::take(&mut output);
        for j in 0..input.len() {
            let current = input[j];
            let previous = input[(j + input.len() - 1) % input.len()];
            let s_cur = side(&a, &b, &current);
            let s_prev = side(&a, &b, &previous);
            if s_cur >= 0.0 {
                if s_prev < 0.0 {
                    output.push(line_intersection(&previous, &current, s_prev, s_cur));
                }
                output.push(current);
            } else if s_prev >= 0.0 {
                output.push(line_intersection(&previous, &current, s_prev, s_cur));
            }
        }
    }
    output
}

/// The point where segment `p → q` crosses the clip line, given the signed sides of its ends.
fn line_intersection(p: &Point2<f64>, q: &Point2<f64>, s_p: f64, s_q: f64) -> Point2<f64> {
    let t = s_p / (s_p - s_q);
    Point2::new(p.x + t * (q.x - p.x), p.y + t * (q.y - p.y))
}

/// Area of the intersection of two convex polygons.
pub fn intersection_area(a: &[Point2<f64>], b: &[Point2<f64>]) -> f64 {
    area(&convex_intersection(a, b))
}

/// The convex hull of a point set (Andrew's monotone chain), counter-clockwise, without collinear points.
pub fn convex_hull(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut pts: Vec<Point2<f64>> = points
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<Point2<f64>> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point2<f64>>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2 && side(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn square(c: f64, half: f64, angle: f64) -> Vec<Point2<f64>> {
        (0..4)
            .map(|k| {
                let a = angle + std::f64::consts::FRAC_PI_4 + k as f64 * std::f64::consts::FRAC_PI_2;
                let r = half * std::f64::consts::SQRT_2;
                Point2::new(c + r * a.cos(), c + r * a.sin())
            })
            .collect()
    }

    #[test]
    fn unit_square_and_its_45_degree_rotation_overlap_in_an_octagon() {
        let a = square(0.0, 0.5, 0.0);
        let b = square(0.0, 0.5, std::f64::consts::FRAC_PI_4);
        let inter = convex_intersection(&a, &b);
        assert_eq!(inter.len(), 8, "{inter:?}");
        assert_relative_eq!(
            area(&inter),
            2.0 * (std::f64::consts::SQRT_2 - 1.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn disjoint_polygons_have_empty_intersection() {
        let a = square(0.0, 0.5, 0.0);
        let b = square(3.0, 0.5, 0.3);
        assert!(convex_intersection(&a, &b).is_empty());
    }

    #[test]
    fn clockwise_input_is_accepted() {
        let mut a = square(0.0, 1.0, 0.2);
        a.reverse();
        let b = square(0.5, 1.0, 0.0);
        let mut a_ccw = a.clone();
        a_ccw.reverse();
        assert_relative_eq!(
            intersection_area(&a, &b),
            intersection_area(&a_ccw, &b),
            epsilon = 1e-12
        );
    }

    #[test]
    fn hull_of_square_with_interior_points_is_the_square() {
        let mut pts = square(0.0, 1.0, 0.0);
        pts.push(Point2::new(0.1, 0.2));
        pts.push(Point2::new(-0.3, 0.4));
        let hull = convex_hull(&pts);
        assert_eq!(hull.len(), 4);
        assert_relative_eq!(area(&hull), 4.0, epsilon = 1e-12);
    }
}
