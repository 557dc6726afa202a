//! Do the 2D-agreement gates still admit good 3D boxes when the 2D boxes are loose or noisy, as annotated and
//! detected boxes are? Renders synthetic videos, takes the hidden 3D box of every static car within 50 m, and
//! scores it against its own 2D boxes after they were dilated and jittered — with and without an edge
//! tolerance ([`ba2det_geom::boxfit::AgreementConfig::edge_tolerance_px`]) — next to the same box moved by a
//! typical fitting error (1.5 m along its heading, 10 % of its range along the viewing ray, 20° of yaw). Prints,
//! per perturbation and tolerance, the share of true boxes that pass the box-fit completeness gate (0.6) and the
//! G_θ gate (0.7), and the share of moved boxes that pass them too.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example box_tolerance -- [--frames 40] [--out DIR] [seeds…]
//! ```
//!
//! The dataset's poses stand in for the reconstruction (the gate's input is the 3D box and the frames' poses),
//! so no structure-from-motion runs. The rendered 2D boxes are 0.966 × 0.936 of their boxes' projections (the
//! renderer's cars are rounder than their boxes, `examples/box_projection_bias`); the projections are scaled by
//! that silhouette ratio before comparing, so that unperturbed boxes stand for real annotations (KITTI: 1.007).

use std::collections::BTreeMap;
use std::path::PathBuf;

use ba2det_data::kitti::TrackingDataset;
use ba2det_data::synth::{SynthConfig, generate_dataset};
use ba2det_geom::boxfit::{AgreementConfig, box_agreement};
use ba2det_geom::pose::CameraFromCamera;
use ba2det_geom::{Box2d, Box3d, ReconstructedFrame, Reconstruction, ScaleSource};
use clap::Parser;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The 2D-agreement gates on loose and noisy 2D boxes.
#[derive(Parser)]
struct Args {
    /// Seeds of the synthetic videos, one video each (none: 201 202 203).
    seeds: Vec<u64>,
    /// Frames rendered per video.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Folder that receives each seed's dataset, in `SEED/`.
    #[arg(long, default_value = "/tmp/ba2det-box-tolerance")]
    out: PathBuf,
    /// Edge tolerances to compare, pixels.
    #[arg(long, value_delimiter = ',', default_value = "0,3,5,8,10")]
    tolerances: Vec<f64>,
}

/// How the 2D boxes are degraded: growth per side and the standard deviation of each edge's noise, pixels.
const PERTURBATIONS: [(f64, f64); 6] = [
    (0.0, 0.0),
    (5.0, 0.0),
    (10.0, 0.0),
    (0.0, 5.0),
    (0.0, 10.0),
    (5.0, 5.0),
];
/// The box-fit completeness gate and the G_θ gate (defaults of `CompletenessConfig` and `GbaConfig`).
const GATES: [f64; 2] = [0.6, 0.7];

/// Counts of one (perturbation, tolerance) cell: boxes passing each of [`GATES`], and boxes scored.
#[derive(Default)]
struct Tally {
    true_pass: [usize; 2],
    moved_pass: [usize; 2],
    true_scored: usize,
    moved_scored: usize,
}

/// One static car: its world box and its 2D boxes `(frame position, box)`.
struct Car {
    box_in_world: Box3d,
    range: f64,
    boxes: Vec<(usize, Box2d)>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let seeds = if args.seeds.is_empty() {
        vec![201, 202, 203]
    } else {
        args.seeds.clone()
    };
    // (perturbation, tolerance) → counts.
    let mut tally: BTreeMap<(usize, usize), Tally> = BTreeMap::new();
    let mut true_means: BTreeMap<(usize, usize), Vec<f64>> = BTreeMap::new();
    for &seed in &seeds {
        let data = args.out.join(seed.to_string());
        generate_dataset(
            &SynthConfig {
                seed,
                sequences: 1,
                frames: args.frames,
                ..SynthConfig::default()
            },
            &data,
            &mut |_| {},
        )?;
        let dataset = TrackingDataset::open(&data)?;
        let name = dataset.sequence_names()[0].clone();
        let sequence = dataset.load_sequence(&name)?;
        let meta = sequence.meta.clone().unwrap_or_default();
        let frames: Vec<ReconstructedFrame> = sequence
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| ReconstructedFrame {
                index: i,
                camera_from_world: sequence.pose(f.index).map(|p| p.inverse()),
            })
            .collect();
        let reconstruction = Reconstruction {
            camera: sequence.camera,
            frames,
            points: Vec::new(),
            ground_plane: None,
            scale_source: ScaleSource::GivenPoses,
        };
        let position: BTreeMap<u32, usize> = sequence
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| (f.index, i))
            .collect();
        let mut cars: BTreeMap<i64, Car> = BTreeMap::new();
        for l in &sequence.labels {
            if l.object.class.as_str() != "Car" || meta.is_moving(l.track_id) != Some(false) {
                continue;
            }
            let (Some(b), Some(pose), Some(&frame)) =
                (l.object.box3d(), sequence.pose(l.frame), position.get(&l.frame))
            else {
                continue;
            };
            let range = b.bottom_center.coords.norm();
            let world_from_camera: CameraFromCamera = pose.relabel();
            let car = cars.entry(l.track_id).or_insert(Car {
                box_in_world: b.transformed(&world_from_camera),
                range,
                boxes: Vec::new(),
            });
            if range < car.range {
                car.range = range;
                car.box_in_world = b.transformed(&world_from_camera);
            }
            car.boxes.push((frame, l.object.bbox));
        }
        let (width, height) = (
            f64::from(sequence.camera.width),
            f64::from(sequence.camera.height),
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for car in cars.values().filter(|c| c.range <= 50.0) {
            let moved = moved_boxes(car, &reconstruction);
            for (p, &(dilate, jitter)) in PERTURBATIONS.iter().enumerate() {
                let noise = Normal::new(0.0, jitter)?;
                let boxes: Vec<(usize, Box2d)> = car
                    .boxes
                    .iter()
                    .map(|&(f, b)| {
                        let mut edge = |v: f64, grow: f64, limit: f64| {
                            (v + grow + noise.sample(&mut rng)).clamp(0.0, limit - 1.0)
                        };
                        let (x1, y1) = (edge(b.x1, -dilate, width), edge(b.y1, -dilate, height));
                        let (x2, y2) = (edge(b.x2, dilate, width), edge(b.y2, dilate, height));
                        (
                            f,
                            Box2d::new(
                                x1.min(x2 - 1.0),
                                y1.min(y2 - 1.0),
                                x2.max(x1 + 1.0),
                                y2.max(y1 + 1.0),
                            ),
                        )
                    })
                    .collect();
                for (t, &tolerance) in args.tolerances.iter().enumerate() {
                    let config = AgreementConfig {
                        silhouette_scale: [0.966, 0.936],
                        edge_tolerance_px: tolerance,
                        ..AgreementConfig::default()
                    };
                    let score = |b: &Box3d| {
                        box_agreement(b, &reconstruction, boxes.iter().copied(), &config).trimmed_mean_iou
                    };
                    let Some(truth) = score(&car.box_in_world) else {
                        continue;
                    };
                    let entry = tally.entry((p, t)).or_default();
                    entry.true_scored += 1;
                    true_means.entry((p, t)).or_default().push(truth);
                    for (g, gate) in GATES.iter().enumerate() {
                        entry.true_pass[g] += usize::from(truth >= *gate);
                    }
                    for m in &moved {
                        let Some(v) = score(m) else { continue };
                        entry.moved_scored += 1;
                        for (g, gate) in GATES.iter().enumerate() {
                            entry.moved_pass[g] += usize::from(v >= *gate);
                        }
                    }
                }
            }
        }
        println!(
            "seed {seed}: {} static cars within 50 m",
            cars.values().filter(|c| c.range <= 50.0).count()
        );
    }
    println!(
        "\n| 2D boxes | tolerance px | median agreement, true box | true boxes ≥ 0.6 / ≥ 0.7 | moved boxes ≥ 0.6 / ≥ 0.7 |"
    );
    println!("|---|---|---|---|---|");
    for ((p, t), counts) in &tally {
        let (dilate, jitter) = PERTURBATIONS[*p];
        let mut means = true_means[&(*p, *t)].clone();
        means.sort_by(f64::total_cmp);
        let share = |k: usize, n: usize| 100.0 * k as f64 / n.max(1) as f64;
        println!(
            "| +{dilate} px, σ {jitter} px | {} | {:.3} | {:.0} % / {:.0} % | {:.0} % / {:.0} % |",
            args.tolerances[*t],
            means.get(means.len() / 2).copied().unwrap_or(f64::NAN),
            share(counts.true_pass[0], counts.true_scored),
            share(counts.true_pass[1], counts.true_scored),
            share(counts.moved_pass[0], counts.moved_scored),
            share(counts.moved_pass[1], counts.moved_scored),
        );
    }
    Ok(())
}

/// The car's box with typical fitting errors: 1.5 m along its heading (either way), 10 % of its range along the
/// viewing ray of the frame where it is nearest (nearer and farther), and 20° of yaw about its centre.
fn moved_boxes(car: &Car, reconstruction: &Reconstruction) -> Vec<Box3d> {
    let b = car.box_in_world;
    let centre = b.bottom_center;
    // The viewing ray from the camera of the car's first frame.
    let ray = car
        .boxes
        .first()
        .and_then(|&(f, _)| reconstruction.camera_from_world(f))
        .map(|p| {
            let camera = p.inverse().transform_point(&nalgebra::Point3::origin());
            (centre - camera).normalize()
        })
        .unwrap_or_else(nalgebra::Vector3::z);
    let step = 0.1 * car.range;
    let mut moved = vec![
        Box3d {
            bottom_center: centre + b.heading() * 1.5,
            ..b
        },
        Box3d {
            bottom_center: centre - b.heading() * 1.5,
            ..b
        },
        Box3d {
            bottom_center: centre + ray * step,
            ..b
        },
        Box3d {
            bottom_center: centre - ray * step,
            ..b
        },
    ];
    for sign in [-1.0, 1.0] {
        moved.push(Box3d {
            yaw: b.yaw + sign * 20f64.to_radians(),
            ..b
        });
    }
    moved
}
