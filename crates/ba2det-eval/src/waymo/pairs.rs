//! One frame's predictions and GT of a class, their pairwise table, and the matching and counts at a score cutoff.

use ba2det_geom::Box3d;
use ba2det_geom::iou::iou_3d;

use super::breakdown::BREAKDOWN_OVERLAP;
use super::config::{LetConfig, WaymoMatch};
use super::let_metrics::{heading_accuracy, range_aligned};
use crate::matching::max_weight_matching;

/// Counts of one shard at one cutoff.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Counts {
    pub(super) tp: i64,
    pub(super) fp: i64,
    pub(super) fn_: i64,
    pub(super) sum_ha: f64,
    pub(super) sum_aff: f64,
}

impl Counts {
    pub(super) fn add(&mut self, other: &Counts, sign: i64) {
        self.tp += sign * other.tp;
        self.fp += sign * other.fp;
        self.fn_ += sign * other.fn_;
        self.sum_ha += sign as f64 * other.sum_ha;
        self.sum_aff += sign as f64 * other.sum_aff;
    }
}

/// GT and predictions of one frame for one class, with their pairwise quantities.
pub(super) struct FramePairs {
    /// Predictions sorted by score, descending: `(score, box)`.
    pub(super) preds: Vec<(f64, Box3d)>,
    /// GT boxes.
    pub(super) gts: Vec<Box3d>,
    /// Shard membership of each GT: `gt_shards[g][s]`.
    pub(super) gt_shards: Vec<Vec<bool>>,
    /// Shard membership of an unattributed prediction: `pred_shards[p][s]`.
    pub(super) pred_shards: Vec<Vec<bool>>,
}

/// Pairwise numbers for one matching kind: overlap (3D IoU or LET-IoU), affinity and heading accuracy.
pub(super) struct PairTable {
    overlap: Vec<f64>,
    affinity: Vec<f64>,
    heading: Vec<f64>,
    n_gt: usize,
}

impl PairTable {
    pub(super) fn new(frame: &FramePairs, matching: WaymoMatch, let_cfg: &LetConfig) -> Self {
        let n_gt = frame.gts.len();
        let n = frame.preds.len() * n_gt;
        let (mut overlap, mut affinity, mut heading) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for (_, p) in &frame.preds {
            for g in &frame.gts {
                heading.push(heading_accuracy(p.yaw, g.yaw));
                match matching {
                    WaymoMatch::Iou3d => {
                        overlap.push(iou_3d(p, g));
                        affinity.push(1.0);
                    }
                    WaymoMatch::Let => {
                        let a = let_cfg.longitudinal_affinity(&p.center(), &g.center());
                        affinity.push(a);
                        overlap.push(if a > 0.0 {
                            iou_3d(&range_aligned(p, g), g)
                        } else {
                            0.0
                        });
                    }
                }
            }
        }
        Self {
            overlap,
            affinity,
            heading,
            n_gt,
        }
    }

    fn at(&self, p: usize, g: usize) -> usize {
        p * self.n_gt + g
    }
}

/// Counts of every shard for the first `k` predictions of a frame.
pub(super) fn prefix_counts(
    frame: &FramePairs,
    table: &PairTable,
    threshold: f64,
    k: usize,
    n_shards: usize,
) -> Vec<Counts> {
    let n_gt = frame.gts.len();
    let pairs = max_weight_matching(k, n_gt, |p, g| {
        let i = table.at(p, g);
        let matchable = table.affinity[i] > 0.0 && table.overlap[i] >= threshold;
        matchable.then(|| table.overlap[i] * table.affinity[i])
    });
    let mut counts = vec![Counts::default(); n_shards];
    let mut pred_matched = vec![false; k];
    let mut gt_matched = vec![false; n_gt];
    for &(p, g) in &pairs {
        pred_matched[p] = true;
        gt_matched[g] = true;
        let i = table.at(p, g);
        for (s, c) in counts.iter_mut().enumerate() {
            if frame.gt_shards[g][s] {
                c.tp += 1;
                c.sum_ha += table.heading[i];
                c.sum_aff += table.affinity[i];
            }
        }
    }
    for (p, _) in pred_matched.iter().enumerate().filter(|(_, m)| !**m) {
        // Attribute to the GT it overlaps most, if any (Waymo's FindGTWithLargestIoU).
        let mut best: Option<(usize, f64)> = None;
        for g in 0..n_gt {
            let o = table.overlap[table.at(p, g)];
            if o >= BREAKDOWN_OVERLAP && best.is_none_or(|(_, b)| o >= b) {
                best = Some((g, o));
            }
        }
        for (s, c) in counts.iter_mut().enumerate() {
            let in_shard = match best {
                Some((g, _)) => s == 0 || frame.gt_shards[g][s],
                None => frame.pred_shards[p][s],
            };
            if in_shard {
                c.fp += 1;
            }
        }
    }
    for (g, _) in gt_matched.iter().enumerate().filter(|(_, m)| !**m) {
        for (s, c) in counts.iter_mut().enumerate() {
            if frame.gt_shards[g][s] {
                c.fn_ += 1;
            }
        }
    }
    counts
}
