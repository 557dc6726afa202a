//! How an annotated 2D box compares with the projection of the same object's 3D box, on unoccluded,
//! untruncated objects within 50 m: the bias that [`ba2det_geom::boxfit::box_agreement`] sees even for a perfect
//! 3D box (a car's silhouette is smaller than its bounding box's projection). It only reads and prints, so it
//! takes no output folder.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example box_projection_bias -- DATA_ROOT [DATA_ROOT…]
//! ```
//! `DATA_ROOT` is a KITTI tracking folder with 3D labels (e.g. `/tmp/ba2det-pseudo-synth/201/data` written by the
//! `pseudo_synth` example, or `../shared/data/kitti-tracking-labels`: real KITTI, CC BY-NC-SA 3.0). Sequences
//! without images are taken at KITTI's 1242×375.

use std::path::PathBuf;

use ba2det_data::kitti::{TrackingDataset, read_calib};
use ba2det_geom::PinholeCamera;
use clap::Parser;

/// Compares annotated 2D boxes with the projections of their 3D boxes.
#[derive(Parser)]
struct Args {
    /// KITTI tracking folders with 3D labels (`label_02/`, `calib/`, optionally `image_02/`).
    data_roots: Vec<PathBuf>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for root in Args::parse().data_roots {
        let dataset = TrackingDataset::open(&root);
        let (mut w, mut h, mut iou) = (Vec::new(), Vec::new(), Vec::new());
        let names: Vec<String> = match &dataset {
            Ok(d) => d.sequence_names(),
            Err(_) => Vec::new(),
        };
        // Labels straight from label_02 with the calibration (image folders may be missing).
        let label_dir = root.join("label_02");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&label_dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "txt"))
            .collect();
        files.sort();
        for file in files {
            let Some(stem) = file.file_stem().and_then(|s| s.to_str()) else {
                continue;
            };
            let calib = read_calib(&root.join("calib").join(format!("{stem}.txt")))?;
            let loaded = match &dataset {
                Ok(d) if names.iter().any(|n| n == stem) => d.load_sequence(stem).ok(),
                _ => None,
            };
            let (width, height) = loaded.map_or((1242, 375), |s| (s.camera.width, s.camera.height));
            let camera = PinholeCamera::from_projection_matrix(&calib.p2, width, height)?;
            let labels = ba2det_data::kitti::read_tracking_labels(&file)?;
            for l in labels {
                let o = &l.object;
                let Some(b) = o.box3d() else { continue };
                let a = o.bbox;
                let inside = a.x1 > 3.0
                    && a.y1 > 3.0
                    && a.x2 < f64::from(width) - 3.0
                    && a.y2 < f64::from(height) - 3.0;
                if o.class.as_str() != "Car" || o.occluded != 0 || o.truncated > 0.0 || !inside {
                    continue;
                }
                if b.bottom_center.z > 50.0 || b.bottom_center.z < 2.0 {
                    continue;
                }
                let Some(p) = b.project_to_image(&camera) else {
                    continue;
                };
                w.push(a.width() / p.width());
                h.push(a.height() / p.height());
                iou.push(a.iou(&p));
            }
        }
        let n = iou.len();
        println!(
            "{}: {n} unoccluded, untruncated cars 2–50 m: annotated / projected width median {:.3}, height {:.3}, IoU median {:.3}",
            root.display(),
            median(&mut w),
            median(&mut h),
            median(&mut iou)
        );
    }
    Ok(())
}
