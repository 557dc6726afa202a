//! Writing a generated dataset in the KITTI tracking layout.
//!
//! ```text
//! DIR/synth.json                      the SynthConfig (seed included) that made the dataset, written last: it
//!                                     marks a finished dataset
//! DIR/synth.partial                   while the generator writes (removed at the end): marks the folder as its
//!                                     own, so that a killed run is replaced by the next one
//! DIR/image_02/SSSS/NNNNNN.png        frames
//! DIR/label_02/SSSS.txt               KITTI tracking labels: 2D boxes of visible pixels + 3D boxes + track ids
//! DIR/calib/SSSS.txt                  KITTI tracking calibration (P2 = K [I | 0])
//! DIR/poses/SSSS.txt                  WorldFromCamera per frame (world = camera of frame 0, y down)
//! DIR/meta/SSSS.json                  per-track `moving` flag
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use rayon::prelude::*;

use ba2det_geom::PinholeCamera;

use crate::DatasetError;
use crate::io::{remove_stale_temp_files, write_atomic, write_json_atomic};
use crate::kitti::{SequenceMeta, TrackingCalib, TrackingDataset, calib, poses, tracking};

use super::SynthError;
use super::config::SynthConfig;
use super::frame::SequenceGenerator;

/// Frames rendered and encoded together (bounds memory; the order of files stays the frame order).
const BATCH: usize = 8;
/// Folders of the dataset that the generator owns and clears before writing.
const OWNED_FOLDERS: [&str; 5] = ["image_02", "label_02", "calib", "poses", "meta"];
/// The config of a finished dataset, written last.
pub const SYNTH_CONFIG_FILE: &str = "synth.json";
/// The marker of a dataset being written (see the module docs).
const PARTIAL_MARKER: &str = "synth.partial";

/// Progress of [`generate_dataset`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Frames written so far (all sequences).
    pub frames_done: usize,
    /// Frames to write in all.
    pub frames_total: usize,
}

/// What was written for one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSummary {
    /// Sequence name (`SSSS`).
    pub name: String,
    /// Frames.
    pub frames: usize,
    /// Label lines.
    pub labels: usize,
    /// Tracks with at least one label.
    pub tracks: usize,
    /// Of those, moving ones.
    pub moving_tracks: usize,
    /// Whether this is the stop sequence.
    pub stop: bool,
    /// Mean over the frames of the share of the image covered by the union of the 2D boxes
    /// ([`RenderedFrame::box_coverage`](super::RenderedFrame::box_coverage)).
    pub box_coverage: f64,
}

/// What [`generate_dataset`] wrote, and how fast.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Dataset root.
    pub root: PathBuf,
    /// Per sequence.
    pub sequences: Vec<SequenceSummary>,
    /// Frames written.
    pub frames: usize,
    /// Wall time, seconds (rendering, encoding and writing).
    pub seconds: f64,
}

impl DatasetSummary {
    /// Frames written per second of wall time.
    pub fn frames_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.frames as f64 / self.seconds
        } else {
            0.0
        }
    }
}

/// Renders a synthetic dataset under `root` and opens it: the set-up of tests and examples.
///
/// `sequences` ordinary sequences of `frames` frames at image `scale`, drawn with `seed`; every other field is
/// [`SynthConfig::default`]'s (no stop sequence). Scale 0.25 gives 311 × 94 images, a few milliseconds a frame.
///
/// # Errors
/// As [`generate_dataset`] (an out-of-range count or scale is [`SynthError::InvalidConfig`]), and
/// [`SynthError::Dataset`] when the written dataset cannot be opened.
pub fn render_and_open(
    root: &Path,
    seed: u64,
    sequences: usize,
    frames: usize,
    scale: f64,
) -> Result<TrackingDataset, SynthError> {
    let config = SynthConfig {
        seed,
        sequences,
        frames,
        scale,
        ..SynthConfig::default()
    };
    generate_dataset(&config, root, &mut |_| {})?;
    Ok(TrackingDataset::open(root)?)
}

/// The KITTI tracking calibration of a synthetic camera: `P2 = K [I | 0]` (the synthetic camera is the reference
/// camera), the other fields as [`TrackingCalib::from_camera`] makes them.
pub fn synth_calib(camera: &PinholeCamera) -> TrackingCalib {
    TrackingCalib::from_camera(camera)
}

fn encode_png(image: &image::RgbImage, path: &Path) -> Result<Vec<u8>, DatasetError> {
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Sub)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| DatasetError::Image {
            path: path.into(),
            source: e,
        })?;
    Ok(bytes)
}

/// Prepares `root`: creates it, or — if it already holds a synthetic dataset (`synth.json`) or one a killed run
/// left half-written (`synth.partial`) — removes the folders this generator writes, the old `synth.json` and the
/// temporary files of killed writers, so no frame of an earlier run survives. Then marks the folder as being
/// written.
fn prepare_root(root: &Path) -> Result<(), SynthError> {
    if root.exists() {
        let mut entries = std::fs::read_dir(root).map_err(|e| DatasetError::io(root, e))?;
        let empty = entries.next().is_none();
        if !empty {
            let config = root.join(SYNTH_CONFIG_FILE);
            if !config.is_file() && !root.join(PARTIAL_MARKER).is_file() {
                return Err(SynthError::OutputFolder {
                    path: root.into(),
                    reason: format!(
                        "exists, is not empty and holds no {SYNTH_CONFIG_FILE}; refusing to write a dataset into it"
                    ),
                });
            }
            // The marker first: a run killed from here on is still recognised as ours.
            write_atomic(&root.join(PARTIAL_MARKER), b"")?;
            if config.is_file() {
                std::fs::remove_file(&config).map_err(|e| DatasetError::io(&config, e))?;
            }
            for folder in OWNED_FOLDERS {
                let p = root.join(folder);
                if p.exists() {
                    std::fs::remove_dir_all(&p).map_err(|e| DatasetError::io(&p, e))?;
                }
            }
            remove_stale_temp_files(root)?;
            return Ok(());
        }
    }
    write_atomic(&root.join(PARTIAL_MARKER), b"")?;
    Ok(())
}

/// Marks the dataset in `root` finished: `synth.json`, then the marker of a dataset being written removed.
fn finish_root(root: &Path, config: &SynthConfig) -> Result<(), SynthError> {
    write_json_atomic(&root.join(SYNTH_CONFIG_FILE), config)?;
    let marker = root.join(PARTIAL_MARKER);
    std::fs::remove_file(&marker).map_err(|e| DatasetError::io(&marker, e))?;
    Ok(())
}

/// Removes what a failed generator wrote into `root` (the folders it owns, the marker), best effort: the error
/// that stopped it is the one to report. A folder left empty is removed too.
fn discard_partial(root: &Path) {
    for folder in OWNED_FOLDERS {
        let _ = std::fs::remove_dir_all(root.join(folder));
    }
    let _ = std::fs::remove_file(root.join(PARTIAL_MARKER));
    let _ = std::fs::remove_dir(root);
}

/// Generates the dataset described by `config` under `root` and reports progress after every batch of frames.
///
/// A generator that fails (a full disk, an unwritable folder) removes what it wrote before returning the
/// error; one that is killed leaves `synth.partial`, and the next run into `root` replaces it.
///
/// # Errors
/// [`SynthError::InvalidConfig`] for a bad config, [`SynthError::OutputFolder`] when `root` is a non-empty folder
/// that is not a synthetic dataset, [`SynthError::Dataset`] when a file cannot be written.
pub fn generate_dataset(
    config: &SynthConfig,
    root: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<DatasetSummary, SynthError> {
    config.validate()?;
    let start = Instant::now();
    if let Err(e) = prepare_root(root) {
        if root.join(PARTIAL_MARKER).is_file() {
            discard_partial(root);
        }
        return Err(e);
    }
    let result = write_dataset(config, root, progress, start);
    if result.is_err() {
        discard_partial(root);
    }
    result
}

/// The body of [`generate_dataset`] once `root` is prepared.
fn write_dataset(
    config: &SynthConfig,
    root: &Path,
    progress: &mut dyn FnMut(Progress),
    start: Instant,
) -> Result<DatasetSummary, SynthError> {
    let frames_total = config.total_sequences() * config.frames;
    let mut frames_done = 0;
    let mut sequences = Vec::new();
    for index in 0..config.total_sequences() {
        let generator = SequenceGenerator::new(config, index)?;
        let name = generator.name();
        let image_dir = root.join("image_02").join(&name);
        let mut labels = Vec::new();
        let mut coverage = 0.0;
        let mut frame = 0;
        while frame < generator.frames() {
            let end = (frame + BATCH).min(generator.frames());
            let batch: Vec<Result<_, SynthError>> = (frame..end)
                .into_par_iter()
                .map(|i| {
                    let rendered = generator.render_frame(i)?;
                    let path = image_dir.join(format!("{i:06}.png"));
                    let png = encode_png(&rendered.image, &path)?;
                    Ok((path, png, rendered.tracked_objects(), rendered.box_coverage()))
                })
                .collect();
            for item in batch {
                let (path, png, objects, covered) = item?;
                write_atomic(&path, &png)?;
                coverage += covered;
                labels.extend(objects);
            }
            frames_done += end - frame;
            frame = end;
            progress(Progress {
                frames_done,
                frames_total,
            });
        }
        let camera = generator.camera();
        tracking::write_tracking_labels(&root.join("label_02").join(format!("{name}.txt")), &labels)?;
        calib::write_calib(
            &root.join("calib").join(format!("{name}.txt")),
            &synth_calib(camera),
        )?;
        let poses: Vec<_> = (0..generator.frames())
            .map(|i| generator.world_from_camera(i))
            .collect();
        poses::write_poses(&root.join("poses").join(format!("{name}.txt")), &poses)?;
        let mut labelled: Vec<i64> = labels.iter().map(|l| l.track_id).collect();
        labelled.sort_unstable();
        labelled.dedup();
        let tracks: Vec<_> = generator
            .tracks()
            .into_iter()
            .filter(|t| labelled.binary_search(&t.track_id).is_ok())
            .map(|t| t.meta())
            .collect();
        let meta = SequenceMeta { tracks };
        write_json_atomic(&root.join("meta").join(format!("{name}.json")), &meta)?;
        sequences.push(SequenceSummary {
            name,
            frames: generator.frames(),
            labels: labels.len(),
            tracks: meta.tracks.len(),
            moving_tracks: meta.tracks.iter().filter(|t| t.moving).count(),
            stop: config.is_stop_sequence(index),
            box_coverage: coverage / generator.frames().max(1) as f64,
        });
    }
    finish_root(root, config)?;
    Ok(DatasetSummary {
        root: root.into(),
        sequences,
        frames: frames_done,
        seconds: start.elapsed().as_secs_f64(),
    })
}
