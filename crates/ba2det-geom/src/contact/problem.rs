//! The least-squares problem behind the ground-contact candidates and its Levenberg–Marquardt solver.
//!
//! Unknowns: `S` object states `(x, z, yaw)` in the world frame (one for the static model, one per frame for the
//! moving one), then the log size `(ln h, ln w, ln l)` shared by all states. The box stands on the road plane, so
//! its bottom height follows from `(x, z)`. Residual blocks:
//! - per 2D box: the four edges of the projected box (scaled about its centre by the silhouette ratio; a box
//!   truncated at the image border is shrunk in 3D before it is projected) minus the annotated ones, pixels,
//!   Huber-weighted; truncated or occluded edges only bound the projection;
//! - moving model, per step: sideways velocity and yaw rate; per pair of steps: acceleration and yaw
//!   acceleration, each divided by its standard deviation;
//! - the size prior in log space;
//! - static model, optionally: `sin(yaw − road yaw)`, a weak pull towards the direction of the road, and each
//!   cluster point's distance outside the box's footprint (Cauchy-weighted by default, [`PointLoss`]);
//! - moving model, optionally, per state: `sin(yaw − heading)`, a pull towards a given direction of travel.
//!
//! Jacobians are central differences per block (a block touches at most three states and the size), the normal
//! equations are dense (`3S + 3` unknowns: at most a few hundred) and solved by Cholesky.

use nalgebra::{DMatrix, DVector, Matrix3, Point3, Vector3};

use super::PointLoss;
use crate::boxfit::silhouette_box;
use crate::{Box2d, Box3d, Cabin, Dimensions, PinholeCamera, Plane};

/// One 2D box of the track, with the pose of its frame.
#[derive(Debug, Clone)]
pub(super) struct Observation {
    /// Index of the state it constrains.
    pub state: usize,
    /// Rotation of the frame's camera-from-world pose.
    pub rotation: Matrix3<f64>,
    /// Translation of the same pose.
    pub translation: Vector3<f64>,
    /// The annotated box.
    pub bbox: Box2d,
    /// Per edge `[x1, y1, x2, y2]`: whether the edge only bounds the projection (truncated or occluded).
    pub bound_only: [bool; 4],
    /// Whether the box reaches the image border: the object is seen close and its silhouette is shrunk in 3D.
    pub truncated: bool,
}

/// Motion prior of the moving model (standard deviations).
#[derive(Debug, Clone, Copy)]
pub(super) struct MotionPrior {
    pub accel: f64,
    pub yaw_rate: f64,
    /// Yaw change per metre travelled (0: the yaw rate's σ does not depend on the speed).
    pub turn: f64,
    pub yaw_accel: f64,
    pub lateral: f64,
}

/// The problem (see the module docs).
#[derive(Clone)]
pub(super) struct Problem<'a> {
    pub camera: &'a PinholeCamera,
    pub plane: Plane,
    pub observations: Vec<Observation>,
    /// Time of each state, seconds (one state: static).
    pub times: Vec<f64>,
    /// `None`: the static model.
    pub motion: Option<MotionPrior>,
    pub prior_log: [f64; 3],
    pub sigma_log: [f64; 3],
    pub log_min: [f64; 3],
    pub log_max: [f64; 3],
    pub silhouette: [f64; 2],
    /// Vehicle outline: clearance (m) and wheel inset (fraction of the length); `[0, 0]` the plain box.
    pub outline: [f64; 2],
    /// The vehicle's cabin in the outline ([`crate::boxfit::AgreementConfig::cabin`]).
    pub cabin: Cabin,
    /// Pixels off every edge of the scaled projection ([`crate::boxfit::AgreementConfig::edge_inset_px`]).
    pub edge_inset: f64,
    pub huber: f64,
    /// Yaw of the road (the camera's direction of travel): the static model's yaw is pulled towards it modulo π.
    pub road_yaw: Option<f64>,
    /// Standard deviation of that pull, on `sin(yaw − road_yaw)`.
    pub road_yaw_sigma: f64,
    /// Moving model, per state: a direction of travel the state's yaw is pulled towards modulo π
    /// (`sin(yaw − heading)`, standard deviation [`Self::heading_sigma`]); empty or `None`: no pull.
    pub headings: Vec<Option<f64>>,
    /// Standard deviation of the pull towards [`Self::headings`].
    pub heading_sigma: f64,
    /// The object's cluster points in bird's-eye view `(x, z)` (static model): each should lie inside the box's
    /// footprint.
    pub points: Vec<(f64, f64)>,
    /// Standard deviation of a point's distance outside the footprint, metres.
    pub point_sigma: f64,
    /// The robust loss of the point residuals (scale [`Self::huber`]).
    pub point_loss: PointLoss,
}

/// Standard deviation of the yaw rate of a standing object, rad/s ([`MotionPrior::turn`]).
const STANDING_YAW_RATE: f64 = 0.02;

/// A residual block: which unknowns it reads.
#[derive(Debug, Clone, Copy)]
enum Block {
    Edges(usize),
    Step(usize),
    Accel(usize),
    Size,
    RoadYaw,
    Heading(usize),
    Points,
}

impl Problem<'_> {
    fn states(&self) -> usize {
        self.times.len()
    }

    /// Number of unknowns.
    pub fn unknowns(&self) -> usize {
        3 * self.states() + 3
    }

    fn size_index(&self) -> usize {
        3 * self.states()
    }

    /// The box of state `s` under the unknowns `v`, world frame.
    pub fn box_of(&self, v: &[f64], s: usize) -> Box3d {
        let (x, z, yaw) = (v[3 * s], v[3 * s + 1], v[3 * s + 2]);
        let k = self.size_index();
        let dims = Dimensions::new(v[k].exp(), v[k + 1].exp(), v[k + 2].exp());
        let n = self.plane.normal;
        // On the plane: n·(x, y, z) + offset = 0 (the road is never vertical in a driving video).
        let y = -(n.x * x + n.z * z + self.plane.offset) / n.y;
        Box3d::new(Point3::new(x, y, z), dims, yaw)
    }

    /// The projected box (shrunk by the silhouette ratio) of `b` in the frame of `o`; `None` when a corner is
    /// behind or too near the camera. The projection is scaled about its centre; for a box truncated at the
    /// image border the box is shrunk in 3D instead, about its own centre (width and length by the first ratio,
    /// height by the second), before it is projected. The ratio was measured on whole cars; a car that leaves
    /// the image is seen close and deep, and its body's rounding costs a few pixels at its far end, not a share of
    /// a projection many times the image's width.
    pub fn projection(&self, o: &Observation, b: &Box3d) -> Option<Box2d> {
        let [sw, sh] = self.silhouette;
        // The ratio shrinks the box itself where it is truncated, its projection elsewhere.
        let (b, scale) = if o.truncated {
            let d = b.dimensions;
            let dims = Dimensions::new(sh * d.height, sw * d.width, sw * d.length);
            (Box3d::from_center(b.center(), dims, b.yaw), [1.0, 1.0])
        } else {
            (*b, self.silhouette)
        };
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for c in b.outline_points(self.outline[0], self.outline[1], &self.cabin) {
            let p = o.rotation * c.coords + o.translation;
            if p.z + self.camera.offset.z < 0.5 {
                return None;
            }
            let (u, w, _) = self.camera.project_unchecked(&Point3::from(p));
            lo = [lo[0].min(u), lo[1].min(w)];
            hi = [hi[0].max(u), hi[1].max(w)];
        }
        let outline = Box2d::new(lo[0], lo[1], hi[0], hi[1]);
        Some(silhouette_box(&outline, scale, self.edge_inset))
    }

    /// Edge errors of observation `o` under `v`, pixels (bounding edges clamped at 0 on their free side).
    fn edge_errors(&self, v: &[f64], o: &Observation) -> [f64; 4] {
        let b = self.box_of(v, o.state);
        let Some(p) = self.projection(o, &b) else {
            // Behind the camera: a constant penalty (no gradient; starts are always in front).
            return [100.0; 4];
        };
        let a = o.bbox;
        let d = [p.x1 - a.x1, p.y1 - a.y1, p.x2 - a.x2, p.y2 - a.y2];
        // The projection must reach at least as far out as a bounding edge: x1, y1 no larger, x2, y2 no smaller.
        let mut e = d;
        for i in 0..4 {
            if o.bound_only[i] {
                e[i] = if i < 2 { d[i].max(0.0) } else { d[i].min(0.0) };
            }
        }
        e
    }

    fn blocks(&self) -> Vec<Block> {
        let mut blocks: Vec<Block> = (0..self.observations.len()).map(Block::Edges).collect();
        if self.motion.is_some() {
            let s = self.states();
            blocks.extend((0..s.saturating_sub(1)).map(Block::Step));
            blocks.extend((1..s.saturating_sub(1)).map(Block::Accel));
        }
        blocks.push(Block::Size);
        if self.road_yaw.is_some() {
            blocks.push(Block::RoadYaw);
        }
        blocks.extend(
            self.headings
                .iter()
                .enumerate()
                .take(self.states())
                .filter(|(_, h)| h.is_some())
                .map(|(s, _)| Block::Heading(s)),
        );
        if !self.points.is_empty() && self.states() == 1 {
            blocks.push(Block::Points);
        }
        blocks
    }

    fn params(&self, block: Block) -> Vec<usize> {
        let k = self.size_index();
        let state = |s: usize| [3 * s, 3 * s + 1, 3 * s + 2];
        match block {
            Block::Edges(i) => {
                let s = self.observations[i].state;
                let mut p = state(s).to_vec();
                p.extend([k, k + 1, k + 2]);
                p
            }
            Block::Step(s) => [state(s), state(s + 1)].concat(),
            Block::Accel(s) => [state(s - 1), state(s), state(s + 1)].concat(),
            Block::Size => vec![k, k + 1, k + 2],
            Block::RoadYaw => vec![2],
            Block::Heading(s) => vec![3 * s + 2],
            Block::Points => vec![0, 1, 2, k + 1, k + 2],
        }
    }

    /// Residuals of one block (before robust weighting).
    fn residuals(&self, block: Block, v: &[f64]) -> Vec<f64> {
        match block {
            Block::Edges(i) => self.edge_errors(v, &self.observations[i]).to_vec(),
            Block::Step(s) => {
                let Some(m) = self.motion else {
                    return vec![0.0, 0.0];
                };
                let dt = (self.times[s + 1] - self.times[s]).max(1e-3);
                let (dx, dz) = (v[3 * (s + 1)] - v[3 * s], v[3 * (s + 1) + 1] - v[3 * s + 1]);
                let yaw = v[3 * s + 2];
                // Heading (cos, −sin) in (x, z); its normal (sin, cos).
                let lateral = (dx * yaw.sin() + dz * yaw.cos()) / dt;
                let rate = (v[3 * (s + 1) + 2] - yaw) / dt;
                // A car turns only while it moves: the yaw rate's σ shrinks with the speed.
                let rate_sigma = if m.turn > 0.0 {
                    let speed = dx.hypot(dz) / dt;
                    m.yaw_rate.min(m.turn * speed + STANDING_YAW_RATE)
                } else {
                    m.yaw_rate
                };
                vec![lateral / m.lateral, rate / rate_sigma]
            }
            Block::Accel(s) => {
                let Some(m) = self.motion else {
                    return vec![0.0, 0.0, 0.0];
                };
                let (t0, t1, t2) = (self.times[s - 1], self.times[s], self.times[s + 1]);
                let (dt0, dt1) = ((t1 - t0).max(1e-3), (t2 - t1).max(1e-3));
                let mid = 0.5 * (dt0 + dt1);
                let diff = |j: usize| {
                    let v0 = (v[3 * s + j] - v[3 * (s - 1) + j]) / dt0;
                    let v1 = (v[3 * (s + 1) + j] - v[3 * s + j]) / dt1;
                    (v1 - v0) / mid
                };
                vec![diff(0) / m.accel, diff(1) / m.accel, diff(2) / m.yaw_accel]
            }
            Block::Size => {
                let k = self.size_index();
                (0..3)
                    .map(|j| (v[k + j] - self.prior_log[j]) / self.sigma_log[j])
                    .collect()
            }
            Block::RoadYaw => {
                let Some(road) = self.road_yaw else {
                    return vec![0.0];
                };
                vec![(v[2] - road).sin() / self.road_yaw_sigma]
            }
            Block::Heading(s) => {
                let Some(Some(heading)) = self.headings.get(s) else {
                    return vec![0.0];
                };
                vec![(v[3 * s + 2] - heading).sin() / self.heading_sigma]
            }
            Block::Points => {
                let (x, z, yaw) = (v[0], v[1], v[2]);
                let k = self.size_index();
                let (half_w, half_l) = (0.5 * v[k + 1].exp(), 0.5 * v[k + 2].exp());
                let (c, s) = (yaw.cos(), yaw.sin());
                self.points
                    .iter()
                    .map(|&(px, pz)| {
                        // In the box frame: along the heading (cos, −sin) and across it (sin, cos).
                        let (dx, dz) = (px - x, pz - z);
                        let along = dx * c - dz * s;
                        let across = dx * s + dz * c;
                        let out_a = (along.abs() - half_l).max(0.0);
                        let out_c = (across.abs() - half_w).max(0.0);
                        out_a.hypot(out_c) / self.point_sigma
                    })
                    .collect()
            }
        }
    }

    /// Robust weight of one residual of `block`.
    fn weight(&self, block: Block, r: f64) -> f64 {
        match block {
            Block::Points if self.point_loss == PointLoss::Cauchy => 1.0 / (1.0 + (r / self.huber).powi(2)),
            Block::Edges(_) | Block::Points if r.abs() > self.huber => self.huber / r.abs(),
            _ => 1.0,
        }
    }

    /// The robust cost: Huber on the edges, the point loss on the points, squares elsewhere (halved).
    pub fn cost(&self, v: &[f64]) -> f64 {
        self.blocks()
            .into_iter()
            .map(|b| {
                self.residuals(b, v)
                    .into_iter()
                    .map(|r| match b {
                        Block::Points if self.point_loss == PointLoss::Cauchy => {
                            0.5 * self.huber * self.huber * (r / self.huber).powi(2).ln_1p()
                        }
                        Block::Edges(_) | Block::Points if r.abs() > self.huber => {
                            self.huber * (r.abs() - 0.5 * self.huber)
                        }
                        _ => 0.5 * r * r,
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    fn clamp(&self, v: &mut [f64]) {
        let k = self.size_index();
        for j in 0..3 {
            v[k + j] = v[k + j].clamp(self.log_min[j], self.log_max[j]);
        }
    }

    /// Levenberg–Marquardt from `start`: the unknowns at the end and their cost.
    pub fn solve(&self, start: Vec<f64>, max_iterations: usize) -> (Vec<f64>, f64) {
        let n = self.unknowns();
        let blocks = self.blocks();
        let mut v = start;
        self.clamp(&mut v);
        let mut cost = self.cost(&v);
        let mut lambda = 1e-3;
        for _ in 0..max_iterations {
            let mut h = DMatrix::<f64>::zeros(n, n);
            let mut g = DVector::<f64>::zeros(n);
            for &b in &blocks {
                let params = self.params(b);
                let r0 = self.residuals(b, &v);
                let weights: Vec<f64> = r0.iter().map(|&r| self.weight(b, r).sqrt()).collect();
                let mut jac = vec![vec![0.0; params.len()]; r0.len()];
                let mut probe = v.clone();
                for (c, &p) in params.iter().enumerate() {
                    let step = if p % 3 == 2 || p >= self.size_index() {
                        1e-5
                    } else {
                        1e-4
                    };
                    probe[p] = v[p] + step;
                    let plus = self.residuals(b, &probe);
                    probe[p] = v[p] - step;
                    let minus = self.residuals(b, &probe);
                    probe[p] = v[p];
                    for (row, (a, m)) in jac.iter_mut().zip(plus.iter().zip(&minus)) {
                        row[c] = (a - m) / (2.0 * step);
                    }
                }
                for (row, (r, w)) in jac.iter().zip(r0.iter().zip(&weights)) {
                    for (a, &pa) in params.iter().enumerate() {
                        let ja = row[a] * w;
                        if ja == 0.0 {
                            continue;
                        }
                        g[pa] += ja * r * w;
                        for (c, &pc) in params.iter().enumerate() {
                            h[(pa, pc)] += ja * row[c] * w;
                        }
                    }
                }
            }
            let mut improved = false;
            for _ in 0..8 {
                let mut a = h.clone();
                for i in 0..n {
                    a[(i, i)] += lambda * h[(i, i)].max(1e-6) + 1e-9;
                }
                let Some(chol) = a.cholesky() else {
                    lambda *= 4.0;
                    continue;
                };
                let delta = chol.solve(&(-&g));
                let mut candidate: Vec<f64> = v.iter().zip(delta.iter()).map(|(a, d)| a + d).collect();
                self.clamp(&mut candidate);
                let c = self.cost(&candidate);
                if c.is_finite() && c < cost {
                    let gain = cost - c;
                    v = candidate;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-7);
                    improved = gain > 1e-6 * cost.max(1e-9) && delta.amax() > 1e-6;
                    break;
                }
                lambda *= 4.0;
            }
            if !improved {
                break;
            }
        }
        (v, cost)
    }
}
