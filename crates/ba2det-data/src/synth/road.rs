//! The road: a flat centre line with straights, curves and clothoid-like transitions, and its cross-section.
//!
//! The road frame is the frame the scene is built in: x right, y down, z forward at arc length `s = 0`, the road
//! surface at `y = 0`. A point of the road is addressed by `(s, lateral)`, `lateral` positive to the right of
//! the centre line (driving on the right).
//!
//! ```text
//!   kerb  parking   oncoming  oncoming | same dir  ego lane  parking  kerb  pavement  buildings
//!  −8.7    −7.55     −4.8      −1.6    0   1.6      4.8       7.55    8.7
//! ```

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Lane width, metres.
pub(crate) const LANE: f64 = 3.2;
/// Parking strip width, metres.
pub(crate) const PARKING: f64 = 2.3;
/// Lateral position of the kerb (road edge), metres from the centre line.
pub(crate) const KERB: f64 = 2.0 * LANE + PARKING;
/// Kerb height, metres.
pub(crate) const KERB_HEIGHT: f64 = 0.13;
/// Centre of the parking strips.
pub(crate) const PARKING_CENTER: f64 = 2.0 * LANE + 0.5 * PARKING;

/// Table spacing, metres.
const STEP: f64 = 0.5;

/// The centre line as a table of positions and headings.
#[derive(Debug, Clone)]
pub(crate) struct Road {
    s_min: f64,
    /// `(x, z, heading)` at `s_min + i·STEP`; heading 0 points along +z, positive turns right (towards +x).
    table: Vec<(f64, f64, f64)>,
}

impl Road {
    /// A road straight before `s = 0` and made of random straights and curves after it, covering
    /// `[s_min, s_max]`; curvature stays within ±`max_curvature` (1/m).
    pub(crate) fn generate(rng: &mut ChaCha8Rng, s_min: f64, s_max: f64, max_curvature: f64) -> Self {
        // Curvature knots: (s, kappa) with linear ramps between a segment's start and its plateau.
        let mut knots = vec![(f64::MIN, 0.0), (0.0, 0.0)];
        let mut s = rng.random_range(10.0..50.0);
        knots.push((s, 0.0));
        while s < s_max {
            let straight = rng.random_bool(0.4);
            let kappa = if straight || max_curvature <= 0.0 {
                0.0
            } else {
                let k = rng.random_range(0.35..1.0) * max_curvature;
                if rng.random_bool(0.5) { k } else { -k }
            };
            let ramp = rng.random_range(15.0..30.0);
            let len = rng.random_range(30.0..90.0);
            knots.push((s + ramp, kappa));
            knots.push((s + ramp + len, kappa));
            s += ramp + len;
        }
        let kappa_at = |s: f64| -> f64 {
            let i = knots.partition_point(|k| k.0 <= s);
            if i == 0 || i >= knots.len() {
                return knots.last().map_or(0.0, |k| k.1);
            }
            let (a, b) = (knots[i - 1], knots[i]);
            a.1 + (b.1 - a.1) * ((s - a.0) / (b.0 - a.0)).clamp(0.0, 1.0)
        };
        let n_back = (-s_min / STEP).ceil().max(0.0) as usize;
        let n_fwd = (s_max / STEP).ceil().max(0.0) as usize + 1;
        let mut fwd = Vec::with_capacity(n_fwd);
        let (mut x, mut z, mut th) = (0.0, 0.0, 0.0);
        for i in 0..n_fwd {
            fwd.push((x, z, th));
            // Midpoint integration of the heading.
            let s = i as f64 * STEP;
            let mid = th + 0.5 * STEP * kappa_at(s);
            x += STEP * mid.sin();
            z += STEP * mid.cos();
            th += STEP * kappa_at(s + 0.5 * STEP);
        }
        let mut table: Vec<(f64, f64, f64)> = (1..=n_back)
            .rev()
            .map(|i| (0.0, -(i as f64) * STEP, 0.0))
            .collect();
        table.extend(fwd);
        Self {
            s_min: -(n_back as f64) * STEP,
            table,
        }
    }

    /// Centre-line `(x, z, heading)` at arc length `s` (linear interpolation; straight extrapolation outside).
    pub(crate) fn at(&self, s: f64) -> (f64, f64, f64) {
        let f = (s - self.s_min) / STEP;
        let last = self.table.len() - 1;
        let (i, t) = if f <= 0.0 {
            (0, f)
        } else if f >= last as f64 {
            (last - 1, f - (last - 1) as f64)
        } else {
            let i = f.floor() as usize;
            (i, f - i as f64)
        };
        let (a, b) = (self.table[i], self.table[(i + 1).min(last)]);
        if t <= 0.0 || t >= 1.0 {
            // Extrapolate along the end heading.
            let (base, h, ds) = if t <= 0.0 {
                (a, a.2, t * STEP)
            } else {
                (b, b.2, (t - 1.0) * STEP)
            };
            return (base.0 + ds * h.sin(), base.1 + ds * h.cos(), h);
        }
        (
            a.0 + (b.0 - a.0) * t,
            a.1 + (b.1 - a.1) * t,
            a.2 + (b.2 - a.2) * t,
        )
    }

    /// The point `lateral` metres right of the centre line at `s`, `up` metres above the road.
    pub(crate) fn point(&self, s: f64, lateral: f64, up: f64) -> Point3<f64> {
        let (x, z, h) = self.at(s);
        Point3::new(x + lateral * h.cos(), -up, z - lateral * h.sin())
    }

    /// The road-aligned frame at `(s, lateral)`: x to the right of the road, y down, z along the road.
    pub(crate) fn road_from_local(&self, s: f64, lateral: f64) -> Isometry3<f64> {
        let (_, _, h) = self.at(s);
        let p = self.point(s, lateral, 0.0);
        Isometry3::from_parts(
            Translation3::from(p.coords),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), h),
        )
    }

    /// The pose of a vehicle at `(s, lateral)` heading along the road (`reversed`: against it), with an extra
    /// yaw `extra_yaw` (positive turns the heading to the right): maps the KITTI object frame (x forward) to the
    /// road frame.
    pub(crate) fn road_from_object(
        &self,
        s: f64,
        lateral: f64,
        reversed: bool,
        extra_yaw: f64,
    ) -> Isometry3<f64> {
        let (_, _, h) = self.at(s);
        let heading = h + extra_yaw + if reversed { std::f64::consts::PI } else { 0.0 };
        // Object x (forward) must map to (sin heading, 0, cos heading): a rotation about y by heading − π/2.
        let yaw = heading - std::f64::consts::FRAC_PI_2;
        let p = self.point(s, lateral, 0.0);
        Isometry3::from_parts(
            Translation3::from(p.coords),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_road_is_continuous_arc_length_parametrised_and_starts_along_z() {
        let road = Road::generate(&mut ChaCha8Rng::seed_from_u64(4), -50.0, 600.0, 1.0 / 80.0);
        let (x, z, h) = road.at(0.0);
        assert!(x.abs() < 1e-12 && z.abs() < 1e-12 && h.abs() < 1e-12);
        for i in -80..1200 {
            let s = i as f64 * 0.5;
            let (a, b) = (road.point(s, 0.0, 0.0), road.point(s + 0.5, 0.0, 0.0));
            let d = (b - a).norm();
            assert!((d - 0.5).abs() < 2e-3, "step at s = {s}: {d}");
        }
        let (_, _, h) = road.at(599.0);
        assert!(h.abs() < 10.0);
    }

    #[test]
    fn object_frame_points_forward_along_the_road() {
        let road = Road::generate(&mut ChaCha8Rng::seed_from_u64(5), -50.0, 300.0, 1.0 / 80.0);
        let s = 123.0;
        let pose = road.road_from_object(s, 2.0, false, 0.0);
        let fwd = pose.rotation * Vector3::x();
        let along = road.point(s + 0.5, 2.0, 0.0) - road.point(s - 0.5, 2.0, 0.0);
        assert!(fwd.dot(&along.normalize()) > 0.999, "{fwd} vs {along}");
        let right = road.road_from_local(s, 0.0).rotation * Vector3::x();
        let lateral = road.point(s, 1.0, 0.0) - road.point(s, 0.0, 0.0);
        assert!((right - lateral).norm() < 1e-9, "{right} vs {lateral}");
    }
}
