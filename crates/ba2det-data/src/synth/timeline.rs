//! Stop-and-go speed profiles and their exact integrals: how far a vehicle (or the ego car) has driven at any time.
//!
//! A profile is a list of knots `(t, v)` joined by smoothstep ramps, `v(t) = v₀ + (v₁ − v₀)·(3x² − 2x³)` with
//! `x = (t − t₀)/(t₁ − t₀)`. A ramp over `Δt` seconds has a peak acceleration of `1.5·|v₁ − v₀|/Δt`, so choosing
//! `Δt = 1.5·|Δv|/a` bounds the acceleration by `a` everywhere. That bound is what keeps queues moving "with" a
//! profile: a vehicle that follows the same profile `λ` seconds earlier or later differs from it in speed by at
//! most `a·|λ|`, and in position by at most `v_max·|λ|`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One knot of a profile: time (s), speed (m/s) and the distance driven up to it (m).
#[derive(Debug, Clone, Copy)]
struct Knot {
    t: f64,
    v: f64,
    s: f64,
}

/// A speed profile over time and its integral (distance 0 at `t = 0`); constant speed outside its knots.
#[derive(Debug, Clone)]
pub(crate) struct Timeline {
    knots: Vec<Knot>,
}

/// Distance driven over the first fraction `x` of a smoothstep ramp from `v0` to `v1` lasting `d` seconds.
fn ramp_distance(v0: f64, v1: f64, d: f64, x: f64) -> f64 {
    d * (v0 * x + (v1 - v0) * (x * x * x - 0.5 * x * x * x * x))
}

impl Timeline {
    /// The profile through `(t, v)` knots (times strictly increasing).
    fn from_knots(points: &[(f64, f64)]) -> Self {
        let mut knots: Vec<Knot> = Vec::with_capacity(points.len());
        for &(t, v) in points {
            let s = knots
                .last()
                .map_or(0.0, |k| k.s + ramp_distance(k.v, v, t - k.t, 1.0));
            knots.push(Knot { t, v, s });
        }
        let mut timeline = Self { knots };
        let s0 = timeline.s_at(0.0);
        for k in &mut timeline.knots {
            k.s -= s0;
        }
        timeline
    }

    /// The segment containing `t` and the fraction of it, or the knot beyond which `t` lies.
    fn locate(&self, t: f64) -> Result<(usize, f64), Knot> {
        let (Some(&first), Some(&last)) = (self.knots.first(), self.knots.last()) else {
            return Err(Knot { t, v: 0.0, s: 0.0 });
        };
        if t <= first.t {
            return Err(first);
        }
        if t >= last.t {
            return Err(last);
        }
        let i = self.knots.partition_point(|k| k.t <= t) - 1;
        let (a, b) = (self.knots[i], self.knots[i + 1]);
        Ok((i, (t - a.t) / (b.t - a.t)))
    }

    /// Distance driven at time `t` seconds (0 at `t = 0`), metres.
    pub(crate) fn s_at(&self, t: f64) -> f64 {
        match self.locate(t) {
            Ok((i, x)) => {
                let (a, b) = (self.knots[i], self.knots[i + 1]);
                a.s + ramp_distance(a.v, b.v, b.t - a.t, x)
            }
            Err(k) => k.s + k.v * (t - k.t),
        }
    }

    /// Speed at time `t` seconds, m/s (the tests check the profiles with it).
    #[cfg(test)]
    pub(crate) fn speed_at(&self, t: f64) -> f64 {
        match self.locate(t) {
            Ok((i, x)) => {
                let (a, b) = (self.knots[i], self.knots[i + 1]);
                a.v + (b.v - a.v) * x * x * (3.0 - 2.0 * x)
            }
            Err(k) => k.v,
        }
    }
}

/// The shape of a stop-and-go profile.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StopAndGo {
    /// Range of the speeds reached between stops, m/s.
    pub cruise: (f64, f64),
    /// Highest speed, m/s (cruise speeds drift within `cruise.0..=top`).
    pub top: f64,
    /// Range of the peak accelerations (and decelerations) of the ramps, m/s².
    pub accel: (f64, f64),
    /// Range of the standstill durations, s.
    pub stop: (f64, f64),
    /// Range of the durations at cruise speed, s.
    pub hold: (f64, f64),
    /// Chance that a slow-down ends in a crawl (0.5–1.5 m/s) rather than a standstill.
    pub crawl: f64,
}

impl StopAndGo {
    /// Knots of alternating go and stop phases starting at time 0 from a standstill, as `(time, speed)`, until
    /// past `until` seconds. The first knot is `(0, 0)`.
    fn phases(&self, rng: &mut ChaCha8Rng, until: f64) -> Vec<(f64, f64)> {
        /// Appends a ramp from the last knot to `target` with peak acceleration `a`.
        fn ramp(knots: &mut Vec<(f64, f64)>, target: f64, a: f64) {
            let (t, v) = knots.last().copied().unwrap_or((0.0, 0.0));
            knots.push((t + (1.5 * (target - v).abs() / a).max(0.2), target));
        }
        /// Appends a stretch of constant speed.
        fn hold(knots: &mut Vec<(f64, f64)>, duration: f64) {
            let (t, v) = knots.last().copied().unwrap_or((0.0, 0.0));
            knots.push((t + duration, v));
        }
        let mut knots = vec![(0.0, 0.0)];
        while knots.last().is_some_and(|k| k.0 <= until) {
            // Go: ramp up, hold (drifting a little: a ramp no steeper than the acceleration bound), ramp down to
            // a standstill or a crawl, and stay there.
            let target = rng.random_range(self.cruise.0..=self.cruise.1);
            ramp(&mut knots, target, rng.random_range(self.accel.0..=self.accel.1));
            let duration = rng.random_range(self.hold.0..=self.hold.1);
            let drift = (target + rng.random_range(-1.0..=1.0)).clamp(self.cruise.0, self.top);
            let (t, v) = knots.last().copied().unwrap_or((0.0, 0.0));
            knots.push((t + duration.max(1.5 * (drift - v).abs() / self.accel.1), drift));
            let a = rng.random_range(self.accel.0..=self.accel.1);
            let end = if rng.random_bool(self.crawl) {
                rng.random_range(0.5..=1.5f64).min(drift)
            } else {
                0.0
            };
            ramp(&mut knots, end, a);
            hold(&mut knots, rng.random_range(self.stop.0..=self.stop.1));
        }
        knots
    }

    /// A profile covering `[t_from, t_to]` seconds that stands still from `stop_at` for `stop_for` seconds
    /// (the anchor standstill), with random go and stop phases before and after it.
    pub(crate) fn timeline(
        &self,
        rng: &mut ChaCha8Rng,
        t_from: f64,
        t_to: f64,
        stop_at: f64,
        stop_for: f64,
    ) -> Timeline {
        let resume = stop_at + stop_for.max(0.0);
        // A smoothstep ramp run backwards is a ramp, so the phases before the anchor are drawn forwards and
        // mirrored in time.
        let before = self.phases(rng, stop_at - t_from);
        let after = self.phases(rng, t_to - resume);
        let mut points: Vec<(f64, f64)> = before.iter().rev().map(|&(dt, v)| (stop_at - dt, v)).collect();
        if resume > stop_at {
            points.push((resume, 0.0));
        }
        points.extend(after.iter().skip(1).map(|&(dt, v)| (resume + dt, v)));
        Timeline::from_knots(&points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    const EGO: StopAndGo = StopAndGo {
        cruise: (3.0, 7.0),
        top: 8.0,
        accel: (0.8, 1.5),
        stop: (1.0, 3.0),
        hold: (0.5, 3.0),
        crawl: 0.3,
    };

    #[test]
    fn the_distance_is_the_integral_of_the_speed() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let tl = EGO.timeline(&mut rng, -30.0, 60.0, 4.0, 2.0);
        assert!(tl.s_at(0.0).abs() < 1e-12);
        let h = 1e-3;
        let mut t = -29.0;
        while t < 59.0 {
            let numeric = (tl.s_at(t + h) - tl.s_at(t - h)) / (2.0 * h);
            assert!(
                (numeric - tl.speed_at(t)).abs() < 1e-6,
                "t = {t}: ds/dt {numeric} vs v {}",
                tl.speed_at(t)
            );
            t += 0.037;
        }
    }

    #[test]
    fn speed_and_acceleration_stay_within_the_shape_and_the_anchor_stands_still() {
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let tl = EGO.timeline(&mut rng, -30.0, 60.0, 4.0, 2.0);
            let dt = 0.01;
            let mut t = -30.0;
            while t < 60.0 {
                let v = tl.speed_at(t);
                assert!(
                    (-1e-12..=EGO.top + 1e-9).contains(&v),
                    "seed {seed} t {t}: v = {v}"
                );
                let a = (tl.speed_at(t + dt) - v) / dt;
                assert!(a.abs() <= EGO.accel.1 + 1e-3, "seed {seed} t {t}: a = {a}");
                t += dt;
            }
            assert_eq!(tl.s_at(4.0), tl.s_at(6.0), "seed {seed}: the anchor stop moves");
            assert!(tl.s_at(60.0) - tl.s_at(6.0) > 50.0, "seed {seed}: hardly moves");
        }
    }
}
