//! Running a trained detector on an image, a folder of images or a KITTI tracking folder (`ba2det-cli detect`).
//!
//! Writes, under the output folder:
//! - KITTI tracking layout input: `label_02/SSSS.txt` (track id −1, scores in the last column), ready for
//!   `ba2det-cli eval`;
//! - image or folder input: `labels/NAME.txt` in the KITTI object format;
//! - always: `json/SEQ/NAME.json` (the detections), `overlay/SEQ/NAME.png` (3D boxes drawn in the image) and
//!   `bev/SEQ/NAME.png` (bird's-eye view), unless pictures are turned off;
//! - `detect.json` ([`DetectRecord`]), written before the first frame: the weights, the input, the decoder's
//!   and the tracker's settings, the detector's config and the versions, so the outputs say how they were made.
//!
//! Plain images carry no calibration: given a KITTI calib file, its P2 is used, otherwise a KITTI-like camera is
//! assumed ([`default_camera`]) with a warning.
//!
//! [`video`] (KITTI tracking folder input) treats each sequence as a video: the detections of every frame go
//! through the 3D tracker (one ImmortalTracker-style tracker per class, in the world frame of the dataset's ego
//! poses, or of the camera with a warning when the dataset has none) and, with local BA, through object-centric
//! local BA per track. `label_02/SSSS.txt` then holds the tracked boxes with their track ids (the tracker's score
//! filter `min_score` of the [`LbaConfig`] applies), the pictures show the track ids, and `json/` keeps the raw
//! per-frame detections.
//!
//! Split by role: [`jobs`](find_jobs) finds the frames, `camera` holds the default camera, `images` runs frame by
//! frame, `video` tracks; this file holds the request, the report and the output paths.

mod camera;
mod images;
mod jobs;
mod video;

use std::fmt;
use std::path::{Path, PathBuf};

use ba2det_data::viz::{self, ShownObject};
use ba2det_geom::PinholeCamera;
use ba2det_model::DecodeConfig;
use ba2det_pipeline::RunLayout;
use ba2det_pipeline::lba::LbaConfig;
use image::RgbImage;

use crate::TrainError;
use crate::inference::Predictor;

pub use camera::{KITTI_FOCAL_AT_1242, default_camera};
pub use images::images;
pub use jobs::{Job, Jobs, find_jobs, is_tracking_folder, sequence_names};
pub use video::video;

/// What to run the detector on and what to write.
#[derive(Debug, Clone)]
pub struct DetectOptions {
    /// The checkpoint the predictor was loaded from (recorded in `detect.json`).
    pub weights: PathBuf,
    /// An image, a folder of images, or a KITTI tracking folder (`image_02/`, `calib/`).
    pub data: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// KITTI calibration file for image or folder input (P2 is used).
    pub calib: Option<PathBuf>,
    /// Only this sequence of a KITTI tracking folder.
    pub sequence: Option<String>,
    /// The decoder's settings (see [`DecodeOverrides::resolve`]).
    pub decode: DecodeConfig,
    /// Lowest heatmap score drawn in the pictures of [`images`] (the tags give the written score).
    pub draw_threshold: f64,
    /// Images per forward pass.
    pub batch_size: usize,
    /// Write the overlay and bird's-eye pictures.
    pub pictures: bool,
    /// Track each sequence ([`video`]) instead of detecting frame by frame ([`images`]).
    pub video: Option<VideoOptions>,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// The file in the output folder that records how a detection run was made.
pub const RECORD_FILE: &str = "detect.json";

/// The content of `OUT/detect.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectRecord {
    /// The checkpoint.
    pub weights: PathBuf,
    /// The input (image, folder, dataset or raw drive).
    pub data: PathBuf,
    /// The KITTI calibration file given for plain images.
    pub calib: Option<PathBuf>,
    /// The one sequence run on, when chosen.
    pub sequence: Option<String>,
    /// `images` (frame by frame) or `video` (tracked).
    pub mode: String,
    /// The decoder's settings, resolved.
    pub decode: DecodeConfig,
    /// The tracker's and local BA's settings in video mode.
    pub lba: Option<LbaConfig>,
    /// Whether local BA refined the tracks.
    pub local_ba: bool,
    /// Lowest heatmap score drawn in the pictures.
    pub draw_threshold: f64,
    /// Images per forward pass.
    pub batch_size: usize,
    /// The detector's config, as the checkpoint holds it.
    pub detector: ba2det_model::DetectorConfig,
    /// `ba2det-train`'s version (the workspace's).
    pub ba2det_version: String,
    /// The burn version the workspace pins.
    pub burn_version: String,
    /// The backend the predictor ran on.
    pub device: String,
}

/// The burn version of the workspace (`burn = "=…"` in the root `Cargo.toml`).
pub const BURN_VERSION: &str = "0.22.1";

/// The settings of [`video`].
#[derive(Debug, Clone, Default)]
pub struct VideoOptions {
    /// Tracker, local BA and score-filter settings.
    pub lba: LbaConfig,
    /// Refine every long-enough track by object-centric local BA (KLT keypoints in its boxes).
    pub local_ba: bool,
}

/// The decoder settings a user may choose; `None` takes the mode's default.
///
/// Frame by frame the defaults are [`DecodeConfig::default`]'s. In video mode they are
/// [`DecodeConfig::max_pool_peaks_heatmap_scored`]'s: heatmap scores, for the tracker's score filter, and 3×3 max-pool peaks, on
/// which the tracker was set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeOverrides {
    /// Lowest heatmap score written (compared before the depth confidence weights the score).
    pub score_threshold: f64,
    /// Weight `a` of the depth uncertainty σ (metres) in the score `heatmap · exp(−a·σ − b·σ/z)`.
    pub depth_confidence_per_metre: Option<f64>,
    /// Weight `b` of the relative depth uncertainty σ/z in the score.
    pub depth_confidence_relative: Option<f64>,
    /// Candidates decoded per image.
    pub top_k: Option<usize>,
    /// Side of the max-pool window that finds heatmap peaks (odd; 1: every cell is a candidate).
    pub peak_window: Option<usize>,
    /// Bird's-eye-view IoU above which a detection is dropped for a better-scored one (1: no suppression).
    pub bev_nms_iou: Option<f64>,
}

impl DecodeOverrides {
    /// The decoder's settings: these choices over the mode's defaults (`video`: [`DecodeConfig::max_pool_peaks_heatmap_scored`],
    /// else [`DecodeConfig::default`]). Not validated (see [`DecodeConfig::validate`]).
    pub fn resolve(&self, video: bool) -> DecodeConfig {
        let base = if video {
            DecodeConfig::max_pool_peaks_heatmap_scored()
        } else {
            DecodeConfig::default()
        };
        DecodeConfig {
            top_k: self.top_k.unwrap_or(base.top_k),
            score_threshold: self.score_threshold,
            depth_confidence_per_metre: self
                .depth_confidence_per_metre
                .unwrap_or(base.depth_confidence_per_metre),
            depth_confidence_relative: self
                .depth_confidence_relative
                .unwrap_or(base.depth_confidence_relative),
            peak_window: self.peak_window.unwrap_or(base.peak_window),
            bev_nms_iou: self.bev_nms_iou.unwrap_or(base.bev_nms_iou),
        }
    }
}

/// What a run did; its `Display` is the summary `ba2det-cli detect` prints.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectReport {
    /// Frames run on.
    pub frames: usize,
    /// Detections written to `json/` (before tracking, in video mode).
    pub detections: usize,
    /// Time in the model, seconds: resize, forward and decode (and image loading in video mode).
    pub model_seconds: f64,
    /// Time from the first frame to the last output, seconds.
    pub total_seconds: f64,
    /// The detector's input size, pixels (width, height).
    pub input_size: (usize, usize),
    /// The output folder.
    pub out: PathBuf,
    /// The tracking, in video mode.
    pub video: Option<VideoReport>,
}

/// The tracking part of a [`DetectReport`].
#[derive(Debug, Clone, PartialEq)]
pub struct VideoReport {
    /// One summary per sequence, in the order run.
    pub sequences: Vec<TrackedSequence>,
    /// Time in tracking (and local BA), seconds.
    pub track_seconds: f64,
    /// Whether local BA refined the tracks.
    pub local_ba: bool,
}

/// One tracked sequence; its `Display` is its summary line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackedSequence {
    /// The sequence.
    pub name: String,
    /// Its frames.
    pub frames: usize,
    /// Detections left after the tracker's score filter and depth cap.
    pub kept_detections: usize,
    /// 3D tracks.
    pub tracks: usize,
    /// Tracks refined by local BA.
    pub refined_tracks: usize,
    /// Refined tracks found moving.
    pub moving_tracks: usize,
    /// Tracked boxes written (lines of `label_02/SSSS.txt`).
    pub tracked_boxes: usize,
}

/// A rate per second that stays finite for a zero duration.
fn per_second(count: usize, seconds: f64) -> f64 {
    count as f64 / seconds.max(1e-9)
}

impl fmt::Display for TrackedSequence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "sequence {}: {} frames, {} kept detections, {} tracks ({} refined by local BA, {} moving), {} \
             tracked boxes",
            self.name,
            self.frames,
            self.kept_detections,
            self.tracks,
            self.refined_tracks,
            self.moving_tracks,
            self.tracked_boxes
        )
    }
}

impl fmt::Display for DetectReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (width, height) = self.input_size;
        let model = per_second(self.frames, self.model_seconds);
        let overall = per_second(self.frames, self.total_seconds);
        match &self.video {
            None => write!(
                f,
                "{} images: {model:.1} images/s model (resize + forward + decode at {width}x{height}), \
                 {overall:.1} images/s overall; wrote {}",
                self.frames,
                self.out.display()
            ),
            Some(v) => {
                for s in &v.sequences {
                    writeln!(f, "{s}")?;
                }
                write!(
                    f,
                    "{} frames: {model:.1} images/s model (load + resize + forward + decode at {width}x{height}), \
                     tracking{} {:.1} frames/s, {overall:.1} frames/s overall; wrote {}",
                    self.frames,
                    if v.local_ba { " + local BA" } else { "" },
                    per_second(self.frames, v.track_seconds),
                    self.out.display()
                )
            }
        }
    }
}

/// Runs `predictor` as `options` say: [`video`] when it has [`VideoOptions`], else [`images`].
///
/// # Errors
/// As [`images`] and [`video`].
pub fn run(predictor: &Predictor, options: &DetectOptions) -> Result<DetectReport, TrainError> {
    // What a killed run left half-written; every output is written again (atomically).
    ba2det_data::io::remove_stale_temp_files(&options.out)?;
    write_record(predictor, options)?;
    match &options.video {
        Some(video_options) => video(predictor, options, video_options),
        None => images(predictor, options),
    }
}

/// Writes `OUT/detect.json` ([`DetectRecord`]).
///
/// # Errors
/// [`TrainError::Dataset`] naming the file when it cannot be written.
pub fn write_record(predictor: &Predictor, options: &DetectOptions) -> Result<(), TrainError> {
    let record = DetectRecord {
        weights: options.weights.clone(),
        data: options.data.clone(),
        calib: options.calib.clone(),
        sequence: options.sequence.clone(),
        mode: if options.video.is_some() {
            "video"
        } else {
            "images"
        }
        .to_owned(),
        decode: options.decode.clone(),
        lba: options.video.as_ref().map(|v| v.lba.clone()),
        local_ba: options.video.as_ref().is_some_and(|v| v.local_ba),
        draw_threshold: options.draw_threshold,
        batch_size: options.batch_size,
        detector: predictor.config().clone(),
        ba2det_version: env!("CARGO_PKG_VERSION").to_owned(),
        burn_version: BURN_VERSION.to_owned(),
        device: format!("{:?}", predictor.device()),
    };
    ba2det_data::io::write_json_atomic(&options.out.join(RECORD_FILE), &record)?;
    Ok(())
}

/// The output files under the output folder.
struct Outputs<'a> {
    out: &'a Path,
}

impl Outputs<'_> {
    /// `OUT/json/SEQ/NAME.json`.
    fn json(&self, sequence: &str, name: &str) -> PathBuf {
        self.out.join("json").join(sequence).join(format!("{name}.json"))
    }

    /// `OUT/labels/NAME.txt`.
    fn object_labels(&self, name: &str) -> PathBuf {
        self.out.join("labels").join(format!("{name}.txt"))
    }

    /// `OUT/label_02/SEQ.txt`.
    fn tracking_labels(&self, sequence: &str) -> PathBuf {
        RunLayout::label_file(self.out, sequence)
    }

    /// Writes `OUT/overlay/SEQ/NAME.png` and `OUT/bev/SEQ/NAME.png` of `shown` on `image`.
    fn write_pictures(
        &self,
        sequence: &str,
        name: &str,
        image: &RgbImage,
        camera: &PinholeCamera,
        shown: &[ShownObject],
    ) -> Result<(), TrainError> {
        let file = format!("{name}.png");
        ba2det_data::io::write_png_atomic(
            &self.out.join("overlay").join(sequence).join(&file),
            &viz::objects_overlay(image, camera, shown),
        )?;
        let bev_path = self.out.join("bev").join(sequence).join(&file);
        let bev = viz::objects_bev(shown).map_err(|e| TrainError::Picture {
            path: bev_path.clone(),
            reason: e.to_string(),
        })?;
        ba2det_data::io::write_png_atomic(&bev_path, &bev)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn none(score_threshold: f64) -> DecodeOverrides {
        DecodeOverrides {
            score_threshold,
            depth_confidence_per_metre: None,
            depth_confidence_relative: None,
            top_k: None,
            peak_window: None,
            bev_nms_iou: None,
        }
    }

    #[test]
    fn unset_choices_take_the_modes_defaults_and_set_ones_win() {
        let images = none(0.2).resolve(false);
        assert_eq!(
            images,
            DecodeConfig {
                score_threshold: 0.2,
                ..DecodeConfig::default()
            }
        );
        let video = none(0.2).resolve(true);
        assert_eq!(
            video,
            DecodeConfig {
                score_threshold: 0.2,
                ..DecodeConfig::max_pool_peaks_heatmap_scored()
            }
        );
        let chosen = DecodeOverrides {
            top_k: Some(7),
            bev_nms_iou: Some(0.5),
            ..none(0.2)
        }
        .resolve(true);
        assert_eq!((chosen.top_k, chosen.bev_nms_iou), (7, 0.5));
        assert_eq!(
            chosen.peak_window,
            DecodeConfig::max_pool_peaks_heatmap_scored().peak_window
        );
    }

    #[test]
    fn the_summary_is_the_lines_detect_prints() {
        let mut report = DetectReport {
            frames: 10,
            detections: 3,
            model_seconds: 2.0,
            total_seconds: 4.0,
            input_size: (160, 48),
            out: PathBuf::from("out"),
            video: None,
        };
        assert_eq!(
            report.to_string(),
            "10 images: 5.0 images/s model (resize + forward + decode at 160x48), 2.5 images/s overall; wrote out"
        );
        report.video = Some(VideoReport {
            sequences: vec![TrackedSequence {
                name: "0000".into(),
                frames: 10,
                kept_detections: 6,
                tracks: 2,
                refined_tracks: 1,
                moving_tracks: 0,
                tracked_boxes: 5,
            }],
            track_seconds: 1.0,
            local_ba: true,
        });
        assert_eq!(
            report.to_string(),
            "sequence 0000: 10 frames, 6 kept detections, 2 tracks (1 refined by local BA, 0 moving), 5 tracked \
             boxes\n10 frames: 5.0 images/s model (load + resize + forward + decode at 160x48), tracking + local BA \
             10.0 frames/s, 2.5 frames/s overall; wrote out"
        );
    }
}
