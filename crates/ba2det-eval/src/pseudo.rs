//! Quality of pseudo labels on training videos, where every GT object should receive a label.
//!
//! Per frame, labels and GT of the class are matched by a Hungarian matching maximising the summed rotated
//! bird's-eye-view IoU over pairs with BEV IoU ≥ the threshold, once per recall threshold (0.25, 0.5, 0.7 by
//! default). Recall = matched GT / GT passing the filters; precision = matched labels / labels taking part.
//! The error statistics (centre, depth, size, yaw) are taken over the pairs matched at
//! [`PseudoLabelConfig::error_match_iou`].
//!
//! Filters: class (both sides), maximum distance (each side by its own distance), motion (GT only: labels
//! matched to a GT of the other motion state are left out of the precision) and any predicate on the labels
//! (e.g. their provenance); labels rejected by the predicate do not take part at all.

use std::borrow::Borrow;

use ba2det_data::kitti::{KittiObject, ObjectClass};
use ba2det_geom::Box3d;
use ba2det_geom::iou::bev_iou;
use ba2det_geom::pose::{angle_distance, angle_distance_mod_pi};
use serde::{Deserialize, Serialize};

use crate::frames::{DistanceMeasure, Frames, GtObject, all_keys};
use crate::matching::max_weight_matching;

/// Which GT objects a pseudo-label evaluation looks at, by motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotionFilter {
    /// All GT.
    #[default]
    All,
    /// Only GT marked moving (GT without the flag are left out).
    Moving,
    /// Only GT marked static (GT without the flag are left out).
    Static,
}

/// Configuration of [`pseudo_label_quality`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PseudoLabelConfig {
    /// Class of GT and labels.
    pub class: ObjectClass,
    /// BEV IoU thresholds for recall and precision.
    pub bev_iou_thresholds: Vec<f64>,
    /// BEV IoU of the matching whose pairs give the error statistics.
    pub error_match_iou: f64,
    /// Objects farther than this are left out (each side by its own distance), metres; `None`: no limit.
    pub max_distance: Option<f64>,
    /// How distance is measured.
    pub distance: DistanceMeasure,
    /// Motion filter on the GT.
    pub motion: MotionFilter,
}

impl Default for PseudoLabelConfig {
    /// Cars, BEV IoU 0.25 / 0.5 / 0.7, errors over the 0.25 matches, no distance limit, all GT.
    fn default() -> Self {
        Self {
            class: ObjectClass::Car,
            bev_iou_thresholds: vec![0.25, 0.5, 0.7],
            error_match_iou: 0.25,
            max_distance: None,
            distance: DistanceMeasure::Depth,
            motion: MotionFilter::All,
        }
    }
}

/// Summary of a list of non-negative errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ErrorStats {
    /// Number of values.
    pub count: usize,
    /// Mean (`None` when empty).
    pub mean: Option<f64>,
    /// Median: the middle value, or the mean of the two middle values (`None` when empty).
    pub median: Option<f64>,
    /// 90th percentile, nearest rank (`None` when empty).
    pub p90: Option<f64>,
}

impl ErrorStats {
    /// Statistics of `values` (NaNs are not expected; they sort last).
    pub fn from_values(mut values: Vec<f64>) -> Self {
        let count = values.len();
        if count == 0 {
            return Self::default();
        }
        values.sort_by(|a, b| a.total_cmp(b));
        let median = if count % 2 == 1 {
            values[count / 2]
        } else {
            0.5 * (values[count / 2 - 1] + values[count / 2])
        };
        let rank = ((0.9 * count as f64).ceil() as usize).clamp(1, count);
        Self {
            count,
            mean: Some(values.iter().sum::<f64>() / count as f64),
            median: Some(median),
            p90: Some(values[rank - 1]),
        }
    }
}

/// Recall and precision at one BEV IoU threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecallAt {
    /// BEV IoU threshold.
    pub bev_iou: f64,
    /// Matched GT / GT.
    pub recall: f64,
    /// Matched labels / labels.
    pub precision: f64,
    /// Number of matched pairs.
    pub matched: usize,
}

/// Result of [`pseudo_label_quality`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PseudoLabelReport {
    /// The configuration used.
    pub config: PseudoLabelConfig,
    /// GT objects passing the filters (with a 3D box).
    pub num_gt: usize,
    /// Labels taking part (class, distance, predicate, with a 3D box).
    pub num_labels: usize,
    /// Per threshold.
    pub recall: Vec<RecallAt>,
    /// Distance between box centres, metres.
    pub center_error_m: ErrorStats,
    /// `|Δz|` of the box centres, metres.
    pub depth_error_m: ErrorStats,
    /// `|Δz| / z_gt`.
    pub relative_depth_error: ErrorStats,
    /// `|Δl|`, metres.
    pub length_error_m: ErrorStats,
    /// `|Δw|`, metres.
    pub width_error_m: ErrorStats,
    /// `|Δh|`, metres.
    pub height_error_m: ErrorStats,
    /// Yaw error modulo π (heading direction ignored), radians, in `[0, π/2]`.
    pub yaw_error_mod_pi_rad: ErrorStats,
    /// Yaw error over the full circle, radians, in `[0, π]`.
    pub yaw_error_rad: ErrorStats,
}

/// Scores pseudo labels against the GT of the same frames; `keep` selects the labels that take part.
///
/// Labels are anything that can be borrowed as a [`KittiObject`] (the pipeline's labels with provenance, or
/// plain objects).
pub fn pseudo_label_quality<L: Borrow<KittiObject>>(
    gt: &Frames<GtObject>,
    labels: &Frames<L>,
    cfg: &PseudoLabelConfig,
    keep: impl Fn(&L) -> bool,
) -> PseudoLabelReport {
    let within = |b: &Box3d| {
        cfg.max_distance
            .is_none_or(|m| cfg.distance.of_center(&b.center()) <= m)
    };
    let mut num_gt = 0;
    let mut num_labels = 0;
    let mut matched = vec![(0usize, 0usize); cfg.bev_iou_thresholds.len()];
    let mut errors: [Vec<f64>; 8] = Default::default();
    for key in all_keys(gt, labels) {
        // GT of the class within range: (box, passes the motion filter).
        let gts: Vec<(Box3d, bool)> = gt
            .get(key)
            .into_iter()
            .flatten()
            .filter(|g| g.object.class == cfg.class)
            .filter_map(|g| {
                g.object
                    .box3d()
                    .filter(|b| within(b))
                    .map(|b| (b, motion_passes(cfg.motion, g.moving)))
            })
            .collect();
        let lbls: Vec<Box3d> = labels
            .get(key)
            .into_iter()
            .flatten()
            .filter(|l| keep(l))
            .map(|l| l.borrow())
            .filter(|l| l.class == cfg.class)
            .filter_map(|l| l.box3d().filter(|b| within(b)))
            .collect();
        let ious: Vec<f64> = lbls
            .iter()
            .flat_map(|l| gts.iter().map(move |(g, _)| bev_iou(l, g)))
            .collect();
        let iou = |l: usize, g: usize| ious[l * gts.len() + g];
        let pairs_at =
            |t: f64| max_weight_matching(lbls.len(), gts.len(), |l, g| (iou(l, g) >= t).then(|| iou(l, g)));
        // Labels matched (at the loosest threshold) to a GT failing the motion filter are out of the precision.
        let loosest = cfg
            .bev_iou_thresholds
            .iter()
            .copied()
            .fold(cfg.error_match_iou, f64::min);
        let excluded: Vec<usize> = pairs_at(loosest)
            .into_iter()
            .filter(|&(_, g)| !gts[g].1)
            .map(|(l, _)| l)
            .collect();
        num_gt += gts.iter().filter(|g| g.1).count();
        num_labels += lbls.len() - excluded.len();
        for (t, m) in cfg.bev_iou_thresholds.iter().zip(matched.iter_mut()) {
            let pairs = pairs_at(*t);
            let good = pairs.iter().filter(|&&(_, g)| gts[g].1).count();
            m.0 += good;
            m.1 += good;
        }
        for (l, g) in pairs_at(cfg.error_match_iou)
            .into_iter()
            .filter(|&(_, g)| gts[g].1)
        {
            let (p, q) = (&lbls[l], &gts[g].0);
            let (pc, qc) = (p.center(), q.center());
            let (pd, qd) = (p.dimensions, q.dimensions);
            let values = [
                (pc - qc).norm(),
                (pc.z - qc.z).abs(),
                (pc.z - qc.z).abs() / qc.z.abs().max(1e-6),
                (pd.length - qd.length).abs(),
                (pd.width - qd.width).abs(),
                (pd.height - qd.height).abs(),
                angle_distance_mod_pi(p.yaw, q.yaw),
                angle_distance(p.yaw, q.yaw),
            ];
            for (e, v) in errors.iter_mut().zip(values) {
                e.push(v);
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let [center, depth, rel_depth, length, width, height, yaw_pi, yaw] = errors;
    PseudoLabelReport {
        config: cfg.clone(),
        num_gt,
        num_labels,
        recall: cfg
            .bev_iou_thresholds
            .iter()
            .zip(&matched)
            .map(|(t, m)| RecallAt {
                bev_iou: *t,
                recall: ratio(m.0, num_gt),
                precision: ratio(m.1, num_labels),
                matched: m.0,
            })
            .collect(),
        center_error_m: ErrorStats::from_values(center),
        depth_error_m: ErrorStats::from_values(depth),
        relative_depth_error: ErrorStats::from_values(rel_depth),
        length_error_m: ErrorStats::from_values(length),
        width_error_m: ErrorStats::from_values(width),
        height_error_m: ErrorStats::from_values(height),
        yaw_error_mod_pi_rad: ErrorStats::from_values(yaw_pi),
        yaw_error_rad: ErrorStats::from_values(yaw),
    }
}

fn motion_passes(filter: MotionFilter, moving: Option<bool>) -> bool {
    match filter {
        MotionFilter::All => true,
        MotionFilter::Moving => moving == Some(true),
        MotionFilter::Static => moving == Some(false),
    }
}

impl std::fmt::Display for PseudoLabelReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.config;
        let range = c
            .max_distance
            .map_or("no distance limit".to_string(), |m| format!("within {m} m"));
        writeln!(
            f,
            "Pseudo-label quality: {} {} GT, {} labels ({range}, motion {:?})",
            self.num_gt, c.class, self.num_labels, c.motion
        )?;
        for r in &self.recall {
            writeln!(
                f,
                "  BEV IoU >= {:.2}: recall {:6.2} %  precision {:6.2} %  ({} matched)",
                r.bev_iou,
                100.0 * r.recall,
                100.0 * r.precision,
                r.matched
            )?;
        }
        writeln!(
            f,
            "  errors over the pairs matched at BEV IoU >= {:.2}:   median    mean     p90",
            c.error_match_iou
        )?;
        let rows: [(&str, &ErrorStats, f64); 8] = [
            ("centre (m)", &self.center_error_m, 1.0),
            ("depth |dz| (m)", &self.depth_error_m, 1.0),
            ("depth |dz|/z (%)", &self.relative_depth_error, 100.0),
            ("length (m)", &self.length_error_m, 1.0),
            ("width (m)", &self.width_error_m, 1.0),
            ("height (m)", &self.height_error_m, 1.0),
            (
                "yaw mod pi (deg)",
                &self.yaw_error_mod_pi_rad,
                180.0 / std::f64::consts::PI,
            ),
            (
                "yaw full (deg)",
                &self.yaw_error_rad,
                180.0 / std::f64::consts::PI,
            ),
        ];
        for (name, s, scale) in rows {
            let v = |x: Option<f64>| x.map_or("     -".to_string(), |x| format!("{:7.3}", x * scale));
            writeln!(
                f,
                "    {name:<18} {:>28} {} {} {}",
                "",
                v(s.median),
                v(s.mean),
                v(s.p90)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::FrameKey;
    use ba2det_geom::{Box2d, Dimensions};
    use nalgebra::Point3;

    fn car(x: f64, z: f64, yaw: f64) -> KittiObject {
        let b = Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 4.0), yaw);
        KittiObject::new_3d(ObjectClass::Car, Box2d::new(0.0, 0.0, 50.0, 50.0), &b)
    }

    fn gt(objects: &[(KittiObject, Option<bool>)]) -> Frames<GtObject> {
        let v = objects
            .iter()
            .map(|(o, m)| GtObject {
                object: o.clone(),
                track_id: None,
                moving: *m,
            })
            .collect();
        Frames::from([(FrameKey::new("0000", 0), v)])
    }

    #[test]
    fn labels_equal_to_the_ground_truth_have_full_recall_and_no_error() {
        let g = gt(&[(car(0.0, 10.0, 0.3), None), (car(5.0, 20.0, -1.0), None)]);
        let labels: Frames<KittiObject> = g
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().map(|o| o.object.clone()).collect()))
            .collect();
        let r = pseudo_label_quality(&g, &labels, &PseudoLabelConfig::default(), |_| true);
        assert_eq!((r.num_gt, r.num_labels), (2, 2));
        assert!(
            r.recall.iter().all(|x| x.recall == 1.0 && x.precision == 1.0),
            "{:?}",
            r.recall
        );
        assert_eq!(r.center_error_m.median, Some(0.0));
        assert_eq!(r.yaw_error_rad.median, Some(0.0));
    }

    #[test]
    fn a_depth_shift_and_a_half_turn_show_in_the_right_statistics() {
        let g = gt(&[(car(0.0, 10.0, 0.0), None)]);
        // 0.5 m deeper and turned by π: the 1.6 m wide footprints overlap by 1.1 m of 2.1 m, BEV IoU 11/21.
        let labels = Frames::from([(
            FrameKey::new("0000", 0),
            vec![car(0.0, 10.5, std::f64::consts::PI)],
        )]);
        let r = pseudo_label_quality(&g, &labels, &PseudoLabelConfig::default(), |_| true);
        assert_eq!(
            r.recall.iter().map(|x| x.matched).collect::<Vec<_>>(),
            vec![1, 1, 0]
        );
        assert!((r.center_error_m.median.unwrap() - 0.5).abs() < 1e-9);
        assert!((r.depth_error_m.median.unwrap() - 0.5).abs() < 1e-9);
        assert!((r.relative_depth_error.median.unwrap() - 0.05).abs() < 1e-9);
        assert!(r.yaw_error_mod_pi_rad.median.unwrap() < 1e-9);
        assert!((r.yaw_error_rad.median.unwrap() - std::f64::consts::PI).abs() < 1e-9);
        assert!(r.length_error_m.median.unwrap() < 1e-12);
    }

    #[test]
    fn filters_select_ground_truth_and_labels() {
        let g = gt(&[
            (car(0.0, 10.0, 0.0), Some(true)),
            (car(5.0, 60.0, 0.0), Some(false)),
            (car(-5.0, 20.0, 0.0), Some(false)),
        ]);
        let labels = Frames::from([(
            FrameKey::new("0000", 0),
            vec![car(0.0, 10.0, 0.0), car(5.0, 60.0, 0.0)],
        )]);
        let moving = PseudoLabelConfig {
            motion: MotionFilter::Moving,
            ..PseudoLabelConfig::default()
        };
        let r = pseudo_label_quality(&g, &labels, &moving, |_| true);
        // The label on the static car is left out of the precision.
        assert_eq!((r.num_gt, r.num_labels, r.recall[0].matched), (1, 1, 1));
        let near = PseudoLabelConfig {
            max_distance: Some(50.0),
            motion: MotionFilter::Static,
            ..PseudoLabelConfig::default()
        };
        let r = pseudo_label_quality(&g, &labels, &near, |_| true);
        assert_eq!((r.num_gt, r.num_labels, r.recall[0].recall), (1, 0, 0.0));
        let r = pseudo_label_quality(&g, &labels, &PseudoLabelConfig::default(), |l| {
            l.location.z > 50.0
        });
        assert_eq!((r.num_gt, r.num_labels, r.recall[0].matched), (3, 1, 1));
    }

    #[test]
    fn median_averages_the_two_middle_values() {
        let s = ErrorStats::from_values(vec![4.0, 1.0, 3.0, 2.0]);
        assert_eq!((s.median, s.mean, s.p90), (Some(2.5), Some(2.5), Some(4.0)));
        assert_eq!(ErrorStats::from_values(vec![]).median, None);
    }
}
