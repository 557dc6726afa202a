//! The segment's reconstruction and statistics: poses converted to the reference camera, each point with its
//! kept observations and reprojection RMSE, and the counts of [`crate::sfm::SfmStats`].

use crate::reconstruction::{PointObservation, PointStatus, ReconstructedFrame, ScenePoint};
use crate::sfm::report::SfmStats;
use crate::triangulation::{PosedPixel, reprojection_errors};
use crate::{PinholeCamera, Plane, Reconstruction, ScaleSource};

use super::solver::{Solver, physical_from_reference};

impl Solver<'_> {
    /// The reconstruction of the segment (frames numbered from 0); fills the counts of `stats`.
    pub(super) fn output(
        self,
        camera: &PinholeCamera,
        ground_plane: Option<Plane>,
        scale_source: ScaleSource,
        stats: &mut SfmStats,
    ) -> Reconstruction {
        let ref_from_phys = physical_from_reference(camera).inverse();
        let frames = self
            .poses
            .iter()
            .enumerate()
            .map(|(index, p)| ReconstructedFrame {
                index,
                camera_from_world: p.map(|p| ref_from_phys * p),
            })
            .collect();
        let mut sq_sum = 0.0;
        let mut sq_n = 0usize;
        let mut points = Vec::with_capacity(self.points.len());
        for p in &self.points {
            let track = &self.tracks[p.track].track;
            let boxes = &self.tracks[p.track].boxes;
            let mut observations = Vec::new();
            let mut errors = Vec::new();
            for (i, px) in track.pixels.iter().enumerate() {
                let f = track.first_frame + i;
                let Some(pose) = self.poses[f] else { continue };
                if p.rejected[i] && p.status != PointStatus::Dynamic {
                    continue;
                }
                observations.push(PointObservation {
                    frame: f,
                    pixel: *px,
                    box_index: boxes[i],
                });
                errors.push(
                    reprojection_errors(
                        &self.k,
                        &[PosedPixel {
                            camera_from_world: pose,
                            pixel: *px,
                        }],
                        &p.position,
                    )[0],
                );
            }
            if observations.is_empty() {
                continue;
            }
            let sq: f64 = errors.iter().map(|e| e * e).sum();
            if p.status != PointStatus::Dynamic {
                sq_sum += sq;
                sq_n += errors.len();
            }
            match p.status {
                PointStatus::Static => stats.static_points += 1,
                PointStatus::Ground => stats.ground_points += 1,
                PointStatus::Dynamic => stats.dynamic_points += 1,
            }
            stats.observations += observations.len();
            points.push(ScenePoint {
                position_in_world: p.position,
                observations,
                status: p.status,
                // A dynamic point keeps its rejected observations, whose error can be infinite (behind the
                // camera); JSON has no infinity (serde_json writes null and cannot read it back).
                reprojection_rmse: Some((sq / errors.len() as f64).sqrt())
                    .filter(|e| e.is_finite())
                    .unwrap_or(f64::MAX),
                intensity: track.intensity,
            });
        }
        stats.points = points.len();
        stats.registered = self.poses.iter().filter(|p| p.is_some()).count();
        stats.reprojection_rmse_px = if sq_n > 0 {
            (sq_sum / sq_n as f64).sqrt()
        } else {
            0.0
        };
        stats.window_ba_runs = self.window_ba_runs;
        stats.box_tracks = self.box_stats;
        Reconstruction {
            camera: *camera,
            frames,
            points,
            ground_plane,
            scale_source,
        }
    }
}
