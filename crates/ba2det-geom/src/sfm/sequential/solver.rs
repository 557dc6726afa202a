//! The working state of one segment's reconstruction: one [`TrackState`] per feature track, the points made
//! from them ([`PointState`], in the order they were made), and the poses; plus the triangulation of a track
//! and the conversions to kornia's types that the stages share.

use kornia_algebra::Mat3F64;
use nalgebra::{Matrix3, Point3, Rotation3};

use crate::reconstruction::PointStatus;
use crate::sfm::config::SfmConfig;
use crate::sfm::report::BoxTrackStats;
use crate::sfm::tracker::Track;
use crate::triangulation::{PosedPixel, TriangulationConfig, triangulate};
use crate::{Box2d, CameraFromWorld, Intrinsics, PinholeCamera};

use super::{FrameInput, box_index_of};

pub(super) fn to_nalgebra(m: &Mat3F64) -> Matrix3<f64> {
    Matrix3::from_column_slice(&m.to_cols_array())
}

pub(super) fn physical_from_reference(camera: &PinholeCamera) -> crate::CameraFromCamera {
    crate::CameraFromCamera::from_parts(Rotation3::identity(), camera.offset)
}

pub(super) fn kornia_k(k: &Intrinsics) -> Mat3F64 {
    Mat3F64::from_cols_array(&[k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0])
}

/// One feature track of the segment and what the reconstruction knows of it.
pub(super) struct TrackState {
    /// The track's pixels, frames numbered from the segment's start.
    pub(super) track: Track,
    /// Per pixel of the track: the index of the 2D box it lies in ([`box_index_of`]).
    pub(super) boxes: Vec<Option<usize>>,
    /// Whether any of its pixels lies in a box: such tracks take part in pose estimation only once admitted.
    pub(super) in_box: bool,
    /// A box track that passed the static test ([`crate::sfm::BoxTrackPolicy::Verified`]): its point takes part
    /// in registration and adjustment like a track outside boxes.
    pub(super) admitted: bool,
    /// A box track whose point was dropped after the first global adjustment for reprojecting badly: never
    /// admitted again (the dynamic test judges it at the end).
    pub(super) demoted: bool,
    /// The index of its point in [`Solver::points`], once triangulated.
    pub(super) point: Option<usize>,
}

/// A triangulated point.
pub(super) struct PointState {
    /// The index of its track in [`Solver::tracks`].
    pub(super) track: usize,
    pub(super) position: Point3<f64>,
    /// Per track pixel: rejected as an outlier.
    pub(super) rejected: Vec<bool>,
    pub(super) status: PointStatus,
}

/// The working state of [`super::SequentialSfm::finish`] for one segment.
pub(super) struct Solver<'a> {
    pub(super) k: Intrinsics,
    pub(super) config: &'a SfmConfig,
    /// Per track: its state.
    pub(super) tracks: Vec<TrackState>,
    /// Per frame: its 2D boxes.
    pub(super) frame_boxes: Vec<Vec<Box2d>>,
    /// Image width and height, pixels.
    pub(super) image_size: (f64, f64),
    pub(super) poses: Vec<Option<CameraFromWorld>>,
    /// Per frame: the frame in motion whose pose it keeps, when the ego car stood still there (see
    /// [`crate::sfm::SfmConfig::stationary_max_flow_px`]); such frames are in no adjustment and triangulate
    /// nothing.
    pub(super) stationary_at: Vec<Option<usize>>,
    /// The points, in the order they were made (which orders the adjustment's unknowns and the output).
    pub(super) points: Vec<PointState>,
    pub(super) registered_order: Vec<usize>,
    pub(super) fixed_frames: Vec<usize>,
    pub(super) window_ba_runs: usize,
    pub(super) box_stats: BoxTrackStats,
    /// Seconds spent triangulating new tracks and in windowed BA (parts of the registration stage).
    pub(super) triangulation_s: f64,
    pub(super) window_ba_s: f64,
}

impl<'a> Solver<'a> {
    /// The state before any pose is known: `frames` and `tracks` numbered from 0.
    pub(super) fn new(
        camera: &PinholeCamera,
        config: &'a SfmConfig,
        frames: &[FrameInput],
        tracks: Vec<Track>,
    ) -> Self {
        let tracks = tracks
            .into_iter()
            .map(|track| {
                let boxes: Vec<Option<usize>> = track
                    .pixels
                    .iter()
                    .enumerate()
                    .map(|(i, p)| box_index_of(&frames[track.first_frame + i].boxes, p))
                    .collect();
                TrackState {
                    in_box: boxes.iter().any(Option::is_some),
                    admitted: false,
                    demoted: false,
                    boxes,
                    track,
                    point: None,
                }
            })
            .collect();
        Self {
            k: camera.intrinsics,
            config,
            tracks,
            frame_boxes: frames.iter().map(|f| f.boxes.clone()).collect(),
            image_size: (f64::from(camera.width), f64::from(camera.height)),
            poses: vec![None; frames.len()],
            stationary_at: vec![None; frames.len()],
            points: Vec::new(),
            registered_order: Vec::new(),
            fixed_frames: Vec::new(),
            window_ba_runs: 0,
            box_stats: BoxTrackStats::default(),
            triangulation_s: 0.0,
            window_ba_s: 0.0,
        }
    }
}

impl Solver<'_> {
    /// Whether track `t`'s point takes part in pose estimation: outside boxes, or admitted by the static test.
    pub(super) fn in_pose(&self, t: usize) -> bool {
        let track = &self.tracks[t];
        !track.in_box || track.admitted
    }

    /// Whether frame `f` is registered and in motion (not a stationary frame keeping another's pose).
    pub(super) fn moving(&self, f: usize) -> bool {
        self.poses[f].is_some() && self.stationary_at[f].is_none()
    }

    /// Gives every stationary frame the pose of the frame in motion it keeps (after an adjustment moved that one).
    pub(super) fn sync_stationary(&mut self) {
        for f in 0..self.poses.len() {
            if let Some(a) = self.stationary_at[f] {
                self.poses[f] = self.poses[a];
            }
        }
    }

    /// Removes the points for which `drop` is true, keeping the track–point links consistent.
    pub(super) fn drop_points(&mut self, drop: impl Fn(&Self, &PointState) -> bool) {
        let keep: Vec<bool> = self.points.iter().map(|p| !drop(self, p)).collect();
        let mut kept = Vec::with_capacity(self.points.len());
        for (p, k) in self.points.drain(..).zip(keep) {
            if k {
                kept.push(p);
            }
        }
        self.tracks.iter_mut().for_each(|t| t.point = None);
        for (j, p) in kept.iter().enumerate() {
            self.tracks[p.track].point = Some(j);
        }
        self.points = kept;
    }

    /// Views of track `t` in registered frames, skipping rejected pixels (`rejected` aligned to its pixels).
    pub(super) fn views(&self, t: usize, rejected: Option<&[bool]>) -> Vec<PosedPixel> {
        let track = &self.tracks[t].track;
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

    /// Views of track `t` in registered frames in motion (stationary frames left out).
    pub(super) fn moving_views(&self, t: usize) -> Vec<PosedPixel> {
        let track = &self.tracks[t].track;
        track
            .frames()
            .zip(&track.pixels)
            .filter(|(f, _)| self.moving(*f))
            .filter_map(|(f, p)| {
                self.poses[f].map(|pose| PosedPixel {
                    camera_from_world: pose,
                    pixel: *p,
                })
            })
            .collect()
    }

    /// Makes a static point of box track `t` when it passes the static test
    /// ([`crate::sfm::BoxTrackPolicy::Verified`]): seen in enough frames in motion, triangulating with
    /// parallax and every view within [`crate::sfm::SfmConfig::box_track_max_error_px`]. Marks it admitted.
    pub(super) fn try_admit_box_track(&mut self, t: usize) -> bool {
        let views = self.moving_views(t);
        if views.len() < self.config.box_track_min_views {
            return false;
        }
        let config = TriangulationConfig {
            max_reprojection_px: self.config.box_track_max_error_px,
            ..self.config.triangulation
        };
        match triangulate(&self.k, &views, &config) {
            Ok(p) => {
                self.add_point(t, p.position_in_world);
                self.tracks[t].admitted = true;
                self.box_stats.pose_points += 1;
                true
            }
            Err(_) => false,
        }
    }

    /// Makes a static point of track `t` from its views in registered frames, when they triangulate.
    pub(super) fn try_triangulate(&mut self, t: usize, config: &TriangulationConfig) -> bool {
        let views = self.views(t, None);
        if views.len() < 2 {
            return false;
        }
        match triangulate(&self.k, &views, config) {
            Ok(p) => {
                self.add_point(t, p.position_in_world);
                true
            }
            Err(_) => false,
        }
    }

    /// Adds a static point of track `t` at `position`, none of its pixels rejected.
    pub(super) fn add_point(&mut self, t: usize, position: Point3<f64>) {
        self.tracks[t].point = Some(self.points.len());
        self.points.push(PointState {
            track: t,
            position,
            rejected: vec![false; self.tracks[t].track.pixels.len()],
            status: PointStatus::Static,
        });
    }
}
