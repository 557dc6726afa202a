//! Moving-car pseudo labels from tracking + object-centric local BA on the rendered synthetic dataset.
//!
//! Renders a sequence (`ba2det_data::synth`), makes detector-like boxes from its hidden 3D labels (depth error
//! ~5 % of the depth per frame plus a 2 % per-track bias, lateral 0.15 m, yaw 0.12 rad with 10 % flipped by π, size
//! 5 % per frame plus 3 % per track, 2D boxes ±2 px, 10 % missed, a false positive in 30 % of the frames), and
//! scores the pseudo labels of the MOVING cars within 50 m at BEV IoU 0.5 (`ba2det_eval::pseudo_label_quality`,
//! motion filter from `meta/SSSS.json`): the raw detections gated onto the 2D labels ("before") against
//! `ba2det_pipeline::lba::refine_sequence` ("after": tracking + local BA, then the same gating).
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example lba_moving -- [--frames N] [--out DIR] [seeds…]
//! ```
//! Writes each seed's dataset under `OUT/SEED/` (`--out`, default `/tmp/ba2det-lba-moving`); seeds default to
//! 301 302, 60 frames each.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::PathBuf;

use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_data::synth::render_and_open;
use ba2det_eval::{FrameKey, Frames, GtObject, MotionFilter, PseudoLabelConfig, pseudo_label_quality};
use ba2det_geom::{Box2d, Box3d, Dimensions, WorldFromCamera};
use ba2det_pipeline::lba::{KeypointConfig, LbaConfig, gate_detections, refine_sequence};
use clap::Parser;
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A draw from the normal distribution of mean 0 and standard deviation `std`.
fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    std * rng.sample::<f64, _>(StandardNormal)
}

/// Per-track biases of the simulated detector: relative depth and size.
struct TrackBias {
    depth: f64,
    size: f64,
}

/// Detector-like boxes for every frame from the GT labels (see the module docs for the noise).
fn simulate_detections(
    sequence: &ba2det_data::kitti::dataset::Sequence,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<KittiObject>> {
    let mut bias: HashMap<i64, TrackBias> = HashMap::new();
    sequence
        .frames
        .iter()
        .map(|frame| {
            let mut out = Vec::new();
            for label in sequence.labels_in_frame(frame.index) {
                let Some(gt) = label.object.box3d() else {
                    continue;
                };
                if label.object.class == ObjectClass::DontCare || rng.random_bool(0.1) {
                    continue;
                }
                let b = bias.entry(label.track_id).or_insert_with(|| TrackBias {
                    depth: gaussian(rng, 0.02),
                    size: gaussian(rng, 0.03),
                });
                let (depth_bias, size_bias) = (b.depth, b.size);
                let factor = 1.0 + depth_bias + gaussian(rng, 0.05);
                let c = gt.bottom_center;
                let location = Point3::new(c.x * factor + gaussian(rng, 0.15), c.y, c.z * factor);
                let mut yaw = gt.yaw + gaussian(rng, 0.12);
                if rng.random_bool(0.1) {
                    yaw += PI;
                }
                let d = gt.dimensions;
                let mut scale = || (1.0 + size_bias + gaussian(rng, 0.05)).max(0.5);
                let dimensions = Dimensions::new(d.height * scale(), d.width * scale(), d.length * scale());
                let bb = label.object.bbox;
                let bbox = Box2d::new(
                    bb.x1 + gaussian(rng, 2.0),
                    bb.y1 + gaussian(rng, 2.0),
                    bb.x2 + gaussian(rng, 2.0),
                    bb.y2 + gaussian(rng, 2.0),
                );
                let mut object = KittiObject::new_3d(
                    label.object.class.clone(),
                    bbox,
                    &Box3d::new(location, dimensions, ba2det_geom::pose::wrap_angle(yaw)),
                );
                object.score = Some(rng.random_range(0.55..1.0));
                out.push(object);
            }
            if rng.random_bool(0.3) {
                let fp = Box3d::new(
                    Point3::new(rng.random_range(-10.0..10.0), 1.65, rng.random_range(5.0..60.0)),
                    Dimensions::new(1.5, 1.7, 4.2),
                    rng.random_range(-PI..PI),
                );
                if let Some(bbox) = fp.project_to_image(&sequence.camera) {
                    let mut object = KittiObject::new_3d(ObjectClass::Car, bbox, &fp);
                    object.score = Some(rng.random_range(0.5..0.8));
                    out.push(object);
                }
            }
            out
        })
        .collect()
}

/// Moving-car pseudo labels from tracking + object-centric local BA on rendered synthetic videos.
#[derive(Parser)]
struct Args {
    /// Seeds of the synthetic videos, one video each (none: 301 302).
    seeds: Vec<u64>,
    /// Frames rendered per video.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Folder that receives each seed's dataset, in `SEED/data`.
    #[arg(long, default_value = "/tmp/ba2det-lba-moving")]
    out: PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let frames = args.frames;
    let mut seeds = args.seeds;
    if seeds.is_empty() {
        seeds = vec![301, 302];
    }
    let config = LbaConfig::default();
    let eval = |motion| PseudoLabelConfig {
        bev_iou_thresholds: vec![0.5],
        error_match_iou: 0.5,
        max_distance: Some(50.0),
        motion,
        ..PseudoLabelConfig::default()
    };
    let mut all_gt: Frames<GtObject> = Frames::new();
    let mut all_before: Frames<KittiObject> = Frames::new();
    let mut all_after: Frames<KittiObject> = Frames::new();
    let mut all_boxes_only: Frames<KittiObject> = Frames::new();
    // Ablation: the same tracks and local BA with no keypoints (box and motion priors only).
    let boxes_only = LbaConfig {
        keypoints: KeypointConfig {
            max_points_per_track: 0,
            ..KeypointConfig::default()
        },
        ..LbaConfig::default()
    };
    for seed in &seeds {
        let dir = args.out.join(seed.to_string());
        let data = dir.join("data");
        let start = std::time::Instant::now();
        let dataset = render_and_open(&data, *seed, 1, frames, 1.0)?;
        let render_s = start.elapsed().as_secs_f64();
        let name = dataset
            .sequence_names()
            .into_iter()
            .next()
            .ok_or("no sequence rendered")?;
        let sequence = dataset.load_sequence(&name)?;
        let poses: Vec<WorldFromCamera> = sequence
            .frames
            .iter()
            .map(|f| sequence.pose(f.index).copied().ok_or("a frame has no ego pose"))
            .collect::<Result<_, _>>()?;
        let mut rng = ChaCha8Rng::seed_from_u64(*seed);
        let detections = simulate_detections(&sequence, &mut rng);

        let (before, _) = gate_detections(&sequence, &detections, &config);
        let start = std::time::Instant::now();
        let refined = refine_sequence(&sequence, &poses, &detections, &config, false)?;
        let refine_s = start.elapsed().as_secs_f64();
        let ablation = refine_sequence(&sequence, &poses, &detections, &boxes_only, false)?;

        let meta = sequence.meta.clone().unwrap_or_default();
        let key = |l: &TrackedObject| FrameKey::new(format!("{seed}/{}", sequence.name), l.frame);
        let mut gt: Frames<GtObject> = Frames::new();
        for l in &sequence.labels {
            let g = GtObject {
                object: l.object.clone(),
                track_id: Some(l.track_id),
                moving: meta.is_moving(l.track_id),
            };
            gt.entry(key(l)).or_default().push(g.clone());
            all_gt.entry(key(l)).or_default().push(g);
        }
        let as_frames = |lines: &[TrackedObject]| {
            let mut f: Frames<KittiObject> = Frames::new();
            for l in lines {
                f.entry(key(l)).or_default().push(l.object.clone());
            }
            f
        };
        for l in &before {
            all_before.entry(key(l)).or_default().push(l.object.clone());
        }
        for l in &refined.labels {
            all_after.entry(key(l)).or_default().push(l.object.clone());
        }
        for l in &ablation.labels {
            all_boxes_only.entry(key(l)).or_default().push(l.object.clone());
        }
        let b = pseudo_label_quality(&gt, &as_frames(&before), &eval(MotionFilter::Moving), |_| true);
        let a = pseudo_label_quality(
            &gt,
            &as_frames(&refined.labels),
            &eval(MotionFilter::Moving),
            |_| true,
        );
        let long = refined
            .tracks
            .iter()
            .filter(|t| t.frames.len() >= config.min_track_frames)
            .count();
        let ba = refined.tracks.iter().filter(|t| t.refined).count();
        let moving = refined.tracks.iter().filter(|t| t.moving).count();
        let keypoints: usize = refined.tracks.iter().map(|t| t.keypoints).sum();
        println!(
            "seed {seed}: {} frames, {} kept detections, {} tracks ({long} ≥ {} frames, {ba} refined, {moving} moving, {keypoints} keypoints); render {render_s:.0} s, tracking + keypoints + local BA {refine_s:.1} s",
            sequence.frames.len(),
            refined.kept_detections,
            refined.tracks.len(),
            config.min_track_frames
        );
        println!(
            "  moving cars ≤ 50 m ({} GT boxes): recall@BEV0.5 before {:.3} → after {:.3}",
            a.num_gt, b.recall[0].recall, a.recall[0].recall
        );
    }
    println!("all seeds {seeds:?}:");
    for (what, motion) in [("moving", MotionFilter::Moving), ("static", MotionFilter::Static)] {
        let b = pseudo_label_quality(&all_gt, &all_before, &eval(motion), |_| true);
        let a = pseudo_label_quality(&all_gt, &all_after, &eval(motion), |_| true);
        let n = pseudo_label_quality(&all_gt, &all_boxes_only, &eval(motion), |_| true);
        let med = |s: &ba2det_eval::pseudo::ErrorStats| s.median.unwrap_or(f64::NAN);
        println!(
            "  {what} cars ≤ 50 m ({} GT boxes): recall@BEV0.5 before {:.3} → after {:.3}; precision {:.3} → {:.3}",
            a.num_gt, b.recall[0].recall, a.recall[0].recall, b.recall[0].precision, a.recall[0].precision
        );
        println!(
            "    median centre error {:.2} → {:.2} m, median yaw error {:.1}° → {:.1}° (mod π {:.1}° → {:.1}°) over the BEV-0.5 matches",
            med(&b.center_error_m),
            med(&a.center_error_m),
            med(&b.yaw_error_rad).to_degrees(),
            med(&a.yaw_error_rad).to_degrees(),
            med(&b.yaw_error_mod_pi_rad).to_degrees(),
            med(&a.yaw_error_mod_pi_rad).to_degrees()
        );
        println!(
            "    ablation, local BA without keypoints: recall {:.3}, median centre error {:.2} m, median yaw error {:.1}°",
            n.recall[0].recall,
            med(&n.center_error_m),
            med(&n.yaw_error_rad).to_degrees()
        );
    }
    Ok(())
}
