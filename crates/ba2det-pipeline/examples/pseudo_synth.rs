//! Pseudo-label quality on the rendered synthetic dataset: render (`ba2det_data::synth`), reconstruct
//! (`ba2det_pipeline::reconstruct`, dataset poses held fixed), pseudo-label, and score against the hidden 3D
//! labels with `ba2det_eval::pseudo_label_quality` (static cars, depth ≤ 50 m, BEV IoU 0.5).
//!
//! ```text
//! cargo run --release -p ba2det-pipeline --example pseudo_synth -- [--frames=N] [seeds…]
//! ```
//! Writes each seed's dataset and pseudo-label outputs under `/tmp/ba2det-pseudo-synth/SEED/`.

use std::path::PathBuf;

use ba2det_data::kitti::{KittiObject, TrackingDataset};
use ba2det_data::synth::{SynthConfig, generate_dataset};
use ba2det_eval::{FrameKey, Frames, GtObject, MotionFilter, PseudoLabelConfig, pseudo_label_quality};
use ba2det_geom::sfm::{PoseMode, SfmConfig, SfmOutcome};
use ba2det_pipeline::pseudo::{
    IncompletePolicy, PseudoConfig, frame_labels, pseudo_label, write_pseudo_labels,
};
use ba2det_pipeline::reconstruct::{open_sequences, run_sfm};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let frames = args
        .iter()
        .find_map(|a| a.strip_prefix("--frames="))
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    let mut seeds: Vec<u64> = args.iter().filter_map(|a| a.parse().ok()).collect();
    if seeds.is_empty() {
        seeds = vec![201, 202, 203];
    }
    for seed in seeds {
        let dir = PathBuf::from(format!("/tmp/ba2det-pseudo-synth/{seed}"));
        let data = dir.join("data");
        let start = std::time::Instant::now();
        generate_dataset(
            &SynthConfig {
                seed,
                sequences: 1,
                frames,
                ..SynthConfig::default()
            },
            &data,
            &mut |_| {},
        )?;
        let render_s = start.elapsed().as_secs_f64();
        let input = open_sequences(&data, None)?.remove(0);
        let sfm = SfmConfig {
            pose_mode: PoseMode::Given,
            ..SfmConfig::default()
        };
        let start = std::time::Instant::now();
        let (outcome, _) = run_sfm(&input, &sfm, &|_, _| {})?;
        let sfm_s = start.elapsed().as_secs_f64();
        let SfmOutcome::Reconstructed(result) = outcome else {
            println!("seed {seed}: reconstruction skipped");
            continue;
        };
        let reconstruction = &result.reconstruction;
        let sequence = TrackingDataset::open(&data)?.load_sequence(&input.name)?;
        let labels = frame_labels(&sequence);
        let start = std::time::Instant::now();
        let complete = pseudo_label(&sequence.name, reconstruction, &labels, &PseudoConfig::default())?;
        let pseudo_s = start.elapsed().as_secs_f64();
        let fitted_config = PseudoConfig {
            incomplete: IncompletePolicy::FittedBox,
            ..PseudoConfig::default()
        };
        let fitted = pseudo_label(&sequence.name, reconstruction, &labels, &fitted_config)?;
        write_pseudo_labels(&dir.join("pseudo"), reconstruction, &complete, Some(&labels))?;

        let meta = sequence.meta.clone().unwrap_or_default();
        let mut gt: Frames<GtObject> = Frames::new();
        for l in &sequence.labels {
            gt.entry(FrameKey::new(&sequence.name, l.frame))
                .or_default()
                .push(GtObject {
                    object: l.object.clone(),
                    track_id: Some(l.track_id),
                    moving: meta.is_moving(l.track_id),
                });
        }
        let as_frames = |lines: &[ba2det_data::kitti::TrackedObject]| {
            let mut f: Frames<KittiObject> = Frames::new();
            for l in lines {
                f.entry(FrameKey::new(&sequence.name, l.frame))
                    .or_default()
                    .push(l.object.clone());
            }
            f
        };
        let eval = PseudoLabelConfig {
            bev_iou_thresholds: vec![0.5],
            error_match_iou: 0.5,
            max_distance: Some(50.0),
            motion: MotionFilter::Static,
            ..PseudoLabelConfig::default()
        };
        let c = pseudo_label_quality(&gt, &as_frames(&complete.labels), &eval, |_| true);
        let a = pseudo_label_quality(&gt, &as_frames(&fitted.labels), &eval, |_| true);
        let counts = complete.provenance.counts;
        println!(
            "seed {seed}: {} frames, {} points (render {render_s:.0} s, SfM {sfm_s:.1} s, pseudo {pseudo_s:.2} s); objects complete/incomplete/2D/moving/rejected {counts:?}",
            reconstruction.frames.len(),
            reconstruction.points.len()
        );
        println!(
            "  complete labels: {} lines vs {} static GT lines ≤ 50 m: precision@BEV0.5 {:.3}, recall {:.3}, median centre error {:.3} m, median yaw error mod π {:.1}°",
            c.num_labels,
            c.num_gt,
            c.recall[0].precision,
            c.recall[0].recall,
            c.center_error_m.median.unwrap_or(f64::NAN),
            c.yaw_error_mod_pi_rad.median.unwrap_or(f64::NAN).to_degrees()
        );
        println!(
            "  all fitted labels: {} lines: recall of static cars ≤ 50 m @BEV0.5 {:.3}, precision {:.3}, median centre error {:.3} m",
            a.num_labels,
            a.recall[0].recall,
            a.recall[0].precision,
            a.center_error_m.median.unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
