//! The road plane and the metric scale: a plane fitted in the camera frame to road points of every frame
//! ([`crate::sfm::GroundFitConfig`]) gives the camera's height, which sets the scale in the estimate mode; then
//! the road plane in the world frame marks the ground points.

use nalgebra::{Point2, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::ground::{PlaneRansacConfig, fit_plane_ransac, refine_plane_with_roll_prior};
use crate::reconstruction::PointStatus;
use crate::sfm::config::{GroundFitConfig, PoseMode};
use crate::sfm::report::SfmStats;
use crate::{CameraFromWorld, PinholeCamera, Plane, ScaleSource};

use super::solver::Solver;

impl Solver<'_> {
    /// The road plane in the camera frame, fitted to the road candidates of every frame (two passes, see
    /// [`GroundFitConfig`]): the plane (its offset is the camera's height over it, in the reconstruction's unit),
    /// the indices of the points on it, and the number of frames that gave candidates.
    fn road_in_camera(&self, camera: &PinholeCamera) -> (Option<Plane>, Vec<usize>, usize) {
        let g: &GroundFitConfig = &self.config.ground_fit;
        let k = &self.k;
        let (w, h) = (f64::from(camera.width), f64::from(camera.height));
        let in_road_roi = |p: &Point2<f64>| {
            p.y > k.cy + g.roi_below_centre_frac * h && (p.x - k.cx).abs() < g.roi_half_width_frac * w
        };
        // Road candidates of every frame, each expressed in the camera that sees it: a car-mounted camera keeps
        // its height and pitch over the road, so all frames vote for one plane in the camera frame.
        let mut ids = Vec::new();
        let mut pts = Vec::new();
        let mut frames_used = std::collections::BTreeSet::new();
        for f in 0..self.poses.len() {
            // A stationary frame would repeat its anchor's vote.
            let (Some(pose), true) = (self.poses[f], self.moving(f)) else {
                continue;
            };
            for (j, p) in self.points.iter().enumerate() {
                // Tracks outside boxes only: admitting box tracks that leave their box in some frames as road
                // candidates made the scale worse on the urban scenes and the boxed KITTI frames (measured).
                if p.status != PointStatus::Static || self.tracks[p.track].in_box {
                    continue;
                }
                let Some(px) = self.tracks[p.track].track.pixel(f) else {
                    continue;
                };
                if in_road_roi(&px) {
                    ids.push(j);
                    pts.push(pose.transform_point(&p.position));
                    frames_used.insert(f);
                }
            }
        }
        let mut road_plane = None;
        let mut road_points: Vec<usize> = Vec::new();
        if pts.len() >= g.min_candidates {
            let mut depths: Vec<f64> = pts.iter().map(|p| p.z).collect();
            depths.sort_by(f64::total_cmp);
            let median_depth = depths[depths.len() / 2];
            let cfg = PlaneRansacConfig {
                inlier_distance: g.inlier_depth_frac * median_depth,
                iterations: g.iterations,
                min_inliers: g.min_inliers,
                seed: g.seed,
            };
            if let Ok(first) = fit_plane_ransac(&pts, &Point3::origin(), &cfg) {
                // Second pass in the corridor straight ahead (about ±2 m, up to ~30 m), where the road is free of
                // curbs and sidewalks, with a tighter band (≈ 5 cm at a 1.65 m camera).
                let h0 = first.plane.offset;
                let corridor: Vec<usize> = (0..pts.len())
                    .filter(|&i| {
                        pts[i].x.abs() < g.corridor_half_width_h * h0 && pts[i].z < g.corridor_depth_h * h0
                    })
                    .collect();
                let corridor_pts: Vec<Point3<f64>> = corridor.iter().map(|&i| pts[i]).collect();
                let cfg = PlaneRansacConfig {
                    inlier_distance: g.corridor_inlier_h * h0,
                    min_inliers: g.corridor_min_inliers,
                    ..cfg
                };
                // Corridor points can lie close to one line (lane markings straight ahead), around which planes of
                // any tilt fit: keep the corridor plane only when it agrees with the first one within 10°.
                let fit = fit_plane_ransac(&corridor_pts, &Point3::origin(), &cfg)
                    .ok()
                    .filter(|f| {
                        f.plane.normal.dot(&first.plane.normal) >= g.corridor_max_angle_deg.to_radians().cos()
                    });
                let (mut plane, mut inliers): (Plane, Vec<usize>) = match fit {
                    Some(fit) => (fit.plane, fit.inliers.iter().map(|&i| corridor[i]).collect()),
                    None => (first.plane, first.inliers.clone()),
                };
                let spread = depth_spread(inliers.iter().map(|&i| pts[i].z)) / h0;
                let is_road = |p: &Plane| -p.normal.y >= g.max_tilt_deg.to_radians().cos();
                let travel = self.travel_normal();
                // A fitted plane tilted against the road the cameras travel on by more than
                // `max_motion_angle_deg` fits something else (the bottoms of cars, a kerb, a pavement).
                let off_motion = travel.is_some_and(|n| {
                    let angle = n.dot(&plane.normal).clamp(-1.0, 1.0).acos().to_degrees();
                    tracing::debug!("ground: fitted normal {angle:.2}° from the motion normal");
                    g.max_motion_angle_deg > 0.0 && angle > g.max_motion_angle_deg
                });
                if (spread < g.min_depth_spread_h || !is_road(&plane) || off_motion)
                    && let Some(normal) = travel
                    && let Some((h, within)) =
                        height_along(&pts, &first.inliers, &normal, g.corridor_inlier_h * h0)
                {
                    tracing::debug!(
                        "ground: depth spread {spread:.2} h, fitted h {:.4}; normal from the ego-motion {normal:?}, h {h:.4} ({} points)",
                        plane.offset,
                        within.len()
                    );
                    // The camera frame folds the whole video onto a few metres of road ahead, where a small
                    // error of the cameras' pitch moves the points' height; in the world frame the same points lie
                    // along the whole path, and their plane's distance to the camera centres needs no attitude.
                    let point_ids: Vec<usize> = within.iter().map(|&i| ids[i]).collect();
                    let h = match self.height_in_world(&point_ids, &normal, g.corridor_inlier_h * h) {
                        Some(world) => {
                            tracing::debug!(
                                "ground: height in the world frame {world:.4} (camera frame {h:.4})"
                            );
                            world
                        }
                        None => h,
                    };
                    plane = Plane { normal, offset: h };
                    inliers = within;
                }
                {
                    tracing::debug!(
                        "ground: {} candidates, first h {h0:.4} ({} inliers), corridor {} → h {:.4} ({} inliers), normal {:?}",
                        pts.len(),
                        first.inliers.len(),
                        corridor.len(),
                        plane.offset,
                        inliers.len(),
                        plane.normal
                    );
                }
                // The road normal points up: −y in the camera frame, within 15°.
                if -plane.normal.y >= g.max_tilt_deg.to_radians().cos() {
                    road_plane = Some(plane);
                    road_points = inliers.iter().map(|&i| ids[i]).collect();
                }
            }
        }
        (road_plane, road_points, frames_used.len())
    }

    /// The road normal (pointing up) in the camera frame that the ego-motion implies: the cameras travel along
    /// the road and their x axes lie across it, so the normal is `x × travel`, summed over consecutive moving
    /// frames (each weighted by the distance travelled). `None` without motion.
    fn travel_normal(&self) -> Option<Unit<Vector3<f64>>> {
        let moving: Vec<usize> = (0..self.poses.len()).filter(|&f| self.moving(f)).collect();
        let sum = moving.windows(2).fold(Vector3::zeros(), |sum, pair| {
            let (Some(a), Some(b)) = (self.poses[pair[0]], self.poses[pair[1]]) else {
                return sum;
            };
            // From frame a to frame b, in camera a's frame.
            let travel = a.transform_point(&Point3::from(b.inverse().translation())).coords;
            sum + Vector3::x().cross(&travel)
        });
        Unit::try_new(sum, 1e-12)
    }

    /// The camera's height over the road points `point_ids` (indices into [`Solver::points`]) measured in the
    /// world frame: a plane fitted to their positions (RANSAC with inlier band `band`), whose normal agrees with
    /// the camera-frame road normal `normal` carried into the world (within
    /// [`GroundFitConfig::corridor_max_angle_deg`]), and the median distance of the moving frames' camera
    /// centres from it. `None` with fewer than [`GroundFitConfig::world_min_inliers`] points on the plane.
    fn height_in_world(&self, point_ids: &[usize], normal: &Unit<Vector3<f64>>, band: f64) -> Option<f64> {
        let g = &self.config.ground_fit;
        let mut ids = point_ids.to_vec();
        ids.sort_unstable();
        ids.dedup();
        if ids.len() < g.world_min_inliers.max(3) {
            return None;
        }
        let points: Vec<Point3<f64>> = ids.iter().map(|&j| self.points[j].position).collect();
        let moving: Vec<CameraFromWorld> = (0..self.poses.len())
            .filter(|&f| self.moving(f))
            .filter_map(|f| self.poses[f])
            .collect();
        let centres: Vec<Point3<f64>> = moving
            .iter()
            .map(|p| Point3::from(p.inverse().translation()))
            .collect();
        // The camera-frame normal in the world, averaged over the frames (it points up, away from the road).
        let up = moving.iter().fold(Vector3::zeros(), |sum, p| {
            sum + p.rotation().inverse() * normal.into_inner()
        });
        let up = Unit::try_new(up, 1e-12)?;
        let cfg = PlaneRansacConfig {
            inlier_distance: band,
            iterations: g.iterations,
            min_inliers: g.world_min_inliers.max(3),
            seed: g.seed,
        };
        let fit = fit_plane_ransac(&points, centres.first()?, &cfg).ok()?;
        if fit.plane.normal.dot(&up) < g.corridor_max_angle_deg.to_radians().cos() {
            return None;
        }
        let mut heights: Vec<f64> = centres.iter().map(|c| fit.plane.signed_distance(c)).collect();
        heights.sort_by(f64::total_cmp);
        heights.get(heights.len() / 2).copied().filter(|&h| h > 0.0)
    }

    /// Fits the road plane; in the estimate mode scales the reconstruction to put the camera at
    /// [`crate::sfm::SfmConfig::camera_height_m`] over it. Marks the road's points [`PointStatus::Ground`].
    pub(super) fn ground(
        &mut self,
        camera: &PinholeCamera,
        stats: &mut SfmStats,
    ) -> (Option<Plane>, ScaleSource) {
        let (camera_plane, mut road_points, frames_used) = self.road_in_camera(camera);
        let height = camera_plane.map(|p| p.offset);
        stats.ground_fits = frames_used;
        stats.frame_height_median = height;
        let mut scale_source = match self.config.pose_mode {
            PoseMode::Given => ScaleSource::GivenPoses,
            PoseMode::Estimate => ScaleSource::Unknown,
        };
        if self.config.pose_mode == PoseMode::Estimate
            && let Some(median) = height
            && median > 1e-9
        {
            let s = self.config.camera_height_m / median;
            self.apply_scale(s);
            stats.scale_factor = Some(s);
            scale_source = ScaleSource::CameraHeight {
                height: self.config.camera_height_m,
            };
        }
        if scale_source == ScaleSource::Unknown {
            return (None, scale_source);
        }
        road_points.sort_unstable();
        road_points.dedup();
        let pts: Vec<Point3<f64>> = road_points.iter().map(|&j| self.points[j].position).collect();
        let first_centre = self
            .registered_order
            .iter()
            .filter_map(|&f| self.poses[f])
            .map(|p| Point3::from(p.inverse().translation()))
            .next()
            .unwrap_or_else(Point3::origin);
        let band = self.config.ground.inlier_distance;
        let mut fit = match fit_plane_ransac(&pts, &first_centre, &self.config.ground) {
            Ok(fit) => fit,
            // Too few road points in the world frame for their own plane (a few dozen, spread over the video):
            // the camera-frame plane, which every frame voted for, carried into the world by the poses.
            Err(_) => {
                // Only where the camera-frame plane can be checked: known poses, the camera at its configured
                // height over it (±5 %) and the plane within 1.5° of level (a plane from a few points of a short
                // video can be pitched by a degree, which moves a car 30 m ahead by 0.5 m in height).
                let trusted = camera_plane.filter(|p| {
                    self.config.pose_mode == PoseMode::Given
                        && (p.offset / self.config.camera_height_m - 1.0).abs() <= 0.05
                        && -p.normal.y >= 1.5f64.to_radians().cos()
                });
                let s = stats.scale_factor.unwrap_or(1.0);
                let Some(plane) = trusted.and_then(|p| self.world_plane(&p, s, &first_centre)) else {
                    return (None, scale_source);
                };
                let inliers = (0..pts.len())
                    .filter(|&i| plane.signed_distance(&pts[i]).abs() <= band)
                    .collect();
                crate::ground::PlaneFit { plane, inliers }
            }
        };
        let roll_sigma = self.config.ground_fit.roll_sigma_deg.to_radians();
        let lateral = self.poses.iter().flatten().fold(Vector3::zeros(), |a, p| {
            a + p.rotation().matrix().row(0).transpose()
        });
        if roll_sigma > 0.0
            && let Some(lateral) = lateral.try_normalize(1e-9)
        {
            fit.plane = refine_plane_with_roll_prior(&pts, fit.plane, &lateral, band, roll_sigma);
            fit.inliers = (0..pts.len())
                .filter(|&i| fit.plane.signed_distance(&pts[i]).abs() <= band)
                .collect();
        }
        for &i in &fit.inliers {
            self.points[road_points[i]].status = PointStatus::Ground;
        }
        let mut cam_heights: Vec<f64> = self
            .poses
            .iter()
            .flatten()
            .map(|p| {
                fit.plane
                    .signed_distance(&Point3::from(p.inverse().translation()))
            })
            .collect();
        cam_heights.sort_by(f64::total_cmp);
        stats.camera_height_m = cam_heights.get(cam_heights.len() / 2).copied();
        (Some(fit.plane), scale_source)
    }

    /// The road plane of the camera frame (`n·x + d = 0`, before the scale `s` was applied) in the world frame,
    /// averaged over the registered frames (a car-mounted camera keeps its height and attitude over the road);
    /// oriented with `towards` on its positive side.
    fn world_plane(&self, in_camera: &Plane, s: f64, towards: &Point3<f64>) -> Option<Plane> {
        let (mut normal, mut offsets) = (Vector3::zeros(), Vec::new());
        for pose in self.poses.iter().flatten() {
            // n·(R x + t) + d = 0  ⇔  (Rᵀ n)·x + (n·t + d) = 0.
            let n = pose.rotation().inverse() * in_camera.normal.into_inner();
            normal += n;
            offsets.push(in_camera.normal.dot(&pose.translation()) + in_camera.offset * s);
        }
        let normal = nalgebra::Unit::try_new(normal, 1e-9)?;
        offsets.sort_by(f64::total_cmp);
        let offset = *offsets.get(offsets.len() / 2)?;
        let plane = Plane { normal, offset };
        Some(if plane.signed_distance(towards) < 0.0 {
            Plane {
                normal: -plane.normal,
                offset: -plane.offset,
            }
        } else {
            plane
        })
    }

    /// Scales the poses' translations and the points by `s`.
    fn apply_scale(&mut self, s: f64) {
        for p in self.poses.iter_mut().flatten() {
            *p = CameraFromWorld::from_isometry(nalgebra::Isometry3::from_parts(
                Translation3::from(p.translation() * s),
                UnitQuaternion::from_rotation_matrix(&p.rotation()),
            ));
        }
        for p in &mut self.points {
            p.position = Point3::from(p.position.coords * s);
        }
    }
}

/// Standard deviation of `values` (0 when empty).
fn depth_spread(values: impl Iterator<Item = f64>) -> f64 {
    let values: Vec<f64> = values.collect();
    if values.is_empty() {
        return 0.0;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

/// The camera's height over a road of known (upward) `normal`: the median of `−normal·x` over the `seeds`,
/// refined three times as the median over all `points` within `band` of it. Returns the height and the points
/// within the band; `None` without seeds or when none is left in the band.
fn height_along(
    points: &[Point3<f64>],
    seeds: &[usize],
    normal: &Unit<Vector3<f64>>,
    band: f64,
) -> Option<(f64, Vec<usize>)> {
    let height = |i: usize| -normal.dot(&points[i].coords);
    let median = |ids: &[usize]| {
        let mut hs: Vec<f64> = ids.iter().map(|&i| height(i)).collect();
        hs.sort_by(f64::total_cmp);
        hs.get(hs.len() / 2).copied()
    };
    let mut h = median(seeds)?;
    let mut within = Vec::new();
    for _ in 0..3 {
        within = (0..points.len())
            .filter(|&i| (height(i) - h).abs() <= band)
            .collect();
        h = median(&within)?;
    }
    Some((h, within))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_height_along_a_known_normal_ignores_points_off_the_road() {
        let normal = Unit::new_normalize(Vector3::new(0.0, -1.0, 0.03));
        let mut points = Vec::new();
        // A shallow road patch (depth 5–6) 1.3 under the camera, and a third as many points 0.4 higher.
        for i in 0..60 {
            let (x, z) = (-2.0 + 0.07 * f64::from(i), 5.0 + 0.017 * f64::from(i));
            let on_road = |h: f64| {
                // normal · p = −h with p = (x, y, z).
                let y = -(h + normal.x * x + normal.z * z) / normal.y;
                Point3::new(x, y, z)
            };
            points.push(on_road(1.3 + 0.002 * f64::from(i % 5) - 0.004));
            if i % 3 == 0 {
                points.push(on_road(0.9));
            }
        }
        let seeds: Vec<usize> = (0..points.len()).collect();
        let (h, within) = height_along(&points, &seeds, &normal, 0.05).unwrap();
        assert!((h - 1.3).abs() < 0.005, "height {h}");
        assert_eq!(within.len(), 60);
        assert!(height_along(&points, &[], &normal, 0.05).is_none());
        assert!((depth_spread([1.0, 3.0].into_iter()) - 1.0).abs() < 1e-12);
    }
}
