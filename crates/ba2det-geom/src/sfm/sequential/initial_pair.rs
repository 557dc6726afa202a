//! The initial pair of the estimate mode: the first two frames whose tracks outside boxes, after removing the
//! rotation between them, still move enough (median rotation-compensated parallax), with enough inliers of
//! their essential matrix; the first is the origin, the second is one unit away (the scale comes later).

use kornia_3d::pose::{decompose_essential, ransac_essential_5pt};
use kornia_algebra::Vec2F64;
use nalgebra::{Point2, Rotation3, Vector3};

use crate::triangulation::{PosedPixel, TriangulationConfig, triangulate};
use crate::{CameraFromWorld, Intrinsics};

use super::solver::{Solver, kornia_k, to_nalgebra};

/// The relative pose of a candidate pair and how much parallax it has.
struct PairModel {
    /// Camera `b` from camera `a`, unit translation.
    pose_b: CameraFromWorld,
    /// Median over the essential matrix's inliers of the rotation-compensated parallax, pixels.
    parallax_px: f64,
    /// Inliers of its essential matrix.
    inliers: usize,
}

/// `|x_b − H x_a|` with `H = K R K⁻¹` the homography of the rotation `b_from_a` alone: what is left of a track's
/// displacement once the camera's rotation is taken out (zero for a point at infinity).
fn rotation_compensated_parallax(
    k: &Intrinsics,
    b_from_a: &Rotation3<f64>,
    pa: &Point2<f64>,
    pb: &Point2<f64>,
) -> f64 {
    let ray = b_from_a * Vector3::new((pa.x - k.cx) / k.fx, (pa.y - k.cy) / k.fy, 1.0);
    if ray.z <= 1e-9 {
        return f64::INFINITY;
    }
    let rotated = Point2::new(k.fx * ray.x / ray.z + k.cx, k.fy * ray.y / ray.z + k.cy);
    (pb - rotated).norm()
}

impl Solver<'_> {
    /// Picks the first pair of frames with enough rotation-compensated parallax, estimates its relative pose,
    /// triangulates: within [`crate::sfm::SfmConfig::init_max_gap_frames`], else within
    /// [`crate::sfm::SfmConfig::init_slow_gap_frames`].
    ///
    /// Where neither search finds a pair, the pairs within the larger gap are searched once more with
    /// [`crate::sfm::SfmConfig::init_fallback_parallax_px`] for the parallax (dense traffic: the near structure
    /// is boxed, the tracks left outside boxes are on the far background).
    pub(super) fn initialise(&mut self) -> Option<(usize, usize)> {
        let (gap, slow_gap) = (self.config.init_max_gap_frames, self.config.init_slow_gap_frames);
        let parallax = self.config.init_min_parallax_px;
        let fallback = self.config.init_fallback_parallax_px;
        self.initialise_within(1, gap, parallax)
            .or_else(|| {
                if slow_gap > gap {
                    tracing::debug!("no initial pair within {gap} frames; searching within {slow_gap}");
                    // The pairs up to `gap` apart failed already (deterministically: seeded RANSAC, failed
                    // initialisations undone).
                    self.initialise_within(gap + 1, slow_gap, parallax)
                } else {
                    None
                }
            })
            .or_else(|| {
                (fallback > 0.0 && fallback < parallax).then(|| {
                    tracing::debug!(
                        "no initial pair with {parallax:.1} px of parallax; searching with {fallback:.1} px"
                    );
                    self.initialise_within(1, gap.max(slow_gap), fallback)
                })?
            })
    }

    /// [`Self::initialise`] over the pairs `min_gap..=max_gap` frames apart, with at least `min_parallax_px` of
    /// median rotation-compensated parallax.
    fn initialise_within(
        &mut self,
        min_gap: usize,
        max_gap: usize,
        min_parallax_px: f64,
    ) -> Option<(usize, usize)> {
        let n = self.poses.len();
        for a in 0..n.saturating_sub(1) {
            for b in a + min_gap..n.min(a + max_gap + 1) {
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
                let Some(model) = self.pair_model(a, b, &common) else {
                    continue;
                };
                tracing::debug!(
                    "initial pair candidate {a}–{b}: median flow {:.1} px, rotation-compensated parallax {:.1} px, rotation {:.2}°, {} of {} inliers",
                    flow[flow.len() / 2],
                    model.parallax_px,
                    model.pose_b.rotation().angle().to_degrees(),
                    model.inliers,
                    common.len()
                );
                if model.parallax_px < min_parallax_px
                    || model.parallax_px > self.config.init_max_parallax_ratio * flow[flow.len() / 2]
                {
                    continue;
                }
                if self.try_initial_pair(a, b, &common, model.pose_b) {
                    return Some((a, b));
                }
            }
        }
        None
    }

    /// The relative pose of `a` and `b` from the tracks `common` to both: the essential matrix's decomposition
    /// with most points in front of both cameras, and the median rotation-compensated parallax of its inliers.
    fn pair_model(&self, a: usize, b: usize, common: &[usize]) -> Option<PairModel> {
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
        let fit = ransac_essential_5pt(&x1, &x2, &k, &k, &params).ok()?;
        let candidates = decompose_essential(&fit.model)?;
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
        let (_, pose_b) = best?;
        let rotation = pose_b.rotation();
        let mut parallax: Vec<f64> = inlier_idx
            .iter()
            .map(|&i| rotation_compensated_parallax(&self.k, &rotation, &pa[i], &pb[i]))
            .collect();
        if parallax.is_empty() {
            return None;
        }
        let mid = parallax.len() / 2;
        let (_, median, _) = parallax.select_nth_unstable_by(mid, f64::total_cmp);
        Some(PairModel {
            pose_b,
            parallax_px: *median,
            inliers: inlier_idx.len(),
        })
    }

    /// Makes `a` (the origin) and `b` (at `pose_b`) the initial pair and triangulates the tracks `common` to
    /// both; undone when too few points triangulate.
    fn try_initial_pair(&mut self, a: usize, b: usize, common: &[usize], pose_b: CameraFromWorld) -> bool {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::rotation_about_y;

    const K: Intrinsics = Intrinsics {
        fx: 700.0,
        fy: 700.0,
        cx: 600.0,
        cy: 180.0,
    };

    fn project(pose: &CameraFromWorld, p: &nalgebra::Point3<f64>) -> Point2<f64> {
        let c = pose.transform_point(p);
        Point2::new(K.fx * c.x / c.z + K.cx, K.fy * c.y / c.z + K.cy)
    }

    #[test]
    fn a_turn_on_the_spot_has_flow_but_no_rotation_compensated_parallax() {
        let turn = CameraFromWorld::from_parts(rotation_about_y(0.05), Vector3::zeros());
        for p in [
            nalgebra::Point3::new(-4.0, 1.0, 9.0),
            nalgebra::Point3::new(3.0, -2.0, 25.0),
            nalgebra::Point3::new(0.5, 1.5, 6.0),
        ] {
            let (pa, pb) = (project(&CameraFromWorld::identity(), &p), project(&turn, &p));
            assert!((pb - pa).norm() > 20.0, "flow {}", (pb - pa).norm());
            let parallax = rotation_compensated_parallax(&K, &turn.rotation(), &pa, &pb);
            assert!(parallax < 1e-9, "parallax {parallax} px");
        }
    }

    #[test]
    fn a_forward_step_keeps_its_parallax_when_the_camera_also_turns() {
        let p = nalgebra::Point3::new(-4.0, 1.0, 9.0);
        let step = CameraFromWorld::from_parts(Rotation3::identity(), Vector3::new(0.0, 0.0, -1.0));
        let turning = CameraFromWorld::from_parts(rotation_about_y(0.05), Vector3::new(0.0, 0.0, -1.0));
        let pa = project(&CameraFromWorld::identity(), &p);
        let straight = (project(&step, &p) - pa).norm();
        let flow = (project(&turning, &p) - pa).norm();
        let compensated = rotation_compensated_parallax(&K, &turning.rotation(), &pa, &project(&turning, &p));
        assert!(
            (compensated - straight).abs() < 0.2 * straight
                && (compensated - straight).abs() < 0.5 * (flow - straight).abs(),
            "parallax {compensated} px turning, {straight} px straight, flow {flow} px turning"
        );
    }
}
