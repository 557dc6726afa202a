//! Synthetic reconstructions with known ground truth, for testing and measuring DoubleClustering and box fitting
//! before (and besides) a real structure-from-motion run.
//!
//! A camera drives down a straight road (1 m per frame, gentle sway) past parked cars on both sides (parallel
//! parking, plus one pair parked side by side, perpendicular to the road), two moving cars, buildings and the
//! ground. Points are sampled on the surfaces of cars that face a camera (never on faces no camera sees),
//! slightly inside the box to mimic rounded bodies, on the road and on the building fronts; each point is
//! observed over a random window of the frames where it is in view and not hidden behind a car, its position is
//! perturbed by Gaussian noise (the reconstruction error), and observations carry the index of the nearest-bottom
//! 2D box holding their pixel — so points of a car behind, seen through a box, land in that box as in real data.
//! Moving cars' points are marked [`PointStatus::Dynamic`] (most of them) with a meaningless position.
//!
//! The ground truth (`objects`) is for checking only; nothing in the clustering reads it.

use nalgebra::{Point2, Point3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::boxfit::FittedBox;
use crate::iou::bev_iou;
use crate::pose::{CameraFromCamera, angle_distance_mod_pi, rotation_about_y};
use crate::reconstruction::{PointObservation, PointStatus, ScaleSource, ScenePoint};
use crate::track2d::LabelledBox;
use crate::{
    Box3d, CameraFromWorld, Dimensions, GeometryError, PinholeCamera, Plane, ReconstructedFrame,
    Reconstruction, WorldFromCamera,
};

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Seed of the random stream (ChaCha8).
    pub seed: u64,
    /// Number of frames.
    pub frames: usize,
    /// Camera travel per frame, metres.
    pub step: f64,
    /// Camera height above the road, metres.
    pub camera_height: f64,
    /// Points per square metre of car surface facing a camera.
    pub car_density: f64,
    /// Road points.
    pub ground_points: usize,
    /// Fraction of road points the reconstruction failed to mark as ground.
    pub ground_leak: f64,
    /// Points per square metre of building front.
    pub building_density: f64,
    /// Standard deviation of the reconstructed positions, metres.
    pub position_noise: f64,
    /// Standard deviation of the observed pixels, pixels.
    pub pixel_noise: f64,
    /// Fraction of a moving car's points marked dynamic.
    pub dynamic_detection: f64,
    /// Points are observed up to this depth, metres.
    pub max_depth: f64,
    /// Shortest and longest run of frames a point is observed in.
    pub track_length: (usize, usize),
}

impl Default for SceneConfig {
    /// A KITTI-like 40-frame drive: camera 1.65 m high, 20 points per m² of visible car surface, 7 cm position
    /// noise, half-pixel observation noise, 10 % of the road left unmarked, 90 % of moving points flagged.
    fn default() -> Self {
        Self {
            seed: 1,
            frames: 40,
            step: 1.0,
            camera_height: 1.65,
            car_density: 20.0,
            ground_points: 3000,
            ground_leak: 0.1,
            building_density: 1.5,
            position_noise: 0.07,
            pixel_noise: 0.5,
            dynamic_detection: 0.9,
            max_depth: 80.0,
            track_length: (3, 15),
        }
    }
}

/// One ground-truth object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Its track id in the 2D labels.
    pub track_id: i64,
    /// Class (`"Car"`).
    pub class: String,
    /// Whether it moves.
    pub moving: bool,
    /// Its box in the world frame, per frame (all equal for a static object).
    pub boxes_in_world: Vec<Box3d>,
}

/// A generated scene: the reconstruction, the 2D labels it was made with, and the hidden truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticScene {
    /// The reconstruction (poses, points with observations and statuses, ground plane).
    pub reconstruction: Reconstruction,
    /// Per frame, the 2D boxes (projected ground truth with track ids) the observations' `box_index` refers to.
    pub boxes_per_frame: Vec<Vec<LabelledBox>>,
    /// Ground truth.
    pub objects: Vec<SceneObject>,
    /// Ground truth: for each reconstructed point, the index into `objects` of the car it lies on.
    pub point_objects: Vec<Option<usize>>,
}

/// KITTI-like camera (P2 intrinsics of the tracking sequences, 1242 × 375).
pub fn kitti_like_camera() -> PinholeCamera {
    PinholeCamera::kitti()
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(rand_distr::StandardNormal)
}

/// Whether the segment `from → to` passes through `b` (slab test in the box frame), ignoring the last 5 cm.
fn segment_hits_box(from: &Point3<f64>, to: &Point3<f64>, b: &Box3d) -> bool {
    let r = rotation_about_y(b.yaw).inverse();
    let a = r * (from - b.bottom_center);
    let d = r * (to - from);
    let length = d.norm();
    if length < 1e-9 {
        return false;
    }
    let Dimensions {
        height,
        width,
        length: l,
    } = b.dimensions;
    let lo = [-0.5 * l, -height, -0.5 * width];
    let hi = [0.5 * l, 0.0, 0.5 * width];
    let (mut t0, mut t1) = (0.0f64, 1.0 - 0.05 / length);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let (ta, tb) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// One face of a car box, in the box frame: centre, outward normal, two half-extent axes, relative density.
struct Face {
    centre: Vector3<f64>,
    normal: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    density: f64,
}

/// A surface sample: position, outward normal, owning object.
struct Sample {
    position: Point3<f64>,
    normal: Option<Vector3<f64>>,
    object: Option<usize>,
    kind: PointStatus,
}

impl SyntheticScene {
    /// Generates a scene.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] for a config with no frames, a non-positive step or density, or an empty
    /// track-length range.
    pub fn generate(config: &SceneConfig) -> Result<Self, GeometryError> {
        let invalid = |what: &'static str, value: String| Err(GeometryError::Invalid { what, value });
        if config.frames < 2 {
            return invalid("scene frames", config.frames.to_string());
        }
        if config.step.is_nan()
            || config.step <= 0.0
            || config.car_density.is_nan()
            || config.car_density <= 0.0
        {
            return invalid(
                "scene step / car density",
                format!("{} / {}", config.step, config.car_density),
            );
        }
        if config.track_length.0 < 2 || config.track_length.0 > config.track_length.1 {
            return invalid("scene track length", format!("{:?}", config.track_length));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let camera = kitti_like_camera();
        let frames = config.frames;
        let road_end = frames as f64 * config.step + 60.0;
        let ground_y = config.camera_height;

        // Camera trajectory: along +z with a gentle sway and heading change.
        let world_from_cameras: Vec<WorldFromCamera> = (0..frames)
            .map(|i| {
                let s = i as f64;
                let centre = Vector3::new(0.4 * (s / 15.0).sin(), 0.0, s * config.step);
                WorldFromCamera::from_parts(rotation_about_y(0.02 * (s / 10.0).sin()), centre)
            })
            .collect();
        let camera_from_worlds: Vec<CameraFromWorld> =
            world_from_cameras.iter().map(|p| p.inverse()).collect();
        let centres: Vec<Point3<f64>> = world_from_cameras
            .iter()
            .map(|p| p.transform_point(&Point3::origin()))
            .collect();

        // Objects.
        let mut objects: Vec<SceneObject> = Vec::new();
        let car_dims = |rng: &mut ChaCha8Rng| {
            Dimensions::new(
                rng.random_range(1.4..1.65),
                rng.random_range(1.6..1.85),
                rng.random_range(3.7..4.6),
            )
        };
        let pair_z = rng.random_range(18.0..30.0);
        let push_static = |objects: &mut Vec<SceneObject>, b: Box3d| {
            let track_id = objects.len() as i64;
            objects.push(SceneObject {
                track_id,
                class: "Car".into(),
                moving: false,
                boxes_in_world: vec![b; frames],
            });
        };
        for side in [-1.0, 1.0] {
            let mut z = rng.random_range(6.0..12.0);
            while z < road_end {
                let d = car_dims(&mut rng);
                let centre_z = z + 0.5 * d.length;
                let near_pair = side > 0.0 && (centre_z - pair_z).abs() < 5.0;
                if !near_pair {
                    let x = side * rng.random_range(3.9..5.0);
                    let heading = if rng.random_bool(0.5) { -1.0 } else { 1.0 } * std::f64::consts::FRAC_PI_2;
                    let yaw = heading + rng.random_range(-0.08..0.08);
                    push_static(
                        &mut objects,
                        Box3d::new(Point3::new(x, ground_y, centre_z), d, yaw),
                    );
                }
                z += d.length + rng.random_range(1.5..9.0);
            }
        }
        // Two cars side by side, perpendicular to the road, 0.8–1.2 m apart.
        let gap = rng.random_range(0.8..1.2);
        for k in [-0.5, 0.5] {
            let d = car_dims(&mut rng);
            let z = pair_z + k * (1.8 + gap);
            push_static(
                &mut objects,
                Box3d::new(Point3::new(6.5, ground_y, z), d, rng.random_range(-0.05..0.05)),
            );
        }
        // Moving cars: one oncoming, one ahead in the ego lane.
        for (x, z0, speed, yaw) in [
            (
                -1.9,
                rng.random_range(40.0..70.0),
                -0.9,
                std::f64::consts::FRAC_PI_2,
            ),
            (
                0.1,
                rng.random_range(12.0..18.0),
                1.1 * config.step,
                -std::f64::consts::FRAC_PI_2,
            ),
        ] {
            let d = car_dims(&mut rng);
            let boxes_in_world = (0..frames)
                .map(|i| Box3d::new(Point3::new(x, ground_y, z0 + speed * i as f64), d, yaw))
                .collect();
            let track_id = objects.len() as i64;
            objects.push(SceneObject {
                track_id,
                class: "Car".into(),
                moving: true,
                boxes_in_world,
            });
        }

        // 2D labels per frame (projected ground truth, visible ones only).
        let mut boxes_per_frame: Vec<Vec<LabelledBox>> = Vec::with_capacity(frames);
        for f in 0..frames {
            let camera_from_camera: CameraFromCamera = camera_from_worlds[f].relabel(); // world is a y-down camera-style frame
            let mut boxes = Vec::new();
            for (o, object) in objects.iter().enumerate() {
                let b = object.boxes_in_world[f];
                let in_camera = b.transformed(&camera_from_camera);
                if in_camera.bottom_center.z < 2.0 || in_camera.bottom_center.z > config.max_depth {
                    continue;
                }
                let Some(bbox) = in_camera.project_to_image(&camera) else {
                    continue;
                };
                if bbox.height() < 12.0 || bbox.width() < 4.0 {
                    continue;
                }
                let mut probes: Vec<Point3<f64>> = b.corners().to_vec();
                probes.push(b.center());
                let seen = probes.iter().any(|p| {
                    camera
                        .project(&camera_from_worlds[f].transform_point(p))
                        .is_some_and(|px| camera.contains(&px))
                        && !objects.iter().enumerate().any(|(k, other)| {
                            k != o && segment_hits_box(&centres[f], p, &other.boxes_in_world[f])
                        })
                });
                if seen {
                    boxes.push(LabelledBox {
                        bbox,
                        class: object.class.clone(),
                        track_id: Some(object.track_id),
                    });
                }
            }
            boxes_per_frame.push(boxes);
        }

        // Surface samples.
        let mut samples: Vec<Sample> = Vec::new();
        for (o, object) in objects.iter().enumerate() {
            let b = object.boxes_in_world[0];
            let r = rotation_about_y(b.yaw);
            let Dimensions {
                height: h,
                width: w,
                length: l,
            } = b.dimensions;
            // The roof is seen rarely: a third of the density.
            let faces = [
                Face {
                    centre: Vector3::new(0.5 * l, -0.5 * h, 0.0),
                    normal: Vector3::x(),
                    u: Vector3::new(0.0, 0.5 * h, 0.0),
                    v: Vector3::new(0.0, 0.0, 0.5 * w),
                    density: 1.0,
                },
                Face {
                    centre: Vector3::new(-0.5 * l, -0.5 * h, 0.0),
                    normal: -Vector3::x(),
                    u: Vector3::new(0.0, 0.5 * h, 0.0),
                    v: Vector3::new(0.0, 0.0, 0.5 * w),
                    density: 1.0,
                },
                Face {
                    centre: Vector3::new(0.0, -0.5 * h, 0.5 * w),
                    normal: Vector3::z(),
                    u: Vector3::new(0.5 * l, 0.0, 0.0),
                    v: Vector3::new(0.0, 0.5 * h, 0.0),
                    density: 1.0,
                },
                Face {
                    centre: Vector3::new(0.0, -0.5 * h, -0.5 * w),
                    normal: -Vector3::z(),
                    u: Vector3::new(0.5 * l, 0.0, 0.0),
                    v: Vector3::new(0.0, 0.5 * h, 0.0),
                    density: 1.0,
                },
                Face {
                    centre: Vector3::new(0.0, -h, 0.0),
                    normal: -Vector3::y(),
                    u: Vector3::new(0.5 * l, 0.0, 0.0),
                    v: Vector3::new(0.0, 0.0, 0.5 * w),
                    density: 0.3,
                },
            ];
            for Face {
                centre,
                normal,
                u,
                v,
                density: factor,
            } in faces
            {
                let area = 4.0 * u.norm() * v.norm();
                let count = (area * config.car_density * factor).round() as usize;
                for _ in 0..count {
                    let (a, c): (f64, f64) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                    let inset = rng.random_range(0.0..0.15);
                    let local = centre + u * a + v * c - normal * inset;
                    samples.push(Sample {
                        position: b.bottom_center + r * local,
                        normal: Some(r * normal),
                        object: Some(o),
                        kind: if object.moving {
                            PointStatus::Dynamic
                        } else {
                            PointStatus::Static
                        },
                    });
                }
            }
        }
        for _ in 0..config.ground_points {
            let p = Point3::new(
                rng.random_range(-12.0..12.0),
                ground_y,
                rng.random_range(0.0..road_end),
            );
            samples.push(Sample {
                position: p,
                normal: None,
                object: None,
                kind: PointStatus::Ground,
            });
        }
        for side in [-1.0, 1.0] {
            let x = side * rng.random_range(12.0..15.0);
            let count = (road_end * 6.0 * config.building_density).round() as usize;
            for _ in 0..count {
                let p = Point3::new(
                    x,
                    ground_y - rng.random_range(0.0..6.0),
                    rng.random_range(0.0..road_end + 20.0),
                );
                samples.push(Sample {
                    position: p,
                    normal: Some(Vector3::x() * -side),
                    object: None,
                    kind: PointStatus::Static,
                });
            }
        }

        // Observations.
        let mut points: Vec<ScenePoint> = Vec::new();
        let mut point_objects: Vec<Option<usize>> = Vec::new();
        for sample in samples {
            let mut visible: Vec<(usize, Point2<f64>)> = Vec::new();
            for f in 0..frames {
                let position = match sample.object {
                    Some(o) => {
                        let object = &objects[o];
                        let (b0, bf) = (object.boxes_in_world[0], object.boxes_in_world[f]);
                        sample.position + (bf.bottom_center - b0.bottom_center)
                    }
                    None => sample.position,
                };
                let in_camera = camera_from_worlds[f].transform_point(&position);
                if in_camera.z < 1.0 || in_camera.z > config.max_depth {
                    continue;
                }
                let Some(pixel) = camera.project(&in_camera) else {
                    continue;
                };
                if !camera.contains(&pixel) {
                    continue;
                }
                if sample
                    .normal
                    .is_some_and(|n| n.dot(&(centres[f] - position)) <= 0.0)
                {
                    continue;
                }
                let hidden = objects.iter().enumerate().any(|(k, other)| {
                    Some(k) != sample.object
                        && segment_hits_box(&centres[f], &position, &other.boxes_in_world[f])
                });
                if !hidden {
                    visible.push((f, pixel));
                }
            }
            // A contiguous window of the visible frames, as a feature track would give.
            if visible.len() < config.track_length.0 {
                continue;
            }
            let length = rng
                .random_range(config.track_length.0..=config.track_length.1)
                .min(visible.len());
            let start = rng.random_range(0..=visible.len() - length);
            let observations: Vec<PointObservation> = visible[start..start + length]
                .iter()
                .map(|&(frame, pixel)| {
                    let pixel = pixel
                        + nalgebra::Vector2::new(gaussian(&mut rng), gaussian(&mut rng)) * config.pixel_noise;
                    let box_index = boxes_per_frame[frame]
                        .iter()
                        .enumerate()
                        .filter(|(_, b)| b.bbox.contains(&pixel))
                        .max_by(|a, b| a.1.bbox.y2.total_cmp(&b.1.bbox.y2))
                        .map(|(i, _)| i);
                    PointObservation {
                        frame,
                        pixel,
                        box_index,
                    }
                })
                .collect();
            let noise = Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng))
                * config.position_noise;
            let (position, status) = match sample.kind {
                PointStatus::Dynamic => {
                    // Triangulating a moving point gives a meaningless position near the object's track.
                    let drift = Vector3::new(
                        gaussian(&mut rng),
                        0.3 * gaussian(&mut rng),
                        3.0 * gaussian(&mut rng),
                    );
                    let status = if rng.random_bool(config.dynamic_detection) {
                        PointStatus::Dynamic
                    } else {
                        PointStatus::Static
                    };
                    (sample.position + drift, status)
                }
                PointStatus::Ground => {
                    let status = if rng.random_bool(config.ground_leak) {
                        PointStatus::Static
                    } else {
                        PointStatus::Ground
                    };
                    (sample.position + noise, status)
                }
                PointStatus::Static => (sample.position + noise, PointStatus::Static),
            };
            point_objects.push(sample.object);
            points.push(ScenePoint {
                position_in_world: position,
                observations,
                status,
                reprojection_rmse: config.pixel_noise,
                intensity: 128,
            });
        }
        let reconstruction = Reconstruction {
            camera,
            frames: camera_from_worlds
                .iter()
                .enumerate()
                .map(|(index, &p)| ReconstructedFrame {
                    index,
                    camera_from_world: Some(p),
                })
                .collect(),
            points,
            ground_plane: Some(Plane {
                normal: Unit::new_normalize(-Vector3::y()),
                offset: ground_y,
            }),
            scale_source: ScaleSource::GivenPoses,
        };
        Ok(Self {
            reconstruction,
            boxes_per_frame,
            objects,
            point_objects,
        })
    }

    /// Whether the object with this label track id moves (`false` for unknown ids).
    pub fn is_moving(&self, track_id: Option<i64>) -> bool {
        self.objects
            .iter()
            .any(|o| Some(o.track_id) == track_id && o.moving)
    }

    /// Bird's-eye-view distance from `point` to the nearest camera centre, metres.
    pub fn distance_to_trajectory(&self, point: &Point3<f64>) -> f64 {
        self.reconstruction
            .frames
            .iter()
            .filter_map(|f| f.camera_from_world)
            .map(|p| {
                let c = p.inverse().transform_point(&Point3::origin());
                ((c.x - point.x).powi(2) + (c.z - point.z).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// One pseudo box to evaluate, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldPseudoBox {
    /// The fitted box.
    pub fit: FittedBox,
    /// Ranking score (the point count).
    pub score: f64,
}

/// Quality of pseudo boxes against a synthetic scene's static cars.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PseudoQuality {
    /// Static ground-truth cars within the range.
    pub static_cars: usize,
    /// Complete pseudo boxes within the range.
    pub complete_boxes: usize,
    /// Ground-truth cars that some complete box overlaps (the denominator of the AP).
    pub complete_targets: usize,
    /// BEV AP at IoU 0.5 of the complete boxes (all-point interpolation, ranked by score) against the ground-truth
    /// cars they overlap; IoU in BEV is the same for yaw and yaw + π.
    pub complete_ap_bev50: f64,
    /// Median 3D centre error of the complete boxes matched at BEV IoU 0.5, metres.
    pub complete_median_centre_error: f64,
    /// Median yaw error modulo π of those boxes, degrees.
    pub complete_median_yaw_error_deg: f64,
    /// Fraction of static cars within range that any pseudo box (complete or not) matches at BEV IoU 0.5.
    pub recall_all_bev50: f64,
}

fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Scores pseudo boxes against the static cars of `scene` within `range` metres of the trajectory.
pub fn evaluate(scene: &SyntheticScene, pseudo: &[WorldPseudoBox], range: f64) -> PseudoQuality {
    let truth: Vec<Box3d> = scene
        .objects
        .iter()
        .filter(|o| !o.moving)
        .map(|o| o.boxes_in_world[0])
        .filter(|b| scene.distance_to_trajectory(&b.bottom_center) <= range)
        .collect();
    let in_range: Vec<&WorldPseudoBox> = pseudo
        .iter()
        .filter(|p| scene.distance_to_trajectory(&p.fit.box_in_world.bottom_center) <= range)
        .collect();
    let mut complete: Vec<&WorldPseudoBox> = in_range.iter().copied().filter(|p| p.fit.complete).collect();
    complete.sort_by(|a, b| b.score.total_cmp(&a.score));
    let targets: Vec<usize> = (0..truth.len())
        .filter(|&g| {
            complete
                .iter()
                .any(|p| bev_iou(&p.fit.box_in_world, &truth[g]) > 0.0)
        })
        .collect();
    let mut matched = vec![false; truth.len()];
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut curve: Vec<(f64, f64)> = Vec::new();
    let (mut centre_errors, mut yaw_errors) = (Vec::new(), Vec::new());
    for p in &complete {
        let best = (0..truth.len())
            .filter(|&g| !matched[g])
            .map(|g| (g, bev_iou(&p.fit.box_in_world, &truth[g])))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((g, iou)) if iou >= 0.5 => {
                matched[g] = true;
                tp += 1;
                centre_errors.push((p.fit.box_in_world.center() - truth[g].center()).norm());
                yaw_errors.push(angle_distance_mod_pi(p.fit.box_in_world.yaw, truth[g].yaw).to_degrees());
            }
            _ => fp += 1,
        }
        curve.push((
            tp as f64 / targets.len().max(1) as f64,
            tp as f64 / (tp + fp) as f64,
        ));
    }
    // All-point interpolated AP.
    let mut ap = 0.0;
    let mut previous_recall = 0.0;
    for (k, &(recall, _)) in curve.iter().enumerate() {
        let precision = curve[k..].iter().map(|c| c.1).fold(0.0, f64::max);
        ap += (recall - previous_recall) * precision;
        previous_recall = recall;
    }
    let recalled = truth
        .iter()
        .filter(|g| in_range.iter().any(|p| bev_iou(&p.fit.box_in_world, g) >= 0.5))
        .count();
    PseudoQuality {
        static_cars: truth.len(),
        complete_boxes: complete.len(),
        complete_targets: targets.len(),
        complete_ap_bev50: if targets.is_empty() { 0.0 } else { ap },
        complete_median_centre_error: median(centre_errors),
        complete_median_yaw_error_deg: median(yaw_errors),
        recall_all_bev50: recalled as f64 / truth.len().max(1) as f64,
    }
}
