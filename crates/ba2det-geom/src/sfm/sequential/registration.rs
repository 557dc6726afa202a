//! Registration of a frame of the estimate mode: a frame where the ego car stands still keeps the pose of the
//! last frame in motion; any other has its pose predicted from its registered neighbours, refined on the 2D–3D
//! matches of the points it sees (PnP RANSAC when the prediction fails); then its new tracks are triangulated
//! and its box tracks that pass the static test admitted.

use std::time::Instant;

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::ba::{Correspondence, refine_pose};
use crate::pose::Camera;
use crate::sfm::config::BoxTrackPolicy;
use crate::sfm::report::LostTrack;
use crate::{CameraFromWorld, Intrinsics};

use super::solver::Solver;

impl Solver<'_> {
    /// The pose of frame `f` before refinement: interpolated between registered neighbours on both sides,
    /// else extrapolated at constant velocity from the nearest two on one side.
    fn predict(&self, f: usize) -> Option<CameraFromWorld> {
        let get = |i: Option<usize>| i.and_then(|i| self.poses.get(i).copied().flatten());
        // Between two registered frames (inside the initial pair): interpolate.
        let prev = (0..f).rev().find(|&i| self.poses[i].is_some());
        let next = (f + 1..self.poses.len()).find(|&i| self.poses[i].is_some());
        if let (Some(p), Some(q)) = (prev, next) {
            let (tp, tq) = (self.poses[p]?, self.poses[q]?);
            let s = (f - p) as f64 / (q - p) as f64;
            return Some(tp.interpolate(&tq, s));
        }
        let (n1, n2) = if prev.is_some() {
            (prev, prev.and_then(|p| p.checked_sub(1)))
        } else {
            (next, next.map(|q| q + 1))
        };
        let t1 = get(n1)?;
        match get(n2) {
            // Constant velocity: camera_f ≈ (camera_n1 from camera_n2) · camera_n1.
            Some(t2) => {
                let delta: crate::Pose<Camera, Camera> = t1 * t2.inverse();
                Some(delta * t1)
            }
            None => Some(t1),
        }
    }

    /// The 2D–3D matches of frame `f`, and for each the point's index and the pixel's index in its track.
    fn correspondences(&self, f: usize) -> (Vec<Correspondence>, Vec<(usize, usize)>) {
        let mut corr = Vec::new();
        let mut which = Vec::new();
        for (j, p) in self.points.iter().enumerate() {
            let track = &self.tracks[p.track].track;
            if let Some(px) = track.pixel(f) {
                corr.push(Correspondence {
                    point_in_world: p.position,
                    pixel: px,
                });
                which.push((j, f - track.first_frame));
            }
        }
        (corr, which)
    }

    /// The frame in motion that a stationary frame `f` would keep the pose of: the registered neighbour `from`
    /// (the frame registered just before on the side registration comes from), or the frame that one keeps.
    /// `Some` when the median displacement of the tracks in pose estimation seen in both frames stays below
    /// [`crate::sfm::SfmConfig::stationary_max_flow_px`].
    fn stationary_anchor(&self, f: usize, from: usize) -> Option<usize> {
        let cfg = self.config;
        if cfg.stationary_max_flow_px <= 0.0 || self.poses[from].is_none() {
            return None;
        }
        let anchor = self.stationary_at[from].unwrap_or(from);
        let mut flow: Vec<f64> = (0..self.tracks.len())
            .filter(|&t| self.in_pose(t))
            .filter_map(|t| {
                let track = &self.tracks[t].track;
                Some((track.pixel(f)? - track.pixel(anchor)?).norm())
            })
            .collect();
        if flow.len() < cfg.stationary_min_tracks {
            return None;
        }
        let mid = flow.len() / 2;
        let (_, median, _) = flow.select_nth_unstable_by(mid, f64::total_cmp);
        (*median < cfg.stationary_max_flow_px).then_some(anchor)
    }

    /// Registers frame `f` (and triangulates the tracks it newly sees), or says why it is lost. `from` is the
    /// registered frame next to it on the side registration comes from; when the ego car stood still since
    /// then, `f` keeps that pose and triangulates nothing (`Ok(true)`).
    pub(super) fn register(&mut self, f: usize, from: Option<usize>) -> Result<bool, LostTrack> {
        if let Some(anchor) = from.and_then(|from| self.stationary_anchor(f, from)) {
            self.poses[f] = self.poses[anchor];
            self.stationary_at[f] = Some(anchor);
            return Ok(true);
        }
        let (corr, which) = self.correspondences(f);
        let cfg = self.config;
        let lost = |inliers| LostTrack {
            frame: f,
            inliers,
            candidates: corr.len(),
        };
        let Some(prediction) = self.predict(f) else {
            return Err(lost(0));
        };
        let refine = |initial| {
            refine_pose(
                &self.k,
                initial,
                &corr,
                cfg.registration_huber_px,
                cfg.registration_inlier_px,
                cfg.registration_iterations,
            )
        };
        let mut refined = refine(prediction);
        // The prediction failed (a jerk, a turn): fall back to PnP RANSAC from scratch.
        if refined.inlier_count < cfg.min_registration_inliers.max(corr.len() / 3)
            && let Some(pnp) = pnp_ransac(
                &self.k,
                &corr,
                cfg.registration_inlier_px,
                cfg.pnp_ransac_iterations,
            )
        {
            let second = refine(pnp);
            if second.inlier_count > refined.inlier_count {
                refined = second;
            }
        }
        // The arguments are evaluated only when the line is logged.
        tracing::debug!(
            "frame {f}: {} of {} matches inliers ({} of admitted box tracks)",
            refined.inlier_count,
            corr.len(),
            which
                .iter()
                .filter(|(j, _)| self.tracks[self.points[*j].track].in_box)
                .count()
        );
        if refined.inlier_count < cfg.min_registration_inliers {
            return Err(lost(refined.inlier_count));
        }
        self.poses[f] = Some(refined.camera_from_world);
        self.registered_order.push(f);
        for ((j, i), ok) in which.iter().zip(&refined.inliers) {
            if !ok {
                self.points[*j].rejected[*i] = true;
            }
        }
        // New points from tracks seen here.
        let tri_start = Instant::now();
        let tri = cfg.triangulation;
        let mut box_candidates = Vec::new();
        for t in 0..self.tracks.len() {
            let track = &self.tracks[t];
            if track.point.is_some() || track.track.pixel(f).is_none() {
                continue;
            }
            if !track.in_box {
                self.try_triangulate(t, &tri);
            } else if !track.demoted {
                box_candidates.push(t);
            }
        }
        if cfg.box_tracks == BoxTrackPolicy::Verified {
            self.admit_box_tracks(f, box_candidates);
        }
        self.triangulation_s += tri_start.elapsed().as_secs_f64();
        Ok(false)
    }

    /// Tries the box tracks `candidates` seen in frame `f` for the static test, while the points of admitted box
    /// tracks seen in `f` stay within [`crate::sfm::SfmConfig::box_track_max_ratio`] × those of tracks outside
    /// boxes: box points never outvote the trusted ones. Candidates are tried in a fixed pseudo-random order, so
    /// that the budget spreads over the boxes instead of filling the first one.
    fn admit_box_tracks(&mut self, f: usize, mut candidates: Vec<usize>) {
        let (mut outside, mut admitted) = (0usize, 0usize);
        for p in &self.points {
            let track = &self.tracks[p.track];
            if track.track.pixel(f).is_some() {
                if !track.in_box {
                    outside += 1;
                } else if track.admitted {
                    admitted += 1;
                }
            }
        }
        let budget = (self.config.box_track_max_ratio * outside as f64) as usize;
        if admitted >= budget {
            return;
        }
        candidates.sort_by_key(|&t| (t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        for t in candidates {
            if admitted >= budget {
                break;
            }
            if self.try_admit_box_track(t) {
                admitted += 1;
            }
        }
    }
}

/// PnP with RANSAC (kornia-3d, AP3P kernel + EPnP refit) on world points centred at their mean, so that its
/// `f32` arithmetic keeps sub-millimetre resolution.
fn pnp_ransac(
    k: &Intrinsics,
    corr: &[Correspondence],
    threshold_px: f64,
    iterations: usize,
) -> Option<CameraFromWorld> {
    use kornia_3d::pnp::{PnPMethod, RansacParams, solve_pnp_ransac};
    use kornia_algebra::{Mat3AF32, Vec2F32, Vec3AF32};
    if corr.len() < 6 {
        return None;
    }
    let centre = corr
        .iter()
        .fold(Vector3::zeros(), |a, c| a + c.point_in_world.coords)
        / corr.len() as f64;
    let world: Vec<Vec3AF32> = corr
        .iter()
        .map(|c| {
            let d = c.point_in_world.coords - centre;
            Vec3AF32::new(d.x as f32, d.y as f32, d.z as f32)
        })
        .collect();
    let image: Vec<Vec2F32> = corr
        .iter()
        .map(|c| Vec2F32::new(c.pixel.x as f32, c.pixel.y as f32))
        .collect();
    let km = Mat3AF32::from_cols_array(&[
        k.fx as f32,
        0.0,
        0.0,
        0.0,
        k.fy as f32,
        0.0,
        k.cx as f32,
        k.cy as f32,
        1.0,
    ]);
    let params = RansacParams {
        max_iterations: iterations,
        reproj_threshold_px: threshold_px as f32,
        random_seed: Some(0),
        ..RansacParams::default()
    };
    let result = solve_pnp_ransac(&world, &image, &km, None, PnPMethod::AP3PDefault, &params).ok()?;
    let r = result.pose.rotation.to_cols_array();
    let rot = Matrix3::from_column_slice(&r.map(f64::from));
    let rot = Rotation3::from_matrix_eps(&rot, 1e-9, 50, Rotation3::identity());
    let t = result.pose.translation;
    let t = Vector3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z));
    // p_cam = R (X − c) + t = R X + (t − R c).
    Some(CameraFromWorld::from_parts(rot, t - rot * centre))
}
