//! The initial pair of the estimate mode: the first two frames with enough track displacement whose essential
//! matrix has enough inliers; the first is the origin, the second is one unit away (the scale comes later).

use kornia_3d::pose::{decompose_essential, ransac_essential_5pt};
use kornia_algebra::Vec2F64;
use nalgebra::{Point2, Rotation3, Vector3};

use crate::CameraFromWorld;
use crate::triangulation::{PosedPixel, TriangulationConfig, triangulate};

use super::solver::{Solver, kornia_k, to_nalgebra};

impl Solver<'_> {
    /// Picks the first pair of frames with enough flow, estimates its relative pose, triangulates.
    pub(super) fn initialise(&mut self) -> Option<(usize, usize)> {
        let n = self.poses.len();
        for a in 0..n.saturating_sub(1) {
            for b in a + 1..n.min(a + self.config.init_max_gap_frames + 1) {
                let common: Vec<usize> = (0..self.tracks.len())
                    .filter(|&t| {
                        let track = &self.tracks[t];
                        !track.in_box && track.track.first_frame <= a && track.track.last_frame() >= b
                    })
                    .collect();
                if common.len() < self.config.init_min_inliers {
                    break;
                }
                let mut flow: Vec<f64> = common
                    .iter()
                    .filter_map(|&t| {
                        let track = &self.tracks[t].track;
                        Some((track.pixel(b)? - track.pixel(a)?).norm())
                    })
                    .collect();
                flow.sort_by(f64::total_cmp);
                if flow[flow.len() / 2] < self.config.init_min_flow_px {
                    continue;
                }
                if self.try_initial_pair(a, b, &common) {
                    return Some((a, b));
                }
            }
        }
        None
    }

    /// Tries `a` and `b` as the initial pair with the tracks `common` to both: the essential matrix's
    /// decomposition with most points in front of both cameras, then the triangulation of `common`; undone when
    /// too few points triangulate.
    fn try_initial_pair(&mut self, a: usize, b: usize, common: &[usize]) -> bool {
        let pa: Vec<Point2<f64>> = common
            .iter()
            .filter_map(|&t| self.tracks[t].track.pixel(a))
            .collect();
        let pb: Vec<Point2<f64>> = common
            .iter()
            .filter_map(|&t| self.tracks[t].track.pixel(b))
            .collect();
        let x1: Vec<Vec2F64> = pa.iter().map(|p| Vec2F64::new(p.x, p.y)).collect();
        let x2: Vec<Vec2F64> = pb.iter().map(|p| Vec2F64::new(p.x, p.y)).collect();
        let k = kornia_k(&self.k);
        let params = kornia_3d::pose::RansacParams {
            max_iterations: self.config.init_ransac_iterations,
            threshold: self.config.essential_threshold_px,
            min_inliers: self.config.init_min_inliers,
            random_seed: Some(0),
            refit: false,
        };
        let Ok(fit) = ransac_essential_5pt(&x1, &x2, &k, &k, &params) else {
            return false;
        };
        let Some(candidates) = decompose_essential(&fit.model) else {
            return false;
        };
        let inlier_idx: Vec<usize> = (0..common.len()).filter(|&i| fit.inliers[i]).collect();
        let mut best: Option<(usize, CameraFromWorld)> = None;
        for (r, t) in candidates {
            let rot = Rotation3::from_matrix_unchecked(to_nalgebra(&r));
            let tv = Vector3::new(t.x, t.y, t.z);
            if tv.norm() < 1e-12 {
                continue;
            }
            let pose_b = CameraFromWorld::from_parts(rot, tv.normalize());
            let cfg = TriangulationConfig {
                min_parallax_deg: 0.0,
                max_reprojection_px: 1e9,
                ..self.config.triangulation
            };
            let positive = inlier_idx
                .iter()
                .filter(|&&i| {
                    let views = [
                        PosedPixel {
                            camera_from_world: CameraFromWorld::identity(),
                            pixel: pa[i],
                        },
                        PosedPixel {
                            camera_from_world: pose_b,
                            pixel: pb[i],
                        },
                    ];
                    triangulate(&self.k, &views, &cfg).is_ok_and(|p| {
                        p.position_in_world.z > 0.0 && pose_b.transform_point(&p.position_in_world).z > 0.0
                    })
                })
                .count();
            if best.is_none_or(|(c, _)| positive > c) {
                best = Some((positive, pose_b));
            }
        }
        let Some((_, pose_b)) = best else { return false };
        self.poses[a] = Some(CameraFromWorld::identity());
        self.poses[b] = Some(pose_b);
        let mut made = 0;
        for &t in common {
            if self.try_triangulate(t, &self.config.triangulation.clone()) {
                made += 1;
            }
        }
        if made < self.config.init_min_inliers / 2 {
            // Undo.
            self.poses[a] = None;
            self.poses[b] = None;
            for p in self.points.drain(..) {
                self.tracks[p.track].point = None;
            }
            return false;
        }
        self.registered_order = vec![a, b];
        self.fixed_frames = vec![a, b];
        true
    }
}
