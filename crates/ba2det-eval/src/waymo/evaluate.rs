//! The sweep over score cutoffs that turns per-frame counts into AP, APH and APL.

use ba2det_data::kitti::KittiObject;
use ba2det_geom::Box3d;

use super::ap::mean_average_precision;
use super::breakdown::{Breakdown, in_shard, shards};
use super::config::{WaymoConfig, WaymoMatch};
use super::pairs::{Counts, FramePairs, PairTable, prefix_counts};
use super::result::{WaymoReport, WaymoResult};
use crate::frames::{Frames, GtObject, all_keys, is_class, score_of};

/// Scores predictions against ground truth with the Waymo-style 3D AP/APH and LET-AP/APL/APH.
///
/// Only objects with a 3D box take part; predictions without a score count as score 1.
pub fn evaluate_waymo(gt: &Frames<GtObject>, pred: &Frames<KittiObject>, cfg: &WaymoConfig) -> WaymoReport {
    let mut report = WaymoReport::default();
    let keys = all_keys(gt, pred);
    for class in &cfg.classes {
        let has_motion = gt
            .values()
            .flatten()
            .any(|g| is_class(&g.object, class) && g.moving.is_some());
        let shards = shards(cfg, has_motion);
        let frames: Vec<FramePairs> = keys
            .iter()
            .map(|k| {
                let mut preds: Vec<(f64, Box3d)> = pred
                    .get(*k)
                    .into_iter()
                    .flatten()
                    .filter(|p| is_class(p, class))
                    .filter_map(|p| p.box3d().map(|b| (score_of(p), b)))
                    .collect();
                preds.sort_by(|a, b| b.0.total_cmp(&a.0));
                let gt_objects: Vec<(&GtObject, Box3d)> = gt
                    .get(*k)
                    .into_iter()
                    .flatten()
                    .filter(|g| is_class(&g.object, class))
                    .filter_map(|g| g.object.box3d().map(|b| (g, b)))
                    .collect();
                let gt_shards = gt_objects
                    .iter()
                    .map(|(g, b)| {
                        let d = cfg.distance.of_center(&b.center());
                        shards
                            .iter()
                            .map(|s| in_shard(s, d, g.moving, g.object.occluded, false))
                            .collect()
                    })
                    .collect();
                let pred_shards = preds
                    .iter()
                    .map(|(_, b)| {
                        let d = cfg.distance.of_center(&b.center());
                        shards.iter().map(|s| in_shard(s, d, None, 0, true)).collect()
                    })
                    .collect();
                FramePairs {
                    preds,
                    gts: gt_objects.into_iter().map(|(_, b)| b).collect(),
                    gt_shards,
                    pred_shards,
                }
            })
            .collect();
        // Global cutoffs: every distinct score, descending.
        let mut cutoffs: Vec<f64> = frames.iter().flat_map(|f| f.preds.iter().map(|p| p.0)).collect();
        cutoffs.sort_by(|a, b| b.total_cmp(a));
        cutoffs.dedup();
        let runs: Vec<(WaymoMatch, f64)> = cfg
            .iou_thresholds
            .iter()
            .map(|t| (WaymoMatch::Iou3d, *t))
            .chain(
                cfg.let_config
                    .iou_thresholds
                    .iter()
                    .map(|t| (WaymoMatch::Let, *t)),
            )
            .collect();
        for matching in [WaymoMatch::Iou3d, WaymoMatch::Let] {
            let tables: Vec<PairTable> = if runs.iter().any(|r| r.0 == matching) {
                frames
                    .iter()
                    .map(|f| PairTable::new(f, matching, &cfg.let_config))
                    .collect()
            } else {
                continue;
            };
            for &(_, threshold) in runs.iter().filter(|r| r.0 == matching) {
                let mut base = vec![Counts::default(); shards.len()];
                let mut deltas = vec![vec![Counts::default(); shards.len()]; cutoffs.len()];
                for (frame, table) in frames.iter().zip(&tables) {
                    let mut previous = prefix_counts(frame, table, threshold, 0, shards.len());
                    for (b, c) in base.iter_mut().zip(&previous) {
                        b.add(c, 1);
                    }
                    let mut k = 0;
                    while k < frame.preds.len() {
                        let score = frame.preds[k].0;
                        while k < frame.preds.len() && frame.preds[k].0 == score {
                            k += 1;
                        }
                        let current = prefix_counts(frame, table, threshold, k, shards.len());
                        let index = cutoffs.partition_point(|c| *c > score);
                        for s in 0..shards.len() {
                            deltas[index][s].add(&current[s], 1);
                            deltas[index][s].add(&previous[s], -1);
                        }
                        previous = current;
                    }
                }
                for (s, shard) in shards.iter().enumerate() {
                    let mut running = base[s];
                    let (mut p, mut r, mut p_ha, mut p_aff) = (vec![], vec![], vec![], vec![]);
                    for delta in &deltas {
                        running.add(&delta[s], 1);
                        let detections = (running.tp + running.fp) as f64;
                        let positives = (running.tp + running.fn_) as f64;
                        let recall = if positives > 0.0 {
                            running.tp as f64 / positives
                        } else {
                            0.0
                        };
                        let ratio = |x: f64| {
                            if recall == 0.0 {
                                1.0
                            } else if detections > 0.0 {
                                x / detections
                            } else {
                                0.0
                            }
                        };
                        r.push(recall);
                        p.push(ratio(running.tp as f64));
                        p_ha.push(ratio(running.sum_ha));
                        p_aff.push(ratio(running.sum_aff));
                    }
                    let delta = cfg.max_recall_delta;
                    let tp = running.tp.max(0) as usize;
                    let num_gt = (running.tp + running.fn_).max(0) as usize;
                    if num_gt == 0 && *shard != Breakdown::All {
                        // An empty breakdown shard has no AP; it is left out of the report.
                        continue;
                    }
                    report.results.push(WaymoResult {
                        class: class.clone(),
                        matching,
                        iou_threshold: threshold,
                        breakdown: shard.clone(),
                        ap: mean_average_precision(&p, &r, delta),
                        aph: mean_average_precision(&p_ha, &r, delta),
                        apl: mean_average_precision(&p_aff, &r, delta),
                        num_gt,
                        tp,
                        fp: running.fp.max(0) as usize,
                        max_recall: r.last().copied().unwrap_or(0.0),
                        mean_heading_accuracy: (tp > 0).then(|| running.sum_ha / tp as f64),
                        mean_longitudinal_affinity: (tp > 0).then(|| running.sum_aff / tp as f64),
                    });
                }
            }
        }
    }
    report
}
