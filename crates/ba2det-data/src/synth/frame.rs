//! Rendering one frame of a sequence and deriving its ground truth from the id buffer.

use ba2det_geom::polygon::{area, convex_hull, convex_intersection};
use ba2det_geom::{Box2d, Box3d, Dimensions, PinholeCamera, WorldFromCamera};
use image::RgbImage;
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use rayon::prelude::*;

use crate::kitti::{KittiObject, ObjectClass, TrackMeta, TrackedObject};

use super::SynthError;
use super::config::SynthConfig;
use super::noise::{gaussianish, hash32};
use super::raster::{self, NO_OBJECT, ScreenTri, View};
use super::scene::Scene;
use super::texture::tex;

/// Occluded fraction up to which an object counts as fully visible (KITTI occlusion level 0).
pub const FULLY_VISIBLE_MAX_OCCLUDED: f64 = 0.05;
/// Occluded fraction up to which an object counts as partly occluded (level 1); above it, largely (level 2).
pub const PARTLY_OCCLUDED_MAX_OCCLUDED: f64 = 0.5;

/// The full-size KITTI-like camera (`P2 = K [I | 0]`).
pub fn kitti_camera() -> PinholeCamera {
    PinholeCamera::kitti()
}

/// The KITTI occlusion level (0 fully visible, 1 partly, 2 largely occluded) of an object of which
/// `visible` of `unoccluded` pixels are seen.
pub fn occlusion_level(visible: u32, unoccluded: u32) -> i32 {
    if unoccluded == 0 {
        return 2;
    }
    let occluded = 1.0 - (visible as f64 / unoccluded as f64).min(1.0);
    if occluded <= FULLY_VISIBLE_MAX_OCCLUDED {
        0
    } else if occluded <= PARTLY_OCCLUDED_MAX_OCCLUDED {
        1
    } else {
        2
    }
}

/// The fraction of the projected 3D box (the convex hull of its projected outline) that lies outside the image,
/// in `[0, 1]`, rounded to hundredths.
pub fn truncation(box3d: &Box3d, camera: &PinholeCamera) -> f64 {
    let hull = convex_hull(&box3d.projected_outline(camera));
    let total = area(&hull);
    if total <= 0.0 {
        return 1.0;
    }
    let (w, h) = (camera.width as f64 - 0.5, camera.height as f64 - 0.5);
    let image = [
        Point2::new(-0.5, -0.5),
        Point2::new(w, -0.5),
        Point2::new(w, h),
        Point2::new(-0.5, h),
    ];
    let inside = area(&convex_intersection(&hull, &image));
    ((1.0 - inside / total).clamp(0.0, 1.0) * 100.0).round() / 100.0
}

/// Ground truth of one object in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectLabel {
    /// Track id (unique within the sequence).
    pub track_id: i64,
    /// Class.
    pub class: ObjectClass,
    /// Box of the visible pixels (inclusive pixel indices: `x1` is the leftmost visible column, `x2` the rightmost).
    pub box2d: Box2d,
    /// 3D box in this frame's camera frame.
    pub box3d: Box3d,
    /// Fraction of the projected 3D box outside the image.
    pub truncation: f64,
    /// KITTI occlusion level 0/1/2 (see [`occlusion_level`]).
    pub occlusion: i32,
    /// Pixels where the object is the nearest surface.
    pub visible_pixels: u32,
    /// Pixels the object would cover inside the image if nothing occluded it.
    pub unoccluded_pixels: u32,
    /// Whether the object moves during the sequence.
    pub moving: bool,
}

impl ObjectLabel {
    /// The KITTI tracking label line of this object in frame `frame`.
    pub fn to_tracked(&self, frame: u32) -> TrackedObject {
        let mut object = KittiObject::new_3d(self.class.clone(), self.box2d, &self.box3d);
        object.truncated = self.truncation;
        object.occluded = self.occlusion;
        TrackedObject {
            frame,
            track_id: self.track_id,
            object,
        }
    }
}

/// One rendered frame: the image, the object-id buffer and the ground truth.
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    /// Frame index within the sequence.
    pub index: usize,
    /// The camera image.
    pub image: RgbImage,
    /// Row-major object ids, one per pixel: 0 for the static scene and the sky, `track_id + 1` for a vehicle.
    pub object_ids: Vec<u32>,
    /// Labels of every object with at least `min_visible_pixels` visible pixels, by track id.
    pub objects: Vec<ObjectLabel>,
    /// The camera pose (world = camera frame of frame 0).
    pub world_from_camera: WorldFromCamera,
}

impl RenderedFrame {
    /// The track id of the vehicle seen at pixel `(x, y)`, if any.
    pub fn track_at(&self, x: u32, y: u32) -> Option<i64> {
        let i = (y as usize).checked_mul(self.image.width() as usize)? + x as usize;
        match self.object_ids.get(i) {
            Some(&id) if id != NO_OBJECT => Some(id as i64 - 1),
            _ => None,
        }
    }

    /// The share of the image covered by the union of the labelled objects' 2D boxes, in `[0, 1]` (how much of
    /// the view a 2D detector's boxes would mask).
    pub fn box_coverage(&self) -> f64 {
        let (w, h) = (self.image.width() as usize, self.image.height() as usize);
        if w == 0 || h == 0 {
            return 0.0;
        }
        let mut covered = vec![false; w * h];
        for o in &self.objects {
            let b = o.box2d;
            // Inclusive pixel indices, clamped to the image.
            let (x1, x2) = (b.x1.max(0.0) as usize, (b.x2.max(0.0) as usize).min(w - 1));
            let (y1, y2) = (b.y1.max(0.0) as usize, (b.y2.max(0.0) as usize).min(h - 1));
            for y in y1..=y2 {
                covered[y * w + x1..=y * w + x2].fill(true);
            }
        }
        covered.iter().filter(|&&c| c).count() as f64 / (w * h) as f64
    }

    /// The KITTI tracking labels of this frame.
    pub fn tracked_objects(&self) -> Vec<TrackedObject> {
        self.objects
            .iter()
            .map(|o| o.to_tracked(self.index as u32))
            .collect()
    }
}

/// Facts about one vehicle of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackInfo {
    /// Track id.
    pub track_id: i64,
    /// Class.
    pub class: ObjectClass,
    /// Size.
    pub dimensions: Dimensions,
    /// Whether it moves.
    pub moving: bool,
}

impl TrackInfo {
    /// The `meta/SSSS.json` entry.
    pub fn meta(&self) -> TrackMeta {
        TrackMeta {
            track_id: self.track_id,
            class: self.class.clone(),
            moving: self.moving,
        }
    }
}

/// Generates the frames of one sequence in memory, each independently of the others (so in any order and in
/// parallel, with identical results).
#[derive(Debug, Clone)]
pub struct SequenceGenerator {
    index: usize,
    camera: PinholeCamera,
    scene: Scene,
    camera0_from_road: Isometry3<f64>,
    view_distance: f64,
    noise_sigma: f64,
    min_visible_pixels: u32,
}

impl SequenceGenerator {
    /// Builds sequence `index` (0-based; the stop sequence, if configured, is index `config.sequences`).
    ///
    /// # Errors
    /// [`SynthError::InvalidConfig`] when the config does not validate or `index` is out of range.
    pub fn new(config: &SynthConfig, index: usize) -> Result<Self, SynthError> {
        config.validate()?;
        if index >= config.total_sequences() {
            return Err(SynthError::InvalidConfig {
                field: "sequence index",
                value: index.to_string(),
                reason: "beyond the configured sequences",
            });
        }
        let camera = kitti_camera().scaled(config.scale)?;
        let scene = Scene::generate(config, index);
        let camera0_from_road = scene.road_from_camera(0).inverse();
        Ok(Self {
            index,
            camera,
            scene,
            camera0_from_road,
            view_distance: config.view_distance,
            noise_sigma: config.noise_sigma,
            min_visible_pixels: config.min_visible_pixels.max(1),
        })
    }

    /// The KITTI sequence name, `SSSS`.
    pub fn name(&self) -> String {
        format!("{:04}", self.index)
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.scene.frames()
    }

    /// The camera (intrinsics and image size at the configured scale).
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// The camera pose of frame `frame` in the world frame (the camera frame of frame 0; y down).
    pub fn world_from_camera(&self, frame: usize) -> WorldFromCamera {
        WorldFromCamera::from_isometry(self.camera0_from_road * self.scene.road_from_camera(frame))
    }

    /// How far `point_in_world` (world = camera 0, y down) lies above the road surface (the flat plane `y = 0` of
    /// the road frame; kerbs and pavements are not part of it), metres: positive above, negative below.
    pub fn height_above_road(&self, point_in_world: &nalgebra::Point3<f64>) -> f64 {
        -(self.camera0_from_road.inverse() * point_in_world).y
    }

    /// Every vehicle of the sequence, by track id.
    pub fn tracks(&self) -> Vec<TrackInfo> {
        self.scene
            .vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| TrackInfo {
                track_id: k as i64,
                class: v.class.clone(),
                dimensions: v.dims,
                moving: v.moving(),
            })
            .collect()
    }

    /// The 3D box of track `track_id` at frame `frame` in the world frame (KITTI convention; world = camera 0),
    /// or `None` for an unknown track.
    pub fn box_in_world(&self, track_id: i64, frame: usize) -> Option<Box3d> {
        let k = usize::try_from(track_id)
            .ok()
            .filter(|&k| k < self.scene.vehicles.len())?;
        Some(self.box_in(&self.camera0_from_road, k, frame))
    }

    fn box_in(&self, frame_from_road: &Isometry3<f64>, k: usize, frame: usize) -> Box3d {
        let pose = frame_from_road * self.scene.road_from_object(k, frame);
        let heading = pose.rotation * Vector3::x();
        Box3d::new(
            Point3::from(pose.translation.vector),
            self.scene.vehicles[k].dims,
            (-heading.z).atan2(heading.x),
        )
    }

    /// Renders frame `frame`: image, id buffer and labels.
    ///
    /// # Errors
    /// [`SynthError::InvalidConfig`] when `frame` is beyond the sequence.
    pub fn render_frame(&self, frame: usize) -> Result<RenderedFrame, SynthError> {
        if frame >= self.frames() {
            return Err(SynthError::InvalidConfig {
                field: "frame index",
                value: frame.to_string(),
                reason: "beyond the sequence",
            });
        }
        let scene = &self.scene;
        let road_from_camera = scene.road_from_camera(frame);
        let camera_from_road = road_from_camera.inverse();
        let view = View {
            camera: &self.camera,
            far: self.view_distance,
            light: &scene.light,
        };
        // Front to back (vehicles, then static chunks, each nearest first) so that hidden surfaces mostly fail
        // the depth test before they are shaded. The order is a pure function of the frame.
        let distance = |p: Point3<f64>| (camera_from_road * p).coords.norm();
        let mut vehicle_order: Vec<(f64, usize, Isometry3<f64>)> = Vec::new();
        for (k, v) in scene.vehicles.iter().enumerate() {
            let road_from_object = scene.road_from_object(k, frame);
            let camera_from_object = camera_from_road * road_from_object;
            let r = 0.5 * v.dims.length + v.dims.height;
            if self.outside_view(
                &camera_from_object,
                &Point3::new(-r, -r, -r),
                &Point3::new(r, r, r),
            ) {
                continue;
            }
            vehicle_order.push((camera_from_object.translation.vector.norm(), k, road_from_object));
        }
        vehicle_order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut chunk_order: Vec<(f64, usize)> = scene
            .chunks
            .iter()
            .enumerate()
            .filter(|(_, c)| !self.outside_view(&camera_from_road, &c.lo, &c.hi))
            .map(|(i, c)| (distance(Point3::from((c.lo.coords + c.hi.coords) * 0.5)), i))
            .collect();
        chunk_order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut tris: Vec<ScreenTri> = Vec::with_capacity(16_384);
        let mut ranges = Vec::new();
        let mut shadows = Vec::new();
        for &(_, k, road_from_object) in &vehicle_order {
            let camera_from_object = camera_from_road * road_from_object;
            let start = tris.len();
            let model = &scene.vehicles[k].model;
            raster::project_mesh(
                &model.body.tris,
                &camera_from_object,
                &road_from_object,
                k as u32 + 1,
                &view,
                &mut tris,
            );
            ranges.push((k, start..tris.len()));
            raster::project_mesh(
                &model.shadow.tris,
                &camera_from_object,
                &road_from_object,
                NO_OBJECT,
                &view,
                &mut shadows,
            );
        }
        for &(_, i) in &chunk_order {
            let mesh = &scene.chunks[i].mesh;
            raster::project_mesh(
                &mesh.tris,
                &camera_from_road,
                &Isometry3::identity(),
                NO_OBJECT,
                &view,
                &mut tris,
            );
        }
        tris.extend(shadows);
        ranges.sort_by_key(|r| r.0);
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let buffers = raster::rasterize(&tris, &scene.textures, w, h);

        // Visible pixels per object, and their extent.
        let mut stats: Vec<(u32, u32, u32, u32, u32)> =
            vec![(0, u32::MAX, u32::MAX, 0, 0); scene.vehicles.len() + 1];
        for (i, &id) in buffers.ids.iter().enumerate() {
            if id == NO_OBJECT {
                continue;
            }
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            let s = &mut stats[id as usize];
            s.0 += 1;
            s.1 = s.1.min(x);
            s.2 = s.2.min(y);
            s.3 = s.3.max(x);
            s.4 = s.4.max(y);
        }
        let mut objects = Vec::new();
        for (k, range) in ranges {
            let (count, x1, y1, x2, y2) = stats[k + 1];
            // The box spans pixel centres x1..=x2, y1..=y2: a sliver one pixel wide or tall would be a box of
            // zero area, which no label file may hold; it is left unlabelled like any object too small to see.
            if count < self.min_visible_pixels || x1 == x2 || y1 == y2 {
                continue;
            }
            let unoccluded = raster::coverage(&tris[range], w, h);
            let box3d = self.box_in(&camera_from_road, k, frame);
            let vehicle = &scene.vehicles[k];
            objects.push(ObjectLabel {
                track_id: k as i64,
                class: vehicle.class.clone(),
                box2d: Box2d::new(x1 as f64, y1 as f64, x2 as f64, y2 as f64),
                box3d,
                truncation: truncation(&box3d, &self.camera),
                occlusion: occlusion_level(count, unoccluded),
                visible_pixels: count,
                unoccluded_pixels: unoccluded,
                moving: vehicle.moving(),
            });
        }
        let image = self.develop(&buffers, &road_from_camera, frame);
        Ok(RenderedFrame {
            index: frame,
            image,
            object_ids: buffers.ids,
            objects,
            world_from_camera: WorldFromCamera::from_isometry(self.camera0_from_road * road_from_camera),
        })
    }

    /// Whether the axis-aligned box `[lo, hi]` (in a frame mapped to the camera by `camera_from_local`) is
    /// entirely outside the view frustum.
    fn outside_view(&self, camera_from_local: &Isometry3<f64>, lo: &Point3<f64>, hi: &Point3<f64>) -> bool {
        let k = &self.camera.intrinsics;
        let (w, h) = (self.camera.width as f64, self.camera.height as f64);
        let (right, left) = ((w - 0.5 - k.cx) / k.fx, (k.cx + 0.5) / k.fx);
        let (bottom, top) = ((h - 0.5 - k.cy) / k.fy, (k.cy + 0.5) / k.fy);
        let corners: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                let p = Point3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                );
                camera_from_local * p
            })
            .collect();
        let all = |f: &dyn Fn(&Point3<f64>) -> bool| corners.iter().all(f);
        all(&|p| p.z < raster::NEAR)
            || all(&|p| p.z > self.view_distance)
            || all(&|p| p.x > right * p.z)
            || all(&|p| p.x < -left * p.z)
            || all(&|p| p.y > bottom * p.z)
            || all(&|p| p.y < -top * p.z)
    }

    /// Sky, fog, exposure, vignetting and sensor noise: the linear buffer to an 8-bit image.
    fn develop(&self, b: &raster::Buffers, road_from_camera: &Isometry3<f64>, frame: usize) -> RgbImage {
        let (w, h) = (b.width, b.height);
        let k = self.camera.intrinsics;
        let scene = &self.scene;
        let t = frame as f64 / scene.fps;
        let gain = scene.exposure.at(t);
        let gains = scene.exposure.balance.map(|c| (c * gain) as f32);
        let horizon = [0.8f32, 0.84, 0.9];
        let zenith = [0.36f32, 0.54, 0.84];
        let clouds = scene.textures.get(tex::CLOUDS);
        let rot = road_from_camera.rotation;
        let view = self.view_distance as f32;
        let frame_seed = hash32(scene.noise_seed ^ hash32(frame as u32 ^ 0x5bd1_e995));
        let sigma = self.noise_sigma as f32;
        let half_diag2 = (k.cx * k.cx + k.cy * k.cy) as f32;
        let mut out = vec![0u8; w * h * 3];
        out.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
            let dy = (y as f64 - k.cy) / k.fy;
            for x in 0..w {
                let i = y * w + x;
                let mut c = b.color[i];
                let inv_z = b.inv_depth[i];
                if inv_z <= 0.0 {
                    let dir = (rot * Vector3::new((x as f64 - k.cx) / k.fx, dy, 1.0)).normalize();
                    let e = (-dir.y) as f32;
                    let s = (e * 2.5).clamp(0.0, 1.0).sqrt();
                    c = [0, 1, 2].map(|j| horizon[j] + (zenith[j] - horizon[j]) * s);
                    if e > 0.02 {
                        let (cu, cv) = ((dir.x as f32 / e) * 90.0, (dir.z as f32 / e) * 90.0);
                        let lod = (90.0 / (e * e * k.fx as f32)).max(1.0).log2();
                        let cloud = clouds.sample(cu, cv, lod)[0] * (e * 6.0).min(1.0) * 0.85;
                        c = c.map(|v| v + (0.97 - v) * cloud);
                    }
                } else {
                    let f = (0.5 * (1.0 / inv_z / view).powi(2)).min(0.5);
                    c = [0, 1, 2].map(|j| c[j] + (horizon[j] - c[j]) * f);
                }
                let (vx, vy) = (x as f32 - k.cx as f32, y as f32 - k.cy as f32);
                let vignette = (1.0 - 0.18 * (vx * vx + vy * vy) / half_diag2) * 255.0;
                let v = [0, 1, 2].map(|j| c[j] * gains[j] * vignette);
                // Shot + read noise: the spread grows with the square root of the (mean) signal.
                let mean = (v[0] + v[1] + v[2]) * (1.0 / 3.0);
                let sd = sigma * ((mean.max(0.0) + 16.0) * (1.0 / 144.0)).sqrt();
                let seed = frame_seed ^ (i as u32).wrapping_mul(0x9e37_79b9);
                let (h0, h1) = (hash32(seed), hash32(seed ^ 0x68e3_1da4));
                // Four bytes each for red and green (Irwin–Hall sums), the spare bytes mixed for blue.
                let n = [
                    gaussianish(h0),
                    gaussianish(h1),
                    gaussianish(h0.rotate_left(13) ^ h1.rotate_left(7)),
                ];
                for j in 0..3 {
                    // `as u8` saturates; +0.5 rounds (values are non-negative after the max).
                    row[x * 3 + j] = ((v[j] + n[j] * sd).max(0.0) + 0.5) as u8;
                }
            }
        });
        RgbImage::from_raw(w as u32, h as u32, out).unwrap_or_else(|| RgbImage::new(w as u32, h as u32))
    }
}
