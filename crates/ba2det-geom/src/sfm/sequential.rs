//! The sequential reconstruction: frames are tracked as they arrive ([`SequentialSfm::add_frame`]); the
//! structure-from-motion runs over all tracks at the end ([`SequentialSfm::finish`]).
//!
//! ```text
//! add_frame:  KLT track + re-detect ─► essential-matrix check (prune bad tracks) ─► box index per pixel
//! finish:     estimate mode:  initial pair (5-point RANSAC) ─► per frame: pose refinement (+ PnP RANSAC
//!             fallback), triangulation of new tracks, windowed BA ─► global BA, outlier removal, global BA
//!             given mode:     poses from the frames, held fixed ─► triangulation ─► point-only BA
//!             both:           box tracks triangulated against the final poses, dynamic test
//!                             ─► road plane (and metric scale from the camera height in estimate mode)
//! ```
//!
//! Tracks that fall inside a 2D box in any frame never take part in pose estimation.
//!
//! Internally poses are those of the physical camera that took the images (`P = K [I | 0]`); the output converts
//! them to the reference camera with the camera's offset.

use std::time::Instant;

use kornia_3d::pose::{decompose_essential, ransac_essential_5pt};
use kornia_algebra::{Mat3F64, Vec2F64};
use nalgebra::{Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::ba::{BaConfig, BaObservation, Correspondence, bundle_adjust, refine_pose};
use crate::ground::{PlaneRansacConfig, fit_plane_ransac};
use crate::reconstruction::{PointObservation, PointStatus, ReconstructedFrame, ScenePoint};
use crate::sfm::config::{PoseMode, SfmConfig};
use crate::sfm::report::{
    BoxTrackStats, LostTrack, SegmentReport, SfmOutcome, SfmResult, SfmStats, SkipReason, SplitReason,
    StageTimes,
};
use crate::sfm::tracker::{GrayImage, KltTracker, Track};
use crate::triangulation::{PosedPixel, TriangulationConfig, reprojection_errors, triangulate};
use crate::{
    Box2d, CameraFromWorld, GeometryError, Intrinsics, PinholeCamera, Plane, Reconstruction, ScaleSource,
};
use crate::{WorldFromCamera, pose::Camera};

struct FrameInput {
    boxes: Vec<Box2d>,
    world_from_camera: Option<WorldFromCamera>,
    live_tracks: usize,
}

/// Builds a reconstruction frame by frame.
pub struct SequentialSfm {
    camera: PinholeCamera,
    config: SfmConfig,
    tracker: KltTracker,
    frames: Vec<FrameInput>,
    times: StageTimes,
    error: Option<SkipReason>,
}

/// The index of the box containing `pixel`: the one whose bottom edge is lowest (nearest object) when several do.
pub fn box_index_of(boxes: &[Box2d], pixel: &Point2<f64>) -> Option<usize> {
    boxes
        .iter()
        .enumerate()
        .filter(|(_, b)| pixel.x >= b.x1 && pixel.x <= b.x2 && pixel.y >= b.y1 && pixel.y <= b.y2)
        .max_by(|a, b| a.1.y2.total_cmp(&b.1.y2))
        .map(|(i, _)| i)
}

fn to_nalgebra(m: &Mat3F64) -> Matrix3<f64> {
    Matrix3::from_column_slice(&m.to_cols_array())
}

fn physical_from_reference(camera: &PinholeCamera) -> crate::CameraFromCamera {
    crate::CameraFromCamera::from_parts(Rotation3::identity(), camera.offset)
}

struct PointState {
    track: usize,
    position: Point3<f64>,
    /// Per track pixel: rejected as an outlier.
    rejected: Vec<bool>,
    status: PointStatus,
}

/// The working state of [`SequentialSfm::finish`].
struct Solver<'a> {
    k: Intrinsics,
    config: &'a SfmConfig,
    tracks: Vec<Track>,
    /// Per track: box index per pixel.
    track_boxes: Vec<Vec<Option<usize>>>,
    in_box: Vec<bool>,
    /// Per frame: its 2D boxes.
    frame_boxes: Vec<Vec<Box2d>>,
    /// Image width and height, pixels.
    image_size: (f64, f64),
    poses: Vec<Option<CameraFromWorld>>,
    point_of_track: Vec<Option<usize>>,
    points: Vec<PointState>,
    registered_order: Vec<usize>,
    fixed_frames: Vec<usize>,
    window_ba_runs: usize,
    box_stats: BoxTrackStats,
    /// Seconds spent triangulating new tracks and in windowed BA (parts of the registration stage).
    triangulation_s: f64,
    window_ba_s: f64,
}

impl SequentialSfm {
    /// Starts a sequence shot with `camera`.
    pub fn new(camera: PinholeCamera, config: SfmConfig) -> Self {
        let tracker = KltTracker::new(config.tracker.clone());
        Self {
            camera,
            config,
            tracker,
            frames: Vec::new(),
            times: StageTimes::default(),
            error: None,
        }
    }

    /// Number of frames added.
    pub fn frames(&self) -> usize {
        self.frames.len()
    }

    /// Adds the next frame: its grayscale image, the 2D boxes in it, and its ego pose if known.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] when the image does not match the camera's size. Problems that only make the
    /// sequence unusable are reported by [`SequentialSfm::finish`] as a [`SkipReason`].
    pub fn add_frame(
        &mut self,
        image: GrayImage<'_>,
        boxes: &[Box2d],
        world_from_camera: Option<WorldFromCamera>,
    ) -> Result<(), GeometryError> {
        if image.width != self.camera.width || image.height != self.camera.height {
            return Err(GeometryError::Invalid {
                what: "frame size",
                value: format!(
                    "{}x{} for a {}x{} camera",
                    image.width, image.height, self.camera.width, self.camera.height
                ),
            });
        }
        let start = Instant::now();
        self.tracker.push_with_boxes(image, boxes)?;
        self.prune_with_essential_matrix();
        self.frames.push(FrameInput {
            boxes: boxes.to_vec(),
            world_from_camera,
            live_tracks: self.tracker.live_tracks(),
        });
        self.times.tracking_s += start.elapsed().as_secs_f64();
        Ok(())
    }

    /// Drops the newest pixel of tracks that violate the epipolar geometry of the last two frames.
    fn prune_with_essential_matrix(&mut self) {
        let pairs = self.tracker.live_pairs();
        if pairs.len() < 30 {
            return;
        }
        let mut flow: Vec<f64> = pairs.iter().map(|(_, a, b)| (b - a).norm()).collect();
        flow.sort_by(f64::total_cmp);
        // Without motion the essential matrix is undefined; the forward–backward check has to suffice.
        if flow[flow.len() / 2] < 1.0 {
            return;
        }
        let x1: Vec<Vec2F64> = pairs.iter().map(|(_, a, _)| Vec2F64::new(a.x, a.y)).collect();
        let x2: Vec<Vec2F64> = pairs.iter().map(|(_, _, b)| Vec2F64::new(b.x, b.y)).collect();
        let k = kornia_k(&self.camera.intrinsics);
        let params = kornia_3d::pose::RansacParams {
            max_iterations: 300,
            threshold: self.config.essential_threshold_px,
            min_inliers: 15,
            random_seed: Some(self.frames.len() as u64),
            refit: false,
        };
        match ransac_essential_5pt(&x1, &x2, &k, &k, &params) {
            Ok(fit) => {
                let rejected: Vec<usize> = pairs
                    .iter()
                    .zip(&fit.inliers)
                    .filter(|(_, ok)| !**ok)
                    .map(|((t, _, _), _)| *t)
                    .collect();
                tracing::trace!(
                    "essential check: {} of {} tracks rejected",
                    rejected.len(),
                    pairs.len()
                );
                self.tracker.reject_latest(&rejected);
            }
            Err(e) => tracing::debug!("essential check skipped: {e}"),
        }
    }

    /// Runs the reconstruction over everything added.
    ///
    /// A sequence is split into segments, each reconstructed on its own, at runs of featureless frames (fewer
    /// than [`SfmConfig::min_tracks`] live tracks) and, in the estimate mode, where registration fails
    /// ([`SplitReason`]); the segment with most registered frames is the returned reconstruction, the others
    /// are in [`SfmResult::other_segments`], and [`SfmStats::segments`] says what happened to every frame.
    /// `Skipped` only when no segment could be reconstructed (the reason of the longest one).
    pub fn finish(self) -> SfmOutcome {
        let SequentialSfm {
            camera,
            config,
            tracker,
            frames,
            mut times,
            error,
        } = self;
        if let Some(e) = error {
            return SfmOutcome::Skipped(e);
        }
        let need = config.min_frames.max(2);
        if frames.len() < need {
            return SfmOutcome::Skipped(SkipReason::TooFewFrames {
                frames: frames.len(),
                need,
            });
        }
        let n = frames.len();
        let tracks: Vec<Track> = tracker
            .finish()
            .into_iter()
            .filter(|t| t.pixels.len() >= 2)
            .collect();
        let mut segments = featureless_split(&frames, config.min_tracks);
        let mut results: Vec<(usize, SfmResult)> = Vec::new();
        let mut i = 0;
        while i < segments.len() {
            let (s, e) = (segments[i].first_frame, segments[i].end_frame);
            if segments[i].skipped.is_none() && e - s < need {
                segments[i].skipped = Some(SkipReason::TooFewFrames { frames: e - s, need });
            }
            if segments[i].skipped.is_some() {
                i += 1;
                continue;
            }
            let segment_tracks = clip_tracks(&tracks, s, e);
            match solve_segment(&camera, &config, &frames[s..e], segment_tracks, &mut times) {
                Err(reason) => segments[i].skipped = Some(shift_skip(reason, s)),
                Ok((mut result, forward_lost)) => {
                    rebase(&mut result, s, n);
                    if let Some(mut lost) = forward_lost {
                        lost.frame += s;
                        let tail = SegmentReport {
                            first_frame: lost.frame,
                            end_frame: e,
                            registered: 0,
                            skipped: None,
                            ended_by: segments[i].ended_by.take(),
                            main: false,
                        };
                        segments[i].end_frame = lost.frame;
                        segments[i].ended_by = Some(SplitReason::LostTrack(lost));
                        segments.insert(i + 1, tail);
                        tracing::info!("sequence split at frame {}: registration lost", lost.frame);
                    }
                    segments[i].registered = result.stats.registered;
                    results.push((i, result));
                }
            }
            i += 1;
        }
        let Some(main_at) =
            (0..results.len()).max_by_key(|&r| (results[r].1.stats.registered, usize::MAX - r))
        else {
            let longest = segments
                .iter()
                .filter(|s| s.skipped.is_some())
                .max_by_key(|s| (s.end_frame - s.first_frame, usize::MAX - s.first_frame));
            return SfmOutcome::Skipped(
                longest
                    .and_then(|s| s.skipped.clone())
                    .unwrap_or(SkipReason::TooFewFrames { frames: n, need }),
            );
        };
        segments[results[main_at].0].main = true;
        let (_, mut main) = results.remove(main_at);
        main.stats.frames = n;
        main.stats.times = times;
        main.stats.segments = segments;
        main.other_segments = results.into_iter().map(|(_, r)| r).collect();
        SfmOutcome::Reconstructed(Box::new(main))
    }
}

/// Segments between runs of frames with fewer than `min_tracks` live tracks; the runs are skipped segments.
fn featureless_split(frames: &[FrameInput], min_tracks: usize) -> Vec<SegmentReport> {
    let segment = |first_frame, end_frame, skipped| SegmentReport {
        first_frame,
        end_frame,
        registered: 0,
        skipped,
        ended_by: None,
        main: false,
    };
    let mut out: Vec<SegmentReport> = Vec::new();
    let mut f = 0;
    while f < frames.len() {
        let featureless = frames[f].live_tracks < min_tracks;
        let first = f;
        while f < frames.len() && (frames[f].live_tracks < min_tracks) == featureless {
            f += 1;
        }
        if featureless {
            let tracks = frames[first..f].iter().map(|x| x.live_tracks).min().unwrap_or(0);
            let reason = SplitReason::Featureless {
                first,
                last: f - 1,
                tracks,
                need: min_tracks,
            };
            if let Some(previous) = out.last_mut() {
                previous.ended_by = Some(reason);
            }
            out.push(segment(
                first,
                f,
                Some(SkipReason::TooFewFeatures {
                    frame: first,
                    tracks: frames[first].live_tracks,
                    need: min_tracks,
                }),
            ));
        } else {
            out.push(segment(first, f, None));
        }
    }
    out
}

/// The parts of `tracks` inside frames `s..e`, renumbered from `s`, with at least two pixels.
fn clip_tracks(tracks: &[Track], s: usize, e: usize) -> Vec<Track> {
    tracks
        .iter()
        .filter_map(|t| {
            let first = t.first_frame.max(s);
            let end = (t.last_frame() + 1).min(e);
            (end >= first + 2).then(|| Track {
                first_frame: first - s,
                pixels: t.pixels[first - t.first_frame..end - t.first_frame].to_vec(),
                intensity: t.intensity,
            })
        })
        .collect()
}

fn shift_skip(reason: SkipReason, s: usize) -> SkipReason {
    match reason {
        SkipReason::TooFewFeatures { frame, tracks, need } => SkipReason::TooFewFeatures {
            frame: frame + s,
            tracks,
            need,
        },
        SkipReason::MissingPoses { frame } => SkipReason::MissingPoses { frame: frame + s },
        other => other,
    }
}

/// Moves a segment's result (frames numbered from 0) to the frame numbers of the sequence of `n` frames.
fn rebase(result: &mut SfmResult, s: usize, n: usize) {
    let recon = &mut result.reconstruction;
    let mut frames: Vec<ReconstructedFrame> = (0..n)
        .map(|index| ReconstructedFrame {
            index,
            camera_from_world: None,
        })
        .collect();
    for f in &recon.frames {
        frames[f.index + s].camera_from_world = f.camera_from_world;
    }
    recon.frames = frames;
    for p in &mut recon.points {
        for o in &mut p.observations {
            o.frame += s;
        }
    }
    let stats = &mut result.stats;
    stats.initial_pair = stats.initial_pair.map(|(a, b)| (a + s, b + s));
    if let Some(l) = &mut stats.lost {
        l.frame += s;
    }
}

/// Reconstructs one segment: `frames` and `tracks` numbered from 0. Returns the result and, in the estimate mode,
/// where registration was lost going forward (the frames from there on are left unregistered).
fn solve_segment(
    camera: &PinholeCamera,
    config: &SfmConfig,
    frames: &[FrameInput],
    tracks: Vec<Track>,
    times: &mut StageTimes,
) -> Result<(SfmResult, Option<LostTrack>), SkipReason> {
    let camera = *camera;
    let mut forward_lost = None;
    let track_boxes: Vec<Vec<Option<usize>>> = tracks
        .iter()
        .map(|t| {
            t.pixels
                .iter()
                .enumerate()
                .map(|(i, p)| box_index_of(&frames[t.first_frame + i].boxes, p))
                .collect()
        })
        .collect();
    let in_box = track_boxes
        .iter()
        .map(|b| b.iter().any(Option::is_some))
        .collect();
    let n = frames.len();
    let mut solver = Solver {
        k: camera.intrinsics,
        config,
        point_of_track: vec![None; tracks.len()],
        tracks,
        track_boxes,
        in_box,
        frame_boxes: frames.iter().map(|f| f.boxes.clone()).collect(),
        image_size: (f64::from(camera.width), f64::from(camera.height)),
        poses: vec![None; n],
        points: Vec::new(),
        registered_order: Vec::new(),
        fixed_frames: Vec::new(),
        window_ba_runs: 0,
        box_stats: BoxTrackStats::default(),
        triangulation_s: 0.0,
        window_ba_s: 0.0,
    };
    let mut stats = SfmStats {
        frames: n,
        tracks: solver.tracks.len(),
        ..SfmStats::default()
    };
    let phys_from_ref = physical_from_reference(&camera);

    match config.pose_mode {
        PoseMode::Given => {
            let start = Instant::now();
            let mut poses = Vec::with_capacity(n);
            for (i, f) in frames.iter().enumerate() {
                let Some(w) = f.world_from_camera else {
                    return Err(SkipReason::MissingPoses { frame: i });
                };
                poses.push(w);
            }
            let path: f64 = poses
                .windows(2)
                .map(|w| (w[1].translation() - w[0].translation()).norm())
                .sum();
            if path < config.min_path_m {
                return Err(SkipReason::NoEgoMotion {
                    detail: format!("given poses travel {path:.3} m < {:.3} m", config.min_path_m),
                });
            }
            for (i, w) in poses.iter().enumerate() {
                solver.poses[i] = Some(phys_from_ref * w.inverse());
                solver.registered_order.push(i);
            }
            solver.fixed_frames = (0..n).collect();
            let tri_start = Instant::now();
            for t in 0..solver.tracks.len() {
                if !solver.in_box[t] {
                    solver.try_triangulate(t, &config.triangulation);
                }
            }
            solver.triangulation_s += tri_start.elapsed().as_secs_f64();
            times.registration_s += start.elapsed().as_secs_f64();
        }
        PoseMode::Estimate => {
            let start = Instant::now();
            let Some((a, b)) = solver.initialise() else {
                return Err(SkipReason::NoEgoMotion {
                    detail: format!(
                        "no frame pair with median track displacement ≥ {:.1} px and ≥ {} essential-matrix inliers",
                        config.init_min_flow_px, config.init_min_inliers
                    ),
                });
            };
            stats.initial_pair = Some((a, b));
            times.initialisation_s += start.elapsed().as_secs_f64();
            let start = Instant::now();
            let order: Vec<usize> = (a + 1..b).chain(b + 1..n).chain((0..a).rev()).collect();
            for f in order {
                if let Err(lost) = solver.register(f) {
                    // Frames after a lost one (in the same direction) cannot be predicted: stop there.
                    stats.lost = Some(lost);
                    if f > b {
                        forward_lost = Some(lost);
                        break;
                    }
                    continue;
                }
                if config.window_ba_every > 0
                    && solver
                        .registered_order
                        .len()
                        .is_multiple_of(config.window_ba_every)
                {
                    solver.window_ba();
                }
            }
            times.registration_s += start.elapsed().as_secs_f64();
        }
    }

    let start = Instant::now();
    stats.global_ba_iterations += solver.global_ba();
    solver.remove_outliers(config.outlier_px);
    stats.global_ba_iterations += solver.global_ba();
    solver.remove_outliers(config.outlier_px);
    times.global_ba_s += start.elapsed().as_secs_f64();

    let start = Instant::now();
    solver.triangulate_box_tracks();
    solver.flag_dynamic();
    times.dynamics_s += start.elapsed().as_secs_f64();

    let start = Instant::now();
    let (plane, scale_source) = solver.ground(&camera, &mut stats);
    solver.flag_dynamic_objects(plane.as_ref());
    times.ground_s += start.elapsed().as_secs_f64();

    times.triangulation_s += solver.triangulation_s;
    times.window_ba_s += solver.window_ba_s;
    stats.times = *times;
    let reconstruction = solver.output(&camera, plane, scale_source, &mut stats);
    Ok((
        SfmResult {
            reconstruction,
            stats,
            other_segments: Vec::new(),
        },
        forward_lost,
    ))
}

fn kornia_k(k: &Intrinsics) -> Mat3F64 {
    Mat3F64::from_cols_array(&[k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0])
}

impl Solver<'_> {
    /// Views of track `t` in registered frames, skipping rejected pixels (`rejected` aligned to its pixels).
    fn views(&self, t: usize, rejected: Option<&[bool]>) -> Vec<PosedPixel> {
        let track = &self.tracks[t];
        track
            .pixels
            .iter()
            .enumerate()
            .filter(|(i, _)| rejected.is_none_or(|r| !r[*i]))
            .filter_map(|(i, p)| {
                self.poses[track.first_frame + i].map(|pose| PosedPixel {
                    camera_from_world: pose,
                    pixel: *p,
                })
            })
            .collect()
    }

    fn try_triangulate(&mut self, t: usize, config: &TriangulationConfig) -> bool {
        let views = self.views(t, None);
        if views.len() < 2 {
            return false;
        }
        match triangulate(&self.k, &views, config) {
            Ok(p) => {
                self.point_of_track[t] = Some(self.points.len());
                self.points.push(PointState {
                    track: t,
                    position: p.position_in_world,
                    rejected: vec![false; self.tracks[t].pixels.len()],
                    status: PointStatus::Static,
                });
                true
            }
            Err(_) => false,
        }
    }

    /// Picks the first pair of frames with enough flow, estimates its relative pose, triangulates.
    fn initialise(&mut self) -> Option<(usize, usize)> {
        let n = self.poses.len();
        for a in 0..n.saturating_sub(1) {
            for b in a + 1..n.min(a + 15) {
                let common: Vec<usize> = (0..self.tracks.len())
                    .filter(|&t| {
                        !self.in_box[t] && self.tracks[t].first_frame <= a && self.tracks[t].last_frame() >= b
                    })
                    .collect();
                if common.len() < self.config.init_min_inliers {
                    break;
                }
                let mut flow: Vec<f64> = common
                    .iter()
                    .filter_map(|&t| Some((self.tracks[t].pixel(b)? - self.tracks[t].pixel(a)?).norm()))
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

    fn try_initial_pair(&mut self, a: usize, b: usize, common: &[usize]) -> bool {
        let pa: Vec<Point2<f64>> = common.iter().filter_map(|&t| self.tracks[t].pixel(a)).collect();
        let pb: Vec<Point2<f64>> = common.iter().filter_map(|&t| self.tracks[t].pixel(b)).collect();
        let x1: Vec<Vec2F64> = pa.iter().map(|p| Vec2F64::new(p.x, p.y)).collect();
        let x2: Vec<Vec2F64> = pb.iter().map(|p| Vec2F64::new(p.x, p.y)).collect();
        let k = kornia_k(&self.k);
        let params = kornia_3d::pose::RansacParams {
            max_iterations: 1000,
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
                self.point_of_track[p.track] = None;
            }
            return false;
        }
        self.registered_order = vec![a, b];
        self.fixed_frames = vec![a, b];
        true
    }

    fn predict(&self, f: usize) -> Option<CameraFromWorld> {
        let get = |i: Option<usize>| i.and_then(|i| self.poses.get(i).copied().flatten());
        // Between two registered frames (inside the initial pair): interpolate.
        let prev = (0..f).rev().find(|&i| self.poses[i].is_some());
        let next = (f + 1..self.poses.len()).find(|&i| self.poses[i].is_some());
        if let (Some(p), Some(q)) = (prev, next) {
            let (tp, tq) = (self.poses[p]?, self.poses[q]?);
            let s = (f - p) as f64 / (q - p) as f64;
            return Some(tp.interpolate(&tq, s));
        }
        let (n1, n2) = if prev.is_some() {
            (prev, prev.and_then(|p| p.checked_sub(1)))
        } else {
            (next, next.map(|q| q + 1))
        };
        let t1 = get(n1)?;
        match get(n2) {
            // Constant velocity: camera_f ≈ (camera_n1 from camera_n2) · camera_n1.
            Some(t2) => {
                let delta: crate::Pose<Camera, Camera> = t1 * t2.inverse();
                Some(delta * t1)
            }
            None => Some(t1),
        }
    }

    fn correspondences(&self, f: usize) -> (Vec<Correspondence>, Vec<(usize, usize)>) {
        let mut corr = Vec::new();
        let mut which = Vec::new();
        for (j, p) in self.points.iter().enumerate() {
            let track = &self.tracks[p.track];
            if let Some(px) = track.pixel(f) {
                corr.push(Correspondence {
                    point_in_world: p.position,
                    pixel: px,
                });
                which.push((j, f - track.first_frame));
            }
        }
        (corr, which)
    }

    fn register(&mut self, f: usize) -> Result<(), LostTrack> {
        let (corr, which) = self.correspondences(f);
        let cfg = self.config;
        let lost = |inliers| LostTrack {
            frame: f,
            inliers,
            candidates: corr.len(),
        };
        let Some(prediction) = self.predict(f) else {
            return Err(lost(0));
        };
        let mut refined = refine_pose(&self.k, prediction, &corr, 1.0, cfg.registration_inlier_px, 20);
        // The prediction failed (a jerk, a turn): fall back to PnP RANSAC from scratch.
        if refined.inlier_count < cfg.min_registration_inliers.max(corr.len() / 3)
            && let Some(pnp) = pnp_ransac(&self.k, &corr, cfg.registration_inlier_px)
        {
            let second = refine_pose(&self.k, pnp, &corr, 1.0, cfg.registration_inlier_px, 20);
            if second.inlier_count > refined.inlier_count {
                refined = second;
            }
        }
        if refined.inlier_count < cfg.min_registration_inliers {
            return Err(lost(refined.inlier_count));
        }
        self.poses[f] = Some(refined.camera_from_world);
        self.registered_order.push(f);
        for ((j, i), ok) in which.iter().zip(&refined.inliers) {
            if !ok {
                self.points[*j].rejected[*i] = true;
            }
        }
        // New points from tracks seen here.
        let tri_start = Instant::now();
        let tri = cfg.triangulation;
        for t in 0..self.tracks.len() {
            if self.point_of_track[t].is_none() && !self.in_box[t] && self.tracks[t].pixel(f).is_some() {
                self.try_triangulate(t, &tri);
            }
        }
        self.triangulation_s += tri_start.elapsed().as_secs_f64();
        Ok(())
    }

    /// BA problem over the given free frames; every registered frame that sees one of their points joins fixed.
    fn run_ba(&mut self, free: &[usize], config: &BaConfig) -> usize {
        let n = self.poses.len();
        let mut is_free = vec![false; n];
        for &f in free {
            is_free[f] = true;
        }
        for &f in &self.fixed_frames {
            is_free[f] = false;
        }
        let mut local_of_frame = vec![usize::MAX; n];
        let mut frames: Vec<usize> = Vec::new();
        let mut point_ids: Vec<usize> = Vec::new();
        let mut observations = Vec::new();
        for (j, p) in self.points.iter().enumerate() {
            if p.status == PointStatus::Dynamic || self.in_box[p.track] {
                continue;
            }
            let track = &self.tracks[p.track];
            let touches_free = track.frames().any(|f| is_free[f] && self.poses[f].is_some());
            if !touches_free {
                continue;
            }
            let local_point = point_ids.len();
            point_ids.push(j);
            for (i, px) in track.pixels.iter().enumerate() {
                let f = track.first_frame + i;
                if p.rejected[i] || self.poses[f].is_none() {
                    continue;
                }
                if local_of_frame[f] == usize::MAX {
                    local_of_frame[f] = frames.len();
                    frames.push(f);
                }
                observations.push(BaObservation {
                    pose: local_of_frame[f],
                    point: local_point,
                    pixel: *px,
                });
            }
        }
        if frames.is_empty() {
            return 0;
        }
        // Time order keeps the reduced camera system banded (see `crate::ba::bundle`).
        let mut sorted = frames.clone();
        sorted.sort_unstable();
        for (l, &f) in sorted.iter().enumerate() {
            local_of_frame[f] = l;
        }
        for o in &mut observations {
            o.pose = local_of_frame[frames[o.pose]];
        }
        let frames = sorted;
        let mut poses: Vec<CameraFromWorld> = frames.iter().filter_map(|&f| self.poses[f]).collect();
        let fixed: Vec<bool> = frames.iter().map(|&f| !is_free[f]).collect();
        let mut points: Vec<Point3<f64>> = point_ids.iter().map(|&j| self.points[j].position).collect();
        match bundle_adjust(&self.k, &mut poses, &fixed, &mut points, &observations, config) {
            Ok(report) => {
                for (&f, p) in frames.iter().zip(&poses) {
                    self.poses[f] = Some(*p);
                }
                for (&j, p) in point_ids.iter().zip(&points) {
                    self.points[j].position = *p;
                }
                report.iterations
            }
            Err(e) => {
                tracing::warn!("bundle adjustment skipped: {e}");
                0
            }
        }
    }

    fn window_ba(&mut self) {
        let clock = Instant::now();
        let w = self.config.window_size.max(2);
        let start = self.registered_order.len().saturating_sub(w);
        let free: Vec<usize> = self.registered_order[start..].to_vec();
        let config = BaConfig {
            max_iterations: 8,
            ..self.config.ba
        };
        self.run_ba(&free, &config);
        self.window_ba_runs += 1;
        self.remove_outliers(self.config.outlier_px * 2.0);
        self.window_ba_s += clock.elapsed().as_secs_f64();
    }

    fn global_ba(&mut self) -> usize {
        let free: Vec<usize> = self.registered_order.clone();
        // In the estimate mode only the first frame of the initial pair anchors the gauge now.
        if self.config.pose_mode == PoseMode::Estimate {
            self.fixed_frames.truncate(1);
        }
        let config = self.config.ba;
        self.run_ba(&free, &config)
    }

    /// Rejects observations reprojecting worse than `threshold_px`; drops points left with fewer than two.
    fn remove_outliers(&mut self, threshold_px: f64) {
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            let first = self.tracks[t].first_frame;
            let position = self.points[j].position;
            for i in 0..self.tracks[t].pixels.len() {
                if self.points[j].rejected[i] {
                    continue;
                }
                if let Some(pose) = self.poses[first + i] {
                    let e = reprojection_errors(
                        &self.k,
                        &[PosedPixel {
                            camera_from_world: pose,
                            pixel: self.tracks[t].pixels[i],
                        }],
                        &position,
                    )[0];
                    if e > threshold_px {
                        self.points[j].rejected[i] = true;
                    }
                }
            }
        }
        let mut kept = Vec::with_capacity(self.points.len());
        for p in self.points.drain(..) {
            let valid = self.tracks[p.track]
                .frames()
                .enumerate()
                .filter(|(i, f)| !p.rejected[*i] && self.poses[*f].is_some())
                .count();
            if valid >= 2 || p.status == PointStatus::Dynamic {
                kept.push(p);
            }
        }
        self.point_of_track.iter_mut().for_each(|p| *p = None);
        for (j, p) in kept.iter().enumerate() {
            self.point_of_track[p.track] = Some(j);
        }
        self.points = kept;
    }

    /// Triangulates the tracks that fell inside boxes against the final poses, with no reprojection limit: the
    /// dynamic test judges them.
    fn triangulate_box_tracks(&mut self) {
        let cfg = TriangulationConfig {
            max_reprojection_px: f64::INFINITY,
            ..self.config.triangulation
        };
        for t in 0..self.tracks.len() {
            if !self.in_box[t] || self.point_of_track[t].is_some() {
                continue;
            }
            let views = self.views(t, None);
            if views.len() < 2 {
                continue;
            }
            self.box_stats.tracks += 1;
            match triangulate(&self.k, &views, &cfg) {
                Ok(p) => {
                    self.box_stats.triangulated += 1;
                    self.point_of_track[t] = Some(self.points.len());
                    self.points.push(PointState {
                        track: t,
                        position: p.position_in_world,
                        rejected: vec![false; self.tracks[t].pixels.len()],
                        status: PointStatus::Static,
                    });
                }
                Err(_) => self.box_stats.low_parallax += 1,
            }
        }
    }

    /// Flags points whose reprojection RMSE (over all their registered sightings) exceeds the threshold, or which
    /// lie behind a camera, as dynamic.
    fn flag_dynamic(&mut self) {
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            let views = self.views(
                t,
                if self.in_box[t] {
                    None
                } else {
                    Some(&self.points[j].rejected)
                },
            );
            let errors = reprojection_errors(&self.k, &views, &self.points[j].position);
            let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
            if !rmse.is_finite() || rmse > self.config.dynamic_rmse_px {
                self.points[j].status = PointStatus::Dynamic;
                if self.in_box[t] {
                    self.box_stats.dynamic_rmse += 1;
                }
            }
        }
    }

    /// A point seen inside boxes that lies under the road is impossible for a static point (a moving car
    /// triangulated with the wrong depth): flagged dynamic.
    ///
    /// Also the ground-contact test ([`SfmConfig::contact_depth_ratio`]): in most of the frames where it applies, a
    /// point of a box must not be nearer than where the box's bottom edge meets the road.
    fn flag_dynamic_objects(&mut self, plane: Option<&Plane>) {
        let Some(plane) = plane else { return };
        let contact = self.contact_depths(plane);
        for j in 0..self.points.len() {
            let t = self.points[j].track;
            if !self.in_box[t] {
                continue;
            }
            let p = &self.points[j];
            if p.status == PointStatus::Dynamic {
                continue;
            }
            if plane.signed_distance(&p.position) < -self.config.below_ground_m {
                self.points[j].status = PointStatus::Dynamic;
                self.box_stats.dynamic_below_ground += 1;
                continue;
            }
            if self.config.contact_depth_ratio <= 0.0 {
                continue;
            }
            let track = &self.tracks[t];
            let (mut applicable, mut violated) = (0usize, 0usize);
            for (i, b) in self.track_boxes[t].iter().enumerate() {
                let f = track.first_frame + i;
                let (Some(b), Some(pose)) = (b, self.poses[f]) else {
                    continue;
                };
                let Some(z_contact) = contact[f][*b] else { continue };
                if z_contact > self.config.contact_max_depth_m {
                    continue;
                }
                applicable += 1;
                let depth = pose.transform_point(&p.position).z;
                if depth < self.config.contact_depth_ratio * z_contact - self.config.contact_depth_slack_m {
                    violated += 1;
                }
            }
            if violated > 0 && 2 * violated >= applicable {
                self.points[j].status = PointStatus::Dynamic;
                self.box_stats.dynamic_contact += 1;
            }
        }
    }

    /// Per frame and box: the depth (camera z) where the ray through the middle of the box's bottom edge meets
    /// the road, when that edge is likely the object's own ground contact: not at the image's bottom border (a
    /// truncated object) and not covered by another box reaching lower (an occluder).
    fn contact_depths(&self, plane: &Plane) -> Vec<Vec<Option<f64>>> {
        let (_, height) = self.image_size;
        let k = &self.k;
        self.frame_boxes
            .iter()
            .enumerate()
            .map(|(f, boxes)| {
                let Some(pose) = self.poses[f] else {
                    return vec![None; boxes.len()];
                };
                let world_from_camera = pose.inverse();
                let centre = Point3::from(world_from_camera.translation());
                boxes
                    .iter()
                    .enumerate()
                    .map(|(i, b)| {
                        let u = 0.5 * (b.x1 + b.x2);
                        let covered = boxes.iter().enumerate().any(|(j, o)| {
                            j != i
                                && o.y2 > b.y2
                                && o.y1 < b.y2
                                && o.x2.min(b.x2) - o.x1.max(b.x1) > 0.2 * (b.x2 - b.x1)
                        });
                        if covered || b.y2 >= height - 3.0 || b.y2 <= k.cy {
                            return None;
                        }
                        let ray = Vector3::new((u - k.cx) / k.fx, (b.y2 - k.cy) / k.fy, 1.0);
                        let direction = world_from_camera.transform_vector(&ray);
                        let along = plane.normal.dot(&direction);
                        if along >= -1e-9 {
                            return None;
                        }
                        let s = -plane.signed_distance(&centre) / along;
                        let hit = centre + direction * s;
                        Some(pose.transform_point(&hit).z)
                    })
                    .collect()
            })
            .collect()
    }

    fn ground(&mut self, camera: &PinholeCamera, stats: &mut SfmStats) -> (Option<Plane>, ScaleSource) {
        let k = &self.k;
        let (w, h) = (f64::from(camera.width), f64::from(camera.height));
        let in_road_roi = |p: &Point2<f64>| p.y > k.cy + 0.12 * h && (p.x - k.cx).abs() < 0.3 * w;
        // Road candidates of every frame, each expressed in the camera that sees it: a car-mounted camera keeps
        // its height and pitch over the road, so all frames vote for one plane in the camera frame.
        let mut ids = Vec::new();
        let mut pts = Vec::new();
        let mut frames_used = std::collections::BTreeSet::new();
        for f in 0..self.poses.len() {
            let Some(pose) = self.poses[f] else { continue };
            for (j, p) in self.points.iter().enumerate() {
                if p.status != PointStatus::Static || self.in_box[p.track] {
                    continue;
                }
                let Some(px) = self.tracks[p.track].pixel(f) else {
                    continue;
                };
                if in_road_roi(&px) {
                    ids.push(j);
                    pts.push(pose.transform_point(&p.position));
                    frames_used.insert(f);
                }
            }
        }
        let mut height = None;
        let mut road_points: Vec<usize> = Vec::new();
        if pts.len() >= 30 {
            let mut depths: Vec<f64> = pts.iter().map(|p| p.z).collect();
            depths.sort_by(f64::total_cmp);
            let median_depth = depths[depths.len() / 2];
            let cfg = PlaneRansacConfig {
                inlier_distance: 0.01 * median_depth,
                iterations: 300,
                min_inliers: 30,
                seed: 0,
            };
            if let Ok(first) = fit_plane_ransac(&pts, &Point3::origin(), &cfg) {
                // Second pass in the corridor straight ahead (about ±2 m, up to ~30 m), where the road is free of
                // curbs and sidewalks, with a tighter band (≈ 5 cm at a 1.65 m camera).
                let h0 = first.plane.offset;
                let corridor: Vec<usize> = (0..pts.len())
                    .filter(|&i| pts[i].x.abs() < 1.2 * h0 && pts[i].z < 18.0 * h0)
                    .collect();
                let corridor_pts: Vec<Point3<f64>> = corridor.iter().map(|&i| pts[i]).collect();
                let cfg = PlaneRansacConfig {
                    inlier_distance: 0.03 * h0,
                    min_inliers: 20,
                    ..cfg
                };
                // Corridor points can lie close to one line (lane markings straight ahead), around which planes of
                // any tilt fit: keep the corridor plane only when it agrees with the first one within 10°.
                let fit = fit_plane_ransac(&corridor_pts, &Point3::origin(), &cfg)
                    .ok()
                    .filter(|f| f.plane.normal.dot(&first.plane.normal) >= 10f64.to_radians().cos());
                let (plane, inliers): (Plane, Vec<usize>) = match fit {
                    Some(fit) => (fit.plane, fit.inliers.iter().map(|&i| corridor[i]).collect()),
                    None => (first.plane, first.inliers.clone()),
                };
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
                if -plane.normal.y >= 15f64.to_radians().cos() {
                    height = Some(plane.offset);
                    road_points = inliers.iter().map(|&i| ids[i]).collect();
                }
            }
        }
        stats.ground_fits = frames_used.len();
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
        let Ok(fit) = fit_plane_ransac(&pts, &first_centre, &self.config.ground) else {
            return (None, scale_source);
        };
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

    fn output(
        self,
        camera: &PinholeCamera,
        ground_plane: Option<Plane>,
        scale_source: ScaleSource,
        stats: &mut SfmStats,
    ) -> Reconstruction {
        let ref_from_phys = physical_from_reference(camera).inverse();
        let frames = self
            .poses
            .iter()
            .enumerate()
            .map(|(index, p)| ReconstructedFrame {
                index,
                camera_from_world: p.map(|p| ref_from_phys * p),
            })
            .collect();
        let mut sq_sum = 0.0;
        let mut sq_n = 0usize;
        let mut points = Vec::with_capacity(self.points.len());
        for p in &self.points {
            let track = &self.tracks[p.track];
            let boxes = &self.track_boxes[p.track];
            let mut observations = Vec::new();
            let mut errors = Vec::new();
            for (i, px) in track.pixels.iter().enumerate() {
                let f = track.first_frame + i;
                let Some(pose) = self.poses[f] else { continue };
                if p.rejected[i] && p.status != PointStatus::Dynamic {
                    continue;
                }
                observations.push(PointObservation {
                    frame: f,
                    pixel: *px,
                    box_index: boxes[i],
                });
                errors.push(
                    reprojection_errors(
                        &self.k,
                        &[PosedPixel {
                            camera_from_world: pose,
                            pixel: *px,
                        }],
                        &p.position,
                    )[0],
                );
            }
            if observations.is_empty() {
                continue;
            }
            let sq: f64 = errors.iter().map(|e| e * e).sum();
            if p.status != PointStatus::Dynamic {
                sq_sum += sq;
                sq_n += errors.len();
            }
            match p.status {
                PointStatus::Static => stats.static_points += 1,
                PointStatus::Ground => stats.ground_points += 1,
                PointStatus::Dynamic => stats.dynamic_points += 1,
            }
            stats.observations += observations.len();
            points.push(ScenePoint {
                position_in_world: p.position,
                observations,
                status: p.status,
                // A dynamic point keeps its rejected observations, whose error can be infinite (behind the
                // camera); JSON has no infinity (serde_json writes null and cannot read it back).
                reprojection_rmse: Some((sq / errors.len() as f64).sqrt())
                    .filter(|e| e.is_finite())
                    .unwrap_or(f64::MAX),
                intensity: track.intensity,
            });
        }
        stats.points = points.len();
        stats.registered = self.poses.iter().filter(|p| p.is_some()).count();
        stats.reprojection_rmse_px = if sq_n > 0 {
            (sq_sum / sq_n as f64).sqrt()
        } else {
            0.0
        };
        stats.window_ba_runs = self.window_ba_runs;
        stats.box_tracks = self.box_stats;
        Reconstruction {
            camera: *camera,
            frames,
            points,
            ground_plane,
            scale_source,
        }
    }
}

/// PnP with RANSAC (kornia-3d, AP3P kernel + EPnP refit) on world points centred at their mean, so that its
/// `f32` arithmetic keeps sub-millimetre resolution.
fn pnp_ransac(k: &Intrinsics, corr: &[Correspondence], threshold_px: f64) -> Option<CameraFromWorld> {
    use kornia_3d::pnp::{PnPMethod, RansacParams, solve_pnp_ransac};
    use kornia_algebra::{Mat3AF32, Vec2F32, Vec3AF32};
    if corr.len() < 6 {
        return None;
    }
    let centre = corr
        .iter()
        .fold(Vector3::zeros(), |a, c| a + c.point_in_world.coords)
        / corr.len() as f64;
    let world: Vec<Vec3AF32> = corr
        .iter()
        .map(|c| {
            let d = c.point_in_world.coords - centre;
            Vec3AF32::new(d.x as f32, d.y as f32, d.z as f32)
        })
        .collect();
    let image: Vec<Vec2F32> = corr
        .iter()
        .map(|c| Vec2F32::new(c.pixel.x as f32, c.pixel.y as f32))
        .collect();
    let km = Mat3AF32::from_cols_array(&[
        k.fx as f32,
        0.0,
        0.0,
        0.0,
        k.fy as f32,
        0.0,
        k.cx as f32,
        k.cy as f32,
        1.0,
    ]);
    let params = RansacParams {
        max_iterations: 500,
        reproj_threshold_px: threshold_px as f32,
        random_seed: Some(0),
        ..RansacParams::default()
    };
    let result = solve_pnp_ransac(&world, &image, &km, None, PnPMethod::AP3PDefault, &params).ok()?;
    let r = result.pose.rotation.to_cols_array();
    let rot = Matrix3::from_column_slice(&r.map(f64::from));
    let rot = Rotation3::from_matrix_eps(&rot, 1e-9, 50, Rotation3::identity());
    let t = result.pose.translation;
    let t = Vector3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z));
    // p_cam = R (X − c) + t = R X + (t − R c).
    Some(CameraFromWorld::from_parts(rot, t - rot * centre))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Intrinsics;

    fn camera() -> PinholeCamera {
        PinholeCamera::new(
            Intrinsics {
                fx: 300.0,
                fy: 300.0,
                cx: 160.0,
                cy: 100.0,
            },
            320,
            200,
        )
    }

    fn texture(dx: f64) -> Vec<u8> {
        let (w, h) = (320usize, 200usize);
        let mut out = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f64 - dx, y as f64);
                let cell = ((u / 16.0).floor() as i64 * 7919 + (v / 16.0).floor() as i64 * 104_729) & 0xff;
                let s = (u * 0.31).sin() * (v * 0.23).cos() * 40.0 + cell as f64 * 0.6;
                out[y * w + x] = (s + 100.0).clamp(0.0, 255.0) as u8;
            }
        }
        out
    }

    fn run(frames: &[Vec<u8>], config: SfmConfig, poses: Option<&[WorldFromCamera]>) -> SfmOutcome {
        let mut sfm = SequentialSfm::new(camera(), config);
        for (i, f) in frames.iter().enumerate() {
            let pose = poses.map(|p| p[i]);
            sfm.add_frame(GrayImage::new(320, 200, f).unwrap(), &[], pose)
                .unwrap();
        }
        sfm.finish()
    }

    #[test]
    fn a_camera_that_does_not_move_is_skipped_with_no_ego_motion() {
        let frames = vec![texture(0.0); 6];
        let outcome = run(&frames, SfmConfig::default(), None);
        assert!(
            matches!(outcome, SfmOutcome::Skipped(SkipReason::NoEgoMotion { .. })),
            "{outcome:?}"
        );
    }

    #[test]
    fn given_poses_that_do_not_move_are_skipped_with_no_ego_motion() {
        let frames = vec![texture(0.0); 4];
        let poses = vec![WorldFromCamera::identity(); 4];
        let config = SfmConfig {
            pose_mode: PoseMode::Given,
            ..SfmConfig::default()
        };
        let outcome = run(&frames, config, Some(&poses));
        assert!(
            matches!(outcome, SfmOutcome::Skipped(SkipReason::NoEgoMotion { .. })),
            "{outcome:?}"
        );
    }

    #[test]
    fn featureless_frames_are_skipped_with_too_few_features() {
        let frames = vec![vec![128u8; 320 * 200]; 4];
        let outcome = run(&frames, SfmConfig::default(), None);
        assert!(
            matches!(
                outcome,
                SfmOutcome::Skipped(SkipReason::TooFewFeatures { frame: 0, .. })
            ),
            "{outcome:?}"
        );
    }

    #[test]
    fn blank_frames_in_the_middle_split_the_sequence_into_typed_segments() {
        // A fronto-parallel texture 10 m ahead, the camera moving 0.2 m left per frame (6 px of image shift),
        // poses given; frames 5 and 6 are uniform grey.
        let n = 12;
        let frames: Vec<Vec<u8>> = (0..n)
            .map(|i| {
                if i == 5 || i == 6 {
                    vec![128u8; 320 * 200]
                } else {
                    texture(6.0 * i as f64)
                }
            })
            .collect();
        let poses: Vec<WorldFromCamera> = (0..n)
            .map(|i| {
                WorldFromCamera::from_parts(Rotation3::identity(), Vector3::new(-0.2 * i as f64, 0.0, 0.0))
            })
            .collect();
        let config = SfmConfig {
            pose_mode: PoseMode::Given,
            ..SfmConfig::default()
        };
        let SfmOutcome::Reconstructed(result) = run(&frames, config, Some(&poses)) else {
            panic!("a sequence with two good segments was skipped");
        };
        let segments = &result.stats.segments;
        let ranges: Vec<(usize, usize, bool)> = segments
            .iter()
            .map(|s| (s.first_frame, s.end_frame, s.skipped.is_some()))
            .collect();
        assert_eq!(
            ranges,
            vec![(0, 5, false), (5, 7, true), (7, 12, false)],
            "{segments:?}"
        );
        assert!(
            matches!(
                segments[0].ended_by,
                Some(SplitReason::Featureless {
                    first: 5,
                    last: 6,
                    ..
                })
            ),
            "{:?}",
            segments[0].ended_by
        );
        assert!(matches!(
            segments[1].skipped,
            Some(SkipReason::TooFewFeatures { frame: 5, .. })
        ));
        assert_eq!(segments.iter().filter(|s| s.main).count(), 1);
        assert_eq!(result.other_segments.len(), 1);
        let recon = &result.reconstruction;
        assert_eq!(recon.frames.len(), n);
        assert_eq!(result.stats.frames, n);
        let main = segments.iter().find(|s| s.main).unwrap();
        for f in &recon.frames {
            let inside = f.index >= main.first_frame && f.index < main.end_frame;
            assert_eq!(
                f.camera_from_world.is_some(),
                inside,
                "frame {} in main {main:?}",
                f.index
            );
        }
        assert!(
            !recon.points.is_empty(),
            "no point triangulated in the main segment"
        );
        let other = &result.other_segments[0].reconstruction;
        assert_eq!(other.frames.len(), n);
        let frame_range = |r: &Reconstruction| {
            let f: Vec<usize> = r
                .points
                .iter()
                .flat_map(|p| p.observations.iter().map(|o| o.frame))
                .collect();
            (f.iter().min().copied(), f.iter().max().copied())
        };
        let (lo, hi) = frame_range(other);
        let other_segment = segments.iter().find(|s| !s.main && s.skipped.is_none()).unwrap();
        assert!(
            lo.is_none_or(|lo| lo >= other_segment.first_frame)
                && hi.is_none_or(|hi| hi < other_segment.end_frame),
            "observations of the other segment in frames {lo:?}..={hi:?}, segment {other_segment:?}"
        );
    }

    #[test]
    fn a_single_frame_is_too_few() {
        let outcome = run(&[texture(0.0)], SfmConfig::default(), None);
        assert!(
            matches!(
                outcome,
                SfmOutcome::Skipped(SkipReason::TooFewFrames { frames: 1, .. })
            ),
            "{outcome:?}"
        );
    }

    #[test]
    fn missing_poses_in_the_given_mode_are_reported() {
        let frames = [texture(0.0), texture(2.0), texture(4.0)];
        let mut sfm = SequentialSfm::new(
            camera(),
            SfmConfig {
                pose_mode: PoseMode::Given,
                ..SfmConfig::default()
            },
        );
        for (i, f) in frames.iter().enumerate() {
            let pose = (i == 0).then(WorldFromCamera::identity);
            sfm.add_frame(GrayImage::new(320, 200, f).unwrap(), &[], pose)
                .unwrap();
        }
        assert!(matches!(
            sfm.finish(),
            SfmOutcome::Skipped(SkipReason::MissingPoses { frame: 1 })
        ));
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_an_error() {
        let mut sfm = SequentialSfm::new(camera(), SfmConfig::default());
        let data = vec![0u8; 64 * 64];
        assert!(
            sfm.add_frame(GrayImage::new(64, 64, &data).unwrap(), &[], None)
                .is_err()
        );
    }

    #[test]
    fn the_nearest_box_wins_where_boxes_overlap() {
        let boxes = [
            Box2d::new(0.0, 0.0, 100.0, 80.0),
            Box2d::new(50.0, 20.0, 150.0, 120.0),
        ];
        assert_eq!(box_index_of(&boxes, &Point2::new(60.0, 50.0)), Some(1));
        assert_eq!(box_index_of(&boxes, &Point2::new(10.0, 10.0)), Some(0));
        assert_eq!(box_index_of(&boxes, &Point2::new(200.0, 10.0)), None);
    }
}
