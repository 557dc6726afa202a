use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use super::*;
use crate::boxfit::{AgreementConfig, BoxFitConfig, ClassPrior};
use crate::iou::bev_iou;
use crate::pose::{CameraFromWorld, angle_distance, angle_distance_mod_pi};
use crate::{
    Box3d, Cabin, Dimensions, PinholeCamera, Plane, ReconstructedFrame, Reconstruction, ScaleSource,
};

fn car_prior() -> ClassPrior {
    *BoxFitConfig::default().prior("Car").unwrap()
}

/// [`fit_track`] for a car with the default 2D-agreement settings.
fn fit_car(
    r: &Reconstruction,
    observations: &[ContactObservation],
    points: &[Point3<f64>],
    config: &ContactConfig,
) -> Result<ContactFit, ContactRejection> {
    fit_track(
        r,
        observations,
        points,
        &car_prior(),
        &AgreementConfig::default(),
        config,
    )
}

/// A camera 1.65 m above a flat road (y = 1.65, y down), driving along +z at `speed` m/frame with a slight yaw
/// drift, `frames` frames.
fn drive(frames: usize, speed: f64) -> Reconstruction {
    let frames = (0..frames)
        .map(|i| {
            let yaw = 0.004 * i as f64;
            let centre = Vector3::new(0.05 * i as f64, 0.0, speed * i as f64);
            // world_from_camera = (R_y(yaw), centre); camera_from_world is its inverse.
            let world_from_camera = Isometry3::from_parts(
                Translation3::from(centre),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(&Vector3::y_axis(), yaw)),
            );
            ReconstructedFrame {
                index: i,
                camera_from_world: Some(CameraFromWorld::from_isometry(world_from_camera.inverse())),
            }
        })
        .collect();
    Reconstruction {
        camera: PinholeCamera::kitti(),
        frames,
        points: Vec::new(),
        ground_plane: Some(Plane {
            normal: Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0)),
            offset: 1.65,
        }),
        scale_source: ScaleSource::GivenPoses,
    }
}

/// The 2D box of `b` (world frame) in frame `f`, as an annotation of its visible pixels would give it (clipped
/// to the image), or `None` when it is not in view.
fn annotate(r: &Reconstruction, f: usize, b: &Box3d) -> Option<crate::Box2d> {
    let pose = r.camera_from_world(f)?.relabel();
    let in_camera = b.transformed(&pose);
    if in_camera.center().z < 2.0 {
        return None;
    }
    in_camera.project_to_image(&r.camera)
}

fn observations(r: &Reconstruction, boxes: &[(usize, Box3d)]) -> Vec<ContactObservation> {
    boxes
        .iter()
        .filter_map(|(f, b)| {
            annotate(r, *f, b).map(|bbox| ContactObservation {
                frame: *f,
                bbox,
                occluded: false,
                hidden_edges: [false; 4],
            })
        })
        .collect()
}

/// A camera over the same road as [`drive`], straight along +z, `travel(f)` metres from the start in frame `f`
/// (stop and go).
fn drive_along(frames: usize, travel: impl Fn(usize) -> f64) -> Reconstruction {
    let mut r = drive(frames, 0.0);
    for (f, frame) in r.frames.iter_mut().enumerate() {
        let world_from_camera = Isometry3::translation(0.0, 0.0, travel(f));
        frame.camera_from_world = Some(CameraFromWorld::from_isometry(world_from_camera.inverse()));
    }
    r
}

fn on_road(x: f64, z: f64, dims: Dimensions, yaw: f64) -> Box3d {
    Box3d::new(Point3::new(x, 1.65, z), dims, yaw)
}

#[test]
fn a_parked_car_is_placed_from_its_2d_boxes_and_the_road_alone() {
    let r = drive(30, 1.0);
    // Along the road (the camera drives along +z: yaw ≈ ±π/2) with the default pull towards the road direction,
    // and across it without the pull.
    let along = ContactConfig::default();
    let free = ContactConfig {
        road_yaw_sigma: 0.0,
        ..ContactConfig::default()
    };
    for (x, z, yaw, dims, config) in [
        (3.5, 22.0, 1.65, Dimensions::new(1.45, 1.65, 4.2), &along),
        (-4.0, 35.0, -1.45, Dimensions::new(1.6, 1.55, 3.6), &along),
        (6.0, 45.0, 1.5, Dimensions::new(1.5, 1.7, 4.0), &along),
        (3.5, 22.0, 0.3, Dimensions::new(1.45, 1.65, 4.2), &free),
        (-4.0, 35.0, 1.0, Dimensions::new(1.6, 1.55, 3.6), &free),
    ] {
        let truth = on_road(x, z, dims, yaw);
        let boxes: Vec<(usize, Box3d)> = (0..30).map(|f| (f, truth)).collect();
        let obs = observations(&r, &boxes);
        assert!(obs.len() >= 5, "{} boxes", obs.len());
        let fit = fit_car(&r, &obs, &[], config).unwrap_or_else(|e| panic!("car at ({x}, {z}): {e:?}"));
        assert_eq!(fit.motion, ContactMotion::Static);
        assert!(fit.yaw_modulo_pi);
        let b = fit.boxes_in_world[0].1;
        let iou = bev_iou(&b, &truth);
        let centre = (b.center() - truth.center()).norm();
        assert!(
            iou > 0.7,
            "car at ({x}, {z}, yaw {yaw}): BEV IoU {iou:.3}, centre off by {centre:.2} m, {b:?}"
        );
        assert!(angle_distance_mod_pi(b.yaw, yaw) < 0.1, "yaw {} vs {yaw}", b.yaw);
        assert!(fit.agreement > 0.9, "agreement {}", fit.agreement);
    }
}

/// A static box across the road is refitted along it and kept only within `along_road_tolerance` of the free
/// fit's agreement: a car across the road whose whole boxes show it keeps its yaw with the default tolerance (the
/// cases above), and is turned along the road when any agreement is tolerated.
#[test]
fn a_box_across_the_road_is_turned_along_it_only_within_the_agreement_tolerance() {
    let r = drive(30, 1.0);
    let truth = on_road(3.5, 22.0, Dimensions::new(1.45, 1.65, 4.2), 0.3);
    let boxes: Vec<(usize, Box3d)> = (0..30).map(|f| (f, truth)).collect();
    let obs = observations(&r, &boxes);
    let fit_with = |along_road_tolerance: f64| {
        // Turned along the road, the box needs a car's largest width and length to cover the boxes of a car
        // across it, which the footprint gate rejects; off here, to show the refit itself.
        let config = ContactConfig {
            road_yaw_sigma: 0.0,
            along_road_tolerance,
            reject_at_footprint_bound: false,
            ..ContactConfig::default()
        };
        fit_car(&r, &obs, &[], &config).unwrap()
    };
    let default = ContactConfig::default().along_road_tolerance;
    let (kept, turned) = (fit_with(default), fit_with(1.0));
    let yaw = |f: &ContactFit| f.boxes_in_world[0].1.yaw;
    assert!(angle_distance_mod_pi(yaw(&kept), 0.3) < 0.1, "yaw {}", yaw(&kept));
    // The road's yaw: the camera's direction of travel (0.05, 0, 1) per frame; the edges of the boxes, which show
    // a car across the road, still pull the refit a few degrees off it.
    let road = (-1.0f64).atan2(0.05);
    assert!(
        angle_distance_mod_pi(yaw(&turned), road) < 0.25,
        "yaw {} vs {road}",
        yaw(&turned)
    );
    assert!(
        turned.agreement < kept.agreement - default,
        "along the road {:.3}, across {:.3}",
        turned.agreement,
        kept.agreement
    );
}

#[test]
fn a_moving_car_gets_a_smooth_metric_trajectory_and_its_heading_from_motion() {
    let r = drive(40, 0.8);
    let dims = Dimensions::new(1.5, 1.6, 3.9);
    // Overtaking on the left at 1.3 m/frame (13 m/s at 10 fps), drifting slightly right, heading along its motion.
    let truth: Vec<(usize, Box3d)> = (0..40)
        .map(|f| {
            let t = f as f64;
            let (x, z) = (-3.5 + 0.02 * t, 8.0 + 1.3 * t);
            let yaw = (-1.3f64).atan2(0.02); // heading (cos yaw, −sin yaw) ∥ (0.02, 1.3)
            (f, on_road(x, z, dims, yaw))
        })
        .collect();
    let obs = observations(&r, &truth);
    let fit_default = |obs: &[ContactObservation]| fit_car(&r, obs, &[], &ContactConfig::default());
    let fit = fit_default(&obs).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(fit.motion, ContactMotion::Moving);
    assert!(!fit.yaw_modulo_pi, "travelled {:.1} m", fit.travel_m);
    let mut ious = Vec::new();
    for (f, b) in &fit.boxes_in_world {
        let t = truth[*f].1;
        ious.push(bev_iou(b, &t));
        assert!(
            angle_distance(b.yaw, t.yaw) < 0.15,
            "frame {f}: yaw {} vs {}",
            b.yaw,
            t.yaw
        );
    }
    ious.sort_by(f64::total_cmp);
    let median = ious[ious.len() / 2];
    assert!(
        median > 0.6,
        "median BEV IoU {median:.3} over {} frames",
        ious.len()
    );
    // With every bottom edge hidden by a nearer object no box shows where it meets the road: no trajectory.
    let hidden: Vec<ContactObservation> = obs
        .iter()
        .map(|o| ContactObservation {
            hidden_edges: [false, false, false, true],
            ..*o
        })
        .collect();
    let fit = fit_default(&hidden);
    assert!(
        !fit.as_ref().is_ok_and(|f| f.motion == ContactMotion::Moving),
        "{fit:?}"
    );
}

/// A parked car whose bottom edges are all hidden by nearer objects is placed from its other edges and the size
/// prior, and kept only when its boxes agree at least `hidden_bottom_min_agreement`.
#[test]
fn a_parked_car_without_a_visible_ground_contact_needs_the_higher_agreement() {
    let r = drive(30, 1.0);
    let truth = on_road(3.5, 22.0, Dimensions::new(1.45, 1.65, 4.2), 1.6);
    let boxes: Vec<(usize, Box3d)> = (0..30).map(|f| (f, truth)).collect();
    let obs: Vec<ContactObservation> = observations(&r, &boxes)
        .into_iter()
        .map(|o| ContactObservation {
            hidden_edges: [false, false, false, true],
            ..o
        })
        .collect();
    // Its cluster: points on the body (with boxes that show it only in part, they are what allows a candidate).
    let points: Vec<Point3<f64>> = (0..30)
        .map(|i| {
            let (a, b) = ((i % 6) as f64 / 5.0 - 0.5, (i / 6) as f64 / 4.0 - 0.5);
            let d = truth.dimensions;
            let local = Vector3::new(0.8 * a * d.length, -0.5 * d.height, 0.8 * b * d.width);
            truth.bottom_center + crate::pose::rotation_about_y(truth.yaw) * local
        })
        .collect();
    let fit = |hidden_bottom_min_agreement: f64| {
        let config = ContactConfig {
            hidden_bottom_min_agreement,
            ..ContactConfig::default()
        };
        fit_car(&r, &obs, &points, &config)
    };
    let kept = fit(ContactConfig::default().hidden_bottom_min_agreement).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(kept.motion, ContactMotion::Static);
    assert_eq!(kept.ground_contacts, 0);
    assert!(kept.agreement >= 0.9, "agreement {}", kept.agreement);
    let iou = bev_iou(&kept.boxes_in_world[0].1, &truth);
    assert!(iou > 0.6, "BEV IoU {iou:.3}");
    // Above what the boxes reach: no static box, and no trajectory without a ground contact.
    let rejected = fit(kept.agreement + 0.001);
    assert!(
        matches!(rejected, Err(ContactRejection::Disagrees { .. })),
        "{rejected:?}"
    );
}

#[test]
fn an_oncoming_car_whose_2d_boxes_end_at_its_tyres_is_placed_right_with_the_vehicle_outline() {
    let r = drive(40, 0.8);
    let dims = Dimensions::new(1.5, 1.6, 3.9);
    // Oncoming in the next lane at 1.2 m/frame, seen end-on: the lowest point of its silhouette is where the
    // front tyres meet the road, 19 % of its length behind the front, and the body ends 0.17 m above the road.
    let (clearance, inset) = (0.17, 0.19);
    let truth: Vec<(usize, Box3d)> = (0..40)
        .map(|f| {
            (
                f,
                on_road(-3.2, 60.0 - 0.4 * f as f64, dims, std::f64::consts::FRAC_PI_2),
            )
        })
        .collect();
    let obs: Vec<ContactObservation> = truth
        .iter()
        .filter_map(|(f, b)| {
            let pose = r.camera_from_world(*f)?.relabel();
            let in_camera = b.transformed(&pose);
            let bbox = in_camera.project_outline_to_image(&r.camera, clearance, inset, &Cabin::default())?;
            (in_camera.center().z < 50.0).then_some(ContactObservation {
                frame: *f,
                bbox,
                occluded: false,
                hidden_edges: [false; 4],
            })
        })
        .collect();
    let depth_error = |agreement: &AgreementConfig| {
        let fit = fit_track(&r, &obs, &[], &car_prior(), agreement, &ContactConfig::default())
            .unwrap_or_else(|e| panic!("{e:?}"));
        assert_eq!(fit.motion, ContactMotion::Moving);
        let mut errors: Vec<f64> = fit
            .boxes_in_world
            .iter()
            .map(|(f, b)| b.center().z - truth[*f].1.center().z)
            .collect();
        errors.sort_by(f64::total_cmp);
        errors[errors.len() / 2]
    };
    let with_outline = depth_error(&AgreementConfig {
        outline: [clearance, inset],
        ..AgreementConfig::default()
    });
    let as_box = depth_error(&AgreementConfig::default());
    assert!(
        with_outline.abs() < 0.25,
        "median depth error {with_outline:+.2} m with the outline"
    );
    assert!(
        as_box > with_outline.abs() + 0.3,
        "the plain box should put it too far: {as_box:+.2} m (outline {with_outline:+.2} m)"
    );
}

#[test]
fn a_track_that_fits_neither_model_is_rejected_and_a_video_without_road_gives_none() {
    let r = drive(20, 1.0);
    let dims = Dimensions::new(1.5, 1.6, 3.9);
    // Boxes that jump between two far-apart cars every frame: no static box, no smooth trajectory.
    let boxes: Vec<(usize, Box3d)> = (0..20)
        .map(|f| {
            let b = if f % 2 == 0 {
                on_road(-4.0, 25.0, dims, 0.0)
            } else {
                on_road(5.0, 40.0, dims, 1.0)
            };
            (f, b)
        })
        .collect();
    let obs = observations(&r, &boxes);
    let config = ContactConfig {
        moving_min_agreement: 0.8,
        ..ContactConfig::default()
    };
    match fit_car(&r, &obs, &[], &config) {
        Err(ContactRejection::Disagrees { .. } | ContactRejection::Implausible) => {}
        other => panic!("expected a rejection, got {other:?}"),
    }
    let mut no_road = r.clone();
    no_road.ground_plane = None;
    assert_eq!(
        fit_car(&no_road, &obs, &[], &config),
        Err(ContactRejection::NoGroundPlane)
    );
    assert_eq!(
        fit_car(&r, &obs[..2], &[], &config),
        Err(ContactRejection::TooFewBoxes)
    );
}

#[test]
fn every_default_setting_passes_validation_and_a_bad_one_is_named() {
    ContactConfig::default().validate().expect("defaults are valid");
    let bad = ContactConfig {
        fps: 0.0,
        ..ContactConfig::default()
    };
    let error = bad.validate().expect_err("fps 0 is refused").to_string();
    assert!(error.contains("fps"), "{error}");
}

#[test]
fn the_edges_a_nearer_box_covers_are_the_hidden_ones() {
    let far = crate::Box2d::new(100.0, 100.0, 160.0, 140.0);
    // A nearer car (reaching lower) overlapping the far one's lower right: its right and bottom edges are hidden.
    let near = crate::Box2d::new(140.0, 110.0, 260.0, 190.0);
    assert_eq!(hidden_edges(&far, [&near], 2.0), [false, false, true, true]);
    // The near one is not hidden by the far one, and a box does not hide itself.
    assert_eq!(hidden_edges(&near, [&far, &near], 2.0), [false; 4]);
    // A box that does not overlap hides nothing.
    let apart = crate::Box2d::new(400.0, 110.0, 460.0, 190.0);
    assert_eq!(hidden_edges(&far, [&apart], 2.0), [false; 4]);
}

/// A car queued ahead moves with the ego car in stop-and-go traffic: its 2D boxes hardly change while the camera
/// travels metres, and most frames (the stop) see both standing. Its ground contacts drift with the camera, so it
/// gets no static box ([`ContactConfig::static_max_contact_drift`]); a parked car beside it keeps its static box.
#[test]
fn a_car_queued_ahead_that_moves_with_the_camera_gets_no_static_box() {
    // 0.2 m per frame for 20 frames, standing for 40, 0.2 m per frame for 20 again: 8 m in all.
    let travel = |f: usize| 0.2 * (f.min(20) + f.saturating_sub(60).min(20)) as f64;
    let r = drive_along(80, travel);
    let dims = Dimensions::new(1.5, 1.7, 4.0);
    let ahead: Vec<(usize, Box3d)> = (0..80)
        .map(|f| {
            (
                f,
                on_road(
                    0.0,
                    travel(f) + 9.0 + 0.02 * f as f64,
                    dims,
                    std::f64::consts::FRAC_PI_2,
                ),
            )
        })
        .collect();
    let parked: Vec<(usize, Box3d)> = (0..80)
        .map(|f| (f, on_road(4.0, 24.0, dims, std::f64::consts::FRAC_PI_2)))
        .collect();
    let fit =
        |boxes: &[(usize, Box3d)], config: &ContactConfig| fit_car(&r, &observations(&r, boxes), &[], config);
    let default = ContactConfig::default();
    let ungated = ContactConfig {
        static_max_contact_drift: 0.0,
        ..ContactConfig::default()
    };
    let queued = fit(&ahead, &default);
    assert!(
        !queued.as_ref().is_ok_and(|f| f.motion == ContactMotion::Static),
        "the queued car got a static box: {queued:?}"
    );
    if let Ok(f) = &queued {
        for (frame, b) in &f.boxes_in_world {
            let truth = ahead[*frame].1;
            assert!(bev_iou(b, &truth) > 0.5, "frame {frame}: {b:?} vs {truth:?}");
        }
    }
    let parked_fit = fit(&parked, &default).unwrap();
    assert_eq!(parked_fit.motion, ContactMotion::Static);
    assert!(bev_iou(&parked_fit.boxes_in_world[0].1, &parked[0].1) > 0.7);
    // Without the test the static model explains the queued car's boxes well enough (the stop dominates): one
    // box far ahead at the prior's length bound, wrong where the car really is at the end.
    let static_fit = fit(&ahead, &ungated).unwrap();
    assert_eq!(static_fit.motion, ContactMotion::Static);
    assert!(bev_iou(&static_fit.boxes_in_world[0].1, &ahead[79].1) < 0.5);
}

/// A parked car's cluster with a patch of a neighbour's points beside and behind it: with the Huber point loss
/// every stray point pulls, the box grows to the largest plausible width and length of a car and the footprint
/// gate rejects it; the Cauchy loss (the default) lets the far points go and keeps the car's own box.
#[test]
fn a_neighbours_points_drag_a_huber_box_to_the_size_bounds_and_the_gate_rejects_it() {
    let r = drive(30, 1.0);
    let dims = Dimensions::new(1.45, 1.65, 4.2);
    let truth = on_road(3.5, 22.0, dims, std::f64::consts::FRAC_PI_2);
    let boxes: Vec<(usize, Box3d)> = (0..30).map(|f| (f, truth)).collect();
    let obs = observations(&r, &boxes);
    // The car's own points on its footprint (yaw π/2: its length along z), then 30 of the neighbour's, 1.5 m
    // beyond its far side and 1.5 m beyond its far end.
    let mut points: Vec<Point3<f64>> = (0..60)
        .map(|i| {
            let (a, c) = ((i % 10) as f64 / 9.0 - 0.5, (i / 10) as f64 / 5.0 - 0.5);
            Point3::new(3.5 + 1.5 * c, 1.0, 22.0 + 4.0 * a)
        })
        .collect();
    points.extend((0..30).map(|i| {
        let t = (i % 10) as f64 / 9.0;
        if i < 15 {
            Point3::new(3.5 + 0.825 + 1.5, 1.0, 20.0 + 4.0 * t)
        } else {
            Point3::new(3.0 + 1.5 * t, 1.0, 22.0 + 2.1 + 1.5)
        }
    }));
    let fit = |config: &ContactConfig| fit_car(&r, &obs, &points, config);
    let huber = ContactConfig {
        point_loss: PointLoss::Huber,
        reject_at_footprint_bound: false,
        ..ContactConfig::default()
    };
    let dragged = fit(&huber).unwrap();
    let b = dragged.boxes_in_world[0].1;
    let prior = car_prior();
    assert!(
        b.dimensions.width > 0.99 * prior.max.width && b.dimensions.length > 0.99 * prior.max.length,
        "the Huber box is not at the bounds: {b:?}"
    );
    let gated = fit(&ContactConfig {
        reject_at_footprint_bound: true,
        ..huber
    });
    assert!(
        matches!(gated, Err(ContactRejection::AtFootprintBound)),
        "the box at the bounds was kept: {gated:?}"
    );
    let robust = fit(&ContactConfig::default()).unwrap();
    assert_eq!(robust.motion, ContactMotion::Static);
    let b = robust.boxes_in_world[0].1;
    assert!(bev_iou(&b, &truth) > 0.7, "Cauchy box {b:?} vs {truth:?}");
    assert!(b.dimensions.length < 0.95 * prior.max.length, "{b:?}");
}

/// The silhouette ratio shrinks a distant car's projection about its centre; a car that leaves the image is
/// shrunk in 3D instead. At a distance the two agree to a pixel (so the ratio measured on whole cars carries
/// over); close and deep, the 2D ratio would move the far end's edge by a share of the whole projection.
#[test]
fn a_truncated_box_is_shrunk_in_3d_which_matches_the_2d_ratio_at_a_distance() {
    use super::problem::{Observation, Problem};
    let r = drive(1, 0.0);
    let camera = PinholeCamera::kitti();
    let plane = r.ground_plane.unwrap();
    let problem = |silhouette: [f64; 2]| Problem {
        camera: &camera,
        plane,
        observations: Vec::new(),
        times: vec![0.0],
        motion: None,
        prior_log: [0.0; 3],
        sigma_log: [1.0; 3],
        log_min: [-5.0; 3],
        log_max: [5.0; 3],
        silhouette,
        outline: [0.17, 0.19],
        cabin: Cabin::default(),
        edge_inset: 0.0,
        huber: 2.0,
        road_yaw: None,
        road_yaw_sigma: 1.0,
        headings: Vec::new(),
        heading_sigma: 1.0,
        points: Vec::new(),
        point_sigma: 1.0,
        point_loss: PointLoss::Cauchy,
    };
    let observation = |truncated: bool| Observation {
        state: 0,
        rotation: nalgebra::Matrix3::identity(),
        translation: Vector3::zeros(),
        bbox: crate::Box2d::new(0.0, 0.0, 1.0, 1.0),
        bound_only: [false; 4],
        truncated,
    };
    let (shrunk, plain) = (problem([0.964, 0.967]), problem([1.0, 1.0]));
    let dims = Dimensions::new(1.45, 1.6, 4.2);
    let far = on_road(2.8, 25.0, dims, std::f64::consts::FRAC_PI_2);
    let (in_2d, in_3d) = (
        shrunk.projection(&observation(false), &far).unwrap(),
        shrunk.projection(&observation(true), &far).unwrap(),
    );
    for (a, b) in [
        (in_2d.x1, in_3d.x1),
        (in_2d.y1, in_3d.y1),
        (in_2d.x2, in_3d.x2),
        (in_2d.y2, in_3d.y2),
    ] {
        assert!((a - b).abs() < 1.0, "at 25 m: 2D {in_2d:?} vs 3D {in_3d:?}");
    }
    // Beside the camera, 4 m ahead: the projection reaches far beyond the image's right border.
    let near = on_road(2.8, 4.0, dims, std::f64::consts::FRAC_PI_2);
    let whole = plain.projection(&observation(true), &near).unwrap();
    assert!(whole.x2 > 1.5 * f64::from(camera.width), "{whole:?}");
    let in_2d = shrunk.projection(&observation(false), &near).unwrap();
    let in_3d = shrunk.projection(&observation(true), &near).unwrap();
    // The far end's (left) edge: 3D moves it by a few pixels, the 2D ratio by a share of the whole width.
    let (moved_3d, moved_2d) = (in_3d.x1 - whole.x1, in_2d.x1 - whole.x1);
    assert!(
        moved_3d > 0.0 && moved_3d < 8.0,
        "3D shrink moved the far edge {moved_3d:.1} px"
    );
    assert!(
        moved_2d > 2.0 * moved_3d,
        "2D shrink moved it {moved_2d:.1} px, 3D {moved_3d:.1} px"
    );
}

/// A car in the next lane that queues beside the camera through a stop: the same view frame after frame. Its 2D
/// boxes are a rounder silhouette than the fit's model (the renderer's cabin, half a pixel inside), and a turned,
/// wider box explains them as well as the true one. The trajectory is refitted along its own direction of travel
/// and keeps the true heading; with the refit off the boxes turn while the car slows down and stand across the
/// track through the stop. And a car that really turns keeps its turn: its boxes follow its track.
#[test]
fn a_car_queued_beside_the_camera_is_refitted_along_its_track() {
    // 0.3 m per frame for 20 frames, standing for 30, 0.3 m per frame for 30 again.
    let travel = |f: usize| 0.3 * (f.min(20) + f.saturating_sub(50).min(30)) as f64;
    let r = drive_along(80, travel);
    let dims = Dimensions::new(1.41, 1.60, 4.27);
    let heading = -std::f64::consts::FRAC_PI_2;
    let beside: Vec<(usize, Box3d)> = (0..80)
        .map(|f| (f, on_road(-3.32, travel(f) + 8.45, dims, heading)))
        .collect();
    // Annotated as the renderer's silhouette: the cabin's outline, half a pixel inside.
    let rendered = |boxes: &[(usize, Box3d)]| -> Vec<ContactObservation> {
        boxes
            .iter()
            .filter_map(|(f, b)| {
                let pose = r.camera_from_world(*f)?.relabel();
                let p = b.transformed(&pose).project_outline_to_image(
                    &r.camera,
                    0.17,
                    0.19,
                    &Cabin::RENDERED_CAR,
                )?;
                let bbox = crate::Box2d::new(p.x1 + 0.5, p.y1 + 0.5, p.x2 - 0.5, p.y2 - 0.5);
                (!bbox.touches_border(1242.0, 375.0, 3.0)).then_some(ContactObservation {
                    frame: *f,
                    bbox,
                    occluded: false,
                    hidden_edges: [false; 4],
                })
            })
            .collect()
    };
    // The fit's model: the outline scaled by the silhouette ratio, as the synthetic configs have it.
    let agreement = AgreementConfig {
        silhouette_scale: [0.964, 0.967],
        outline: [0.17, 0.19],
        ..AgreementConfig::default()
    };
    let fit = |boxes: &[(usize, Box3d)], config: &ContactConfig| {
        fit_track(&r, &rendered(boxes), &[], &car_prior(), &agreement, config)
            .unwrap_or_else(|e| panic!("{e:?}"))
    };
    // Share of the frames whose box stands more than 20° off the truth's yaw (modulo π).
    let off_share = |f: &ContactFit, truth: &[(usize, Box3d)]| {
        let off = f
            .boxes_in_world
            .iter()
            .filter(|(frame, b)| angle_distance_mod_pi(b.yaw, truth[*frame].1.yaw) > 20f64.to_radians())
            .count();
        off as f64 / f.boxes_in_world.len() as f64
    };
    let refitted = fit(&beside, &ContactConfig::default());
    assert_eq!(refitted.motion, ContactMotion::Moving);
    let off = off_share(&refitted, &beside);
    assert!(off < 0.1, "{:.0} % of the boxes across the track", 100.0 * off);
    let right = refitted
        .boxes_in_world
        .iter()
        .filter(|(frame, b)| bev_iou(b, &beside[*frame].1) > 0.5)
        .count();
    assert!(
        right * 10 >= 9 * refitted.boxes_in_world.len(),
        "{right} boxes right"
    );
    let free = fit(
        &beside,
        &ContactConfig {
            along_road_tolerance: 0.0,
            ..ContactConfig::default()
        },
    );
    let free_off = off_share(&free, &beside);
    assert!(
        free_off > 0.3,
        "without the refit {:.0} % across",
        100.0 * free_off
    );

    // A car that turns off across the camera's path ahead (a quarter circle of 12 m radius, at 2.4 m/s) keeps its
    // turn.
    let turning: Vec<(usize, Box3d)> = (0..80)
        .map(|f| {
            let a = (f as f64 / 79.0) * std::f64::consts::FRAC_PI_2;
            let (x, z) = (12.0 * (1.0 - a.cos()), 24.0 + 12.0 * a.sin());
            (f, on_road(x - 6.0, z, dims, heading + a))
        })
        .collect();
    let turned = fit(&turning, &ContactConfig::default());
    assert_eq!(turned.motion, ContactMotion::Moving);
    let turned_off = off_share(&turned, &turning);
    assert!(
        turned_off < 0.2,
        "{:.0} % of the turning car's boxes off",
        100.0 * turned_off
    );
}

#[test]
fn a_car_beside_the_camera_cut_off_while_both_drive_contradicts_a_static_box() {
    // The camera stands for 50 frames, then drives 0.3 m per frame; the car beside it goes with it, a little
    // slower, so that its bottom leaves the image as soon as both drive (as on jam 903, track 42).
    let travel = |f: usize| 0.3 * f.saturating_sub(50) as f64;
    let r = drive_along(90, travel);
    let dims = Dimensions::new(1.5, 1.6, 4.4);
    let heading = -std::f64::consts::FRAC_PI_2;
    let beside: Vec<(usize, Box3d)> = (0..90)
        .map(|f| {
            let z = 8.3 + 0.9 * travel(f);
            (f, on_road(-3.4, z, dims, heading))
        })
        .collect();
    let seen = observations(&r, &beside);
    let (width, height) = (f64::from(r.camera.width), f64::from(r.camera.height));
    let cut = seen
        .iter()
        .filter(|o| o.bbox.touches_border(width, height, 3.0))
        .count();
    assert!(
        seen.len() >= 85 && cut >= 30,
        "{} boxes, {cut} cut off",
        seen.len()
    );
    let fit = |config: &ContactConfig| fit_car(&r, &seen, &[], config);
    // Without the test the boxes cut off are not scored: the stand explains the rest, and one box stays behind
    // where the car stood while the camera passes it.
    let unchecked = fit(&ContactConfig {
        max_contradicted_share: 1.0,
        ..ContactConfig::default()
    })
    .unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(unchecked.motion, ContactMotion::Static);
    assert!(bev_iou(&unchecked.boxes_in_world[0].1, &beside[89].1) < 0.1);
    // With it the static box contradicts the boxes cut off, and the car gets a trajectory that goes along.
    let checked = fit(&ContactConfig::default()).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(checked.motion, ContactMotion::Moving);
    let right = checked
        .boxes_in_world
        .iter()
        .filter(|(frame, b)| bev_iou(b, &beside[*frame].1) > 0.5)
        .count();
    let n = checked.boxes_in_world.len();
    assert!(right * 10 >= 8 * n, "{right} of {n} right");
}

#[test]
fn an_occluded_car_keeps_the_side_the_nearer_box_does_not_hide() {
    // A parked car 21 m ahead whose right part a nearer car hides: its 2D boxes are the left third of its
    // projection, marked occluded (as on jam 906, track 13, whose bottom was hidden too).
    let r = drive(30, 0.3);
    let truth = on_road(
        2.6,
        21.0,
        Dimensions::new(1.52, 1.63, 3.9),
        -std::f64::consts::FRAC_PI_2,
    );
    let obs: Vec<ContactObservation> = (0..30)
        .filter_map(|f| {
            let p = annotate(&r, f, &truth)?;
            let bbox = crate::Box2d::new(p.x1, p.y1, p.x1 + 0.35 * p.width(), p.y2);
            Some(ContactObservation {
                frame: f,
                bbox,
                occluded: true,
                hidden_edges: [false, false, true, false],
            })
        })
        .collect();
    let fit = |occluded_keeps_free_side: bool| {
        let config = ContactConfig {
            occluded_keeps_free_side,
            min_points_for_occluded: 0,
            ..ContactConfig::default()
        };
        fit_car(&r, &obs, &[], &config)
    };
    let kept = fit(true).unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(kept.motion, ContactMotion::Static);
    let b = kept.boxes_in_world[0].1;
    let iou = bev_iou(&b, &truth);
    assert!(iou > 0.6, "BEV IoU {iou:.3}: {b:?}");
    // Both sides bounds only: the box may slide sideways under the sliver.
    let loose = fit(false).unwrap_or_else(|e| panic!("{e:?}"));
    let loose_iou = bev_iou(&loose.boxes_in_world[0].1, &truth);
    assert!(loose_iou < 0.5, "BEV IoU {loose_iou:.3} with both sides loose");
}
