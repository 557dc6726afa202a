//! An object's evidence in plain f64 geometry, its reference frame, and its encoding into the GBA-Learner's
//! features.
//!
//! ```text
//!   reference frame (top view)          y down, origin on the ground under the cluster's BEV median,
//!         z ▲   · · ·  cluster          z pointing from the cameras' mean position to the object
//!           │  ·  ●  ·                  (so a car on the left and one on the right look alike)
//!           └──────▶ x
//!          ╱ │ ╲
//!   cameras ● ● ●
//! ```

use ba2det_geom::boxfit::FittedBox;
use ba2det_geom::cluster::ObjectCluster;
use ba2det_geom::pose::rotation_about_y;
use ba2det_geom::{Box2d, Box3d, CameraFromCamera, CameraFromWorld, PinholeCamera, Plane, Reconstruction};
use ba2det_model::GbaEvidence;
use nalgebra::{Point3, Rotation3, Vector3};

/// Features per point: x, y, z in the reference frame (÷ [`POSITION_SCALE`]) and ln(1 + observations) / 3.
pub const POINT_FEATURES: usize = 4;
/// Features of the context vector (see [`encode`]).
pub const CONTEXT_FEATURES: usize = 28;
/// Positions are divided by this before entering the network, metres.
pub const POSITION_SCALE: f64 = 2.0;
/// Distances are divided by this, metres.
pub const DISTANCE_SCALE: f64 = 30.0;
/// A 2D box side within this many pixels of the image border counts as truncated.
pub const BORDER_PX: f64 = 2.0;

/// One frame in which the object was seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Frame index.
    pub frame: usize,
    /// The frame's pose.
    pub camera_from_world: CameraFromWorld,
    /// The object's 2D box in that frame, pixels.
    pub bbox: Box2d,
}

impl View {
    /// The camera centre in the world frame.
    pub fn centre_in_world(&self) -> Point3<f64> {
        self.camera_from_world
            .inverse()
            .transform_point(&Point3::origin())
    }
}

/// What the reconstruction knows about one object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEvidence {
    /// Its cluster's points, world frame.
    pub points_in_world: Vec<Point3<f64>>,
    /// For each point, the frames it was observed in (sorted).
    pub point_frames: Vec<Vec<usize>>,
    /// The registered frames with a box of the object, in frame order.
    pub views: Vec<View>,
}

impl ObjectEvidence {
    /// The evidence of `object`: its points and the registered frames of its boxes; `boxes[frame][index]` is
    /// the box list the clustering's box references index.
    pub fn from_cluster(
        reconstruction: &Reconstruction,
        object: &ObjectCluster,
        boxes: &[Vec<Box2d>],
    ) -> Self {
        let mut points_in_world = Vec::with_capacity(object.points.len());
        let mut point_frames = Vec::with_capacity(object.points.len());
        for &i in &object.points {
            if let Some(p) = reconstruction.points.get(i) {
                points_in_world.push(p.position_in_world);
                let mut frames: Vec<usize> = p.observations.iter().map(|o| o.frame).collect();
                frames.sort_unstable();
                frames.dedup();
                point_frames.push(frames);
            }
        }
        let mut views: Vec<View> = object
            .boxes
            .iter()
            .filter_map(|b| {
                let camera_from_world = reconstruction.camera_from_world(b.frame)?;
                let bbox = *boxes.get(b.frame)?.get(b.box_index)?;
                Some(View {
                    frame: b.frame,
                    camera_from_world,
                    bbox,
                })
            })
            .collect();
        views.sort_by_key(|v| v.frame);
        views.dedup_by_key(|v| v.frame);
        Self {
            points_in_world,
            point_frames,
            views,
        }
    }

    /// Camera centres of the views, world frame.
    pub fn viewers_in_world(&self) -> Vec<Point3<f64>> {
        self.views.iter().map(View::centre_in_world).collect()
    }
}

/// The rotation taking the ground normal (up) to −y, as box fitting levels its points.
fn level_from_world(ground: Option<&Plane>) -> Rotation3<f64> {
    match ground {
        Some(plane) if plane.normal.iter().all(|v| v.is_finite()) => {
            let up = if plane.normal.y <= 0.0 {
                plane.normal.into_inner()
            } else {
                -plane.normal.into_inner()
            };
            Rotation3::rotation_between(&up, &-Vector3::y()).unwrap_or_else(Rotation3::identity)
        }
        _ => Rotation3::identity(),
    }
}

fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// The object's reference frame; `None` without points or views.
///
/// With a box fitted to the evidence, the frame of that box: origin at its bottom centre, x along its heading,
/// y down — so G_θ predicts a correction of the fit, and an all-zero output is the fit itself. Without one,
/// the frame of the module docs: on the ground under the cluster's median, z away from the cameras.
///
/// Both the world and the reference frame are y-down camera-style frames, so the transform is a
/// [`CameraFromCamera`] and boxes move between them with [`Box3d::transformed`].
pub fn reference_from_world(
    evidence: &ObjectEvidence,
    ground: Option<&Plane>,
    fit_in_world: Option<&Box3d>,
) -> Option<CameraFromCamera> {
    if evidence.points_in_world.is_empty() || evidence.views.is_empty() {
        return None;
    }
    let level = level_from_world(ground);
    if let Some(fit) = fit_in_world {
        let level_from_world = CameraFromCamera::from_parts(level, Vector3::zeros());
        let b = fit.transformed(&level_from_world);
        // rotation_about_y(yaw) takes x to the heading, so its inverse takes the heading to x.
        let turn = rotation_about_y(-b.yaw);
        return Some(CameraFromCamera::from_parts(
            turn * level,
            -(turn * b.bottom_center.coords),
        ));
    }
    let points: Vec<Point3<f64>> = evidence.points_in_world.iter().map(|p| level * p).collect();
    let origin_x = median(points.iter().map(|p| p.x).collect());
    let origin_z = median(points.iter().map(|p| p.z).collect());
    let origin_y = match ground {
        Some(plane) if plane.offset.is_finite() => {
            let up = level * plane.normal.into_inner();
            if up.y <= 0.0 { plane.offset } else { -plane.offset }
        }
        _ => points.iter().map(|p| p.y).fold(f64::MIN, f64::max),
    };
    let origin = Vector3::new(origin_x, origin_y, origin_z);
    let viewers: Vec<Point3<f64>> = evidence.viewers_in_world().iter().map(|c| level * c).collect();
    let mean = viewers.iter().fold(Vector3::zeros(), |s, v| s + v.coords) / viewers.len() as f64;
    let (dx, dz) = (origin.x - mean.x, origin.z - mean.z);
    // rotation_about_y(φ) maps (−sin φ, 0, cos φ) to +z: φ = atan2(−dx, dz) turns the viewing direction to +z.
    let turn = if dx.hypot(dz) > 1e-9 {
        rotation_about_y((-dx).atan2(dz))
    } else {
        Rotation3::identity()
    };
    let rotation = turn * level;
    Some(CameraFromCamera::from_parts(rotation, -(turn * origin)))
}

/// Ranks of the view bearings: the span of viewing directions (2π minus the widest gap) in the x–z plane.
fn view_span(bearings: &mut [f64]) -> f64 {
    if bearings.len() < 2 {
        return 0.0;
    }
    bearings.sort_by(f64::total_cmp);
    let mut widest = bearings[0] + std::f64::consts::TAU - bearings[bearings.len() - 1];
    for pair in bearings.windows(2) {
        widest = widest.max(pair[1] - pair[0]);
    }
    std::f64::consts::TAU - widest
}

fn quantile_extent(mut values: Vec<f64>) -> f64 {
    if values.len() < 2 {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let k = values.len() / 20;
    values[values.len() - 1 - k] - values[k]
}

/// Encodes `evidence` in its reference frame `reference_from_world`, with the box fitted to it (if any) and
/// the class prior `(h̄, w̄, l̄)`.
///
/// Context features: 0 ln(1 + points)/5; 1 ln(1 + views)/4; 2 view span / π; 3–4 smallest and largest camera
/// bearing / π; 5–7 smallest, mean and largest camera distance / 30 m; 8–11 mean and largest box width and
/// height back-projected at that distance, metres / 4; 12 fraction of truncated boxes; 13–15 trimmed point
/// extents in x, y, z / 4 m; 16–17 point mean x, z / 2 m; 18 whether a box was fitted; 19–20 its centre x, z / 2 m;
/// 21–22 its (cos 2θ, sin 2θ); 23–25 ln(its h, w, l / prior); 26–27 its observed length and width / 4 m.
pub fn encode(
    evidence: &ObjectEvidence,
    reference_from_world: &CameraFromCamera,
    camera: &PinholeCamera,
    fit: Option<&FittedBox>,
    prior_hwl: [f64; 3],
) -> GbaEvidence {
    let points: Vec<Point3<f64>> = evidence
        .points_in_world
        .iter()
        .map(|p| reference_from_world.transform_point(p))
        .collect();
    let mut point_features = Vec::with_capacity(points.len() * POINT_FEATURES);
    for (p, frames) in points.iter().zip(&evidence.point_frames) {
        point_features.extend([
            (p.x / POSITION_SCALE) as f32,
            (p.y / POSITION_SCALE) as f32,
            (p.z / POSITION_SCALE) as f32,
            ((1.0 + frames.len() as f64).ln() / 3.0) as f32,
        ]);
    }
    let mut c = [0.0f64; CONTEXT_FEATURES];
    c[0] = (1.0 + points.len() as f64).ln() / 5.0;
    c[1] = (1.0 + evidence.views.len() as f64).ln() / 4.0;
    let cameras: Vec<Point3<f64>> = evidence
        .views
        .iter()
        .map(|v| reference_from_world.transform_point(&v.centre_in_world()))
        .collect();
    let mut bearings: Vec<f64> = cameras.iter().map(|q| (-q.x).atan2(-q.z)).collect();
    if !bearings.is_empty() {
        c[3] = bearings.iter().copied().fold(f64::MAX, f64::min) / std::f64::consts::PI;
        c[4] = bearings.iter().copied().fold(f64::MIN, f64::max) / std::f64::consts::PI;
    }
    c[2] = view_span(&mut bearings) / std::f64::consts::PI;
    let distances: Vec<f64> = cameras.iter().map(|q| q.x.hypot(q.z)).collect();
    if !distances.is_empty() {
        c[5] = distances.iter().copied().fold(f64::MAX, f64::min) / DISTANCE_SCALE;
        c[6] = distances.iter().sum::<f64>() / distances.len() as f64 / DISTANCE_SCALE;
        c[7] = distances.iter().copied().fold(f64::MIN, f64::max) / DISTANCE_SCALE;
        let k = &camera.intrinsics;
        let (mut w_sum, mut h_sum, mut w_max, mut h_max, mut truncated) = (0.0, 0.0, 0.0f64, 0.0f64, 0usize);
        for (v, d) in evidence.views.iter().zip(&distances) {
            let w = (v.bbox.x2 - v.bbox.x1).max(0.0) * d / k.fx;
            let h = (v.bbox.y2 - v.bbox.y1).max(0.0) * d / k.fy;
            w_sum += w;
            h_sum += h;
            w_max = w_max.max(w);
            h_max = h_max.max(h);
            let (width, height) = (camera.width as f64, camera.height as f64);
            if v.bbox.x1 <= BORDER_PX
                || v.bbox.y1 <= BORDER_PX
                || v.bbox.x2 >= width - 1.0 - BORDER_PX
                || v.bbox.y2 >= height - 1.0 - BORDER_PX
            {
                truncated += 1;
            }
        }
        let n = distances.len() as f64;
        c[8] = w_sum / n / 4.0;
        c[9] = w_max / 4.0;
        c[10] = h_sum / n / 4.0;
        c[11] = h_max / 4.0;
        c[12] = truncated as f64 / n;
    }
    if !points.is_empty() {
        c[13] = quantile_extent(points.iter().map(|p| p.x).collect()) / 4.0;
        c[14] = quantile_extent(points.iter().map(|p| p.y).collect()) / 4.0;
        c[15] = quantile_extent(points.iter().map(|p| p.z).collect()) / 4.0;
        let n = points.len() as f64;
        c[16] = points.iter().map(|p| p.x).sum::<f64>() / n / POSITION_SCALE;
        c[17] = points.iter().map(|p| p.z).sum::<f64>() / n / POSITION_SCALE;
    }
    if let Some(fit) = fit {
        let b = fit.box_in_world.transformed(reference_from_world);
        c[18] = 1.0;
        c[19] = b.bottom_center.x / POSITION_SCALE;
        c[20] = b.bottom_center.z / POSITION_SCALE;
        c[21] = (2.0 * b.yaw).cos();
        c[22] = (2.0 * b.yaw).sin();
        c[23] = (b.dimensions.height / prior_hwl[0]).ln();
        c[24] = (b.dimensions.width / prior_hwl[1]).ln();
        c[25] = (b.dimensions.length / prior_hwl[2]).ln();
        c[26] = fit.observed.length / 4.0;
        c[27] = fit.observed.width / 4.0;
    }
    GbaEvidence {
        points: point_features,
        context: c
            .iter()
            .map(|&v| if v.is_finite() { v as f32 } else { 0.0 })
            .collect(),
    }
}

/// A box in the world frame expressed in the reference frame.
pub fn box_in_reference(box_in_world: &Box3d, reference_from_world: &CameraFromCamera) -> Box3d {
    box_in_world.transformed(reference_from_world)
}

/// A box in the reference frame expressed in the world frame.
pub fn box_in_world(box_in_reference: &Box3d, reference_from_world: &CameraFromCamera) -> Box3d {
    box_in_reference.transformed(&reference_from_world.inverse())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ba2det_geom::cluster::synthetic::kitti_like_camera;
    use ba2det_geom::iou::bev_iou;
    use ba2det_geom::pose::angle_distance_mod_pi;
    use ba2det_geom::{Dimensions, WorldFromCamera};
    use nalgebra::Unit;

    /// A car at `(x, z)` with yaw `yaw`, points on its surface, seen by cameras along the z axis at x = 0.
    pub(crate) fn scene(x: f64, z: f64, yaw: f64) -> (ObjectEvidence, Box3d, Plane) {
        let car = Box3d::new(Point3::new(x, 1.65, z), Dimensions::new(1.5, 1.7, 4.0), yaw);
        let corners = car.corners();
        let mut points = Vec::new();
        for (i, a) in corners.iter().enumerate() {
            for b in corners.iter().skip(i + 1) {
                points.push(Point3::from((a.coords + b.coords) / 2.0));
            }
        }
        let point_frames = vec![vec![0, 1, 2]; points.len()];
        let views = (0..6)
            .map(|k| {
                let world_from_camera = WorldFromCamera::from_parts(
                    Rotation3::identity(),
                    Vector3::new(0.0, 0.0, k as f64 * 2.0),
                );
                View {
                    frame: k,
                    camera_from_world: world_from_camera.inverse(),
                    bbox: Box2d::new(500.0, 150.0, 600.0, 200.0),
                }
            })
            .collect();
        let ground = Plane {
            normal: Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0)),
            offset: 1.65,
        };
        (
            ObjectEvidence {
                points_in_world: points,
                point_frames,
                views,
            },
            car,
            ground,
        )
    }

    #[test]
    fn the_reference_frame_sits_on_the_ground_under_the_object_facing_away_from_the_cameras() {
        for (x, z) in [(6.0, 20.0), (-6.0, 20.0), (4.0, 3.0)] {
            let (evidence, car, ground) = scene(x, z, 0.3);
            let r = reference_from_world(&evidence, Some(&ground), None).unwrap();
            let b = box_in_reference(&car, &r);
            assert!(
                b.bottom_center.coords.norm() < 0.3,
                "{x},{z}: car at {:?}",
                b.bottom_center
            );
            let mean_camera = evidence
                .viewers_in_world()
                .iter()
                .map(|c| r.transform_point(c).coords)
                .sum::<Vector3<f64>>()
                / 6.0;
            assert!(
                mean_camera.z < 0.0 && mean_camera.x.abs() < 1e-6,
                "{x},{z}: cameras at {mean_camera:?}"
            );
            let back = box_in_world(&b, &r);
            assert!((back.bottom_center - car.bottom_center).norm() < 1e-9);
            assert!(
                angle_distance_mod_pi(back.yaw, car.yaw) < 1e-9,
                "{} vs {}",
                back.yaw,
                car.yaw
            );
            assert!(bev_iou(&back, &car) > 0.999);
        }
    }

    #[test]
    fn mirrored_scenes_encode_to_mirrored_points() {
        let (left, _, ground) = scene(-6.0, 20.0, 0.0);
        let (right, _, _) = scene(6.0, 20.0, 0.0);
        let camera = kitti_like_camera();
        let encode_one = |e: &ObjectEvidence| {
            let r = reference_from_world(e, Some(&ground), None).unwrap();
            encode(e, &r, &camera, None, [1.53, 1.63, 3.88])
        };
        let (a, b) = (encode_one(&left), encode_one(&right));
        assert_eq!(a.points.len(), left.points_in_world.len() * POINT_FEATURES);
        assert_eq!(a.context.len(), CONTEXT_FEATURES);
        // Same distances and extents; the depth coordinate z of each point agrees.
        for k in [0, 1, 5, 6, 7, 13, 14, 15] {
            assert!(
                (a.context[k] - b.context[k]).abs() < 1e-4,
                "feature {k}: {} vs {}",
                a.context[k],
                b.context[k]
            );
        }
        let za: Vec<f32> = a.points.chunks(POINT_FEATURES).map(|p| p[2]).collect();
        let zb: Vec<f32> = b.points.chunks(POINT_FEATURES).map(|p| p[2]).collect();
        let mut sa = za.clone();
        let mut sb = zb.clone();
        sa.sort_by(f32::total_cmp);
        sb.sort_by(f32::total_cmp);
        let diff = sa
            .iter()
            .zip(&sb)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-3, "depths differ by {diff}");
    }

    #[test]
    fn with_a_fitted_box_the_reference_frame_is_the_box_frame() {
        let (evidence, car, ground) = scene(-5.0, 18.0, 0.7);
        let r = reference_from_world(&evidence, Some(&ground), Some(&car)).unwrap();
        let b = box_in_reference(&car, &r);
        assert!(b.bottom_center.coords.norm() < 1e-9, "{:?}", b.bottom_center);
        assert!(b.yaw.abs() < 1e-9, "yaw {}", b.yaw);
        let back = box_in_world(&b, &r);
        assert!((back.bottom_center - car.bottom_center).norm() < 1e-9);
        assert!(angle_distance_mod_pi(back.yaw, car.yaw) < 1e-9);
    }
}
