//! One entry point for the detection metrics: [`EvalConfig`], [`evaluate`] and the printable [`EvalReport`].

use std::fmt;

use ba2det_data::kitti::{KittiObject, ObjectClass};
use serde::{Deserialize, Serialize};

use crate::frames::{DistanceMeasure, Frames, GtObject};
use crate::kitti::{Difficulty, KittiConfig, KittiMetric, KittiReport, evaluate_kitti};
use crate::waymo::{WaymoConfig, WaymoMatch, WaymoReport, evaluate_waymo};

/// Configuration of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// KITTI metrics.
    pub kitti: KittiConfig,
    /// Waymo-style metrics.
    pub waymo: WaymoConfig,
    /// Objects with a 3D box farther than this (each side by its own distance) are removed from both sides
    /// before scoring, metres; objects without a 3D box (`DontCare`, 2D-only) are kept. `None`: no limit.
    pub max_distance: Option<f64>,
    /// How [`EvalConfig::max_distance`] measures distance.
    pub distance: DistanceMeasure,
}

impl Default for EvalConfig {
    /// The KITTI benchmark classes at both IoU settings, Waymo-style Car AP at 0.05 / 0.5 / 0.7 and LET at 0.5,
    /// no distance limit (this project often sets 50 m: "cars within 50 m").
    fn default() -> Self {
        Self {
            kitti: KittiConfig::default(),
            waymo: WaymoConfig::default(),
            max_distance: None,
            distance: DistanceMeasure::Depth,
        }
    }
}

impl EvalConfig {
    /// This configuration scoring only `class` (KITTI at its configured or default thresholds).
    pub fn for_class(mut self, class: ObjectClass) -> Self {
        self.kitti.classes = vec![class.clone()];
        self.waymo.classes = vec![class];
        self
    }
}

/// What was scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EvalSummary {
    /// Frames with GT or predictions.
    pub frames: usize,
    /// GT objects after the distance filter (all classes, `DontCare` included).
    pub gt_objects: usize,
    /// Predictions after the distance filter.
    pub predictions: usize,
    /// The distance limit applied.
    pub max_distance: Option<f64>,
}

/// Every figure of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EvalReport {
    /// What was scored.
    pub summary: EvalSummary,
    /// KITTI object metrics.
    pub kitti: KittiReport,
    /// Waymo-style metrics.
    pub waymo: WaymoReport,
    /// Notes gathered while loading (e.g. sequences scored as no detections).
    pub warnings: Vec<String>,
}

/// Removes objects with a 3D box beyond `max` metres.
fn within_distance<T>(
    frames: &Frames<T>,
    max: Option<f64>,
    measure: DistanceMeasure,
    object: impl Fn(&T) -> &KittiObject,
) -> Frames<T>
where
    T: Clone,
{
    frames
        .iter()
        .map(|(k, v)| {
            let kept = v
                .iter()
                .filter(|o| match (max, measure.of_object(object(o))) {
                    (Some(m), Some(d)) => d <= m,
                    _ => true,
                })
                .cloned()
                .collect();
            (k.clone(), kept)
        })
        .collect()
}

/// Scores predictions against ground truth with the KITTI and Waymo-style metrics.
pub fn evaluate(gt: &Frames<GtObject>, pred: &Frames<KittiObject>, cfg: &EvalConfig) -> EvalReport {
    let gt = within_distance(gt, cfg.max_distance, cfg.distance, |g: &GtObject| &g.object);
    let pred = within_distance(pred, cfg.max_distance, cfg.distance, |p: &KittiObject| p);
    let summary = EvalSummary {
        frames: crate::frames::all_keys(&gt, &pred).len(),
        gt_objects: gt.values().map(Vec::len).sum(),
        predictions: pred.values().map(Vec::len).sum(),
        max_distance: cfg.max_distance,
    };
    EvalReport {
        summary,
        kitti: evaluate_kitti(&gt, &pred, &cfg.kitti),
        waymo: evaluate_waymo(&gt, &pred, &cfg.waymo),
        warnings: Vec::new(),
    }
}

fn pct(v: f64) -> String {
    format!("{:6.2}", 100.0 * v)
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.summary;
        let range = s
            .max_distance
            .map_or("no distance limit".to_string(), |m| format!("within {m} m"));
        writeln!(
            f,
            "{} frames, {} GT objects, {} predictions ({range})",
            s.frames, s.gt_objects, s.predictions
        )?;
        writeln!(
            f,
            "KITTI object metrics (devkit), %        AP R40                  AP R11          #GT"
        )?;
        writeln!(
            f,
            "class       IoU   metric   Easy   Mod.   Hard |  Easy   Mod.   Hard     Mod."
        )?;
        let mut rows: Vec<(ObjectClass, u64, KittiMetric)> = Vec::new();
        for r in &self.kitti.results {
            let key = (r.class.clone(), r.iou_threshold.to_bits(), r.metric);
            if !rows.contains(&key) {
                rows.push(key);
            }
        }
        for (class, iou_bits, metric) in rows {
            let iou = f64::from_bits(iou_bits);
            let get = |d: Difficulty| self.kitti.get(&class, iou, metric, d);
            if Difficulty::ALL
                .iter()
                .all(|d| get(*d).is_none_or(|r| r.num_gt == 0))
            {
                // No GT of this class at any difficulty: nothing to show (the JSON keeps the zeros).
                continue;
            }
            let cell = |d: Difficulty, r40: bool| {
                get(d).map_or("     -".to_string(), |r| {
                    pct(if r40 { r.ap_r40 } else { r.ap_r11 })
                })
            };
            writeln!(
                f,
                "{:<11} {:.2}  {:<6} {} {} {} | {} {} {}   {:>6}",
                class.as_str(),
                iou,
                metric.short_name(),
                cell(Difficulty::Easy, true),
                cell(Difficulty::Moderate, true),
                cell(Difficulty::Hard, true),
                cell(Difficulty::Easy, false),
                cell(Difficulty::Moderate, false),
                cell(Difficulty::Hard, false),
                get(Difficulty::Moderate).map_or(0, |r| r.num_gt),
            )?;
        }
        writeln!(f, "Waymo-style 3D metrics, %")?;
        writeln!(
            f,
            "class       match IoU   breakdown     #GT     TP     FP  recall     AP    APH    APL"
        )?;
        for r in &self.waymo.results {
            let matching = match r.matching {
                WaymoMatch::Iou3d => "3D",
                WaymoMatch::Let => "LET",
            };
            writeln!(
                f,
                "{:<11} {:<5} {:.2}  {:<10} {:>6} {:>6} {:>6}  {} {} {} {}",
                r.class.as_str(),
                matching,
                r.iou_threshold,
                r.breakdown.to_string(),
                r.num_gt,
                r.tp,
                r.fp,
                pct(r.max_recall),
                pct(r.ap),
                pct(r.aph),
                if r.matching == WaymoMatch::Let {
                    pct(r.apl)
                } else {
                    "     -".to_string()
                },
            )?;
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_round_trips_and_partial_files_fill_in_defaults() {
        let cfg = EvalConfig {
            max_distance: Some(50.0),
            ..EvalConfig::default()
        };
        let text = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<EvalConfig>(&text).unwrap(), cfg);
        let partial: EvalConfig =
            serde_json::from_str(r#"{"max_distance": 40.0, "waymo": {"iou_thresholds": [0.3]}}"#).unwrap();
        assert_eq!(partial.max_distance, Some(40.0));
        assert_eq!(partial.waymo.iou_thresholds, vec![0.3]);
        assert_eq!(partial.waymo.let_config, crate::waymo::LetConfig::default());
        assert_eq!(partial.kitti, KittiConfig::default());
    }

    #[test]
    fn the_distance_filter_drops_far_boxes_on_both_sides_and_keeps_2d_only_objects() {
        use crate::frames::FrameKey;
        use ba2det_geom::{Box2d, Box3d, Dimensions};
        let at = |z: f64| {
            let b = Box3d::new(
                nalgebra::Point3::new(0.0, 1.6, z),
                Dimensions::new(1.5, 1.6, 3.9),
                0.0,
            );
            KittiObject::new_3d(ObjectClass::Car, Box2d::new(0.0, 0.0, 60.0, 60.0), &b)
        };
        let dont_care = KittiObject::new_2d(ObjectClass::DontCare, Box2d::new(0.0, 0.0, 10.0, 10.0));
        let key = FrameKey::new("0000", 0);
        let gt = Frames::from([(
            key.clone(),
            vec![
                GtObject::new(at(20.0)),
                GtObject::new(at(60.0)),
                GtObject::new(dont_care),
            ],
        )]);
        let pred = Frames::from([(key, vec![at(20.0), at(70.0)])]);
        let report = evaluate(
            &gt,
            &pred,
            &EvalConfig {
                max_distance: Some(50.0),
                ..EvalConfig::default()
            },
        );
        assert_eq!((report.summary.gt_objects, report.summary.predictions), (2, 1));
        let text = report.to_string();
        assert!(text.contains("within 50 m") && text.contains("Car"), "{text}");
    }
}
