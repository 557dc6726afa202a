//! How an annotated 2D box compares with the projection of the same object's 3D box, on unoccluded,
//! untruncated objects within 50 m: the bias that [`ba2det_geom::boxfit::box_agreement`] sees even for a perfect
//! 3D box (a car's silhouette is smaller than its bounding box's projection). It only reads and prints, so it
//! takes no output folder.
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example box_projection_bias -- [--outline C,I] [--rendered-cabin] DATA_ROOT [DATA_ROOT…]
//! ```
//! `--outline` projects the vehicle outline (`AgreementConfig::outline`: body clearance in metres, tyre inset as
//! a fraction of the length) instead of the box; `--rendered-cabin` adds the synthetic renderer's cabin
//! (`ba2det_geom::Cabin::RENDERED_CAR`: the body up to the belt line, a shorter and narrower roof). Besides the
//! size ratios it prints each edge's median offset (annotated − projected, as a fraction of the projected size):
//! a bottom edge above the projection's is what the outline models. Then, near (2–15 m) and far (15–50 m)
//! apart, each edge's mean offset and mean absolute offset in pixels, with the outermost covered pixel centres
//! taken half a pixel inside the outline (`AgreementConfig::edge_inset_px` 0.5): what is left is the model's
//! error.
//! `DATA_ROOT` is a KITTI tracking folder with 3D labels (e.g. `/tmp/ba2det-pseudo-synth/201/data` written by the
//! `pseudo_synth` example, or `../shared/data/kitti-tracking-labels`: real KITTI, CC BY-NC-SA 3.0). Sequences
//! without images are taken at KITTI's 1242×375.

use std::path::PathBuf;

use ba2det_data::kitti::{TrackingDataset, read_calib};
use ba2det_geom::{Cabin, PinholeCamera};
use clap::Parser;

/// Compares annotated 2D boxes with the projections of their 3D boxes.
#[derive(Parser)]
struct Args {
    /// KITTI tracking folders with 3D labels (`label_02/`, `calib/`, optionally `image_02/`).
    data_roots: Vec<PathBuf>,
    /// Projects the vehicle outline `CLEARANCE_M,WHEEL_INSET` instead of the box.
    #[arg(long, value_delimiter = ',')]
    outline: Option<Vec<f64>>,
    /// Adds the renderer's cabin to the outline (`Cabin::RENDERED_CAR`).
    #[arg(long)]
    rendered_cabin: bool,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let outline = match args.outline.as_deref() {
        None => [0.0, 0.0],
        Some(&[c, i]) => [c, i],
        Some(o) => return Err(format!("--outline takes CLEARANCE_M,WHEEL_INSET, not {o:?}").into()),
    };
    let cabin = if args.rendered_cabin {
        Cabin::RENDERED_CAR
    } else {
        Cabin::default()
    };
    for root in args.data_roots {
        let dataset = TrackingDataset::open(&root);
        let (mut w, mut h, mut iou) = (Vec::new(), Vec::new(), Vec::new());
        let mut edges: [Vec<f64>; 4] = Default::default();
        // Per range (near, far): pixel offsets of the four edges, after the half-pixel inset.
        let mut pixels: [Vec<[f64; 4]>; 2] = Default::default();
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
                let Some(p) = b.project_outline_to_image(&camera, outline[0], outline[1], &cabin) else {
                    continue;
                };
                for (e, d) in edges.iter_mut().zip([
                    (a.x1 - p.x1) / p.width(),
                    (a.y1 - p.y1) / p.height(),
                    (a.x2 - p.x2) / p.width(),
                    (a.y2 - p.y2) / p.height(),
                ]) {
                    e.push(d);
                }
                let near = usize::from(b.bottom_center.z >= 15.0);
                pixels[near].push([
                    a.x1 - (p.x1 + 0.5),
                    a.y1 - (p.y1 + 0.5),
                    a.x2 - (p.x2 - 0.5),
                    a.y2 - (p.y2 - 0.5),
                ]);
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
        let [l, t, r, b] = edges.map(|mut e| median(&mut e));
        println!(
            "  edge offsets (annotated − projected, fraction of the projection): left {l:+.3}, top {t:+.3}, right {r:+.3}, bottom {b:+.3}"
        );
        for (range, offsets) in ["2–15 m", "15–50 m"].iter().zip(&pixels) {
            let n = offsets.len().max(1) as f64;
            let mean = |f: &dyn Fn(f64) -> f64, i: usize| offsets.iter().map(|o| f(o[i])).sum::<f64>() / n;
            let line = |f: &dyn Fn(f64) -> f64| {
                (0..4)
                    .map(|i| format!("{:+.2}", mean(f, i)))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            println!(
                "  {range} ({} cars), pixels after a 0.5 px inset, left top right bottom: mean {}, mean absolute {}",
                offsets.len(),
                line(&|d| d),
                line(&f64::abs)
            );
        }
    }
    Ok(())
}
