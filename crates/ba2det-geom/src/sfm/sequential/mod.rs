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
//! Tracks that fall inside a 2D box in any frame are not trusted: parked and queued cars carry much of the
//! parallax in dense traffic, but cars moving with the ego car do not move in the image at all, and others move
//! along their epipolar lines at a wrong depth. By default they take no part in pose estimation; with
//! [`crate::sfm::BoxTrackPolicy::Verified`] a box
//! track is left out of the initial pair and joins pose estimation only once it triangulates within
//! [`SfmConfig::box_track_max_error_px`] from [`SfmConfig::box_track_min_views`] frames in motion; after the
//! first global adjustment the box points it explains badly are dropped and the poses re-adjusted (estimate →
//! reject dynamic → re-estimate). The initial pair is chosen by rotation-compensated parallax
//! ([`SfmConfig::init_min_parallax_px`]). A frame in which the ego car stands still (its static tracks moved less
//! than [`SfmConfig::stationary_max_flow_px`] since the last frame in motion) keeps that frame's pose,
//! triangulates nothing and stays out of the adjustments, instead of being registered on zero baseline; a real
//! loss of registration splits the sequence and the rest is initialised again (`segments`).
//!
//! Internally poses are those of the physical camera that took the images (`P = K [I | 0]`); the output converts
//! them to the reference camera with the camera's offset.

//!
//! The files follow those steps: `segments` splits the sequence at featureless runs and renumbers each
//! segment's results; `solve` runs one segment through the stages on a `solver::Solver`, whose per-track
//! state is one `solver::TrackState` per track; `initial_pair`, `registration`, `adjustment`, `dynamics`,
//! `ground` and `output` are its stages in order.

mod adjustment;
mod dynamics;
mod ground;
mod initial_pair;
mod output;
mod registration;
mod segments;
mod solve;
mod solver;
#[cfg(test)]
mod tests;

use std::time::Instant;

use kornia_3d::pose::ransac_essential_5pt;
use kornia_algebra::Vec2F64;
use nalgebra::Point2;

use crate::sfm::config::SfmConfig;
use crate::sfm::report::{SegmentReport, SfmOutcome, SfmResult, SkipReason, SplitReason, StageTimes};
use crate::sfm::tracker::{GrayImage, KltTracker, Track};
use crate::{Box2d, GeometryError, PinholeCamera, WorldFromCamera};
use segments::{clip_tracks, featureless_split, rebase, shift_skip};
use solve::solve_segment;
use solver::kornia_k;

/// What [`SequentialSfm::add_frame`] keeps of a frame for [`SequentialSfm::finish`].
struct FrameInput {
    /// The frame's 2D boxes.
    boxes: Vec<Box2d>,
    /// Its ego pose, when given.
    world_from_camera: Option<WorldFromCamera>,
    /// Tracks alive in it after tracking and pruning.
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
        .filter(|(_, b)| b.contains(pixel))
        .max_by(|a, b| a.1.y2.total_cmp(&b.1.y2))
        .map(|(i, _)| i)
}

impl SequentialSfm {
    /// Starts a sequence shot with `camera`.
    pub fn new(camera: PinholeCamera, config: SfmConfig) -> Self {
        let tracker = KltTracker::new(config.klt.clone());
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
        if pairs.len() < self.config.essential_min_tracks {
            return;
        }
        let mut flow: Vec<f64> = pairs.iter().map(|(_, a, b)| (b - a).norm()).collect();
        flow.sort_by(f64::total_cmp);
        // Without motion the essential matrix is undefined; the forward–backward check has to suffice.
        if flow[flow.len() / 2] < self.config.essential_min_flow_px {
            return;
        }
        let x1: Vec<Vec2F64> = pairs.iter().map(|(_, a, _)| Vec2F64::new(a.x, a.y)).collect();
        let x2: Vec<Vec2F64> = pairs.iter().map(|(_, _, b)| Vec2F64::new(b.x, b.y)).collect();
        let k = kornia_k(&self.camera.intrinsics);
        let params = kornia_3d::pose::RansacParams {
            max_iterations: self.config.essential_ransac_iterations,
            threshold: self.config.essential_threshold_px,
            min_inliers: self.config.essential_min_inliers,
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
    /// are in [`SfmResult::other_segments`], and [`SfmStats::segments`](crate::sfm::SfmStats::segments) says what happened to every frame.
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
        if let Err(e) = config.validate() {
            return SfmOutcome::Skipped(SkipReason::InvalidInput {
                detail: e.to_string(),
            });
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
        // One slot per segment: its result once solved (`Some(None)`: tried, nothing reconstructed).
        let mut solved: Vec<Option<Option<SfmResult>>> = vec![None; segments.len()];
        let mut i = 0;
        while i < segments.len() {
            if solved[i].is_some() {
                i += 1;
                continue;
            }
            let (s, e) = (segments[i].first_frame, segments[i].end_frame);
            if segments[i].skipped.is_none() && e - s < need {
                segments[i].skipped = Some(SkipReason::TooFewFrames { frames: e - s, need });
            }
            if segments[i].skipped.is_some() {
                solved[i] = Some(None);
                i += 1;
                continue;
            }
            let segment_tracks = clip_tracks(&tracks, s, e);
            match solve_segment(&camera, &config, &frames[s..e], segment_tracks, &mut times) {
                Err(reason) => {
                    segments[i].skipped = Some(shift_skip(reason, s));
                    solved[i] = Some(None);
                }
                Ok((mut result, losses)) => {
                    rebase(&mut result, s, n);
                    if let Some(mut lost) = losses.forward {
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
                        solved.insert(i + 1, None);
                        tracing::info!(
                            "sequence split at frame {}: registration lost ({} PnP inliers of {} matches)",
                            lost.frame,
                            lost.inliers,
                            lost.candidates
                        );
                    }
                    segments[i].registered = result.stats.registered;
                    solved[i] = Some(Some(result));
                    // Lost going backward: the frames up to the lost one are a segment of their own, solved next.
                    if let Some(mut lost) = losses.backward {
                        lost.frame += s;
                        let head = SegmentReport {
                            first_frame: s,
                            end_frame: lost.frame + 1,
                            registered: 0,
                            skipped: None,
                            ended_by: Some(SplitReason::LostTrack(lost)),
                            main: false,
                        };
                        segments[i].first_frame = lost.frame + 1;
                        segments.insert(i, head);
                        solved.insert(i, None);
                        tracing::info!(
                            "sequence split after frame {}: registration lost going backward ({} PnP inliers of \
                             {} matches)",
                            lost.frame,
                            lost.inliers,
                            lost.candidates
                        );
                        continue;
                    }
                }
            }
            i += 1;
        }
        let mut results: Vec<(usize, SfmResult)> = solved
            .into_iter()
            .enumerate()
            .filter_map(|(i, r)| Some((i, r.flatten()?)))
            .collect();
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
