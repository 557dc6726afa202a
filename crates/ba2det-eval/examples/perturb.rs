//! Makes the fixed perturbed prediction set used to illustrate the metrics, and prints its table.
//!
//! ```text
//! cargo run --release -p ba2det-eval --example perturb -- [--labels LABEL_02_DIR] [--sequence SSSS] [--out DIR]
//! ```
//!
//! Defaults: `../shared/data/kitti-tracking-labels/label_02`, sequence `0001`, `target/perturbed-SSSS`. Writes
//! `OUT/label_02/SSSS.txt` (score in the 18th column) and `OUT/gt/label_02/SSSS.txt` (that sequence's
//! GT alone), then prints the evaluation table (the same as `ba2det-cli eval --gt OUT/gt/label_02 --pred
//! OUT/label_02`) and the pseudo-label quality of the perturbed set.
//!
//! Recipe (deterministic: SplitMix64 seeded with 2024, Box–Muller normals, objects in file order, DontCare
//! lines dropped), per object with a 3D box:
//! - dropped with probability 0.10;
//! - range error: the box slides along its line of sight by `ε · range`, `ε ~ N(0, 0.05)`; lateral noise
//!   `N(0, 0.15 m)` on x, `N(0, 0.05 m)` on y;
//! - each dimension × `(1 + N(0, 0.05))`; yaw + `N(0, 0.08 rad)`, and turned by π with probability 0.10; alpha
//!   recomputed from the new yaw and location;
//! - 2D box: each edge + `N(0, 2 px)`;
//! - score `clamp(0.95 − 3 |ε| + N(0, 0.05), 0.05, 0.99)`;
//! - per frame, with probability 0.15, one false-positive Car (depth U(5, 60) m, x U(−10, 10) m, 2D box
//!   100×50 px at a random place, score U(0.05, 0.6)).
//!
//! The generator and the normals are written out here on purpose, not taken from `rand` / `rand_distr`: the
//! recipe must be reproducible outside Rust (the KITTI-devkit comparison rebuilds the same prediction set), and
//! SplitMix64 with Box–Muller is a few lines in any language, with a stream no library version can change.

use std::path::PathBuf;

use ba2det_data::kitti::{
    KittiObject, ObjectClass, TrackedObject, read_tracking_labels, write_tracking_labels,
};
use ba2det_eval::{
    EvalConfig, Frames, Layout, PseudoLabelConfig, evaluate, load_labels, pseudo_label_quality,
};
use ba2det_geom::{Box2d, Dimensions, alpha_from_yaw, pose::wrap_angle};
use clap::Parser;
use nalgebra::{Point3, Vector3};

/// Writes a perturbed copy of one KITTI tracking sequence's labels and prints its evaluation.
#[derive(Parser)]
struct Args {
    /// KITTI tracking label folder (`label_02`).
    #[arg(long, default_value = "../shared/data/kitti-tracking-labels/label_02")]
    labels: PathBuf,
    /// Sequence perturbed (`SSSS`).
    #[arg(long, default_value = "0001")]
    sequence: String,
    /// Folder that receives the perturbed and the GT label files (default: `target/perturbed-SSSS`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// SplitMix64: a tiny, portable, seeded generator (no dependency, same stream everywhere).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box–Muller, one value per call).
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// The perturbed predictions for one sequence's GT lines.
fn perturb(gt: &[TrackedObject], seed: u64) -> Vec<TrackedObject> {
    let mut rng = SplitMix64(seed);
    let mut out = Vec::new();
    let last_frame = gt.iter().map(|o| o.frame).max().unwrap_or(0);
    for frame in 0..=last_frame {
        for o in gt.iter().filter(|o| o.frame == frame) {
            let Some(b) = o.object.box3d() else { continue };
            if rng.uniform() < 0.10 {
                continue;
            }
            let eps = 0.05 * rng.normal();
            let center = b.center().coords;
            let mut shift = center * eps;
            shift += Vector3::new(0.15 * rng.normal(), 0.05 * rng.normal(), 0.0);
            let mut p = o.object.clone();
            p.location += shift;
            let d = b.dimensions;
            p.dimensions = Dimensions::new(
                d.height * (1.0 + 0.05 * rng.normal()),
                d.width * (1.0 + 0.05 * rng.normal()),
                d.length * (1.0 + 0.05 * rng.normal()),
            );
            let flip = if rng.uniform() < 0.10 {
                std::f64::consts::PI
            } else {
                0.0
            };
            p.rotation_y = wrap_angle(b.yaw + 0.08 * rng.normal() + flip);
            p.alpha = alpha_from_yaw(p.rotation_y, &p.location);
            let bb = o.object.bbox;
            p.bbox = Box2d::new(
                bb.x1 + 2.0 * rng.normal(),
                bb.y1 + 2.0 * rng.normal(),
                bb.x2 + 2.0 * rng.normal(),
                bb.y2 + 2.0 * rng.normal(),
            );
            p.score = Some((0.95 - 3.0 * eps.abs() + 0.05 * rng.normal()).clamp(0.05, 0.99));
            out.push(TrackedObject {
                frame,
                track_id: o.track_id,
                object: p,
            });
        }
        if rng.uniform() < 0.15 {
            let z = rng.range(5.0, 60.0);
            let x = rng.range(-10.0, 10.0);
            let (u, v) = (rng.range(0.0, 1100.0), rng.range(120.0, 300.0));
            let box3d = ba2det_geom::Box3d::new(
                Point3::new(x, 1.6, z),
                Dimensions::new(1.5, 1.6, 3.9),
                rng.range(-3.1, 3.1),
            );
            let mut fp = KittiObject::new_3d(ObjectClass::Car, Box2d::new(u, v, u + 100.0, v + 50.0), &box3d);
            fp.score = Some(rng.range(0.05, 0.6));
            out.push(TrackedObject {
                frame,
                track_id: -1,
                object: fp,
            });
        }
    }
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Args {
        labels,
        sequence,
        out,
    } = Args::parse();
    let out = out.unwrap_or_else(|| PathBuf::from(format!("target/perturbed-{sequence}")));
    let gt_lines = read_tracking_labels(&labels.join(format!("{sequence}.txt")))?;
    let pred_lines = perturb(&gt_lines, 2024);
    write_tracking_labels(&out.join("label_02").join(format!("{sequence}.txt")), &pred_lines)?;
    write_tracking_labels(
        &out.join("gt/label_02").join(format!("{sequence}.txt")),
        &gt_lines,
    )?;
    let gt = load_labels(&out.join("gt/label_02"), Layout::Tracking)?;
    let pred = load_labels(&out.join("label_02"), Layout::Tracking)?;
    let pred: Frames<KittiObject> = pred
        .frames
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|o| o.object).collect()))
        .collect();
    println!(
        "{} GT lines, {} predictions written to {}",
        gt_lines.len(),
        pred_lines.len(),
        out.display()
    );
    print!("{}", evaluate(&gt.frames, &pred, &EvalConfig::default()));
    let quality = pseudo_label_quality(&gt.frames, &pred, &PseudoLabelConfig::default(), |_| true);
    println!("{quality}");
    Ok(())
}
