//! Fitting one 3D box to one object's point cluster.

use nalgebra::{Point2, Point3, Rotation3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::rectangle::{fit_rectangle, quantile};
use super::{BoxFitConfig, ClassPrior, box_agreement, refine_to_boxes};
use crate::cluster::{ClusterOutcome, ObjectCluster};
use crate::pose::{CameraFromCamera, wrap_angle_half};
use crate::track2d::LabelledBox;
use crate::{Box3d, Dimensions, GeometryError, Plane, Reconstruction};

/// A fitted 3D box and what is known about it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FittedBox {
    /// The box in the world frame (which, like a KITTI camera frame, has y pointing down).
    pub box_in_world: Box3d,
    /// The extents the points themselves span (before the class prior clamped and completed them), metres.
    pub observed: Dimensions,
    /// Whether the heading is known only modulo π (always, for a static cluster: front and back look alike).
    pub yaw_modulo_pi: bool,
    /// Span of the bearings from the object to the cameras that saw it, radians.
    pub view_span: f64,
    /// Number of points fitted.
    pub point_count: usize,
    /// Whether the cluster passes the completeness criterion (extent observed, not guessed, and the box agrees
    /// with the 2D boxes).
    pub complete: bool,
    /// Trimmed mean 2D IoU of the final box's projections with the object's 2D boxes
    /// ([`super::agreement`]); `None` when too few untruncated frames could be scored (or none were given).
    #[serde(default)]
    pub agreement: Option<f64>,
    /// Whether the side faces were moved to agree with the 2D boxes ([`super::refine_to_boxes`]).
    #[serde(default)]
    pub refined: bool,
}

/// Fits a box to `points_in_world`, seen from cameras at `viewers_in_world` (in frame order).
///
/// The points are levelled so that the ground normal points along −y, the bird's-eye-view rectangle gives the
/// yaw (modulo π) and the footprint, the height runs from the ground plane (or the lowest points without one) to
/// the top points, and each size is clamped to the class prior; sides of an incomplete cluster shorter than the
/// prior's mean are extended away from the cameras, keeping the faces the cameras saw in place. When the points
/// alone cannot tell length from width (both sides shorter than the prior's widest), the axis closer to the
/// direction of travel is taken as the length.
///
/// # Errors
/// [`GeometryError::Degenerate`] for fewer than 3 points or no viewer; [`GeometryError::Invalid`] for a
/// non-finite ground plane.
pub fn fit_box(
    points_in_world: &[Point3<f64>],
    viewers_in_world: &[Point3<f64>],
    ground: Option<&Plane>,
    prior: &ClassPrior,
    config: &BoxFitConfig,
) -> Result<FittedBox, GeometryError> {
    if points_in_world.len() < 3 || viewers_in_world.is_empty() {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "box fit needs ≥ 3 points and a viewer, got {} points and {} viewers",
                points_in_world.len(),
                viewers_in_world.len()
            ),
        });
    }
    // Level frame: a world rotation taking the ground normal (up) to −y, so the box is upright in it.
    let level_from_world = match ground {
        Some(plane) => {
            if !plane.normal.iter().all(|v| v.is_finite()) || !plane.offset.is_finite() {
                return Err(GeometryError::Invalid {
                    what: "ground plane",
                    value: format!("{plane:?}"),
                });
            }
            let up = if plane.normal.y <= 0.0 {
                plane.normal.into_inner()
            } else {
                -plane.normal.into_inner()
            };
            Rotation3::rotation_between(&up, &-Vector3::y()).unwrap_or_else(Rotation3::identity)
        }
        None => Rotation3::identity(),
    };
    let points: Vec<Point3<f64>> = points_in_world.iter().map(|p| level_from_world * p).collect();
    let viewers: Vec<Point3<f64>> = viewers_in_world.iter().map(|p| level_from_world * p).collect();
    let bev: Vec<Point2<f64>> = points.iter().map(|p| Point2::new(p.x, p.z)).collect();
    let rectangle = fit_rectangle(
        &bev,
        config.criterion,
        config.angle_step_deg,
        config.extent_quantile,
        config.closeness_floor,
    )
    .ok_or_else(|| GeometryError::Degenerate {
        reason: format!("no rectangle through {} bird's-eye-view points", bev.len()),
    })?;

    // Heights (y down in the level frame): the top from the highest points, the bottom on the ground.
    let mut heights: Vec<f64> = points.iter().map(|p| p.y).collect();
    heights.sort_by(f64::total_cmp);
    let top = quantile(&heights, config.top_quantile);
    let bottom = match ground {
        Some(plane) => {
            let up = Unit::new_normalize(level_from_world * plane.normal.into_inner());
            // In the level frame the plane is n'·x + offset = 0 with n' = ±y; its height is y = ±offset.
            if up.y <= 0.0 { plane.offset } else { -plane.offset }
        }
        None => quantile(&heights, 1.0 - config.top_quantile),
    };
    let observed_height = (bottom - top).max(0.0);

    let viewer_mean = viewers
        .iter()
        .fold(Vector2::zeros(), |s, v| s + Vector2::new(v.x, v.z))
        / viewers.len() as f64;
    let travel = match (viewers.first(), viewers.last()) {
        (Some(a), Some(b)) => Vector2::new(b.x - a.x, b.z - a.z),
        _ => Vector2::zeros(),
    };
    let axes = rectangle.axes();
    // Which rectangle axis is the length (heading) axis.
    let longer = if rectangle.extent[0] >= rectangle.extent[1] {
        0
    } else {
        1
    };
    let length_axis = if rectangle.extent[longer] > prior.max.width || travel.norm() < 1e-6 {
        longer
    } else if axes[0].dot(&travel).abs() >= axes[1].dot(&travel).abs() {
        0
    } else {
        1
    };
    let width_axis = 1 - length_axis;
    let observed = Dimensions::new(
        observed_height,
        rectangle.extent[width_axis],
        rectangle.extent[length_axis],
    );

    let view_span = view_span(&rectangle.center, &viewers);
    let completeness = &config.completeness;
    let complete = view_span >= completeness.min_view_span_deg.to_radians()
        && points.len() >= completeness.min_points
        && observed.length >= completeness.min_extent_fraction * prior.min.length
        && observed.width >= completeness.min_extent_fraction * prior.min.width;

    let target = |observed: f64, mean: f64, min: f64, max: f64| {
        let wanted = if complete { observed } else { observed.max(mean) };
        wanted.clamp(min, max.max(min))
    };
    let length = target(
        observed.length,
        prior.mean.length,
        prior.min.length,
        prior.max.length,
    );
    let width = target(observed.width, prior.mean.width, prior.min.width, prior.max.width);
    let height = observed_height.clamp(prior.min.height, prior.max.height.max(prior.min.height));

    // Resize each side, keeping the face nearer the cameras where it was seen.
    let mut center = rectangle.center;
    for (axis, new_extent) in [(length_axis, length), (width_axis, width)] {
        let e = axes[axis];
        let half = 0.5 * rectangle.extent[axis];
        let viewer_offset = e.dot(&(viewer_mean - rectangle.center.coords));
        let shift = 0.5 * (new_extent - rectangle.extent[axis]);
        if viewer_offset > half {
            center -= e * shift; // cameras on the + side: the + face stays, the box grows (or shrinks) on −.
        } else if viewer_offset < -half {
            center += e * shift;
        }
    }
    let heading = axes[length_axis];
    // KITTI heading (cos ry, −sin ry) in the (x, z) plane.
    let yaw = wrap_angle_half((-heading.y).atan2(heading.x));
    let box_in_level = Box3d::new(
        Point3::new(center.x, bottom, center.y),
        Dimensions::new(height, width, length),
        yaw,
    );
    // The level frame and the world frame are both y-down frames related by a pure rotation.
    let world_from_level = CameraFromCamera::from_parts(level_from_world.inverse(), Vector3::zeros());
    let box_in_world = box_in_level.transformed(&world_from_level);
    Ok(FittedBox {
        box_in_world,
        observed,
        yaw_modulo_pi: true,
        view_span,
        point_count: points.len(),
        complete,
        agreement: None,
        refined: false,
    })
}

/// Fits a box to every object of [`crate::cluster::double_cluster`] that is a plausible static cluster of a class
/// with a prior; `None` for the others (moving, too few points, implausible, unknown class, degenerate fit).
///
/// The viewers are the camera centres of the registered frames of the object's boxes. Each fit is then checked
/// against the object's 2D boxes (`boxes_per_frame`, the lists the clustering used): when it was seen over at
/// least [`super::RefineConfig::min_view_span_deg`], its side faces move to where the 2D boxes put them
/// ([`super::refine_to_boxes`]), and a complete fit stays complete only when its agreement reaches
/// [`super::CompletenessConfig::min_agreement`].
pub fn fit_objects(
    reconstruction: &Reconstruction,
    objects: &[ObjectCluster],
    boxes_per_frame: &[Vec<LabelledBox>],
    config: &BoxFitConfig,
) -> Vec<Option<FittedBox>> {
    objects
        .iter()
        .map(|object| {
            if object.outcome != ClusterOutcome::Object {
                return None;
            }
            let prior = config.prior(&object.class)?;
            let points: Vec<Point3<f64>> = object
                .points
                .iter()
                .map(|&i| reconstruction.points[i].position_in_world)
                .collect();
            let mut frames: Vec<usize> = object.boxes.iter().map(|b| b.frame).collect();
            frames.dedup();
            let viewers: Vec<Point3<f64>> = frames
                .iter()
                .filter_map(|&f| reconstruction.camera_from_world(f))
                .map(|camera_from_world| camera_from_world.inverse().transform_point(&Point3::origin()))
                .collect();
            let fit = match fit_box(
                &points,
                &viewers,
                reconstruction.ground_plane.as_ref(),
                prior,
                config,
            ) {
                Ok(fit) => fit,
                Err(error) => {
                    tracing::debug!(object = object.id, %error, "no box for object");
                    return None;
                }
            };
            let annotated = object.boxes.iter().filter_map(|b| {
                let labelled = boxes_per_frame.get(b.frame)?.get(b.box_index)?;
                Some((b.frame, labelled.bbox))
            });
            Some(check_against_boxes(
                fit,
                reconstruction,
                annotated.collect(),
                &points,
                prior,
                config,
            ))
        })
        .collect()
}

/// Refines `fit` against the object's annotated boxes and gates its completeness on the agreement (see
/// [`fit_objects`]).
fn check_against_boxes(
    mut fit: FittedBox,
    reconstruction: &Reconstruction,
    annotated: Vec<(usize, crate::Box2d)>,
    points: &[Point3<f64>],
    prior: &ClassPrior,
    config: &BoxFitConfig,
) -> FittedBox {
    let refined = refine_with_prior(
        &fit.box_in_world,
        fit.view_span,
        reconstruction,
        &annotated,
        points,
        prior,
        config,
    );
    fit.refined = refined != fit.box_in_world;
    fit.box_in_world = refined;
    fit.agreement =
        box_agreement(&fit.box_in_world, reconstruction, annotated, &config.agreement).trimmed_mean_iou;
    let agrees = fit
        .agreement
        .is_some_and(|a| a >= config.completeness.min_agreement);
    fit.complete = fit.complete && (agrees || config.completeness.min_agreement <= 0.0);
    fit
}

/// `box_in_world` with its side faces refined against the object's annotated boxes ([`refine_to_boxes`], within
/// `prior`'s size range) when refinement is enabled and the object was seen over at least
/// [`super::RefineConfig::min_view_span_deg`] (`view_span` in radians); otherwise, or when too few frames can be
/// scored, the box as it is. Box fitting and the GBA-Learner's completions share it.
pub fn refine_with_prior(
    box_in_world: &Box3d,
    view_span: f64,
    reconstruction: &Reconstruction,
    annotated: &[(usize, crate::Box2d)],
    points: &[Point3<f64>],
    prior: &ClassPrior,
    config: &BoxFitConfig,
) -> Box3d {
    let refine = &config.refine;
    if !refine.enabled || view_span < refine.min_view_span_deg.to_radians() {
        return *box_in_world;
    }
    let size_range = (
        (prior.min.length, prior.max.length.max(prior.min.length)),
        (prior.min.width, prior.max.width.max(prior.min.width)),
    );
    refine_to_boxes(
        box_in_world,
        reconstruction,
        annotated.iter().copied(),
        points,
        size_range,
        &config.agreement,
        refine,
    )
    .map_or(*box_in_world, |(refined, _)| refined)
}

/// The angular span of the bearings from `center` to the viewers in the (x, z) plane: 2π minus the widest gap.
fn view_span(center: &Point2<f64>, viewers: &[Point3<f64>]) -> f64 {
    let mut bearings: Vec<f64> = viewers
        .iter()
        .map(|v| (v.z - center.y).atan2(v.x - center.x))
        .collect();
    if bearings.len() < 2 {
        return 0.0;
    }
    bearings.sort_by(f64::total_cmp);
    let mut widest_gap = bearings[0] + std::f64::consts::TAU - bearings[bearings.len() - 1];
    for pair in bearings.windows(2) {
        widest_gap = widest_gap.max(pair[1] - pair[0]);
    }
    std::f64::consts::TAU - widest_gap
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boxfit::CompletenessConfig;
    use crate::iou::bev_iou;
    use crate::pose::angle_distance_mod_pi;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn car_prior() -> ClassPrior {
        *BoxFitConfig::default().prior("Car").unwrap()
    }

    fn ground() -> Plane {
        // y = 1.65 is the road (y down): −y + 1.65 = 0, normal up.
        Plane {
            normal: Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0)),
            offset: 1.65,
        }
    }

    /// Points on the faces of `truth` that face at least one viewer, with Gaussian-ish noise `sigma`.
    fn visible_surface(truth: &Box3d, viewers: &[Point3<f64>], sigma: f64, seed: u64) -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let r = crate::pose::rotation_about_y(truth.yaw);
        let Dimensions {
            height: h,
            width: w,
            length: l,
        } = truth.dimensions;
        let mut points = Vec::new();
        while points.len() < 300 {
            let (a, b, c) = (
                rng.random_range(-0.5..0.5),
                rng.random_range(-1.0..0.0),
                rng.random_range(-0.5..0.5),
            );
            let face = rng.random_range(0..4); // side faces only: SfM rarely reaches a roof
            let (local, normal) = match face {
                0 => (Vector3::new(0.5 * l, b * h, c * w), Vector3::x()),
                1 => (Vector3::new(-0.5 * l, b * h, c * w), -Vector3::x()),
                2 => (Vector3::new(a * l, b * h, 0.5 * w), Vector3::z()),
                3 => (Vector3::new(a * l, b * h, -0.5 * w), -Vector3::z()),
                _ => (Vector3::new(a * l, -h, c * w), -Vector3::y()),
            };
            let p = truth.bottom_center + r * local;
            if viewers.iter().any(|v| (r * normal).dot(&(v - p)) > 0.0) {
                let noise = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                points.push(p + noise * sigma * 1.7);
            }
        }
        points
    }

    #[test]
    fn a_car_seen_from_a_passing_camera_is_recovered() {
        let truth = Box3d::new(
            Point3::new(4.0, 1.65, 25.0),
            Dimensions::new(1.5, 1.7, 4.1),
            -1.45,
        );
        let viewers: Vec<Point3<f64>> = (0..30).map(|k| Point3::new(0.0, 0.0, k as f64)).collect();
        let points = visible_surface(&truth, &viewers, 0.07, 11);
        let fit = fit_box(
            &points,
            &viewers,
            Some(&ground()),
            &car_prior(),
            &BoxFitConfig::default(),
        )
        .unwrap();
        let b = fit.box_in_world;
        assert!(fit.complete, "view span {:.1}°", fit.view_span.to_degrees());
        assert!(
            bev_iou(&b, &truth) > 0.7,
            "BEV IoU {:.3}: {b:?}",
            bev_iou(&b, &truth)
        );
        assert!(
            angle_distance_mod_pi(b.yaw, truth.yaw) < 3f64.to_radians(),
            "yaw {} vs {}",
            b.yaw,
            truth.yaw
        );
        assert!(
            (b.bottom_center.y - 1.65).abs() < 1e-9 && (b.dimensions.height - 1.5).abs() < 0.15,
            "{b:?}"
        );
    }

    #[test]
    fn a_car_seen_only_from_behind_is_incomplete_and_completed_away_from_the_camera() {
        let truth = Box3d::new(
            Point3::new(0.5, 1.65, 30.0),
            Dimensions::new(1.5, 1.7, 4.1),
            -std::f64::consts::FRAC_PI_2,
        );
        let viewers: Vec<Point3<f64>> = (0..5).map(|k| Point3::new(0.0, 0.0, k as f64)).collect();
        let points = visible_surface(&truth, &viewers, 0.05, 12);
        let fit = fit_box(
            &points,
            &viewers,
            Some(&ground()),
            &car_prior(),
            &BoxFitConfig::default(),
        )
        .unwrap();
        assert!(
            !fit.complete,
            "span {:.1}°, observed {:?}",
            fit.view_span.to_degrees(),
            fit.observed
        );
        let b = fit.box_in_world;
        assert!(
            angle_distance_mod_pi(b.yaw, truth.yaw) < 5f64.to_radians(),
            "yaw {} vs {}",
            b.yaw,
            truth.yaw
        );
        // The rear face stays put, so the centre lands half the mean length behind it.
        assert!(
            (b.bottom_center.z - (28.0 - 0.05 + 0.5 * 3.88)).abs() < 0.3,
            "centre {}",
            b.bottom_center
        );
        assert!(bev_iou(&b, &truth) > 0.6, "BEV IoU {:.3}", bev_iou(&b, &truth));
    }

    #[test]
    fn a_tilted_ground_plane_keeps_the_box_upright_on_it() {
        // The world is the level scene rotated by 3° about x: the fitted box, rotated back, matches.
        let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians());
        let truth = Box3d::new(Point3::new(-4.0, 1.65, 20.0), Dimensions::new(1.5, 1.7, 4.1), 1.5);
        let viewers: Vec<Point3<f64>> = (0..25).map(|k| Point3::new(0.0, 0.0, k as f64)).collect();
        let points: Vec<Point3<f64>> = visible_surface(&truth, &viewers, 0.05, 13)
            .iter()
            .map(|p| tilt * p)
            .collect();
        let tilted_viewers: Vec<Point3<f64>> = viewers.iter().map(|p| tilt * p).collect();
        let g = ground();
        let tilted_ground = Plane {
            normal: Unit::new_normalize(tilt * g.normal.into_inner()),
            offset: g.offset,
        };
        let fit = fit_box(
            &points,
            &tilted_viewers,
            Some(&tilted_ground),
            &car_prior(),
            &BoxFitConfig::default(),
        )
        .unwrap();
        let back = fit
            .box_in_world
            .transformed(&CameraFromCamera::from_parts(tilt.inverse(), Vector3::zeros()));
        assert!(
            (back.bottom_center - truth.bottom_center).norm() < 0.3,
            "{back:?} vs {truth:?}"
        );
        assert!(
            bev_iou(&back, &truth) > 0.7,
            "BEV IoU {:.3}",
            bev_iou(&back, &truth)
        );
    }

    #[test]
    fn too_few_points_or_no_viewer_is_an_error() {
        let p = [Point3::new(0.0, 1.0, 10.0), Point3::new(1.0, 1.0, 10.0)];
        let e = fit_box(
            &p,
            &[Point3::origin()],
            None,
            &car_prior(),
            &BoxFitConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("2 points"), "{e}");
        let p3 = [p[0], p[1], Point3::new(1.0, 0.0, 11.0)];
        assert!(fit_box(&p3, &[], None, &car_prior(), &BoxFitConfig::default()).is_err());
    }

    #[test]
    fn view_span_handles_wrap_around() {
        let c = Point2::new(0.0, 0.0);
        let at = |deg: f64| Point3::new(deg.to_radians().cos(), 0.0, deg.to_radians().sin());
        assert!((view_span(&c, &[at(170.0), at(-170.0)]) - 20f64.to_radians()).abs() < 1e-9);
        assert!((view_span(&c, &[at(10.0), at(50.0), at(30.0)]) - 40f64.to_radians()).abs() < 1e-9);
        assert_eq!(view_span(&c, &[at(10.0)]), 0.0);
    }

    #[test]
    fn fit_objects_scores_every_fit_against_its_2d_boxes_and_gates_completeness_on_it() {
        use crate::cluster::synthetic::{SceneConfig, SyntheticScene};
        use crate::cluster::{ClusterConfig, double_cluster};
        use crate::track2d::{Track2dConfig, link_tracks};
        let scene = SyntheticScene::generate(&SceneConfig {
            seed: 11,
            ..SceneConfig::default()
        })
        .unwrap();
        let tracks = link_tracks(
            &scene.boxes_per_frame,
            &scene.reconstruction,
            &Track2dConfig::default(),
        );
        let config = BoxFitConfig::default();
        let objects = double_cluster(
            &scene.reconstruction,
            &scene.boxes_per_frame,
            &tracks,
            &ClusterConfig::default(),
            &config.priors,
        );
        let fits = fit_objects(&scene.reconstruction, &objects, &scene.boxes_per_frame, &config);
        let complete: Vec<&FittedBox> = fits.iter().flatten().filter(|f| f.complete).collect();
        assert!(complete.len() >= 5, "{} complete fits", complete.len());
        for f in &complete {
            let a = f.agreement.unwrap();
            assert!(
                a >= config.completeness.min_agreement,
                "complete with agreement {a:.3}"
            );
        }
        // An unreachable agreement leaves nothing complete; 0 switches the gate off.
        let strict = BoxFitConfig {
            completeness: CompletenessConfig {
                min_agreement: 1.01,
                ..config.completeness.clone()
            },
            ..config.clone()
        };
        let strict_fits = fit_objects(&scene.reconstruction, &objects, &scene.boxes_per_frame, &strict);
        assert_eq!(strict_fits.iter().flatten().filter(|f| f.complete).count(), 0);
        let off = BoxFitConfig {
            completeness: CompletenessConfig {
                min_agreement: 0.0,
                ..config.completeness.clone()
            },
            ..config.clone()
        };
        let off_fits = fit_objects(&scene.reconstruction, &objects, &scene.boxes_per_frame, &off);
        assert!(off_fits.iter().flatten().filter(|f| f.complete).count() >= complete.len());
        // Without 2D boxes nothing can be scored, and nothing is complete while the gate is on.
        let none: Vec<Vec<LabelledBox>> = vec![Vec::new(); scene.boxes_per_frame.len()];
        let unscored = fit_objects(&scene.reconstruction, &objects, &none, &config);
        assert!(
            unscored
                .iter()
                .flatten()
                .all(|f| f.agreement.is_none() && !f.complete)
        );
    }
}
