//! Bundle adjustment of the segment: windowed over the newest registered frames while registering, global over
//! all of them at the end; and the removal of the observations it leaves as outliers.

use std::time::Instant;

use nalgebra::Point3;

use crate::CameraFromWorld;
use crate::ba::{BaConfig, BaObservation, bundle_adjust};
use crate::reconstruction::PointStatus;
use crate::sfm::config::PoseMode;
use crate::triangulation::{PosedPixel, reprojection_errors};

use super::solver::Solver;

impl Solver<'_> {
    /// BA problem over the given free frames; every registered frame that sees one of their points joins fixed.
    fn run_ba(&mut self, free: &[usize], config: &BaConfig) -> usize {
        let n = self.poses.len();
        let mut is_free = vec![false; n];
        for &f in free {
            is_free[f] = true;
        }
        for &f in &self.fixed_frames {
            is_free[f] = false;
        }
        let mut local_of_frame = vec![usize::MAX; n];
        let mut frames: Vec<usize> = Vec::new();
        let mut point_ids: Vec<usize> = Vec::new();
        let mut observations = Vec::new();
        for (j, p) in self.points.iter().enumerate() {
            if p.status == PointStatus::Dynamic || !self.in_pose(p.track) {
                continue;
            }
            let track = &self.tracks[p.track].track;
            let touches_free = track.frames().any(|f| is_free[f] && self.moving(f));
            if !touches_free {
                continue;
            }
            let local_point = point_ids.len();
            point_ids.push(j);
            for (i, px) in track.pixels.iter().enumerate() {
                let f = track.first_frame + i;
                // Stationary frames repeat their anchor's view: they would only weigh it many times over.
                if p.rejected[i] || !self.moving(f) {
                    continue;
                }
                if local_of_frame[f] == usize::MAX {
                    local_of_frame[f] = frames.len();
                    frames.push(f);
                }
                observations.push(BaObservation {
                    pose: local_of_frame[f],
                    point: local_point,
                    pixel: *px,
                });
            }
        }
        if frames.is_empty() {
            return 0;
        }
        // Time order keeps the reduced camera system banded (see `crate::ba::bundle`).
        let mut sorted = frames.clone();
        sorted.sort_unstable();
        for (l, &f) in sorted.iter().enumerate() {
            local_of_frame[f] = l;
        }
        for o in &mut observations {
            o.pose = local_of_frame[frames[o.pose]];
        }
        let frames = sorted;
        let mut poses: Vec<CameraFromWorld> = frames.iter().filter_map(|&f| self.poses[f]).collect();
        let fixed: Vec<bool> = frames.iter().map(|&f| !is_free[f]).collect();
        let mut points: Vec<Point3<f64>> = point_ids.iter().map(|&j| self.points[j].position).collect();
        match bundle_adjust(&self.k, &mut poses, &fixed, &mut points, &observations, config) {
            Ok(report) => {
                for (&f, p) in frames.iter().zip(&poses) {
                    self.poses[f] = Some(*p);
                }
                for (&j, p) in point_ids.iter().zip(&points) {
                    self.points[j].position = *p;
                }
                self.sync_stationary();
                report.iterations
            }
            Err(e) => {
                tracing::warn!("bundle adjustment skipped: {e}");
                0
            }
        }
    }

    /// Adjusts the [`crate::sfm::SfmConfig::window_size`] newest registered frames (with the points they see),
    /// then drops the observations it leaves worst.
    pub(super) fn window_ba(&mut self) {
        let clock = Instant::now();
        let w = self.config.window_size.max(2);
        let start = self.registered_order.len().saturating_sub(w);
        let free: Vec<usize> = self.registered_order[start..].to_vec();
        let config = BaConfig {
            max_iterations: self.config.window_ba_iterations,
            ..self.config.ba
        };
        self.run_ba(&free, &config);
        self.window_ba_runs += 1;
        self.remove_outliers(self.config.outlier_px * self.config.window_outlier_factor);
        self.window_ba_s += clock.elapsed().as_secs_f64();
    }

    /// Adjusts every registered frame; returns the iterations.
    pub(super) fn global_ba(&mut self) -> usize {
        let free: Vec<usize> = self.registered_order.clone();
        // In the estimate mode only the first frame of the initial pair anchors the gauge now.
        if self.config.pose_mode == PoseMode::Estimate {
            self.fixed_frames.truncate(1);
        }
        let config = self.config.ba;
        self.run_ba(&free, &config)
    }

    /// Rejects observations reprojecting worse than `threshold_px`; drops points left with fewer than two.
    pub(super) fn remove_outliers(&mut self, threshold_px: f64) {
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            let track = &self.tracks[t].track;
            let first = track.first_frame;
            let position = self.points[j].position;
            for i in 0..track.pixels.len() {
                if self.points[j].rejected[i] {
                    continue;
                }
                if let Some(pose) = self.poses[first + i] {
                    let e = reprojection_errors(
                        &self.k,
                        &[PosedPixel {
                            camera_from_world: pose,
                            pixel: track.pixels[i],
                        }],
                        &position,
                    )[0];
                    if e > threshold_px {
                        self.points[j].rejected[i] = true;
                    }
                }
            }
        }
        self.drop_points(|solver, p| {
            let valid = solver.tracks[p.track]
                .track
                .frames()
                .enumerate()
                .filter(|(i, f)| !p.rejected[*i] && solver.poses[*f].is_some())
                .count();
            valid < 2 && p.status != PointStatus::Dynamic
        });
    }

    /// The second half of the static test of box tracks: after the first global adjustment, the points of
    /// admitted box tracks that reproject worse than [`crate::sfm::SfmConfig::dynamic_rmse_px`] (RMSE over all
    /// their sightings in frames in motion) are dropped, and their tracks are never admitted again; the next
    /// adjustment re-estimates the poses without them. Returns how many were dropped.
    pub(super) fn demote_inconsistent_box_points(&mut self) -> usize {
        let threshold = self.config.dynamic_rmse_px;
        let bad: Vec<usize> = self
            .points
            .iter()
            .filter(|p| self.tracks[p.track].admitted)
            .filter(|p| {
                let views = self.moving_views(p.track);
                let errors = reprojection_errors(&self.k, &views, &p.position);
                let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
                !rmse.is_finite() || rmse > threshold
            })
            .map(|p| p.track)
            .collect();
        for &t in &bad {
            self.tracks[t].admitted = false;
            self.tracks[t].demoted = true;
        }
        self.drop_points(|solver, p| solver.tracks[p.track].demoted);
        bad.len()
    }
}
