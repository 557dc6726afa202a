//! The scene of one sequence: road, static street furniture, vehicles with their motion, and the ego trajectory.
//!
//! Everything is drawn from one ChaCha8 stream per sequence, in a fixed order, so a sequence depends only on the
//! config and its index. The [`SceneKind`] selects the ego speed profile and the traffic (the urban traffic
//! here, the traffic jam in `jam`); the road and the street furniture are built the same way for both.

use ba2det_geom::Dimensions;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::kitti::ObjectClass;

use super::config::{SceneKind, SynthConfig};
use super::jam;
use super::mesh::{Material, Mesh};
use super::raster::Light;
use super::road::{KERB, KERB_HEIGHT, LANE, PARKING_CENTER, Road};
use super::texture::{TextureSet, tex};
use super::timeline::Timeline;
use super::vehicle::{VehicleModel, build_model, sample_class, sample_dimensions};

/// Length of road per static-scene chunk (the unit of view culling), metres.
const CHUNK_LENGTH: f64 = 12.0;
/// Lateral centre of the ego lane.
pub(crate) const EGO_LANE: f64 = 1.5 * LANE;

/// A piece of the static scene with its bounds.
#[derive(Debug, Clone)]
pub(crate) struct Chunk {
    /// Triangles in the road frame.
    pub mesh: Mesh,
    /// Lower corner of the bounds.
    pub lo: Point3<f64>,
    /// Upper corner of the bounds.
    pub hi: Point3<f64>,
}

/// How a vehicle moves.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Motion {
    /// Standing on a parking strip.
    Parked {
        s: f64,
        lateral: f64,
        reversed: bool,
        yaw: f64,
    },
    /// Driving in a lane at constant speed (`reversed`: oncoming).
    Lane {
        s0: f64,
        speed: f64,
        lateral: f64,
        reversed: bool,
    },
    /// Driving ahead of the ego car in its lane, the gap varying smoothly with the ego position.
    Leader {
        gap: f64,
        swing: f64,
        wavelength: f64,
        phase: f64,
    },
    /// Queued in a lane: at arc length `s0 ± profile(t + lag)` (`−` when `reversed`: oncoming), where
    /// `profile` indexes [`Scene::profiles`] (0: the ego car's); `moving`: whether it moves within the sequence.
    Queue {
        profile: usize,
        lag: f64,
        s0: f64,
        lateral: f64,
        reversed: bool,
        moving: bool,
    },
}

/// One vehicle of the scene.
#[derive(Debug, Clone)]
pub(crate) struct Vehicle {
    /// Class.
    pub class: ObjectClass,
    /// Box size.
    pub dims: Dimensions,
    /// Geometry in the object frame.
    pub model: VehicleModel,
    /// Motion.
    pub motion: Motion,
}

impl Vehicle {
    /// Whether the vehicle moves during the sequence.
    pub(crate) fn moving(&self) -> bool {
        match self.motion {
            Motion::Parked { .. } => false,
            Motion::Queue { moving, .. } => moving,
            Motion::Lane { .. } | Motion::Leader { .. } => true,
        }
    }
}

/// The ego car's position along the road in every frame, and its lateral wobble.
#[derive(Debug, Clone)]
pub(crate) struct Ego {
    /// Arc length per frame.
    pub s: Vec<f64>,
    amplitude: f64,
    wavelength: f64,
    phase: f64,
    height: f64,
}

impl Ego {
    fn lateral(&self, s: f64) -> (f64, f64) {
        let k = std::f64::consts::TAU / self.wavelength;
        let arg = k * s + self.phase;
        (
            EGO_LANE + self.amplitude * arg.sin(),
            self.amplitude * k * arg.cos(),
        )
    }
}

/// Exposure and colour balance of a sequence.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Exposure {
    /// Per-sequence gain.
    pub gain: f64,
    /// Per-channel white balance.
    pub balance: [f64; 3],
    /// Relative amplitude of the slow auto-exposure drift.
    pub drift: f64,
    /// Its period, seconds.
    pub period: f64,
    /// Its phase.
    pub phase: f64,
}

impl Exposure {
    /// The gain at time `t` seconds.
    pub(crate) fn at(&self, t: f64) -> f64 {
        self.gain * (1.0 + self.drift * (std::f64::consts::TAU * t / self.period + self.phase).sin())
    }
}

/// The whole scene of one sequence.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    /// Centre line.
    pub road: Road,
    /// Static geometry.
    pub chunks: Vec<Chunk>,
    /// Vehicles; index `k` has track id `k`.
    pub vehicles: Vec<Vehicle>,
    /// Ego trajectory.
    pub ego: Ego,
    /// Lighting.
    pub light: Light,
    /// Exposure.
    pub exposure: Exposure,
    /// Textures.
    pub textures: TextureSet,
    /// Seed of the per-pixel sensor noise.
    pub noise_seed: u32,
    /// Speed profiles of the queues ([`Motion::Queue`]); empty in the urban scene.
    pub profiles: Vec<Timeline>,
    /// Frame rate.
    pub fps: f64,
}

/// The ego speed per frame: random knots every few seconds within `[min, max]`, smoothly interpolated, and for
/// a stop sequence an envelope that brakes to zero, holds, and pulls away.
fn speed_profile(rng: &mut ChaCha8Rng, config: &SynthConfig, stop: bool) -> Vec<f64> {
    let n = config.frames;
    let dt = 1.0 / config.fps;
    let knot_every = 3.0;
    let knots: Vec<f64> = (0..((n as f64 * dt / knot_every) as usize + 3))
        .map(|_| rng.random_range(config.min_speed..=config.max_speed))
        .collect();
    let duration = n as f64 * dt;
    let (stop_a, stop_b) = (0.35 * duration, 0.65 * duration);
    let ramp = (0.15 * duration).min(2.5).max(dt);
    (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let f = t / knot_every;
            let k = f.floor() as usize;
            let x = f - k as f64;
            let smooth = x * x * (3.0 - 2.0 * x);
            let v = knots[k] + (knots[k + 1] - knots[k]) * smooth;
            if !stop {
                return v;
            }
            let envelope = if t < stop_a - ramp || t > stop_b + ramp {
                1.0
            } else if t <= stop_a {
                (stop_a - t) / ramp
            } else if t >= stop_b {
                (t - stop_b) / ramp
            } else {
                0.0
            };
            v * envelope.clamp(0.0, 1.0)
        })
        .collect()
}

impl Scene {
    /// Generates sequence `index` of `config`.
    pub(crate) fn generate(config: &SynthConfig, index: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(index as u64 + 1);
        let stop = config.is_stop_sequence(index);
        let dt = 1.0 / config.fps;

        // Ego trajectory, frame 0 at s = 0. Urban: integrate the speed (trapezoidal); traffic jam: the
        // stop-and-go profile that the same-direction queues follow too.
        let mut profiles = Vec::new();
        let s = match config.scene {
            SceneKind::Urban => {
                let speeds = speed_profile(&mut rng, config, stop);
                let mut s = Vec::with_capacity(config.frames);
                let mut pos = 0.0;
                for i in 0..config.frames {
                    if i > 0 {
                        pos += 0.5 * (speeds[i - 1] + speeds[i]) * dt;
                    }
                    s.push(pos);
                }
                s
            }
            SceneKind::TrafficJam => {
                let ego = jam::ego_timeline(&mut rng, config);
                let s = (0..config.frames).map(|i| ego.s_at(i as f64 * dt)).collect();
                profiles.push(ego);
                s
            }
        };
        let ego = Ego {
            s,
            amplitude: rng.random_range(0.05..0.2),
            wavelength: rng.random_range(60.0..120.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
            height: config.camera_height,
        };
        let s_end = ego.s.last().copied().unwrap_or(0.0);
        let road = Road::generate(
            &mut rng,
            -400.0,
            s_end + config.view_distance + 800.0,
            config.max_curvature,
        );

        let elevation: f64 = rng.random_range(0.45..1.05);
        let azimuth: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let ambient = rng.random_range(0.5..0.6);
        let light = Light {
            to_sun: Vector3::new(
                elevation.cos() * azimuth.sin(),
                -elevation.sin(),
                elevation.cos() * azimuth.cos(),
            ),
            ambient,
            diffuse: (0.97 - ambient) / elevation.sin().max(0.5),
        };
        let exposure = Exposure {
            gain: rng.random_range(-0.25f64..0.2).exp(),
            balance: [
                1.0 + rng.random_range(-0.04..0.04),
                1.0,
                1.0 + rng.random_range(-0.05..0.05),
            ],
            drift: rng.random_range(0.0..0.04),
            period: rng.random_range(6.0..14.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
        };
        let textures = TextureSet::generate(&mut rng);
        let noise_seed: u32 = rng.random();

        let s_lo = -30.0;
        let s_hi = s_end + config.view_distance + 10.0;
        let chunks = build_static(&road, &mut rng, s_lo, s_hi);
        let vehicles = match config.scene {
            SceneKind::Urban => build_vehicles(&ego, &mut rng, config, s_lo, s_hi),
            SceneKind::TrafficJam => jam::build_vehicles(&ego, &mut rng, config, &mut profiles, s_lo, s_hi),
        };
        Self {
            road,
            chunks,
            vehicles,
            ego,
            light,
            exposure,
            textures,
            noise_seed,
            profiles,
            fps: config.fps,
        }
    }

    /// Number of frames.
    pub(crate) fn frames(&self) -> usize {
        self.ego.s.len()
    }

    /// The camera pose in the road frame at frame `i` (x right, y down, z along the view).
    pub(crate) fn road_from_camera(&self, i: usize) -> Isometry3<f64> {
        let s = self.ego.s[i.min(self.ego.s.len().saturating_sub(1))];
        let (lateral, slope) = self.ego.lateral(s);
        let (_, _, heading) = self.road.at(s);
        let p = self.road.point(s, lateral, self.ego.height);
        let yaw = heading + slope.atan();
        Isometry3::from_parts(
            Translation3::from(p.coords),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
        )
    }

    /// The pose of vehicle `k` in the road frame at frame `i`.
    pub(crate) fn road_from_object(&self, k: usize, i: usize) -> Isometry3<f64> {
        let t = i as f64 / self.fps;
        match self.vehicles[k].motion {
            Motion::Parked {
                s,
                lateral,
                reversed,
                yaw,
            } => self.road.road_from_object(s, lateral, reversed, yaw),
            Motion::Lane {
                s0,
                speed,
                lateral,
                reversed,
            } => {
                let s = s0 + if reversed { -speed * t } else { speed * t };
                self.road.road_from_object(s, lateral, reversed, 0.0)
            }
            Motion::Leader {
                gap,
                swing,
                wavelength,
                phase,
            } => {
                let ego = self.ego.s[i.min(self.ego.s.len().saturating_sub(1))];
                let s = ego + gap + swing * (std::f64::consts::TAU * ego / wavelength + phase).sin();
                self.road.road_from_object(s, EGO_LANE, false, 0.0)
            }
            Motion::Queue {
                profile,
                lag,
                s0,
                lateral,
                reversed,
                ..
            } => {
                let driven = self.profiles.get(profile).map_or(0.0, |p| p.s_at(t + lag));
                let s = s0 + if reversed { -driven } else { driven };
                self.road.road_from_object(s, lateral, reversed, 0.0)
            }
        }
    }
}

fn pale(rng: &mut ChaCha8Rng) -> [f32; 3] {
    let base: f32 = rng.random_range(0.85..1.0);
    [
        base * rng.random_range(0.93..1.0),
        base * rng.random_range(0.93..1.0),
        base * rng.random_range(0.9..1.0),
    ]
}

/// Builds the static scene between `s_lo` and `s_hi`: road surface with markings, kerbs, pavements, verges,
/// buildings, hedges, trees, street lights and signs on both sides.
fn build_static(road: &Road, rng: &mut ChaCha8Rng, s_lo: f64, s_hi: f64) -> Vec<Chunk> {
    let n_chunks = ((s_hi - s_lo) / CHUNK_LENGTH).ceil().max(1.0) as usize;
    let mut meshes = vec![Mesh::default(); n_chunks];
    let chunk_of = |s: f64| (((s - s_lo) / CHUNK_LENGTH).floor().max(0.0) as usize).min(n_chunks - 1);
    let up = -Vector3::y();

    // Road surface: strips between the marking edges, 1.5 m long (dashes are 3 m with 6 m gaps).
    #[derive(Clone, Copy, PartialEq)]
    enum Strip {
        Asphalt,
        Parking,
        Solid,
        Dashed,
    }
    let markings = [
        (-0.1, 0.05, Strip::Solid),
        (0.1, 0.05, Strip::Solid),
        (-LANE, 0.06, Strip::Dashed),
        (LANE, 0.06, Strip::Dashed),
        (-2.0 * LANE, 0.075, Strip::Solid),
        (2.0 * LANE, 0.075, Strip::Solid),
    ];
    let mut edges: Vec<(f64, Strip)> = vec![(-KERB, Strip::Parking)];
    let mut sorted = markings;
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (c, hw, kind) in sorted {
        let after = if c.abs() > 1.5 * LANE {
            if c > 0.0 { Strip::Parking } else { Strip::Asphalt }
        } else {
            Strip::Asphalt
        };
        edges.push((c - hw, kind));
        edges.push((c + hw, after));
    }
    edges.push((KERB, Strip::Asphalt));
    // edges[i] = (start lateral, kind of the strip starting there); the left parking strip is the first.
    let asphalt = Material::lit(tex::ASPHALT, [1.0; 3]);
    let parking = Material::lit(tex::ASPHALT, [0.9, 0.9, 0.93]);
    let paint = Material::lit(tex::PAINT, [1.0; 3]);
    let step = 1.5;
    let mut s = (s_lo / step).floor() * step;
    while s < s_hi {
        let (sa, sb) = (s, s + step);
        let dash_on = ((sa / step).round() as i64).rem_euclid(6) < 2;
        let m = &mut meshes[chunk_of(sa)];
        for i in 0..edges.len() - 1 {
            let (la, kind) = edges[i];
            let lb = edges[i + 1].0;
            let mat = match kind {
                Strip::Asphalt => asphalt,
                Strip::Parking => parking,
                Strip::Solid => paint,
                Strip::Dashed => {
                    if dash_on {
                        paint
                    } else {
                        asphalt
                    }
                }
            };
            let pts = [
                road.point(sa, la, 0.0),
                road.point(sa, lb, 0.0),
                road.point(sb, lb, 0.0),
                road.point(sb, la, 0.0),
            ];
            m.polygon_metric(&pts, &[[la, sa], [lb, sa], [lb, sb], [la, sb]], up, mat);
        }
        s = sb;
    }

    // Kerbs, pavements and verges, 3 m long pieces.
    let kerb = Material::lit(tex::KERB, [1.0; 3]);
    let paving = Material::lit(tex::PAVING, [1.0; 3]);
    let verge = Material::lit(tex::LEAVES, [0.75, 0.8, 0.55]);
    let pavement_width = [rng.random_range(3.0..4.5), rng.random_range(3.0..4.5)];
    let step = 3.0;
    let mut s = (s_lo / step).floor() * step;
    while s < s_hi {
        let (sa, sb) = (s, s + step);
        let m = &mut meshes[chunk_of(sa)];
        for (side, sign) in [(0usize, -1.0f64), (1, 1.0)] {
            let pw = pavement_width[side];
            let l = |d: f64| sign * (KERB + d);
            let h = KERB_HEIGHT;
            // Kerb face, facing the road.
            let (_, _, hd) = road.at(0.5 * (sa + sb));
            let towards_road = Vector3::new(-sign * hd.cos(), 0.0, sign * hd.sin());
            m.polygon_metric(
                &[
                    road.point(sa, l(0.0), 0.0),
                    road.point(sb, l(0.0), 0.0),
                    road.point(sb, l(0.0), h),
                    road.point(sa, l(0.0), h),
                ],
                &[[sa, 0.0], [sb, 0.0], [sb, h], [sa, h]],
                towards_road,
                kerb,
            );
            for (d0, d1, mat) in [(0.0, 0.25, kerb), (0.25, pw, paving), (pw, pw + 30.0, verge)] {
                let (la, lb) = (l(d0), l(d1));
                m.polygon_metric(
                    &[
                        road.point(sa, la, h),
                        road.point(sa, lb, h),
                        road.point(sb, lb, h),
                        road.point(sb, la, h),
                    ],
                    &[[la, sa], [lb, sa], [lb, sb], [la, sb]],
                    up,
                    mat,
                );
            }
        }
        s = sb;
    }

    for (side, sign) in [(0usize, -1.0f64), (1, 1.0)] {
        let pw = pavement_width[side];
        // Buildings and hedges.
        let mut s = s_lo - 20.0;
        while s < s_hi + 20.0 {
            if rng.random_bool(0.18) {
                let gap = rng.random_range(4.0..12.0);
                let height = rng.random_range(0.9..1.6);
                let frame = road.road_from_local(s + 0.5 * gap, sign * (KERB + pw + 0.6));
                let mut hedge = Mesh::default();
                hedge.cuboid(
                    Point3::new(-0.4, -(KERB_HEIGHT + height), -0.5 * gap),
                    Point3::new(0.4, -KERB_HEIGHT, 0.5 * gap),
                    Material::lit(tex::LEAVES, [0.8, 0.9, 0.8]),
                );
                meshes[chunk_of(s)].append(hedge.transformed(&frame));
                s += gap;
                continue;
            }
            let width = rng.random_range(8.0..16.0);
            let setback = rng.random_range(0.0..3.0);
            let floors = rng.random_range(2..=6);
            let height = floors as f64 * 3.2;
            let facade = Material::lit(tex::FACADE0 + rng.random_range(0..tex::FACADES), pale(rng));
            let roof = Material::lit(tex::ROOF, [1.0; 3]);
            let u_off = rng.random_range(0.0..12.8);
            let v_off = (3 - (floors - 1) % 4) as f64 * 3.2;
            let (lf, lb) = (sign * (KERB + pw + setback), sign * (KERB + pw + setback + 12.0));
            let (sa, sb) = (s, s + width);
            let (b, t) = (KERB_HEIGHT, KERB_HEIGHT + height);
            let m = &mut meshes[chunk_of(0.5 * (sa + sb))];
            let (_, _, hd) = road.at(0.5 * (sa + sb));
            let towards_road = Vector3::new(-sign * hd.cos(), 0.0, sign * hd.sin());
            // Front facade: u along the street, v from the roof line down.
            let (u0, u1) = if sign > 0.0 {
                (u_off, u_off + width)
            } else {
                (u_off + width, u_off)
            };
            m.polygon_metric(
                &[
                    road.point(sa, lf, b),
                    road.point(sb, lf, b),
                    road.point(sb, lf, t),
                    road.point(sa, lf, t),
                ],
                &[
                    [u0, v_off + height],
                    [u1, v_off + height],
                    [u1, v_off],
                    [u0, v_off],
                ],
                towards_road,
                facade,
            );
            // Side walls (facing along the street), the same facade.
            for (sx, dir) in [(sa, -1.0), (sb, 1.0)] {
                let (_, _, h) = road.at(sx);
                let normal = Vector3::new(dir * h.sin(), 0.0, dir * h.cos());
                m.polygon_metric(
                    &[
                        road.point(sx, lf, b),
                        road.point(sx, lb, b),
                        road.point(sx, lb, t),
                        road.point(sx, lf, t),
                    ],
                    &[
                        [0.0, v_off + height],
                        [12.0, v_off + height],
                        [12.0, v_off],
                        [0.0, v_off],
                    ],
                    normal,
                    facade,
                );
            }
            m.polygon_metric(
                &[
                    road.point(sa, lf, t),
                    road.point(sb, lf, t),
                    road.point(sb, lb, t),
                    road.point(sa, lb, t),
                ],
                &[[sa, lf], [sb, lf], [sb, lb], [sa, lb]],
                up,
                roof,
            );
            s = sb + rng.random_range(0.0..0.6);
        }

        // Trees on the pavement.
        let bark = Material::lit(tex::BARK, [1.0; 3]);
        let leaves = Material::lit(tex::LEAVES, [1.0; 3]);
        let mut s = s_lo + rng.random_range(0.0..10.0);
        while s < s_hi {
            if rng.random_bool(0.6) {
                let frame = road.road_from_local(s, sign * (KERB + 1.1));
                let mut tree = Mesh::default();
                let trunk = rng.random_range(2.2..3.0);
                let r = rng.random_range(0.12..0.2);
                tree.cylinder_y(0.0, 0.0, r, KERB_HEIGHT, KERB_HEIGHT + trunk + 0.5, 7, bark);
                let radii = Vector3::new(
                    rng.random_range(1.3..2.0),
                    rng.random_range(1.4..2.2),
                    rng.random_range(1.3..2.0),
                );
                let center = Point3::new(0.0, -(KERB_HEIGHT + trunk + radii.y * 0.8), 0.0);
                tree.blob(center, radii, rng.random(), leaves);
                meshes[chunk_of(s)].append(tree.transformed(&frame));
            }
            s += rng.random_range(9.0..18.0);
        }

        // Street lights at the kerb.
        let metal = Material::lit(tex::METAL, [1.0; 3]);
        let mut s = s_lo + rng.random_range(0.0..30.0);
        while s < s_hi {
            let frame = road.road_from_local(s, sign * (KERB + 0.4));
            let mut pole = Mesh::default();
            pole.cylinder_y(0.0, 0.0, 0.09, KERB_HEIGHT, 7.5, 6, metal);
            let towards = -sign;
            let (xa, xb) = if towards > 0.0 { (0.0, 1.9) } else { (-1.9, 0.0) };
            pole.cuboid(Point3::new(xa, -7.4, -0.06), Point3::new(xb, -7.25, 0.06), metal);
            let (la, lb) = if towards > 0.0 { (1.3, 2.0) } else { (-2.0, -1.3) };
            pole.cuboid(
                Point3::new(la, -7.3, -0.22),
                Point3::new(lb, -7.1, 0.22),
                Material::emissive(tex::HEADLIGHT),
            );
            meshes[chunk_of(s)].append(pole.transformed(&frame));
            s += rng.random_range(26.0..36.0);
        }

        // Traffic signs facing the oncoming ego traffic.
        let mut s = s_lo + rng.random_range(5.0..40.0);
        while s < s_hi {
            let frame = road.road_from_local(s, sign * (KERB + 0.7));
            let mut sign_mesh = Mesh::default();
            sign_mesh.cylinder_y(0.0, 0.0, 0.04, KERB_HEIGHT, 2.75, 6, metal);
            let face = Material::lit(tex::SIGN0 + rng.random_range(0..tex::SIGNS), [1.0; 3]).two_sided();
            let (y0, y1) = (-2.0, -2.7);
            sign_mesh.quad_unit(
                [
                    Point3::new(-0.35, y0, -0.06),
                    Point3::new(0.35, y0, -0.06),
                    Point3::new(0.35, y1, -0.06),
                    Point3::new(-0.35, y1, -0.06),
                ],
                -Vector3::z(),
                face,
            );
            sign_mesh.polygon_metric(
                &[
                    Point3::new(-0.35, y0, -0.05),
                    Point3::new(0.35, y0, -0.05),
                    Point3::new(0.35, y1, -0.05),
                    Point3::new(-0.35, y1, -0.05),
                ],
                &[[0.0, 0.0], [0.7, 0.0], [0.7, 0.7], [0.0, 0.7]],
                Vector3::z(),
                metal,
            );
            meshes[chunk_of(s)].append(sign_mesh.transformed(&frame));
            s += rng.random_range(35.0..90.0);
        }
    }

    meshes
        .into_iter()
        .filter_map(|mesh| {
            let (lo, hi) = mesh.bounds()?;
            Some(Chunk { mesh, lo, hi })
        })
        .collect()
}

/// Whether a vehicle at arc length `s` (metres) could be seen in frame `i`.
pub(crate) fn in_window(ego: &Ego, i: usize, s: f64, view: f64) -> bool {
    let e = ego.s[i];
    s > e - 25.0 && s < e + view + 5.0
}

/// Parked vehicles on both parking strips, then moving traffic: oncoming lanes, the overtaking lane and a leader
/// ahead of the ego car. Vehicles that are never near the view are dropped.
fn build_vehicles(
    ego: &Ego,
    rng: &mut ChaCha8Rng,
    config: &SynthConfig,
    s_lo: f64,
    s_hi: f64,
) -> Vec<Vehicle> {
    let mut vehicles = Vec::new();
    add_parked(&mut vehicles, rng, config.parked_density, s_lo, s_hi);
    let mut add = |rng: &mut ChaCha8Rng, class: ObjectClass, dims: Dimensions, motion: Motion| {
        push_vehicle(&mut vehicles, rng, class, dims, motion);
    };
    // Moving lanes: (lateral, oncoming, speed range, probability that the lane has traffic).
    let frames = ego.s.len();
    let lanes = [
        (-1.5 * LANE, true, (9.0, 14.0), 0.85),
        (-0.5 * LANE, true, (9.0, 14.0), 0.9),
        (0.5 * LANE, false, (13.5, 17.5), 0.85),
    ];
    for (lateral, reversed, (v_lo, v_hi), p_busy) in lanes {
        if !rng.random_bool(p_busy) {
            continue;
        }
        let speed = rng.random_range(v_lo..v_hi);
        let dir = if reversed { -1.0 } else { 1.0 };
        // Range of start positions that can reach the view at some frame.
        let mut lo = f64::MAX;
        let mut hi = f64::MIN;
        for i in 0..frames {
            let t = i as f64 / config.fps;
            lo = lo.min(ego.s[i] - 30.0 - dir * speed * t);
            hi = hi.max(ego.s[i] + config.view_distance + 10.0 - dir * speed * t);
        }
        let mut s = lo - rng.random_range(0.0..config.traffic_gap);
        while s < hi {
            let class = sample_class(rng, true);
            let dims = sample_dimensions(rng, &class);
            let s0 = s + 0.5 * dims.length;
            let visible = (0..frames).any(|i| {
                in_window(
                    ego,
                    i,
                    s0 + dir * speed * i as f64 / config.fps,
                    config.view_distance,
                )
            });
            let motion = Motion::Lane {
                s0,
                speed,
                lateral,
                reversed,
            };
            if visible {
                add(rng, class, dims, motion);
            } else {
                // Keep the random stream aligned whether or not the vehicle is kept.
                let _ = build_model(&class, &dims, rng);
            }
            s += dims.length + config.traffic_gap * rng.random_range(0.3..1.7);
        }
    }
    if rng.random_bool(0.6) {
        let class = sample_class(rng, true);
        let dims = sample_dimensions(rng, &class);
        let gap = rng.random_range(16.0..30.0) + 0.5 * dims.length;
        let motion = Motion::Leader {
            gap,
            swing: rng.random_range(2.0..6.0),
            wavelength: rng.random_range(150.0..250.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
        };
        add(rng, class, dims, motion);
    }
    vehicles
}

/// Builds the model of a vehicle (drawing its colour from `rng`) and adds it to `vehicles`.
pub(crate) fn push_vehicle(
    vehicles: &mut Vec<Vehicle>,
    rng: &mut ChaCha8Rng,
    class: ObjectClass,
    dims: Dimensions,
    motion: Motion,
) {
    let model = build_model(&class, &dims, rng);
    vehicles.push(Vehicle {
        class,
        dims,
        model,
        motion,
    });
}

/// Parked vehicles on both parking strips between `s_lo` and `s_hi`, `density` (0–1) of the strips taken: on the
/// right they face along the road, on the left mostly against it (as parked with the traffic).
pub(crate) fn add_parked(
    vehicles: &mut Vec<Vehicle>,
    rng: &mut ChaCha8Rng,
    density: f64,
    s_lo: f64,
    s_hi: f64,
) {
    for sign in [-1.0f64, 1.0] {
        let mut s = s_lo;
        while s < s_hi {
            if rng.random::<f64>() < density {
                let class = sample_class(rng, false);
                let dims = sample_dimensions(rng, &class);
                let center = s + 0.5 * dims.length;
                let lateral = sign * PARKING_CENTER + rng.random_range(-0.12..0.12);
                let reversed = if sign > 0.0 {
                    rng.random_bool(0.2)
                } else {
                    rng.random_bool(0.8)
                };
                let yaw = rng.random_range(-0.03..0.03);
                push_vehicle(
                    vehicles,
                    rng,
                    class,
                    dims,
                    Motion::Parked {
                        s: center,
                        lateral,
                        reversed,
                        yaw,
                    },
                );
                s += dims.length + rng.random_range(0.8..3.5);
            } else {
                s += rng.random_range(3.0..12.0);
            }
        }
    }
}
