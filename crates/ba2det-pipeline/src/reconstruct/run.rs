//! Reconstructs one sequence end to end and writes its outputs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ba2det_data::io::{write_json_atomic, write_png_atomic};
use ba2det_data::viz::{self, BevCanvas};
use ba2det_geom::align::trajectory_error;
use ba2det_geom::sfm::{GrayImage, PoseMode, SequentialSfm, SfmConfig, SfmOutcome, SfmStats};
use ba2det_geom::{PointStatus, Reconstruction};
use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

use crate::PipelineError;
use crate::layout::SequenceOutputs;
use crate::reconstruct::colmap::{write_colmap_text, write_ply};
use crate::reconstruct::input::SequenceInput;

/// Accuracy of the estimated trajectory against the dataset's poses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryEvaluation {
    /// Frames with both an estimated and a reference pose.
    pub frames_compared: usize,
    /// Length of the reference path over those frames, metres.
    pub path_length_m: f64,
    /// RMSE of the camera centres after a 7-DoF similarity alignment, metres.
    pub ate_sim3_m: f64,
    /// The same, percent of the path length.
    pub ate_sim3_percent: f64,
    /// RMSE after a rigid (6-DoF) alignment, i.e. with the estimated metric scale, metres.
    pub ate_se3_m: f64,
    /// Scale error of the estimated metric scale: |s − 1| in percent, s the similarity's scale.
    pub scale_error_percent: f64,
}

/// The JSON report of one sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceReport {
    /// The sequence.
    pub sequence: String,
    /// How poses were obtained.
    pub pose_mode: PoseMode,
    /// Why it was skipped, when it was.
    pub skipped: Option<String>,
    /// The figures of the reconstruction (when not skipped).
    pub stats: Option<SfmStats>,
    /// Against the dataset's poses (estimate mode, when the dataset has poses).
    pub trajectory: Option<TrajectoryEvaluation>,
    /// Time spent decoding images, seconds.
    pub image_loading_s: f64,
    /// Time spent writing outputs, seconds.
    pub writing_s: f64,
    /// End-to-end time, seconds.
    pub total_s: f64,
    /// Frames per second end to end.
    pub frames_per_second: f64,
}

impl SequenceReport {
    /// The one-line summary `ba2det-cli reconstruct` prints: frames registered, points, RMSE, speed and, when
    /// known, the trajectory error; the reason when the sequence was skipped; `None` when it has no figures.
    pub fn summary(&self) -> Option<String> {
        if let Some(reason) = &self.skipped {
            return Some(format!("sequence {}: skipped ({reason})", self.sequence));
        }
        let s = self.stats.as_ref()?;
        let mut line = format!(
            "sequence {}: {}/{} frames registered, {} points ({} ground, {} dynamic), RMSE {:.2} px, {:.1} \
             frames/s",
            self.sequence,
            s.registered,
            s.frames,
            s.points,
            s.ground_points,
            s.dynamic_points,
            s.reprojection_rmse_px,
            self.frames_per_second
        );
        if let Some(t) = &self.trajectory {
            line.push_str(&format!(
                ", ATE {:.3} m ({:.3} % of {:.0} m), scale error {:.1} %",
                t.ate_sim3_m, t.ate_sim3_percent, t.path_length_m, t.scale_error_percent
            ));
        }
        Some(line)
    }
}

/// Compares the registered camera centres with the dataset's poses.
pub fn evaluate_trajectory(recon: &Reconstruction, input: &SequenceInput) -> Option<TrajectoryEvaluation> {
    let mut est = Vec::new();
    let mut gt = Vec::new();
    for f in &recon.frames {
        if let (Some(p), Some(g)) = (f.camera_from_world, input.pose(f.index)) {
            est.push(Point3::from(p.inverse().translation()));
            gt.push(Point3::from(g.translation()));
        }
    }
    let sim = trajectory_error(&est, &gt, true).ok()?;
    let rigid = trajectory_error(&est, &gt, false).ok()?;
    Some(TrajectoryEvaluation {
        frames_compared: est.len(),
        path_length_m: sim.path_length,
        ate_sim3_m: sim.rmse,
        ate_sim3_percent: sim.percent_of_path(),
        ate_se3_m: rigid.rmse,
        scale_error_percent: 100.0 * (sim.alignment.scale - 1.0).abs(),
    })
}

/// Loads the frames of `input` one by one into the reconstruction, and solves it. `progress(done, total)` is
/// called after each frame. Returns the outcome and the time spent decoding images.
///
/// # Errors
/// [`PipelineError::Image`] when a frame cannot be decoded; [`PipelineError::Geometry`] when `config` is invalid
/// ([`SfmConfig::validate`]) or a frame has the wrong size; [`PipelineError::Invalid`] naming the image folder
/// when the sequence has fewer than 2 frames.
pub fn run_sfm(
    input: &SequenceInput,
    config: &SfmConfig,
    progress: &dyn Fn(usize, usize),
) -> Result<(SfmOutcome, f64), PipelineError> {
    config.validate()?;
    if input.image_paths.len() < 2 {
        let folder = input
            .image_paths
            .first()
            .and_then(|p| p.parent())
            .map_or_else(|| PathBuf::from(&input.name), Path::to_path_buf);
        return Err(PipelineError::Invalid {
            path: folder,
            reason: format!(
                "sequence {} has {} frame(s); a reconstruction needs at least 2",
                input.name,
                input.image_paths.len()
            ),
        });
    }
    let mut sfm = SequentialSfm::new(input.camera, config.clone());
    let mut loading = 0.0;
    let total = input.image_paths.len();
    for (i, path) in input.image_paths.iter().enumerate() {
        let start = Instant::now();
        let img = image::open(path)
            .map_err(|e| PipelineError::Image {
                path: path.clone(),
                source: e,
            })?
            .to_luma8();
        loading += start.elapsed().as_secs_f64();
        let (w, h) = img.dimensions();
        let gray = GrayImage::new(w, h, img.as_raw())?;
        let boxes = input.boxes.get(i).map_or(&[][..], Vec::as_slice);
        sfm.add_frame(gray, boxes, input.pose(i))?;
        progress(i + 1, total);
    }
    Ok((sfm.finish(), loading))
}

/// Reconstructs `input` and writes into `out_dir` (created): `cameras.txt`, `images.txt`, `points3D.txt`,
/// `points.ply`, `reconstruction.json`, `report.json` and `bev.png`. A skipped sequence writes only its report.
/// A split sequence (see [`ba2det_geom::sfm::SfmStats::segments`], in the report) writes its main segment there
/// and each other reconstructed segment under `segment-FFFFFF/` (FFFFFF its first registered frame).
///
/// # Errors
/// Loading and writing errors; a sequence that cannot be reconstructed is not an error (see
/// [`SequenceReport::skipped`]).
pub fn reconstruct_sequence(
    input: &SequenceInput,
    config: &SfmConfig,
    out_dir: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<SequenceReport, PipelineError> {
    let start = Instant::now();
    let outputs = SequenceOutputs::new(out_dir);
    let (outcome, image_loading_s) = run_sfm(input, config, progress)?;
    let write_start = Instant::now();
    let mut report = SequenceReport {
        sequence: input.name.clone(),
        pose_mode: config.pose_mode,
        skipped: None,
        stats: None,
        trajectory: None,
        image_loading_s,
        writing_s: 0.0,
        total_s: 0.0,
        frames_per_second: 0.0,
    };
    match outcome {
        SfmOutcome::Skipped(reason) => {
            tracing::warn!("sequence {} skipped: {reason}", input.name);
            report.skipped = Some(reason.to_string());
        }
        SfmOutcome::Reconstructed(result) => {
            let recon = &result.reconstruction;
            if config.pose_mode == PoseMode::Estimate {
                report.trajectory = evaluate_trajectory(recon, input);
            }
            let names: Vec<String> = input
                .image_paths
                .iter()
                .map(|p| {
                    p.file_name()
                        .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
                })
                .collect();
            write_colmap_text(out_dir, recon, &names)?;
            write_ply(&out_dir.join("points.ply"), recon)?;
            write_json_atomic(&outputs.reconstruction_file(), recon)?;
            write_bev(&out_dir.join("bev.png"), recon, input)?;
            // A split sequence: the other segments, each in its own world frame, under `segment-FFFFFF/`.
            for other in &result.other_segments {
                let Some(first) = other
                    .reconstruction
                    .frames
                    .iter()
                    .find(|f| f.camera_from_world.is_some())
                else {
                    continue;
                };
                let segment = outputs.segment(first.index);
                let dir = segment.dir();
                std::fs::create_dir_all(dir).map_err(|e| ba2det_data::DatasetError::io(dir, e))?;
                write_colmap_text(dir, &other.reconstruction, &names)?;
                write_ply(&dir.join("points.ply"), &other.reconstruction)?;
                write_json_atomic(&segment.reconstruction_file(), &other.reconstruction)?;
                write_json_atomic(&dir.join("stats.json"), &other.stats)?;
            }
            if result.stats.segments.len() > 1 {
                tracing::warn!(
                    "sequence {} split into {} segments: {:?}",
                    input.name,
                    result.stats.segments.len(),
                    result.stats.segments
                );
            }
            report.stats = Some(result.stats.clone());
        }
    }
    report.writing_s = write_start.elapsed().as_secs_f64();
    report.total_s = start.elapsed().as_secs_f64();
    report.frames_per_second = input.image_paths.len() as f64 / report.total_s.max(1e-9);
    write_json_atomic(&out_dir.join("report.json"), &report)?;
    Ok(report)
}

/// Draws the trajectory (cyan; the dataset's poses in orange when known) and the points (grey static, green
/// ground, magenta dynamic) from above, in the world x–z plane.
///
/// # Errors
/// [`PipelineError::Picture`] when the canvas cannot be made; writing errors.
pub fn write_bev(path: &Path, recon: &Reconstruction, input: &SequenceInput) -> Result<(), PipelineError> {
    let centres: Vec<Point2<f64>> = recon
        .frames
        .iter()
        .filter_map(|f| f.camera_from_world)
        .map(|p| {
            let c = p.inverse().translation();
            Point2::new(c.x, c.z)
        })
        .collect();
    let picture_error = |reason: String| PipelineError::Picture {
        path: PathBuf::from(path),
        reason,
    };
    if centres.is_empty() {
        return Err(picture_error("no registered frame".into()));
    }
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for c in &centres {
        x0 = x0.min(c.x);
        x1 = x1.max(c.x);
        z0 = z0.min(c.y);
        z1 = z1.max(c.y);
    }
    let margin = 25.0;
    let (x0, x1, z0, z1) = (x0 - margin, x1 + margin, z0 - 5.0, z1 + 2.0 * margin);
    let span = (x1 - x0).max(z1 - z0);
    let ppm = (1200.0 / span).clamp(1.0, 20.0);
    let mut canvas =
        BevCanvas::new((x0, x1), (z0, z1), ppm, viz::DARK).map_err(|e| picture_error(e.to_string()))?;
    canvas.draw_grid(10.0, viz::GRID);
    for status in [PointStatus::Static, PointStatus::Ground, PointStatus::Dynamic] {
        let color = match status {
            PointStatus::Static => viz::GREY,
            PointStatus::Ground => viz::GREEN,
            PointStatus::Dynamic => viz::MAGENTA,
        };
        let pts: Vec<Point2<f64>> = recon
            .points
            .iter()
            .filter(|p| p.status == status)
            .map(|p| Point2::new(p.position_in_world.x, p.position_in_world.z))
            .filter(|p| p.x > x0 && p.x < x1 && p.y > z0 && p.y < z1)
            .collect();
        canvas.draw_points(&pts, 1, color);
    }
    if let Some(poses) = &input.poses {
        let gt: Vec<Point2<f64>> = poses
            .iter()
            .map(|p| Point2::new(p.translation().x, p.translation().z))
            .collect();
        canvas.draw_polyline(&gt, viz::ORANGE, 2);
    }
    canvas.draw_polyline(&centres, viz::CYAN, 2);
    write_png_atomic(path, &canvas.into_image())?;
    Ok(())
}
