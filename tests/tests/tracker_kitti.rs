//! The 3D tracker on the real KITTI tracking labels (`../shared/data/kitti-tracking-labels/label_02`, CC BY-NC-SA
//! 3.0, KITTI Vision Benchmark Suite).
//!
//! The ground-truth Car boxes of all 21 training sequences are turned into detections (position noise growing
//! with depth, size and yaw noise, some yaws reversed by π, 10 % dropped, one false detection in 5 frames) and
//! tracked. The label files come without oxts/poses here, so the tracker runs in the camera frame with identity
//! poses: the ego motion then appears as object motion (a parked car approaches at the ego speed, and swings
//! sideways when the ego car turns), which the constant-velocity model absorbs only as long as the ego motion is
//! smooth; ID switches at sharp turns are expected.
//!
//! Each reported track carries the index of the detection it was matched to, and each detection comes from one
//! GT object, so identity is measured exactly, without a distance threshold (CLEAR-MOT style):
//! `MOTA = 1 − (FN + FP + IDSW) / GT`, an ID switch being a GT object whose track id differs from the one it had
//! the last time it was tracked. Run with `--nocapture` to see the figures:
//! `cargo test --release -p ba2det-tests --test tracker_kitti -- --nocapture`.

// Helpers outside `#[test]` functions are test code too: a failed read should fail the test loudly.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::path::Path;

use ba2det_data::kitti::label::ObjectClass;
use ba2det_data::kitti::read_tracking_labels;
use ba2det_geom::track3d::{Detection3d, FallbackAssociation, Tracker3dConfig};
use ba2det_geom::{Box3d, CameraFromWorld, Tracker3d};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const LABELS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/kitti-tracking-labels/label_02"
);

/// A draw from the normal distribution of mean 0 and standard deviation `std`.
fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    std * rng.sample::<f64, _>(StandardNormal)
}

/// One sequence's GT cars per frame: `(gt track id, box)`.
type Sequence = Vec<Vec<(i64, Box3d)>>;

fn load_sequences() -> Option<Vec<(String, Sequence)>> {
    let dir = Path::new(LABELS);
    if !dir.is_dir() {
        println!("skipping: {LABELS} is absent");
        return None;
    }
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".txt"))
        .collect();
    names.sort();
    let mut out = Vec::new();
    for name in names {
        let labels = read_tracking_labels(&dir.join(&name)).unwrap();
        let frames = labels.iter().map(|l| l.frame as usize + 1).max().unwrap_or(0);
        let mut seq: Sequence = vec![Vec::new(); frames];
        for l in &labels {
            if l.object.class == ObjectClass::Car
                && let Some(b) = l.object.box3d()
            {
                seq[l.frame as usize].push((l.track_id, b));
            }
        }
        out.push((name, seq));
    }
    Some(out)
}

#[derive(Debug, Default, Clone, Copy)]
struct Figures {
    gt: usize,
    false_negatives: usize,
    false_positives: usize,
    id_switches: usize,
    tracks_started: u64,
    gt_ids: usize,
}

impl Figures {
    fn mota(&self) -> f64 {
        1.0 - (self.false_negatives + self.false_positives + self.id_switches) as f64 / self.gt as f64
    }
}

fn evaluate(sequences: &[(String, Sequence)], config: &Tracker3dConfig, seed: u64) -> Figures {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut fig = Figures::default();
    let pose = CameraFromWorld::identity();
    for (_, seq) in sequences {
        let mut tracker = Tracker3d::new(config.clone()).unwrap();
        let mut last_track_of_gt: HashMap<i64, u64> = HashMap::new();
        for (frame, gts) in seq.iter().enumerate() {
            fig.gt += gts.len();
            let mut detections = Vec::new();
            let mut owner: Vec<Option<i64>> = Vec::new();
            for &(id, gt) in gts {
                if rng.random_range(0.0..1.0) < 0.1 {
                    continue;
                }
                let mut b = gt;
                let sigma = 0.1 + 0.01 * gt.bottom_center.z.abs();
                b.bottom_center.x += gaussian(&mut rng, sigma);
                b.bottom_center.z += gaussian(&mut rng, sigma);
                b.bottom_center.y += gaussian(&mut rng, 0.05);
                b.dimensions.length = (b.dimensions.length + gaussian(&mut rng, 0.1)).max(0.5);
                b.dimensions.width = (b.dimensions.width + gaussian(&mut rng, 0.05)).max(0.3);
                b.yaw += gaussian(&mut rng, 0.1);
                if rng.random_range(0.0..1.0) < 0.1 {
                    b.yaw += std::f64::consts::PI;
                }
                detections.push(Detection3d {
                    box_in_camera: b,
                    score: rng.random_range(0.5..1.0),
                });
                owner.push(Some(id));
            }
            if rng.random_range(0.0..1.0) < 0.2 {
                let mut b = gts.first().map_or(
                    Box3d::new(
                        nalgebra::Point3::new(0.0, 1.7, 20.0),
                        ba2det_geom::Dimensions::new(1.5, 1.6, 3.9),
                        0.0,
                    ),
                    |g| g.1,
                );
                b.bottom_center.x = rng.random_range(-15.0..15.0);
                b.bottom_center.z = rng.random_range(5.0..60.0);
                detections.push(Detection3d {
                    box_in_camera: b,
                    score: 0.6,
                });
                owner.push(None);
            }
            let out = tracker.update(frame as u32, &pose, &detections).unwrap();
            let mut tracked = 0;
            for tb in &out {
                match tb.detection_index.and_then(|d| owner[d]) {
                    Some(gt_id) => {
                        tracked += 1;
                        if let Some(prev) = last_track_of_gt.insert(gt_id, tb.track_id)
                            && prev != tb.track_id
                        {
                            fig.id_switches += 1;
                        }
                    }
                    None => fig.false_positives += 1,
                }
            }
            fig.false_negatives += gts.len() - tracked;
        }
        fig.tracks_started += tracker.tracks().iter().map(|t| t.id + 1).max().unwrap_or(0);
        fig.gt_ids += last_track_of_gt.len();
    }
    fig
}

#[test]
fn tracker_keeps_identities_on_noisy_kitti_car_labels() {
    let Some(sequences) = load_sequences() else { return };
    let configs = [
        ("ImmortalTracker default (3D IoU)", Tracker3dConfig::default()),
        (
            "+ fallback BEV-GIoU ≤ 1.5",
            Tracker3dConfig {
                fallback: FallbackAssociation::BevGiou { max_cost: 1.5 },
                ..Tracker3dConfig::default()
            },
        ),
        (
            "+ fallback centre ≤ 3 m",
            Tracker3dConfig {
                fallback: FallbackAssociation::CenterDistance { max_distance_m: 3.0 },
                ..Tracker3dConfig::default()
            },
        ),
    ];
    let mut results = Vec::new();
    println!("KITTI tracking labels, Car, 21 sequences, camera frame (identity poses), seed 1");
    println!(
        "{:<34} {:>6} {:>6} {:>5} {:>5} {:>8} {:>8} {:>7}",
        "config", "GT", "FN", "FP", "IDSW", "tracks", "GT ids", "MOTA"
    );
    for (name, config) in &configs {
        let f = evaluate(&sequences, config, 1);
        println!(
            "{name:<34} {:>6} {:>6} {:>5} {:>5} {:>8} {:>8} {:>7.4}",
            f.gt,
            f.false_negatives,
            f.false_positives,
            f.id_switches,
            f.tracks_started,
            f.gt_ids,
            f.mota()
        );
        results.push(f);
    }
    let (default, giou) = (results[0], results[1]);
    assert!(default.gt > 20_000, "only {} GT cars read", default.gt);
    // 10 % of the detections are dropped and 1 frame in 5 has a false one: FN ≈ 10 %, FP ≈ 6 %.
    assert!(
        default.mota() > 0.65,
        "3D-IoU MOTA {:.4}: {default:?}",
        default.mota()
    );
    // In the camera frame a new track (velocity 0) often has no 3D overlap with its next detection (ego motion
    // ~1–2 m per frame); the BEV-GIoU fallback re-links those.
    assert!(
        giou.id_switches * 5 < default.id_switches,
        "BEV-GIoU {giou:?} vs 3D IoU {default:?}"
    );
    assert!(giou.mota() > 0.8, "BEV-GIoU MOTA {:.4}: {giou:?}", giou.mota());
    let switch_rate = giou.id_switches as f64 / giou.gt as f64;
    assert!(
        switch_rate < 0.015,
        "BEV-GIoU ID switches per GT box {switch_rate:.4}: {giou:?}"
    );
}
