//! `ba2det-cli detect`: runs a trained detector on an image, a folder of images or a KITTI tracking folder.
//!
//! Writes, under `--out`:
//! - KITTI tracking layout input: `label_02/SSSS.txt` (track id −1, scores in the last column), ready for
//!   `ba2det-cli eval`;
//! - image or folder input: `labels/NAME.txt` in the KITTI object format;
//! - always: `json/SEQ/NAME.json` (the detections), `overlay/SEQ/NAME.png` (3D boxes drawn in the image) and
//!   `bev/SEQ/NAME.png` (bird's-eye view), unless `--no-pictures`.
//!
//! Plain images carry no calibration: give `--calib` (a KITTI calib file; P2 is used), otherwise a KITTI-like
//! camera is assumed (f = 721.5 px scaled to the image width, principal point at the centre) with a warning.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use ba2det_data::kitti::{
    KittiObject, TrackedObject, TrackingDataset, read_calib, write_object_labels, write_tracking_labels,
};
use ba2det_data::viz::{self, BevCanvas};
use ba2det_geom::{Intrinsics, PinholeCamera};
use ba2det_model::DecodeConfig;
use ba2det_train::Predictor;
use ba2det_train::batcher::load_rgb;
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
    /// Lowest score written to the label files.
    #[arg(long, default_value_t = DecodeConfig::default().score_threshold)]
    pub score_threshold: f64,
    /// Lowest score drawn in the pictures.
    #[arg(long, default_value_t = 0.3)]
    pub draw_threshold: f64,
    /// Peaks decoded per image.
    #[arg(long, default_value_t = DecodeConfig::default().top_k)]
    pub top_k: usize,
    /// Images per forward pass.
    #[arg(long, default_value_t = 4)]
    pub batch_size: usize,
    /// Write no overlay or BEV pictures (labels and JSON only).
    #[arg(long, default_value_t = false)]
    pub no_pictures: bool,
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
        for name in dataset.sequence_names() {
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

/// Overlay: 3D boxes (magenta) and 2D boxes (green) with scores.
fn overlay(image: &RgbImage, camera: &PinholeCamera, objects: &[KittiObject], threshold: f64) -> RgbImage {
    let mut out = image.clone();
    for o in objects.iter().filter(|o| o.score.unwrap_or(0.0) >= threshold) {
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

/// Bird's-eye view: 40 m wide, 0–80 m ahead, 10 m grid.
fn bev(objects: &[KittiObject], threshold: f64) -> anyhow::Result<RgbImage> {
    let mut canvas = BevCanvas::new((-20.0, 20.0), (0.0, 80.0), 6.0, viz::DARK)?;
    canvas.draw_grid(10.0, viz::GRID);
    canvas.draw_point(0.0, 0.0, 4, viz::WHITE);
    for o in objects.iter().filter(|o| o.score.unwrap_or(0.0) >= threshold) {
        if let Some(b) = o.box3d() {
            canvas.draw_footprint(&b, viz::MAGENTA);
        }
    }
    Ok(canvas.into_image())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = ba2det_train::default_device();
    let predictor = Predictor::load(&args.weights, &device)
        .with_context(|| format!("loading {}", args.weights.display()))?;
    let (jobs, tracking) = jobs(&args)?;
    if jobs.is_empty() {
        bail!("no images found in {}", args.data.display());
    }
    if !tracking && args.calib.is_none() {
        tracing::warn!(
            "no --calib given: assuming a KITTI-like camera (f = 721.5 px at 1242 px width, centred)"
        );
    }
    let decode = DecodeConfig {
        top_k: args.top_k,
        score_threshold: args.score_threshold,
    };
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
        let detections = predictor.detect(&pairs, &decode)?;
        model_seconds += t0.elapsed().as_secs_f64();
        for ((job, (image, camera)), objects) in chunk.iter().zip(&pairs).zip(&detections) {
            let json = args
                .out
                .join("json")
                .join(&job.sequence)
                .join(format!("{}.json", job.name));
            ba2det_data::io::write_json_atomic(&json, objects)?;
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
                    objects,
                )?;
            }
            if !args.no_pictures {
                let name = format!("{}.png", job.name);
                let over = overlay(image, camera, objects, args.draw_threshold);
                ba2det_data::io::write_png_atomic(
                    &args.out.join("overlay").join(&job.sequence).join(&name),
                    &over,
                )?;
                let bird = bev(objects, args.draw_threshold)?;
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
