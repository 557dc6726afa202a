//! `ba2det-cli detect`: runs a trained detector on an image, a folder of images or a KITTI tracking folder.
//!
//! Writes, under `--out`:
//! - KITTI tracking layout input: `label_02/SSSS.txt` (track id −1, scores in the last column), ready for
//!   `ba2det-cli eval`;
//! - image or folder input: `labels/NAME.txt` in the KITTI object format;
//! - always: `json/SEQ/NAME.json` (the detections), `overlay/SEQ/NAME.png` (3D boxes drawn in the image) and
//!   `bev/SEQ/NAME.png` (bird's-eye view), unless `--no-pictures`.
//!
//! Scores are the heatmap score times the depth confidence `exp(−a·σ − b·σ/z)` of `DecodeConfig::default()`
//! (`--depth-confidence-per-metre`, `--depth-confidence-relative`; 0 and 0 give the heatmap score), except
//! with `--video`, where they stay heatmap scores for the tracker's score filter unless the flags are given.
//!
//! Plain images carry no calibration: give `--calib` (a KITTI calib file; P2 is used), otherwise a KITTI-like
//! camera is assumed (f = 721.5 px scaled to the image width, principal point at the centre) with a warning.
//!
//! `--video` (KITTI tracking folder input) treats each sequence as a video: the detections of every frame go
//! through the 3D tracker (one ImmortalTracker-style tracker per class, in the world frame of the dataset's ego
//! poses, or of the camera with a warning when the dataset has none) and, with `--local-ba`, through
//! object-centric local BA per track. `label_02/SSSS.txt` then holds the tracked boxes with their track ids
//! (the tracker's score filter `min_score` of `--lba-config` applies), the pictures show the track ids, and
//! `json/` keeps the raw per-frame detections.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use ba2det_data::kitti::{
    KittiObject, TrackedObject, TrackingDataset, read_calib, write_object_labels, write_tracking_labels,
};
use ba2det_data::viz::{self, BevCanvas};
use ba2det_geom::{Intrinsics, PinholeCamera, WorldFromCamera};
use ba2det_model::DecodeConfig;
use ba2det_pipeline::lba::LbaConfig;
use ba2det_train::batcher::load_rgb;
use ba2det_train::relabel::{detect_sequence, track_sequence};
use ba2det_train::{Predictor, ScoredObject};
use image::RgbImage;

/// Arguments of `ba2det-cli detect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint folder (with model.safetensors and model.json), or a file inside it.
    #[arg(long)]
    pub weights: PathBuf,
    /// An image, a folder of images, or a KITTI tracking folder (image_02/, calib/).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// KITTI calibration file for image/folder input (P2 is used).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Lowest heatmap score written to the label files (compared before the depth confidence weights the
    /// score).
    #[arg(long, default_value_t = DecodeConfig::default().score_threshold)]
    pub score_threshold: f64,
    /// Lowest heatmap score drawn in the pictures (the labels drawn beside the boxes give the written score).
    #[arg(long, default_value_t = 0.3)]
    pub draw_threshold: f64,
    /// Weight `a` of the depth uncertainty σ (metres) in the score, `heatmap · exp(−a·σ − b·σ/z)`. Default:
    /// `DecodeConfig::default()`'s (0.3), or 0 with `--video`, whose tracker score filter is set on heatmap
    /// scores.
    #[arg(long)]
    pub depth_confidence_per_metre: Option<f64>,
    /// Weight `b` of the relative depth uncertainty σ/z in the score (see above). Default:
    /// `DecodeConfig::default()`'s (10), or 0 with `--video`.
    #[arg(long)]
    pub depth_confidence_relative: Option<f64>,
    /// Candidates decoded per image. Default: `DecodeConfig::default()`'s (100), or 50 with `--video`, whose
    /// tracker was set on 3×3 max-pool peaks (`DecodeConfig::heatmap_only`).
    #[arg(long)]
    pub top_k: Option<usize>,
    /// Side of the max-pool window that finds heatmap peaks (odd; 1: every cell is a candidate). Default: 1,
    /// or 3 with `--video`.
    #[arg(long)]
    pub peak_window: Option<usize>,
    /// Drop a detection whose bird's-eye-view IoU with a better-scored one exceeds this (1: no such
    /// suppression). Default: 0.1, or 1 with `--video`.
    #[arg(long)]
    pub bev_nms_iou: Option<f64>,
    /// Images per forward pass.
    #[arg(long, default_value_t = 4)]
    pub batch_size: usize,
    /// Write no overlay or BEV pictures (labels and JSON only).
    #[arg(long, default_value_t = false)]
    pub no_pictures: bool,
    /// Track the detections over each sequence of a KITTI tracking folder in 3D and write track ids.
    #[arg(long, default_value_t = false)]
    pub video: bool,
    /// With `--video`: refine every long-enough track by object-centric local BA (KLT keypoints in its boxes).
    #[arg(long, default_value_t = false, requires = "video")]
    pub local_ba: bool,
    /// With `--video`: tracker, local BA and score-filter settings, a TOML file of `LbaConfig` fields
    /// (`[tracker]`, `[object_ba]`, `[keypoints]`, `min_score`, ...); missing fields take their defaults.
    #[arg(long, requires = "video")]
    pub lba_config: Option<PathBuf>,
    /// Only this sequence of a KITTI tracking folder.
    #[arg(long)]
    pub sequence: Option<String>,
}

/// One frame to run on.
struct Job {
    sequence: String,
    name: String,
    frame: u32,
    path: PathBuf,
    camera: Option<PinholeCamera>,
}

/// KITTI's focal length at its 1242-pixel width, used when an image comes without calibration.
const KITTI_FOCAL_AT_1242: f64 = 721.5377;

fn default_camera(width: u32, height: u32) -> PinholeCamera {
    let f = KITTI_FOCAL_AT_1242 * width as f64 / 1242.0;
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
    };
    PinholeCamera::new(k, width, height)
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The sequences of a KITTI tracking folder, or only `only`.
fn sequence_names(dataset: &TrackingDataset, only: Option<&str>) -> anyhow::Result<Vec<String>> {
    let names = dataset.sequence_names();
    match only {
        None => Ok(names),
        Some(s) if names.iter().any(|n| n == s) => Ok(vec![s.to_string()]),
        Some(s) => bail!(
            "no sequence {s:?} in {}; it has {names:?}",
            dataset.root().display()
        ),
    }
}

/// The frames of the input and whether it is a KITTI tracking folder.
fn jobs(args: &Args) -> anyhow::Result<(Vec<Job>, bool)> {
    let calib_camera = |w: u32, h: u32| -> anyhow::Result<Option<PinholeCamera>> {
        match &args.calib {
            Some(c) => {
                let calib = read_calib(c).with_context(|| format!("reading {}", c.display()))?;
                Ok(Some(calib.camera(w, h)?))
            }
            None => Ok(None),
        }
    };
    if args.data.is_file() {
        let (w, h) = image::image_dimensions(&args.data)
            .with_context(|| format!("reading {}", args.data.display()))?;
        let job = Job {
            sequence: "images".into(),
            name: stem(&args.data),
            frame: 0,
            path: args.data.clone(),
            camera: calib_camera(w, h)?,
        };
        return Ok((vec![job], false));
    }
    if args.data.join("image_02").is_dir() {
        let dataset =
            TrackingDataset::open(&args.data).with_context(|| format!("opening {}", args.data.display()))?;
        let mut out = Vec::new();
        for name in sequence_names(&dataset, args.sequence.as_deref())? {
            let seq = dataset
                .load_sequence(&name)
                .with_context(|| format!("loading sequence {name}"))?;
            for f in &seq.frames {
                out.push(Job {
                    sequence: name.clone(),
                    name: format!("{:06}", f.index),
                    frame: f.index,
                    path: f.image_path.clone(),
                    camera: Some(seq.camera),
                });
            }
        }
        return Ok((out, true));
    }
    if args.data.is_dir() {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&args.data)
            .with_context(|| format!("listing {}", args.data.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        paths.sort();
        let mut out = Vec::new();
        for (i, p) in paths.into_iter().enumerate() {
            let (w, h) = image::image_dimensions(&p).with_context(|| format!("reading {}", p.display()))?;
            out.push(Job {
                sequence: "images".into(),
                name: stem(&p),
                frame: i as u32,
                camera: calib_camera(w, h)?,
                path: p,
            });
        }
        return Ok((out, false));
    }
    bail!(
        "{} is neither an image, a folder of images nor a KITTI tracking folder",
        args.data.display()
    )
}

/// The detections whose heatmap score is at least `threshold` (what the pictures draw).
fn drawn(scored: &[ScoredObject], threshold: f64) -> Vec<&KittiObject> {
    scored
        .iter()
        .filter(|s| s.heatmap_score >= threshold)
        .map(|s| &s.object)
        .collect()
}

/// Overlay of `objects`: 2D boxes green, 3D boxes magenta, each tagged with its score and depth.
fn overlay(image: &RgbImage, camera: &PinholeCamera, objects: &[&KittiObject]) -> RgbImage {
    let mut out = image.clone();
    for o in objects {
        viz::draw_box2d(&mut out, &o.bbox, viz::GREEN);
        if let Some(b) = o.box3d() {
            viz::draw_box3d(&mut out, &b, camera, viz::MAGENTA);
        }
        let text = format!("{:.2} {:.0}m", o.score.unwrap_or(0.0), o.location.z);
        let _ = viz::draw_label(
            &mut out,
            &text,
            o.bbox.x1 as i32,
            (o.bbox.y1 as i32 - 14).max(0),
            11,
            viz::WHITE,
            viz::DARK,
        );
    }
    out
}

/// Bird's-eye view of `objects`: 40 m wide, 0–80 m ahead, 10 m grid.
fn bev(objects: &[&KittiObject]) -> anyhow::Result<RgbImage> {
    let mut canvas = BevCanvas::new((-20.0, 20.0), (0.0, 80.0), 6.0, viz::DARK)?;
    canvas.draw_grid(10.0, viz::GRID);
    canvas.draw_point(0.0, 0.0, 4, viz::WHITE);
    for o in objects {
        if let Some(b) = o.box3d() {
            canvas.draw_footprint(&b, viz::MAGENTA);
        }
    }
    Ok(canvas.into_image())
}

/// Overlay of tracked boxes: 3D boxes coloured by track, tagged with the track id and score.
fn overlay_tracked(image: &RgbImage, camera: &PinholeCamera, lines: &[&TrackedObject]) -> RgbImage {
    let mut out = image.clone();
    for l in lines {
        let color = track_color(l.track_id);
        viz::draw_box2d(&mut out, &l.object.bbox, viz::GREEN);
        if let Some(b) = l.object.box3d() {
            viz::draw_box3d(&mut out, &b, camera, color);
        }
        let text = format!(
            "#{} {:.2} {:.0}m",
            l.track_id,
            l.object.score.unwrap_or(0.0),
            l.object.location.z
        );
        let _ = viz::draw_label(
            &mut out,
            &text,
            l.object.bbox.x1 as i32,
            (l.object.bbox.y1 as i32 - 14).max(0),
            11,
            viz::WHITE,
            viz::DARK,
        );
    }
    out
}

/// A stable colour per track id.
fn track_color(track_id: i64) -> image::Rgb<u8> {
    const PALETTE: [image::Rgb<u8>; 4] = [viz::MAGENTA, viz::CYAN, viz::ORANGE, viz::WHITE];
    PALETTE[track_id.rem_euclid(PALETTE.len() as i64) as usize]
}

/// Bird's-eye view of tracked boxes, coloured by track.
fn bev_tracked(lines: &[&TrackedObject]) -> anyhow::Result<RgbImage> {
    let mut canvas = BevCanvas::new((-20.0, 20.0), (0.0, 80.0), 6.0, viz::DARK)?;
    canvas.draw_grid(10.0, viz::GRID);
    canvas.draw_point(0.0, 0.0, 4, viz::WHITE);
    for l in lines {
        if let Some(b) = l.object.box3d() {
            canvas.draw_footprint(&b, track_color(l.track_id));
        }
    }
    Ok(canvas.into_image())
}

/// `--video`: detect, track (and refine) each sequence of a KITTI tracking folder.
fn run_video(args: &Args, predictor: &Predictor, decode: &DecodeConfig) -> anyhow::Result<()> {
    if !args.data.join("image_02").is_dir() {
        bail!(
            "--video needs a KITTI tracking folder (image_02/, calib/); {} is none",
            args.data.display()
        );
    }
    let lba: LbaConfig = match &args.lba_config {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => LbaConfig::default(),
    };
    let dataset =
        TrackingDataset::open(&args.data).with_context(|| format!("opening {}", args.data.display()))?;
    let started = Instant::now();
    let (mut frames, mut model_seconds, mut track_seconds) = (0usize, 0.0, 0.0);
    for name in sequence_names(&dataset, args.sequence.as_deref())? {
        let seq = dataset
            .load_sequence(&name)
            .with_context(|| format!("loading sequence {name}"))?;
        let t0 = Instant::now();
        let detections = detect_sequence(predictor, &seq, decode, args.batch_size, true)?;
        model_seconds += t0.elapsed().as_secs_f64();
        frames += seq.frames.len();
        let poses: Vec<WorldFromCamera> = match seq
            .frames
            .iter()
            .map(|f| seq.pose(f.index).copied())
            .collect::<Option<Vec<_>>>()
        {
            Some(p) => p,
            None => {
                tracing::warn!(
                    "sequence {name}: the dataset has no ego poses for every frame; tracking in the camera \
                     frame (ego motion appears as object motion)"
                );
                vec![WorldFromCamera::identity(); seq.frames.len()]
            }
        };
        let t1 = Instant::now();
        let (lines, refined) = track_sequence(&seq, &poses, &detections, &lba, args.local_ba, true)?;
        track_seconds += t1.elapsed().as_secs_f64();
        write_tracking_labels(&args.out.join("label_02").join(format!("{name}.txt")), &lines)?;
        for (frame, objects) in seq.frames.iter().zip(&detections) {
            let json = args
                .out
                .join("json")
                .join(&name)
                .join(format!("{:06}.json", frame.index));
            ba2det_data::io::write_json_atomic(&json, objects)?;
            if !args.no_pictures {
                let in_frame: Vec<&TrackedObject> = lines.iter().filter(|l| l.frame == frame.index).collect();
                let image = load_rgb(&frame.image_path)?;
                let file = format!("{:06}.png", frame.index);
                ba2det_data::io::write_png_atomic(
                    &args.out.join("overlay").join(&name).join(&file),
                    &overlay_tracked(&image, &seq.camera, &in_frame),
                )?;
                ba2det_data::io::write_png_atomic(
                    &args.out.join("bev").join(&name).join(&file),
                    &bev_tracked(&in_frame)?,
                )?;
            }
        }
        let refined_tracks = refined.tracks.iter().filter(|t| t.refined).count();
        let moving = refined.tracks.iter().filter(|t| t.refined && t.moving).count();
        println!(
            "sequence {name}: {} frames, {} kept detections, {} tracks ({refined_tracks} refined by local BA, \
             {moving} moving), {} tracked boxes",
            seq.frames.len(),
            refined.kept_detections,
            refined.tracks.len(),
            lines.len()
        );
    }
    let cfg = predictor.config();
    println!(
        "{frames} frames: {:.1} images/s model (load + resize + forward + decode at {}x{}), tracking{} {:.1} \
         frames/s, {:.1} frames/s overall; wrote {}",
        frames as f64 / model_seconds.max(1e-9),
        cfg.input_width,
        cfg.input_height,
        if args.local_ba { " + local BA" } else { "" },
        frames as f64 / track_seconds.max(1e-9),
        frames as f64 / started.elapsed().as_secs_f64().max(1e-9),
        args.out.display()
    );
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = ba2det_train::default_device();
    let predictor = Predictor::load(&args.weights, &device)
        .with_context(|| format!("loading {}", args.weights.display()))?;
    let base = if args.video {
        DecodeConfig::heatmap_only()
    } else {
        DecodeConfig::default()
    };
    let decode = DecodeConfig {
        top_k: args.top_k.unwrap_or(base.top_k),
        score_threshold: args.score_threshold,
        depth_confidence_per_metre: args
            .depth_confidence_per_metre
            .unwrap_or(base.depth_confidence_per_metre),
        depth_confidence_relative: args
            .depth_confidence_relative
            .unwrap_or(base.depth_confidence_relative),
        peak_window: args.peak_window.unwrap_or(base.peak_window),
        bev_nms_iou: args.bev_nms_iou.unwrap_or(base.bev_nms_iou),
    };
    decode.validate().map_err(anyhow::Error::msg)?;
    if args.video {
        return run_video(&args, &predictor, &decode);
    }
    let (jobs, tracking) = jobs(&args)?;
    if jobs.is_empty() {
        bail!("no images found in {}", args.data.display());
    }
    if !tracking && args.calib.is_none() {
        tracing::warn!(
            "no --calib given: assuming a KITTI-like camera (f = 721.5 px at 1242 px width, centred)"
        );
    }
    let mut tracks: std::collections::BTreeMap<String, Vec<TrackedObject>> = Default::default();
    let started = Instant::now();
    let mut model_seconds = 0.0;
    for chunk in jobs.chunks(args.batch_size.max(1)) {
        let images: Vec<RgbImage> = chunk
            .iter()
            .map(|j| load_rgb(&j.path))
            .collect::<Result<_, _>>()?;
        let cameras: Vec<PinholeCamera> = chunk
            .iter()
            .zip(&images)
            .map(|(j, img)| {
                j.camera
                    .unwrap_or_else(|| default_camera(img.width(), img.height()))
            })
            .collect();
        let pairs: Vec<(&RgbImage, PinholeCamera)> = images.iter().zip(cameras.iter().copied()).collect();
        let t0 = Instant::now();
        let detections = predictor.detect_scored(&pairs, &decode)?;
        model_seconds += t0.elapsed().as_secs_f64();
        for ((job, (image, camera)), scored) in chunk.iter().zip(&pairs).zip(&detections) {
            let objects: Vec<KittiObject> = scored.iter().map(|s| s.object.clone()).collect();
            let json = args
                .out
                .join("json")
                .join(&job.sequence)
                .join(format!("{}.json", job.name));
            ba2det_data::io::write_json_atomic(&json, &objects)?;
            if tracking {
                let seq = tracks.entry(job.sequence.clone()).or_default();
                seq.extend(objects.iter().map(|o| TrackedObject {
                    frame: job.frame,
                    track_id: -1,
                    object: o.clone(),
                }));
            } else {
                write_object_labels(
                    &args.out.join("labels").join(format!("{}.txt", job.name)),
                    &objects,
                )?;
            }
            if !args.no_pictures {
                let name = format!("{}.png", job.name);
                let shown = drawn(scored, args.draw_threshold);
                let over = overlay(image, camera, &shown);
                ba2det_data::io::write_png_atomic(
                    &args.out.join("overlay").join(&job.sequence).join(&name),
                    &over,
                )?;
                let bird = bev(&shown)?;
                ba2det_data::io::write_png_atomic(
                    &args.out.join("bev").join(&job.sequence).join(&name),
                    &bird,
                )?;
            }
        }
    }
    for (seq, objects) in &tracks {
        write_tracking_labels(&args.out.join("label_02").join(format!("{seq}.txt")), objects)?;
    }
    let total = started.elapsed().as_secs_f64();
    let cfg = predictor.config();
    println!(
        "{} images: {:.1} images/s model (resize + forward + decode at {}x{}), {:.1} images/s overall; wrote {}",
        jobs.len(),
        jobs.len() as f64 / model_seconds.max(1e-9),
        cfg.input_width,
        cfg.input_height,
        jobs.len() as f64 / total.max(1e-9),
        args.out.display()
    );
    Ok(())
}
