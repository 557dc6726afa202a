//! DoubleClustering and a 3D pseudo box on real KITTI frames: `../shared/data/kitti-odometry-seq1` with the
//! hand-drawn 2D boxes of `tests/data/kitti-odometry-seq1-boxes.json`.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example pseudo_odometry_seq1 -- [--estimate] [--out DIR]
//! ```
//! Reconstructs the sequence (with the dataset's poses held fixed, or `--estimate` for monocular SfM scaled by
//! the camera height), runs the pseudo-label stage and writes `OUT/{label_02,provenance,bev}/…` (`--out`, default
//! `/tmp/ba2det-pseudo-seq1`); prints each object's provenance.

use std::path::{Path, PathBuf};

use ba2det_data::kitti::{KittiObject, ObjectClass, TrackedObject};
use ba2det_geom::Box2d;
use ba2det_geom::sfm::{PoseMode, SfmConfig, SfmOutcome};
use ba2det_pipeline::pseudo::{FrameLabels, PseudoConfig, pseudo_label, write_pseudo_labels};
use ba2det_pipeline::reconstruct::{open_odometry, run_sfm};
use clap::Parser;
use serde::Deserialize;

/// DoubleClustering and 3D pseudo boxes on the real KITTI odometry frames with hand-drawn 2D boxes.
#[derive(Parser)]
struct Args {
    /// Estimate the poses by monocular SfM scaled by the camera height, instead of holding the dataset's fixed.
    #[arg(long)]
    estimate: bool,
    /// Folder that receives the pseudo labels, their provenance and the bird's-eye views.
    #[arg(long, default_value = "/tmp/ba2det-pseudo-seq1")]
    out: PathBuf,
    /// Edge tolerance of the 2D agreement, pixels (`AgreementConfig::edge_tolerance_px`); each object's
    /// agreement is printed with it and without.
    #[arg(long, default_value_t = 0.0)]
    edge_tolerance: f64,
}

#[derive(Deserialize)]
struct Fixture {
    frames: Vec<FixtureFrame>,
}

#[derive(Deserialize)]
struct FixtureFrame {
    frame: usize,
    boxes: Vec<FixtureBox>,
}

#[derive(Deserialize)]
struct FixtureBox {
    track_id: i64,
    bbox: [f64; 4],
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Args {
        estimate,
        out,
        edge_tolerance,
    } = Args::parse();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let data = root.join("../shared/data/kitti-odometry-seq1");
    if !data.is_dir() {
        println!("skipped: {data:?} is absent");
        return Ok(());
    }
    let fixture: Fixture =
        ba2det_data::io::read_json(&root.join("tests/data/kitti-odometry-seq1-boxes.json"))?;
    let mut input = open_odometry(&data)?;
    let mut frames: Vec<FrameLabels> = (0..input.image_paths.len())
        .map(|i| FrameLabels {
            frame: i as u32,
            labels: Vec::new(),
        })
        .collect();
    for f in &fixture.frames {
        let Some(slot) = frames.get_mut(f.frame) else {
            continue;
        };
        for b in &f.boxes {
            let bbox = Box2d::new(b.bbox[0], b.bbox[1], b.bbox[2], b.bbox[3]);
            slot.labels.push(TrackedObject {
                frame: f.frame as u32,
                track_id: b.track_id,
                object: KittiObject::new_2d(ObjectClass::Car, bbox),
            });
        }
    }
    input.boxes = frames
        .iter()
        .map(|f| f.labels.iter().map(|l| l.object.bbox).collect())
        .collect();
    let config = SfmConfig {
        pose_mode: if estimate {
            PoseMode::Estimate
        } else {
            PoseMode::Given
        },
        ..SfmConfig::default()
    };
    let start = std::time::Instant::now();
    let (outcome, _) = run_sfm(&input, &config, &|_, _| {})?;
    let result = match outcome {
        SfmOutcome::Reconstructed(result) => result,
        SfmOutcome::Skipped(reason) => return Err(format!("reconstruction skipped: {reason}").into()),
    };
    let reconstruction = &result.reconstruction;
    println!(
        "reconstructed {} of {} frames, {} points in {:.1} s ({:?} poses)",
        reconstruction.registered_frames(),
        reconstruction.frames.len(),
        reconstruction.points.len(),
        start.elapsed().as_secs_f64(),
        config.pose_mode
    );
    let mut pseudo = PseudoConfig::default();
    pseudo.boxfit.agreement.edge_tolerance_px = edge_tolerance;
    let labels = pseudo_label("kitti-odometry-seq1", reconstruction, &frames, &pseudo)?;
    let outputs = write_pseudo_labels(&out, reconstruction, &labels, None)?;
    for o in &labels.provenance.objects {
        println!(
            "track {} {:?}: {} boxes, {} points, view span {:?}°, observed {:?}, box in world {:?}",
            o.track_id,
            o.provenance,
            o.boxes,
            o.point_count,
            o.view_span_deg.map(|v| (v * 10.0).round() / 10.0),
            o.observed,
            o.box_in_world
        );
        if let Some(b) = &o.box_in_world {
            // The hand-drawn boxes of the object's label tracks (the frame index is the reconstruction's).
            let annotated: Vec<(usize, Box2d)> = frames
                .iter()
                .enumerate()
                .flat_map(|(i, f)| {
                    f.labels
                        .iter()
                        .filter(|l| o.label_track_ids.contains(&l.track_id))
                        .map(move |l| (i, l.object.bbox))
                })
                .collect();
            let agreement = |tolerance: f64| {
                let config = ba2det_geom::boxfit::AgreementConfig {
                    edge_tolerance_px: tolerance,
                    ..pseudo.boxfit.agreement.clone()
                };
                ba2det_geom::boxfit::box_agreement(b, reconstruction, annotated.clone(), &config)
                    .trimmed_mean_iou
                    .map(|v| (v * 1000.0).round() / 1000.0)
            };
            println!(
                "  agreement with the hand-drawn boxes (trimmed mean IoU): {:?} plain, {:?} at {edge_tolerance} px tolerance",
                agreement(0.0),
                agreement(edge_tolerance)
            );
        }
    }
    println!(
        "wrote {:?}, {:?}, {:?}",
        outputs.labels, outputs.provenance, outputs.bev
    );
    Ok(())
}
