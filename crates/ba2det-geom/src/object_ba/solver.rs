//! The Levenberg–Marquardt solver of the object-centric BA (points eliminated by a Schur complement), its
//! initialisation and the heading-from-motion step.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4x3, Point3, Vector3};

use crate::object_ba::config::{ObjectBaConfig, RobustLoss};
use crate::object_ba::problem::{
    HeadingSource, ObjectBaReport, ObjectBaResult, ObjectTrack, RefinedObjectFrame,
};
use crate::object_ba::residual::{PoseParams, box_prior, lateral_velocity, motion_prior, reprojection};
use crate::pose::{angle_distance, rotation_about_y, wrap_angle};
use crate::{
    Box3d, CameraFromCamera, CameraFromWorld, Dimensions, GeometryError, PinholeCamera, WorldFromObject,
};

/// Squared whitened norm charged for an observation whose point falls behind the camera, so a step cannot lower
/// the cost by pushing points out of view.
const BEHIND_CAMERA_SQUARED_NORM: f64 = 1e6;
/// Levenberg–Marquardt damping: start, and the bounds beyond which the solver gives up.
const INITIAL_LAMBDA: f64 = 1e-4;
const MIN_LAMBDA: f64 = 1e-12;
const MAX_LAMBDA: f64 = 1e10;
/// Factors on the reprojection loss's scale, one LM run each, widest first.
const LOSS_SCALE_STAGES: [f64; 3] = [16.0, 4.0, 1.0];

/// Refines one object's track: a bundle adjustment over its per-frame rigid poses and its object-frame points,
/// with robust reprojection residuals, box priors from the initial boxes and a constant-velocity motion prior in
/// the world frame; then the heading from the direction of motion.
///
/// The object's size is shared across the track: the component-wise median of the initial boxes' sizes. Poses are
/// upright (yaw about the world's vertical only), the right model for ground vehicles in a gravity-aligned,
/// camera-style world (y down).
///
/// # Errors
/// [`GeometryError::Invalid`] for a bad config, an empty track, frames that do not increase, an observation whose
/// frame index is out of range or whose pixel is not finite, or an initial box with a non-finite field.
pub fn refine_object_track(
    camera: &PinholeCamera,
    track: &ObjectTrack,
    config: &ObjectBaConfig,
) -> Result<ObjectBaResult, GeometryError> {
    config.validate()?;
    validate_track(track)?;
    let n_frames = track.frames.len();
    let dimensions = median_dimensions(track);
    let times: Vec<f64> = track
        .frames
        .iter()
        .map(|f| f64::from(f.frame) * config.frame_interval_s)
        .collect();

    // Initial poses from the boxes, yaws made consistent modulo π along the track.
    let mut poses: Vec<PoseParams> = track
        .frames
        .iter()
        .map(|f| {
            let world_from_camera: CameraFromCamera = f.camera_from_world.inverse().relabel();
            let b = f.initial_box.transformed(&world_from_camera);
            PoseParams::new(b.bottom_center.x, b.bottom_center.y, b.bottom_center.z, b.yaw)
        })
        .collect();
    for k in 1..n_frames {
        if angle_distance(poses[k][3], poses[k - 1][3]) > std::f64::consts::FRAC_PI_2 {
            poses[k][3] = wrap_angle(poses[k][3] + std::f64::consts::PI);
        }
    }
    let priors = poses.clone();

    // Points: kept when seen in enough distinct frames; initialised at the depth of the box centre.
    let n_points = track
        .observations
        .iter()
        .map(|o| o.point_index + 1)
        .max()
        .unwrap_or(0);
    let mut frames_of_point: Vec<Vec<usize>> = vec![Vec::new(); n_points];
    for o in &track.observations {
        if !frames_of_point[o.point_index].contains(&o.frame_index) {
            frames_of_point[o.point_index].push(o.frame_index);
        }
    }
    let active: Vec<bool> = frames_of_point
        .iter()
        .map(|f| f.len() >= config.min_observations_per_point)
        .collect();
    let mut points = vec![Point3::origin(); n_points];
    let mut counts = vec![0usize; n_points];
    for o in &track.observations {
        if !active[o.point_index] {
            continue;
        }
        let frame = &track.frames[o.frame_index];
        let depth = frame.initial_box.center().z.max(1.0);
        let in_camera = camera.unproject(&o.pixel, depth);
        let in_world = frame.camera_from_world.inverse().transform_point(&in_camera);
        let q = &poses[o.frame_index];
        let in_object = rotation_about_y(q[3]).inverse() * (in_world - Vector3::new(q[0], q[1], q[2]));
        points[o.point_index] += in_object.coords;
        counts[o.point_index] += 1;
    }
    for (p, &c) in points.iter_mut().zip(&counts) {
        if c > 0 {
            *p = Point3::from(p.coords / c as f64);
        }
    }
    let used: Vec<usize> = (0..track.observations.len())
        .filter(|&i| active[track.observations[i].point_index])
        .collect();
    let mut obs_of_point: Vec<Vec<usize>> = vec![Vec::new(); n_points];
    for &i in &used {
        obs_of_point[track.observations[i].point_index].push(i);
    }

    // Graduated non-convexity: the initial points and poses are rough, and a tight robust loss would treat most
    // observations as outliers at first; start with a wide loss and tighten it to the configured one.
    let initial_cost = Problem {
        loss_scale: 1.0,
        ..problem(camera, track, config, &times, &priors, &used, &obs_of_point)
    }
    .cost(&poses, &points);
    let mut iterations = 0;
    let mut converged = false;
    let mut cost = initial_cost;
    let stages: &[f64] = if config.reprojection_loss == RobustLoss::Trivial {
        &[1.0]
    } else {
        &LOSS_SCALE_STAGES
    };
    for &loss_scale in stages {
        let stage = Problem {
            loss_scale,
            ..problem(camera, track, config, &times, &priors, &used, &obs_of_point)
        };
        let (stage_converged, stage_iterations, stage_cost) = stage.minimize(
            &mut poses,
            &mut points,
            config.max_iterations.saturating_sub(iterations),
        );
        iterations += stage_iterations;
        converged = stage_converged;
        cost = stage_cost;
    }

    // Heading from the direction of motion.
    let (first, last) = (&poses[0], &poses[n_frames - 1]);
    let displacement = (last[0] - first[0]).hypot(last[2] - first[2]);
    let duration = times[n_frames - 1] - times[0];
    let heading = if n_frames >= 2
        && displacement >= config.min_heading_displacement_m
        && duration > 0.0
        && displacement / duration >= config.min_heading_speed_mps
    {
        // The keypoints fix the yaws relative to each other, the boxes only their common offset, while the
        // relative positions are precise: turn the object frame so that, on average over the track, its heading
        // (cos θ, 0, −sin θ) points along the ground-plane velocity. This also decides the π ambiguity.
        let (mut s, mut c) = (0.0, 0.0);
        for k in 0..n_frames {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n_frames - 1));
            let (vx, vz) = (poses[b][0] - poses[a][0], poses[b][2] - poses[a][2]);
            if vx.hypot(vz) > 0.0 {
                let offset = (-vz).atan2(vx) - poses[k][3];
                s += offset.sin();
                c += offset.cos();
            }
        }
        let offset = s.atan2(c);
        let flipped = offset.abs() > std::f64::consts::FRAC_PI_2;
        // Turning the object frame by δ about y (X ← R_y(−δ) X, θ ← θ + δ) leaves every world point in place.
        let undo = rotation_about_y(-offset);
        for q in &mut poses {
            q[3] = wrap_angle(q[3] + offset);
        }
        for p in &mut points {
            *p = undo * *p;
        }
        HeadingSource::Motion { flipped }
    } else {
        HeadingSource::Detections
    };

    // Inliers.
    let mut inliers = 0;
    let mut sum_sq = 0.0;
    for &i in &used {
        let o = &track.observations[i];
        let f = &track.frames[o.frame_index];
        if let Some(r) = reprojection(
            camera,
            &f.camera_from_world,
            &poses[o.frame_index],
            &points[o.point_index],
            &o.pixel,
            1.0,
        ) {
            let e = r.residual.norm_squared();
            if e < config.inlier_threshold_px.powi(2) {
                inliers += 1;
                sum_sq += e;
            }
        }
    }

    let frames = (0..n_frames)
        .map(|k| {
            let f = &track.frames[k];
            let q = &poses[k];
            let p = Vector3::new(q[0], q[1], q[2]);
            let world_from_object = WorldFromObject::from_parts(rotation_about_y(q[3]), p);
            let camera_from_object = f.camera_from_world * world_from_object;
            let box_in_world = Box3d::new(Point3::from(p), dimensions, q[3]);
            let camera_from_world_boxes: CameraFromCamera = f.camera_from_world.relabel();
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n_frames - 1));
            let velocity_in_world = if a == b || times[b] <= times[a] {
                Vector3::zeros()
            } else {
                (poses[b].fixed_rows::<3>(0) - poses[a].fixed_rows::<3>(0)) / (times[b] - times[a])
            };
            RefinedObjectFrame {
                frame: f.frame,
                camera_from_object,
                world_from_object,
                box_in_camera: box_in_world.transformed(&camera_from_world_boxes),
                box_in_world,
                velocity_in_world,
            }
        })
        .collect();
    let report = ObjectBaReport {
        converged,
        iterations,
        initial_cost,
        final_cost: cost,
        inliers,
        observations: used.len(),
        inlier_rms_px: if inliers > 0 {
            (sum_sq / inliers as f64).sqrt()
        } else {
            0.0
        },
    };
    let points_in_object = points
        .iter()
        .zip(&active)
        .map(|(p, &a)| a.then_some(*p))
        .collect();
    Ok(ObjectBaResult {
        report,
        frames,
        points_in_object,
        dimensions,
        heading,
    })
}

fn validate_track(track: &ObjectTrack) -> Result<(), GeometryError> {
    if track.frames.is_empty() {
        return Err(GeometryError::Invalid {
            what: "object track",
            value: "no frames".into(),
        });
    }
    for (k, w) in track.frames.windows(2).enumerate() {
        if w[1].frame <= w[0].frame {
            return Err(GeometryError::Invalid {
                what: "object track frames (must increase)",
                value: format!("entry {}: frame {} after {}", k + 1, w[1].frame, w[0].frame),
            });
        }
    }
    for (k, f) in track.frames.iter().enumerate() {
        let b = &f.initial_box;
        let d = b.dimensions;
        if !(b.bottom_center.iter().all(|v| v.is_finite())
            && b.yaw.is_finite()
            && [d.height, d.width, d.length]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0))
        {
            return Err(GeometryError::Invalid {
                what: "object track initial box",
                value: format!("entry {k}: {b:?}"),
            });
        }
    }
    for (i, o) in track.observations.iter().enumerate() {
        if o.frame_index >= track.frames.len() || !o.pixel.x.is_finite() || !o.pixel.y.is_finite() {
            return Err(GeometryError::Invalid {
                what: "object observation",
                value: format!("observation {i}: {o:?} with {} frames", track.frames.len()),
            });
        }
    }
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn median_dimensions(track: &ObjectTrack) -> Dimensions {
    let get = |f: fn(&Dimensions) -> f64| {
        median(
            track
                .frames
                .iter()
                .map(|fr| f(&fr.initial_box.dimensions))
                .collect(),
        )
    };
    Dimensions::new(get(|d| d.height), get(|d| d.width), get(|d| d.length))
}

/// The normal equations at one linearisation point: the pose block (dense), the point blocks (3×3 each), and
/// the pose–point coupling of each observation.
struct System {
    pose_hessian: DMatrix<f64>,
    pose_gradient: DVector<f64>,
    point_hessian: Vec<Matrix3<f64>>,
    point_gradient: Vec<Vector3<f64>>,
    /// Per observation (indexed like the track's observations; zero for unused ones).
    coupling: Vec<Matrix4x3<f64>>,
}

struct Problem<'a> {
    /// Factor on the reprojection loss's scale (graduated non-convexity).
    loss_scale: f64,
    camera: &'a PinholeCamera,
    track: &'a ObjectTrack,
    config: &'a ObjectBaConfig,
    times: &'a [f64],
    priors: &'a [PoseParams],
    used: &'a [usize],
    obs_of_point: &'a [Vec<usize>],
}

fn problem<'a>(
    camera: &'a PinholeCamera,
    track: &'a ObjectTrack,
    config: &'a ObjectBaConfig,
    times: &'a [f64],
    priors: &'a [PoseParams],
    used: &'a [usize],
    obs_of_point: &'a [Vec<usize>],
) -> Problem<'a> {
    Problem {
        loss_scale: 1.0,
        camera,
        track,
        config,
        times,
        priors,
        used,
        obs_of_point,
    }
}

impl Problem<'_> {
    fn reprojection_loss(&self) -> RobustLoss {
        self.config.reprojection_loss.scaled(self.loss_scale)
    }

    /// Levenberg–Marquardt from `poses`, `points` (updated in place) for at most `max_iterations`; returns
    /// `(converged, iterations, cost)`.
    fn minimize(
        &self,
        poses: &mut Vec<PoseParams>,
        points: &mut Vec<Point3<f64>>,
        max_iterations: usize,
    ) -> (bool, usize, f64) {
        let mut cost = self.cost(poses, points);
        let mut lambda = INITIAL_LAMBDA;
        let mut iterations = 0;
        while iterations < max_iterations {
            iterations += 1;
            let system = self.linearize(poses, points);
            loop {
                let Some((dq, dx)) = self.solve(&system, lambda) else {
                    lambda *= 10.0;
                    if lambda > MAX_LAMBDA {
                        return (false, iterations, cost);
                    }
                    continue;
                };
                let new_poses: Vec<PoseParams> = poses
                    .iter()
                    .enumerate()
                    .map(|(k, q)| {
                        let mut n = q + dq.fixed_rows::<4>(4 * k);
                        n[3] = wrap_angle(n[3]);
                        n
                    })
                    .collect();
                let new_points: Vec<Point3<f64>> = points.iter().zip(&dx).map(|(p, d)| p + d).collect();
                let new_cost = self.cost(&new_poses, &new_points);
                if new_cost.is_finite() && new_cost < cost {
                    let decrease = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    *poses = new_poses;
                    *points = new_points;
                    cost = new_cost;
                    lambda = (lambda / 10.0).max(MIN_LAMBDA);
                    if decrease < self.config.relative_cost_tolerance {
                        return (true, iterations, cost);
                    }
                    break;
                }
                lambda *= 10.0;
                if lambda > MAX_LAMBDA {
                    // No step lowers the cost: a minimum to numerical precision.
                    return (true, iterations, cost);
                }
            }
        }
        (false, iterations, cost)
    }

    fn frame_pose(&self, k: usize) -> &CameraFromWorld {
        &self.track.frames[k].camera_from_world
    }

    /// `½ Σ ρ(|r|²)` over every residual block.
    fn cost(&self, poses: &[PoseParams], points: &[Point3<f64>]) -> f64 {
        let c = self.config;
        let mut total = 0.0;
        for &i in self.used {
            let o = &self.track.observations[i];
            let s = reprojection(
                self.camera,
                self.frame_pose(o.frame_index),
                &poses[o.frame_index],
                &points[o.point_index],
                &o.pixel,
                c.pixel_std,
            )
            .map_or(BEHIND_CAMERA_SQUARED_NORM, |r| r.residual.norm_squared());
            total += self.reprojection_loss().cost(s);
        }
        for (q, prior) in poses.iter().zip(self.priors) {
            let (dp, dy) = box_prior(q, prior, c.box_position_std_m, c.box_yaw_std_rad);
            total += c.box_prior_loss.cost(dp.norm_squared()) + c.box_prior_loss.cost(dy * dy);
        }
        for k in 1..poses.len().saturating_sub(1) {
            let (r, _) = self.motion(poses, k);
            total += r.norm_squared();
        }
        if let Some(std) = c.lateral_velocity_std_mps {
            for k in 0..poses.len() {
                if let Some((r, ..)) = self.lateral(poses, k, std) {
                    total += r * r;
                }
            }
        }
        0.5 * total
    }

    /// The lateral-velocity prior of frame `k` (central difference, one-sided at the ends) and the frames its
    /// difference uses; `None` for a one-frame track.
    #[allow(clippy::type_complexity)]
    fn lateral(
        &self,
        poses: &[PoseParams],
        k: usize,
        std: f64,
    ) -> Option<(f64, Vector3<f64>, f64, Vector3<f64>, usize, usize)> {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(poses.len() - 1));
        let dt = self.times[b] - self.times[a];
        if a == b || dt <= 0.0 {
            return None;
        }
        let (r, d_prev, d_yaw, d_next) = lateral_velocity(&poses[a], &poses[k], &poses[b], dt, std);
        Some((r, d_prev, d_yaw, d_next, a, b))
    }

    fn motion(&self, poses: &[PoseParams], k: usize) -> (nalgebra::Vector4<f64>, [f64; 3]) {
        let c = self.config;
        motion_prior(
            [&poses[k - 1], &poses[k], &poses[k + 1]],
            self.times[k] - self.times[k - 1],
            self.times[k + 1] - self.times[k],
            c.acceleration_std,
            c.yaw_acceleration_std,
        )
    }

    fn linearize(&self, poses: &[PoseParams], points: &[Point3<f64>]) -> System {
        let c = self.config;
        let n = poses.len();
        let mut sys = System {
            pose_hessian: DMatrix::zeros(4 * n, 4 * n),
            pose_gradient: DVector::zeros(4 * n),
            point_hessian: vec![Matrix3::zeros(); points.len()],
            point_gradient: vec![Vector3::zeros(); points.len()],
            coupling: vec![Matrix4x3::zeros(); self.track.observations.len()],
        };
        for &i in self.used {
            let o = &self.track.observations[i];
            let k = o.frame_index;
            let Some(r) = reprojection(
                self.camera,
                self.frame_pose(k),
                &poses[k],
                &points[o.point_index],
                &o.pixel,
                c.pixel_std,
            ) else {
                continue;
            };
            let w = self.reprojection_loss().weight(r.residual.norm_squared());
            let jp_t = r.d_pose.transpose() * w;
            let jx_t = r.d_point.transpose() * w;
            let mut block = sys.pose_hessian.view_mut((4 * k, 4 * k), (4, 4));
            block += jp_t * r.d_pose;
            let mut g = sys.pose_gradient.rows_mut(4 * k, 4);
            g += jp_t * r.residual;
            sys.point_hessian[o.point_index] += jx_t * r.d_point;
            sys.point_gradient[o.point_index] += jx_t * r.residual;
            sys.coupling[i] = jp_t * r.d_point;
        }
        let (sp, sy) = (c.box_position_std_m, c.box_yaw_std_rad);
        for (k, (q, prior)) in poses.iter().zip(self.priors).enumerate() {
            let (dp, dy) = box_prior(q, prior, sp, sy);
            let wp = c.box_prior_loss.weight(dp.norm_squared());
            let wy = c.box_prior_loss.weight(dy * dy);
            for a in 0..3 {
                sys.pose_hessian[(4 * k + a, 4 * k + a)] += wp / (sp * sp);
                sys.pose_gradient[4 * k + a] += wp * dp[a] / sp;
            }
            sys.pose_hessian[(4 * k + 3, 4 * k + 3)] += wy / (sy * sy);
            sys.pose_gradient[4 * k + 3] += wy * dy / sy;
        }
        let scale = [
            c.acceleration_std,
            c.acceleration_std,
            c.acceleration_std,
            c.yaw_acceleration_std,
        ];
        for k in 1..n.saturating_sub(1) {
            let (r, coeffs) = self.motion(poses, k);
            for (i, ci) in coeffs.iter().enumerate() {
                let fi = k - 1 + i;
                for a in 0..4 {
                    sys.pose_gradient[4 * fi + a] += ci / scale[a] * r[a];
                    for (l, cl) in coeffs.iter().enumerate() {
                        let fl = k - 1 + l;
                        sys.pose_hessian[(4 * fi + a, 4 * fl + a)] += ci * cl / (scale[a] * scale[a]);
                    }
                }
            }
        }
        if let Some(std) = c.lateral_velocity_std_mps {
            for k in 0..n {
                let Some((r, d_prev, d_yaw, d_next, a, b)) = self.lateral(poses, k, std) else {
                    continue;
                };
                let mut row: Vec<(usize, f64)> = Vec::with_capacity(7);
                for i in 0..3 {
                    row.push((4 * a + i, d_prev[i]));
                    row.push((4 * b + i, d_next[i]));
                }
                row.push((4 * k + 3, d_yaw));
                for &(i, ji) in &row {
                    sys.pose_gradient[i] += ji * r;
                    for &(l, jl) in &row {
                        sys.pose_hessian[(i, l)] += ji * jl;
                    }
                }
            }
        }
        sys
    }

    /// The damped step `(δq, δX)`: points eliminated by the Schur complement, the reduced pose system solved by
    /// Cholesky. `None` when a system is not positive definite at this damping.
    fn solve(&self, sys: &System, lambda: f64) -> Option<(DVector<f64>, Vec<Vector3<f64>>)> {
        let damp = |v: f64| lambda * v.max(1e-9);
        let mut reduced = sys.pose_hessian.clone();
        for i in 0..reduced.nrows() {
            reduced[(i, i)] += damp(sys.pose_hessian[(i, i)]);
        }
        let mut rhs = -&sys.pose_gradient;
        let mut point_inverse = vec![Matrix3::zeros(); sys.point_hessian.len()];
        for (j, obs) in self.obs_of_point.iter().enumerate() {
            if obs.is_empty() {
                continue;
            }
            let mut c = sys.point_hessian[j];
            for a in 0..3 {
                c[(a, a)] += damp(sys.point_hessian[j][(a, a)]);
            }
            let c_inv = c.try_inverse()?;
            point_inverse[j] = c_inv;
            let gx = sys.point_gradient[j];
            for &e in obs {
                let ke = self.track.observations[e].frame_index;
                let b_c = sys.coupling[e] * c_inv;
                let mut r = rhs.rows_mut(4 * ke, 4);
                r += b_c * gx;
                for &f in obs {
                    let kf = self.track.observations[f].frame_index;
                    let mut block = reduced.view_mut((4 * ke, 4 * kf), (4, 4));
                    block -= b_c * sys.coupling[f].transpose();
                }
            }
        }
        let dq = reduced.cholesky()?.solve(&rhs);
        let mut dx = vec![Vector3::zeros(); sys.point_hessian.len()];
        for (j, obs) in self.obs_of_point.iter().enumerate() {
            if obs.is_empty() {
                continue;
            }
            let mut b_t_dq = Vector3::zeros();
            for &e in obs {
                let ke = self.track.observations[e].frame_index;
                b_t_dq += sys.coupling[e].transpose() * dq.fixed_rows::<4>(4 * ke);
            }
            dx[j] = point_inverse[j] * (-sys.point_gradient[j] - b_t_dq);
        }
        if dq
            .iter()
            .chain(dx.iter().flat_map(|d| d.iter()))
            .any(|v| !v.is_finite())
        {
            return None;
        }
        Some((dq, dx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Intrinsics;
    use crate::object_ba::problem::{ObjectFrame, ObjectObservation};
    use nalgebra::Point2;

    /// The Schur-complement step equals the dense solve of the full damped normal equations.
    #[test]
    fn schur_step_equals_the_dense_solve() {
        let camera = PinholeCamera::new(
            Intrinsics {
                fx: 700.0,
                fy: 700.0,
                cx: 600.0,
                cy: 180.0,
            },
            1242,
            375,
        );
        let frames: Vec<ObjectFrame> = (0..4u32)
            .map(|f| ObjectFrame {
                frame: f,
                camera_from_world: CameraFromWorld::from_parts(
                    rotation_about_y(0.02 * f64::from(f)),
                    Vector3::new(0.1, 0.0, -f64::from(f)),
                ),
                initial_box: Box3d::new(Point3::new(1.0, 1.6, 15.0), Dimensions::new(1.5, 1.6, 4.0), 0.3),
            })
            .collect();
        let mut observations = Vec::new();
        for k in 0..4 {
            for j in 0..5 {
                let pixel = Point2::new(
                    560.0 + 13.0 * j as f64 + 3.0 * k as f64,
                    170.0 + 7.0 * (j % 3) as f64 - k as f64,
                );
                observations.push(ObjectObservation {
                    frame_index: k,
                    point_index: j,
                    pixel,
                });
            }
        }
        let track = ObjectTrack { frames, observations };
        let config = ObjectBaConfig::default();
        let times: Vec<f64> = (0..4).map(|f| f64::from(f) * 0.1).collect();
        let poses: Vec<PoseParams> = (0..4)
            .map(|k| {
                PoseParams::new(
                    1.0 + 0.1 * k as f64,
                    1.6,
                    15.0 + 0.8 * k as f64,
                    0.3 + 0.01 * k as f64,
                )
            })
            .collect();
        let priors: Vec<PoseParams> = poses
            .iter()
            .map(|q| q + PoseParams::new(0.3, -0.1, 0.5, 0.1))
            .collect();
        let points: Vec<Point3<f64>> = (0..5)
            .map(|j| Point3::new(-1.5 + 0.7 * j as f64, -0.3 * (j % 3) as f64, 0.8))
            .collect();
        let used: Vec<usize> = (0..20).collect();
        let obs_of_point: Vec<Vec<usize>> = (0..5).map(|j| (0..4).map(|k| 5 * k + j).collect()).collect();
        let problem = problem(&camera, &track, &config, &times, &priors, &used, &obs_of_point);
        let sys = problem.linearize(&poses, &points);
        let lambda = 1e-3;
        let (dq, dx) = problem.solve(&sys, lambda).unwrap();

        let (np, nx) = (16, 15);
        let mut h = DMatrix::zeros(np + nx, np + nx);
        let mut g = DVector::zeros(np + nx);
        h.view_mut((0, 0), (np, np)).copy_from(&sys.pose_hessian);
        g.rows_mut(0, np).copy_from(&sys.pose_gradient);
        for j in 0..5 {
            h.view_mut((np + 3 * j, np + 3 * j), (3, 3))
                .copy_from(&sys.point_hessian[j]);
            g.rows_mut(np + 3 * j, 3).copy_from(&sys.point_gradient[j]);
        }
        for (i, o) in track.observations.iter().enumerate() {
            let (r, c) = (4 * o.frame_index, np + 3 * o.point_index);
            let mut block = h.view_mut((r, c), (4, 3));
            block += sys.coupling[i];
            let mut block_t = h.view_mut((c, r), (3, 4));
            block_t += sys.coupling[i].transpose();
        }
        let diag = h.diagonal();
        for i in 0..np + nx {
            h[(i, i)] += lambda * diag[i].max(1e-9);
        }
        let dense = h.cholesky().unwrap().solve(&(-g));
        let err_q = (dense.rows(0, np) - &dq).abs().max();
        let err_x = (0..5)
            .map(|j| (dense.fixed_rows::<3>(np + 3 * j) - dx[j]).abs().max())
            .fold(0.0, f64::max);
        assert!(
            err_q < 1e-8 && err_x < 1e-8,
            "Schur vs dense: pose step error {err_q:.3e}, point step error {err_x:.3e}"
        );
    }
}
