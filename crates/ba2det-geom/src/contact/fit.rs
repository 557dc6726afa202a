//! The static and the moving model over one track, and the decision between them (see [`super`]).

use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::ContactConfig;
use super::problem::{MotionPrior, Observation, Problem};
use crate::boxfit::{AgreementConfig, ClassPrior};
use crate::{Box2d, Box3d, Reconstruction};

/// One 2D box of a track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactObservation {
    /// Reconstruction frame.
    pub frame: usize,
    /// The annotated box.
    pub bbox: Box2d,
    /// Whether the annotation marks the object occluded (its box may show only a part of it): its side edges
    /// only bound the projection.
    pub occluded: bool,
    /// Edges `[x1, y1, x2, y2]` that lie inside the 2D box of a nearer object of the same frame
    /// ([`hidden_edges`]): they only bound the projection.
    pub hidden_edges: [bool; 4],
}

/// The edges `[x1, y1, x2, y2]` of `b` hidden by a nearer object among `others` (the other 2D boxes of its frame):
/// an object whose box reaches lower in the image stands nearer on a flat road, and an edge of `b` that lies
/// inside such a box (within `margin_px`, and overlapping it along the edge) may be where the occluder starts
/// rather than where the object ends.
pub fn hidden_edges<'a>(b: &Box2d, others: impl IntoIterator<Item = &'a Box2d>, margin_px: f64) -> [bool; 4] {
    let mut hidden = [false; 4];
    for o in others {
        if o.y2 <= b.y2 + 1.0 || o == b {
            continue;
        }
        let rows = o.y1 < b.y2 && o.y2 > b.y1;
        let cols = o.x1 < b.x2 && o.x2 > b.x1;
        if !(rows && cols) {
            continue;
        }
        let within_x = |x: f64| x >= o.x1 - margin_px && x <= o.x2 + margin_px;
        let within_y = |y: f64| y >= o.y1 - margin_px && y <= o.y2 + margin_px;
        hidden[0] |= within_x(b.x1);
        hidden[1] |= within_y(b.y1) && o.x1 <= b.x1 + margin_px && o.x2 >= b.x2 - margin_px;
        hidden[2] |= within_x(b.x2);
        hidden[3] |= within_y(b.y2);
    }
    hidden
}

/// Which model explained the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactMotion {
    /// One box for the whole track.
    Static,
    /// One pose per frame on a smooth trajectory.
    Moving,
}

/// A ground-contact candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactFit {
    /// The model that explained the track.
    pub motion: ContactMotion,
    /// The box in each registered frame of the track, world frame (static: the same box every time).
    pub boxes_in_world: Vec<(usize, Box3d)>,
    /// Whether the yaw is known only modulo π (static objects, and moving ones that travelled too little).
    pub yaw_modulo_pi: bool,
    /// Trimmed mean 2D IoU of the projections with the track's untruncated 2D boxes.
    pub agreement: f64,
    /// What the static model reached (the moving model was tried only below the static gate).
    pub static_agreement: Option<f64>,
    /// Distance between the first and the last position, metres.
    pub travel_m: f64,
    /// Boxes whose bottom edge shows where the object meets the road: not hidden by a nearer object, not at the
    /// image border, not marked occluded. They fix the distance; the others only bound it.
    pub ground_contacts: usize,
}

impl ContactFit {
    /// The box of frame `frame`, if the track has one there.
    pub fn box_at(&self, frame: usize) -> Option<&Box3d> {
        self.boxes_in_world
            .iter()
            .find(|(f, _)| *f == frame)
            .map(|(_, b)| b)
    }
}

/// Why a track got no candidate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum ContactRejection {
    /// The reconstruction has no road plane.
    NoGroundPlane,
    /// Fewer usable 2D boxes than [`ContactConfig::min_boxes`] (registered frames, tall enough, bottom on the road).
    TooFewBoxes,
    /// Fewer boxes than [`ContactConfig::min_clear_boxes`] show the whole object (not occluded, no edge hidden or
    /// truncated).
    TooFewClearBoxes,
    /// Its ground contact is farther than [`ContactConfig::max_distance_m`].
    TooFar,
    /// Neither model agrees with the 2D boxes well enough.
    Disagrees {
        /// Agreement of the static model.
        static_agreement: Option<f64>,
        /// Agreement of the moving model (`None`: not tried or not scorable).
        moving_agreement: Option<f64>,
    },
    /// The moving model needs an implausible speed or leaves the road.
    Implausible,
    /// The box that agrees needs its class's largest (or smallest) width and length at once, or, where no box
    /// shows where the object meets the road, its largest length ([`ContactConfig::reject_at_footprint_bound`]).
    AtFootprintBound,
}

/// Fits the static model to a track's 2D boxes and, when no static box explains them, the moving model (see
/// [`super`]).
///
/// `observations` may come in any order; a second box in the same frame is ignored. `points` (world frame) are
/// the object's cluster points, if it has any: they hold the static box where occluded boxes leave it loose, and
/// with at least [`ContactConfig::min_points_for_occluded`] of them the object needs no unoccluded box.
///
/// # Errors
/// The [`ContactRejection`] that stopped it.
pub fn fit_track(
    reconstruction: &Reconstruction,
    observations: &[ContactObservation],
    points: &[Point3<f64>],
    prior: &ClassPrior,
    agreement: &AgreementConfig,
    config: &ContactConfig,
) -> Result<ContactFit, ContactRejection> {
    let plane = reconstruction
        .ground_plane
        .ok_or(ContactRejection::NoGroundPlane)?;
    if plane.normal.y.abs() < 0.5 {
        return Err(ContactRejection::NoGroundPlane);
    }
    let mut observations: Vec<ContactObservation> = observations
        .iter()
        .filter(|o| o.bbox.height() >= config.min_box_height_px && o.bbox.width() > 0.0)
        .filter(|o| reconstruction.camera_from_world(o.frame).is_some())
        .copied()
        .collect();
    observations.sort_by_key(|o| o.frame);
    observations.dedup_by_key(|o| o.frame);
    if observations.len() < config.min_boxes.max(1) {
        return Err(ContactRejection::TooFewBoxes);
    }
    let camera = &reconstruction.camera;
    let (width, height) = (f64::from(camera.width), f64::from(camera.height));
    let m = config.border_margin_px;
    let guess_all = |allow_occluded: bool, allow_hidden: bool| -> Vec<Option<Point2<f64>>> {
        observations
            .iter()
            .map(|o| {
                let o = ContactObservation {
                    occluded: o.occluded && !allow_occluded,
                    hidden_edges: if allow_hidden { [false; 4] } else { o.hidden_edges },
                    ..*o
                };
                contact_guess(reconstruction, &o, prior, width, height, m)
            })
            .collect()
    };
    // Unoccluded bottom edges first; a track seen only partly occluded (parked in a row) falls back on the
    // occluded ones, and then on hidden bottoms (they bound the distance from above).
    let mut guesses = guess_all(false, false);
    let ground_contacts = guesses.iter().flatten().count();
    // Measured on these only: they are where the object meets the road, the fallbacks below bound it.
    let drift = contact_drift(reconstruction, &observations, &guesses);
    if ground_contacts < config.min_boxes.max(1) {
        guesses = guess_all(true, false);
    }
    if guesses.iter().flatten().count() < config.min_boxes.max(1) {
        guesses = guess_all(true, true);
    }
    let clear = observations
        .iter()
        .filter(|o| {
            !o.occluded && !o.hidden_edges.contains(&true) && !o.bbox.touches_border(width, height, m)
        })
        .count();
    if clear < config.min_clear_boxes && points.len() < config.min_points_for_occluded {
        return Err(ContactRejection::TooFewClearBoxes);
    }
    let usable: Vec<Point2<f64>> = guesses.iter().flatten().copied().collect();
    if usable.len() < config.min_boxes.max(1) {
        return Err(ContactRejection::TooFewBoxes);
    }
    let nearest = observations
        .iter()
        .zip(&guesses)
        .filter_map(|(o, g)| {
            let g = (*g)?;
            let pose = reconstruction.camera_from_world(o.frame)?;
            let c = pose.inverse().transform_point(&Point3::origin());
            Some(((g.x - c.x).powi(2) + (g.y - c.z).powi(2)).sqrt())
        })
        .fold(f64::INFINITY, f64::min);
    if nearest > config.max_distance_m {
        return Err(ContactRejection::TooFar);
    }

    let log = |d: crate::Dimensions| [d.height.ln(), d.width.ln(), d.length.ln()];
    let base = |states: usize, motion: Option<MotionPrior>| Problem {
        camera,
        plane,
        observations: observations
            .iter()
            .enumerate()
            .map(|(i, o)| {
                // Observations are in registered frames (filtered above).
                let pose = reconstruction
                    .camera_from_world(o.frame)
                    .unwrap_or_else(crate::pose::CameraFromWorld::identity);
                let iso = pose.isometry();
                let b = o.bbox;
                let border = b.edges_at_border(width, height, m);
                Observation {
                    state: if states == 1 { 0 } else { i },
                    rotation: *iso.rotation.to_rotation_matrix().matrix(),
                    translation: iso.translation.vector,
                    bbox: b,
                    // An occluder hides a side of the object far more often than its top or bottom.
                    bound_only: {
                        let h = o.hidden_edges;
                        // An occluder shown by a nearer box on one side only: the other side is the object's.
                        let located = config.occluded_keeps_free_side && h[0] != h[2];
                        [
                            border[0] || (o.occluded && !located) || h[0],
                            border[1] || h[1],
                            border[2] || (o.occluded && !located) || h[2],
                            border[3] || h[3],
                        ]
                    },
                    truncated: border.contains(&true),
                }
            })
            .collect(),
        times: if states == 1 {
            vec![0.0]
        } else {
            observations.iter().map(|o| o.frame as f64 / config.fps).collect()
        },
        motion,
        prior_log: log(prior.mean),
        sigma_log: [
            config.size_log_sigma[0],
            config.size_log_sigma[1],
            config.size_log_sigma[2],
        ],
        log_min: log(prior.min),
        log_max: log(prior.max),
        silhouette: agreement.silhouette_scale,
        outline: agreement.outline,
        cabin: agreement.cabin,
        edge_inset: agreement.edge_inset_px,
        huber: config.edge_huber_px,
        road_yaw: None,
        road_yaw_sigma: 1.0,
        headings: Vec::new(),
        heading_sigma: 1.0,
        points: Vec::new(),
        point_sigma: 1.0,
        point_loss: config.point_loss,
    };
    let size_start = log(prior.mean);

    // The static model: four yaw starts (the box is symmetric under π), a weak pull towards the direction the
    // camera drives in (parked and queued cars mostly stand along the road).
    let mut problem = base(1, None);
    let road_yaw_sigma = if ground_contacts == 0 {
        config.hidden_road_yaw_sigma
    } else {
        config.road_yaw_sigma
    };
    let road = road_yaw(reconstruction, &observations);
    problem.road_yaw = road.filter(|_| road_yaw_sigma > 0.0);
    problem.road_yaw_sigma = road_yaw_sigma;
    problem.points = points.iter().map(|p| (p.x, p.z)).collect();
    problem.point_sigma = config.point_sigma_m;
    let centre = Point2::new(
        median(usable.iter().map(|p| p.x)),
        median(usable.iter().map(|p| p.y)),
    );
    let mut best: Option<(Vec<f64>, f64)> = None;
    for k in 0..4 {
        let yaw = k as f64 * std::f64::consts::FRAC_PI_4;
        let start = [vec![centre.x, centre.y, yaw], size_start.to_vec()].concat();
        let (v, cost) = problem.solve(start, config.max_iterations);
        if best.as_ref().is_none_or(|(_, c)| cost < *c) {
            best = Some((v, cost));
        }
    }
    let Some((static_v, _)) = best else {
        return Err(ContactRejection::TooFewBoxes);
    };
    let boxes_of = |v: &[f64]| -> Vec<(usize, Box3d)> {
        let b = problem.box_of(v, 0);
        observations.iter().map(|o| (o.frame, b)).collect()
    };
    let mut static_boxes = boxes_of(&static_v);
    let mut static_agreement = per_frame_agreement(reconstruction, &problem, &static_boxes, agreement);
    // Across the road: refitted along it, and that box kept unless it agrees clearly worse with the 2D boxes.
    let across = |yaw: f64, road: f64| (yaw - road).sin().abs() > std::f64::consts::FRAC_PI_6.sin();
    if config.along_road_tolerance > 0.0
        && let Some(road) = road
        && across(static_v[2], road)
    {
        let mut along = problem.clone();
        along.road_yaw = Some(road);
        along.road_yaw_sigma = ALONG_ROAD_SIGMA;
        let start = [vec![static_v[0], static_v[1], road], size_start.to_vec()].concat();
        let (v, _) = along.solve(start, config.max_iterations);
        let boxes = boxes_of(&v);
        let a = per_frame_agreement(reconstruction, &problem, &boxes, agreement);
        if let (Some(a), Some(free)) = (a, static_agreement)
            && a >= free - config.along_road_tolerance
        {
            static_boxes = boxes;
            static_agreement = Some(a);
        }
    }
    let drifting = config.static_max_contact_drift > 0.0
        && drift.is_some_and(|(drift, distance)| drift > config.static_max_contact_drift * distance);
    let oversized = |b: &Box3d| config.reject_at_footprint_bound && at_footprint_bound(b, prior);
    // No bottom edge where it meets the road: its distance rests on the size prior, and a box at the prior's
    // longest is a sliver explained by length.
    let hidden_bottom = ground_contacts == 0;
    let static_oversized = static_boxes.first().is_some_and(|(_, b)| {
        oversized(b)
            || (hidden_bottom
                && config.reject_at_footprint_bound
                && b.dimensions.length >= (1.0 - FOOTPRINT_BOUND_WITHIN) * prior.max.length)
    });
    let static_min_agreement = if hidden_bottom {
        config
            .static_min_agreement
            .max(config.hidden_bottom_min_agreement)
    } else {
        config.static_min_agreement
    };
    let static_agrees = static_agreement.is_some_and(|a| a >= static_min_agreement)
        && contradicted_share(&problem, &static_boxes) <= config.max_contradicted_share;
    if !drifting && !static_oversized && static_agrees {
        return Ok(ContactFit {
            motion: ContactMotion::Static,
            boxes_in_world: static_boxes,
            yaw_modulo_pi: true,
            agreement: static_agreement.unwrap_or(0.0),
            static_agreement,
            travel_m: 0.0,
            ground_contacts,
        });
    }
    // Why no candidate: the static box agreed but is too large, or neither model agrees.
    let rejection = |moving_agreement: Option<f64>| {
        if !drifting && static_oversized && static_agrees {
            ContactRejection::AtFootprintBound
        } else {
            ContactRejection::Disagrees {
                static_agreement,
                moving_agreement,
            }
        }
    };
    // A trajectory needs boxes that show where the object meets the road: without any, each frame's distance
    // rests on the size prior alone.
    if !config.moving || observations.len() < 3 || hidden_bottom {
        return Err(rejection(None));
    }

    // The moving model: one state per frame, started on the smoothed ground contacts.
    let positions = smoothed(&fill_gaps(&guesses));
    let motion = MotionPrior {
        accel: config.accel_sigma_mps2,
        yaw_rate: config.yaw_rate_sigma,
        turn: config.turn_sigma_rad_per_m,
        yaw_accel: config.yaw_accel_sigma,
        lateral: config.lateral_sigma_mps,
    };
    let problem = base(observations.len(), Some(motion));
    let static_yaw = static_v[2];
    let mut best: Option<(Vec<f64>, f64)> = None;
    for start_yaw in [None, Some(static_yaw)] {
        let mut start = Vec::with_capacity(problem.unknowns());
        for (i, p) in positions.iter().enumerate() {
            let yaw = start_yaw.unwrap_or_else(|| motion_yaw(&positions, i, 3, 0.5).unwrap_or(static_yaw));
            start.extend([p.x, p.y, yaw]);
        }
        unwrap_yaws(&mut start, positions.len());
        start.extend(size_start);
        let (v, cost) = problem.solve(start, config.max_iterations);
        if best.as_ref().is_none_or(|(_, c)| cost < *c) {
            best = Some((v, cost));
        }
    }
    let Some((mut v, _)) = best else {
        return Err(ContactRejection::TooFewBoxes);
    };
    let s = observations.len();
    // Across its own track: a trajectory whose boxes stand more than 30° off the direction it travels in (where
    // it stands: the direction it last or next travelled in, as a car keeps its heading through a stop) in at
    // least [`ACROSS_TRACK_SHARE`] of its frames is refitted along it, and that fit is kept unless it agrees
    // clearly worse with the 2D boxes. A car queued beside the ego car is seen the same way frame after frame, and
    // a turned, wider box explains those views as well; the turn costs little while it slows down.
    if config.along_road_tolerance > 0.0 {
        let moving_boxes = |v: &[f64]| -> Vec<(usize, Box3d)> {
            observations
                .iter()
                .enumerate()
                .map(|(i, o)| (o.frame, problem.box_of(v, i)))
                .collect()
        };
        let track: Vec<Point2<f64>> = (0..s).map(|i| Point2::new(v[3 * i], v[3 * i + 1])).collect();
        let travelled: Vec<Option<f64>> = (0..s)
            .map(|i| motion_yaw(&track, i, HEADING_HALF_WINDOW, HEADING_MIN_TRAVEL_M))
            .collect();
        let headings: Vec<Option<f64>> = (0..s)
            .map(|i| {
                (0..s)
                    .filter_map(|j| travelled[j].map(|h| (i.abs_diff(j), h)))
                    .min_by_key(|(d, _)| *d)
                    .map(|(_, h)| h)
            })
            .collect();
        let off = headings
            .iter()
            .enumerate()
            .filter(|(i, h)| h.is_some_and(|h| across(v[3 * i + 2], h)))
            .count();
        if off >= 3 && off as f64 >= ACROSS_TRACK_SHARE * s as f64 {
            let mut along = problem.clone();
            along.headings = headings.clone();
            along.heading_sigma = ALONG_ROAD_SIGMA;
            let mut start = v.clone();
            for (i, h) in headings.iter().enumerate() {
                if let Some(h) = h {
                    start[3 * i + 2] = *h;
                }
            }
            unwrap_yaws(&mut start, s);
            let (w, _) = along.solve(start, config.max_iterations);
            let free = per_frame_agreement(reconstruction, &problem, &moving_boxes(&v), agreement);
            let refit = per_frame_agreement(reconstruction, &problem, &moving_boxes(&w), agreement);
            if let (Some(a), Some(free)) = (refit, free)
                && a >= free - config.along_road_tolerance
            {
                v = w;
            }
        }
    }
    let first = Point2::new(v[0], v[1]);
    let last = Point2::new(v[3 * (s - 1)], v[3 * (s - 1) + 1]);
    let travel_m = (last - first).norm();
    let mut max_speed: f64 = 0.0;
    let mut along = 0.0;
    for i in 0..s - 1 {
        let dt = ((observations[i + 1].frame - observations[i].frame) as f64 / config.fps).max(1e-3);
        let d = Point2::new(v[3 * (i + 1)], v[3 * (i + 1) + 1]) - Point2::new(v[3 * i], v[3 * i + 1]);
        max_speed = max_speed.max(d.norm() / dt);
        let yaw = v[3 * i + 2];
        along += d.x * yaw.cos() - d.y * yaw.sin();
    }
    if max_speed > config.max_speed_mps {
        return Err(ContactRejection::Implausible);
    }
    let heading_known = travel_m >= config.min_heading_travel_m;
    if heading_known && along < 0.0 {
        // The box is symmetric under π: the motion says which way it faces.
        for i in 0..s {
            v[3 * i + 2] += std::f64::consts::PI;
        }
    }
    let boxes: Vec<(usize, Box3d)> = observations
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let mut b = problem.box_of(&v, i);
            b.yaw = crate::pose::wrap_angle(b.yaw);
            (o.frame, b)
        })
        .collect();
    let moving_agreement = per_frame_agreement(reconstruction, &problem, &boxes, agreement);
    if travel_m < config.min_moving_travel_m {
        // A trajectory that goes nowhere is a static object the static model could not explain.
        return Err(rejection(None));
    }
    let moving_oversized = boxes.first().is_some_and(|(_, b)| oversized(b));
    let moving_agreement =
        moving_agreement.filter(|_| contradicted_share(&problem, &boxes) <= config.max_contradicted_share);
    match moving_agreement {
        Some(a) if a >= config.moving_min_agreement && moving_oversized => {
            Err(ContactRejection::AtFootprintBound)
        }
        Some(a) if a >= config.moving_min_agreement => Ok(ContactFit {
            motion: ContactMotion::Moving,
            boxes_in_world: boxes,
            yaw_modulo_pi: !heading_known,
            agreement: a,
            static_agreement,
            travel_m,
            ground_contacts,
        }),
        _ => Err(rejection(moving_agreement)),
    }
}

/// Whether `b` is as wide and as long as the largest plausible object of its class, or as narrow and as short as
/// the smallest (within 1 %).
fn at_footprint_bound(b: &Box3d, prior: &ClassPrior) -> bool {
    const WITHIN: f64 = FOOTPRINT_BOUND_WITHIN;
    let d = b.dimensions;
    let largest =
        d.width >= (1.0 - WITHIN) * prior.max.width && d.length >= (1.0 - WITHIN) * prior.max.length;
    let smallest =
        d.width <= (1.0 + WITHIN) * prior.min.width && d.length <= (1.0 + WITHIN) * prior.min.length;
    largest || smallest
}

/// How near a size must come to a bound of the class prior to count as at it (relative).
const FOOTPRINT_BOUND_WITHIN: f64 = 0.01;

/// How far a track's ground contacts moved, and how far they lie from the camera: the largest distance between
/// the medians (world `x`, `z`) of any two runs of [`DRIFT_WINDOW`] consecutive `guesses`, and the median
/// distance of all of them from the camera that saw them. `None` with fewer than [`DRIFT_WINDOW`] contacts.
fn contact_drift(
    reconstruction: &Reconstruction,
    observations: &[ContactObservation],
    guesses: &[Option<Point2<f64>>],
) -> Option<(f64, f64)> {
    let seen: Vec<(Point2<f64>, f64)> = observations
        .iter()
        .zip(guesses)
        .filter_map(|(o, g)| {
            let g = (*g)?;
            let c = reconstruction
                .camera_from_world(o.frame)?
                .inverse()
                .transform_point(&Point3::origin());
            Some((g, (g - Point2::new(c.x, c.z)).norm()))
        })
        .collect();
    if seen.len() < DRIFT_WINDOW {
        return None;
    }
    let medians: Vec<Point2<f64>> = seen
        .windows(DRIFT_WINDOW)
        .map(|w| {
            Point2::new(
                median(w.iter().map(|(g, _)| g.x)),
                median(w.iter().map(|(g, _)| g.y)),
            )
        })
        .collect();
    let drift = medians
        .iter()
        .flat_map(|a| medians.iter().map(move |b| (a - b).norm()))
        .fold(0.0, f64::max);
    Some((drift, median(seen.iter().map(|(_, d)| *d))))
}

/// Consecutive ground contacts whose median is one position of [`contact_drift`] (a few boxes' noise averaged).
const DRIFT_WINDOW: usize = 5;

/// The yaw of the camera's direction of travel over the track's frames (first to last camera centre), when it
/// moved at least 1 m.
fn road_yaw(reconstruction: &Reconstruction, observations: &[ContactObservation]) -> Option<f64> {
    let centre = |o: &ContactObservation| {
        reconstruction
            .camera_from_world(o.frame)
            .map(|p| p.inverse().transform_point(&Point3::origin()))
    };
    let (a, b) = (centre(observations.first()?)?, centre(observations.last()?)?);
    let d = b - a;
    (d.x.hypot(d.z) >= 1.0).then(|| (-d.z).atan2(d.x))
}

/// The pull towards the road direction when a static box across the road is refitted along it (on
/// `sin(yaw − road yaw)`: about 1° off at most).
const ALONG_ROAD_SIGMA: f64 = 0.005;

/// The ground position of the object's centre suggested by one 2D box: the bottom edge's centre on the road,
/// pushed back along the line of sight by a quarter of the prior's length + width (the visible bottom edge is the
/// nearest corner or face). `None` for boxes whose bottom is truncated or hidden, occluded ones, and boxes that
/// meet the road behind the camera.
fn contact_guess(
    reconstruction: &Reconstruction,
    o: &ContactObservation,
    prior: &ClassPrior,
    width: f64,
    height: f64,
    margin: f64,
) -> Option<Point2<f64>> {
    let b = o.bbox;
    let border = b.edges_at_border(width, height, margin);
    if o.hidden_edges[3] || o.occluded || border[0] || border[2] || border[3] {
        return None;
    }
    let plane = reconstruction.ground_plane?;
    let world_from_camera = reconstruction.camera_from_world(o.frame)?.inverse();
    let centre = world_from_camera.transform_point(&Point3::origin());
    let ray = world_from_camera
        .transform_vector(&reconstruction.camera.ray(&Point2::new(0.5 * (b.x1 + b.x2), b.y2)));
    let denom = plane.normal.dot(&ray);
    if denom.abs() < 1e-9 {
        return None;
    }
    let t = -(plane.normal.dot(&centre.coords) + plane.offset) / denom;
    if !(t > 0.0 && t.is_finite()) {
        return None;
    }
    let hit = centre + ray * t;
    let flat = Vector3::new(hit.x - centre.x, 0.0, hit.z - centre.z);
    let push = 0.25 * (prior.mean.length + prior.mean.width);
    let out = hit + flat.normalize() * push;
    Some(Point2::new(out.x, out.z))
}

fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return 0.0;
    }
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Missing guesses filled from the nearest present ones (linear between two, constant at the ends).
fn fill_gaps(guesses: &[Option<Point2<f64>>]) -> Vec<Point2<f64>> {
    let present: Vec<(usize, Point2<f64>)> = guesses
        .iter()
        .enumerate()
        .filter_map(|(i, g)| g.map(|p| (i, p)))
        .collect();
    (0..guesses.len())
        .map(|i| {
            if let Some(p) = guesses[i] {
                return p;
            }
            let before = present.iter().rev().find(|(j, _)| *j < i);
            let after = present.iter().find(|(j, _)| *j > i);
            match (before, after) {
                (Some((a, pa)), Some((b, pb))) => {
                    let t = (i - a) as f64 / (b - a) as f64;
                    Point2::from(pa.coords * (1.0 - t) + pb.coords * t)
                }
                (Some((_, p)), None) | (None, Some((_, p))) => *p,
                (None, None) => Point2::origin(),
            }
        })
        .collect()
}

/// A running median over 5 positions per coordinate (single boxes give noisy ground contacts).
fn smoothed(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    (0..points.len())
        .map(|i| {
            let window = &points[i.saturating_sub(2)..(i + 3).min(points.len())];
            Point2::new(
                median(window.iter().map(|p| p.x)),
                median(window.iter().map(|p| p.y)),
            )
        })
        .collect()
}

/// The yaw of the direction of travel around position `i` (± `half_window` positions), when it moved at least
/// `min_m` metres there.
fn motion_yaw(points: &[Point2<f64>], i: usize, half_window: usize, min_m: f64) -> Option<f64> {
    let a = points[i.saturating_sub(half_window)];
    let b = points[(i + half_window).min(points.len() - 1)];
    let d = b - a;
    (d.norm() >= min_m).then(|| (-d.y).atan2(d.x))
}

/// The positions either side of a state over which a trajectory's direction of travel is taken when its boxes
/// are checked against it, and the distance it must have covered there.
const HEADING_HALF_WINDOW: usize = 5;
const HEADING_MIN_TRAVEL_M: f64 = 1.0;

/// The share of a trajectory's frames whose boxes must stand across its direction of travel for the refit along
/// it.
const ACROSS_TRACK_SHARE: f64 = 0.2;

/// Makes the yaws of consecutive states continuous (no jumps of more than π/2: the box is symmetric under π).
fn unwrap_yaws(v: &mut [f64], states: usize) {
    for i in 1..states {
        let prev = v[3 * (i - 1) + 2];
        let mut yaw = v[3 * i + 2];
        while yaw - prev > std::f64::consts::FRAC_PI_2 {
            yaw -= std::f64::consts::PI;
        }
        while yaw - prev < -std::f64::consts::FRAC_PI_2 {
            yaw += std::f64::consts::PI;
        }
        v[3 * i + 2] = yaw;
    }
}

/// Share of the observations of `problem` whose 2D box the per-frame boxes (one per observation) contradict: less
/// than [`BEARING_COVERAGE`] of the 2D box's horizontal angle range, seen from the camera, lies within the 3D box's.
/// Every observation counts, those cut off by the image border and those where the box reaches behind the camera
/// included; an occluded or truncated 2D box shows part of the object, which a right box still covers.
fn contradicted_share(problem: &Problem<'_>, boxes: &[(usize, Box3d)]) -> f64 {
    let k = &problem.camera.intrinsics;
    let offset = problem.camera.offset;
    let in_camera = |o: &Observation, p: &Point3<f64>| o.rotation * p.coords + o.translation + offset;
    let contradicted = boxes
        .iter()
        .zip(&problem.observations)
        .filter(|((_, b), o)| {
            let c = in_camera(o, &b.center());
            let reference = c.x.atan2(c.z);
            let (lo, hi) = b.corners().iter().fold((0.0f64, 0.0f64), |(lo, hi), p| {
                let p = in_camera(o, p);
                let d = crate::pose::wrap_angle(p.x.atan2(p.z) - reference);
                (lo.min(d), hi.max(d))
            });
            let seen = [(o.bbox.x1 - k.cx) / k.fx, (o.bbox.x2 - k.cx) / k.fx].map(f64::atan);
            let covered = (seen[1].min(reference + hi) - seen[0].max(reference + lo)).max(0.0);
            covered < BEARING_COVERAGE * (seen[1] - seen[0])
        })
        .count();
    contradicted as f64 / problem.observations.len().max(1) as f64
}

/// The share of a 2D box's horizontal angle range its 3D box must cover not to contradict it
/// ([`contradicted_share`]).
const BEARING_COVERAGE: f64 = 0.5;

/// Trimmed mean 2D IoU of per-frame boxes (one per observation of `problem`) with their annotated boxes, scored
/// as [`crate::boxfit::box_agreement`] scores one box — border-touching boxes skipped, the lowest
/// [`AgreementConfig::trim_fraction`] left out, `None` with fewer than [`AgreementConfig::min_frames`] — except
/// that an occluded box's side edges count as met where the projection covers them (the occluder hid the rest).
fn per_frame_agreement(
    reconstruction: &Reconstruction,
    problem: &Problem<'_>,
    boxes: &[(usize, Box3d)],
    config: &AgreementConfig,
) -> Option<f64> {
    let camera = &reconstruction.camera;
    let (width, height) = (f64::from(camera.width), f64::from(camera.height));
    let m = config.border_margin_px;
    let mut ious: Vec<f64> = boxes
        .iter()
        .zip(&problem.observations)
        .filter(|(_, o)| !o.bbox.touches_border(width, height, m))
        .map(|((_, box3d), o)| {
            problem.projection(o, box3d).map_or(0.0, |p| {
                let b = o.bbox;
                let covered = Box2d::new(
                    if o.bound_only[0] && p.x1 <= b.x1 {
                        b.x1
                    } else {
                        p.x1
                    },
                    p.y1,
                    if o.bound_only[2] && p.x2 >= b.x2 {
                        b.x2
                    } else {
                        p.x2
                    },
                    p.y2,
                );
                covered.iou_with_tolerance(&b, config.edge_tolerance_px)
            })
        })
        .collect();
    if ious.len() < config.min_frames.max(1) {
        return None;
    }
    ious.sort_by(f64::total_cmp);
    let keep = ious.len() - ((ious.len() as f64 * config.trim_fraction).floor() as usize).min(ious.len() - 1);
    let kept = &ious[ious.len() - keep..];
    Some(kept.iter().sum::<f64>() / kept.len() as f64)
}
