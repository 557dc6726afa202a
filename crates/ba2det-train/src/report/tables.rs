//! What the demo report holds (also `metrics.json`) and its markdown: the headline table, every detector, the
//! pseudo-label ablation, the pictures and the wall times.

use std::fmt::Write as _;

use ba2det_eval::labels::LabelQuality;
use serde::{Deserialize, Serialize};

use super::metrics::DetectorMetrics;
use super::{NOISE_LET_AP, REPORT_IOU};

/// One detector in the headline table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectorRow {
    /// The run's fraction of training videos with 3D ground truth.
    pub gt_fraction: f64,
    /// Training sequences with 3D ground truth / all training sequences.
    pub gt_sequences: (usize, usize),
    /// Which detector: `lba` (trained on the GBA labels) or `round N`; in the detector ablation, what it was
    /// trained on.
    pub detector: String,
    /// The checkpoint folder, relative to the report.
    pub checkpoint: String,
    /// Held-out figures; `None` when the detector is missing.
    pub metrics: Option<DetectorMetrics>,
    /// Why the detector is missing.
    pub missing: Option<String>,
}

/// One label set in the pseudo-label ablation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelRow {
    /// What produced the labels.
    pub stage: String,
    /// The label folder, relative to the report.
    pub labels: String,
    /// Its quality; `None` when the label set is missing.
    pub quality: Option<LabelQuality>,
    /// Why the label set is missing.
    pub missing: Option<String>,
}

/// Wall time and outcome of one step of the demo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTiming {
    /// The run (or `data` for the dataset).
    pub run: String,
    /// The step.
    pub step: String,
    /// Wall time, seconds (0 when skipped).
    pub seconds: f64,
    /// `done`, `reused` or the error.
    pub outcome: String,
}

/// Everything the demo report shows (also written as `metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct DemoReport {
    /// The command that made it.
    pub command: String,
    /// The dataset: training and held-out sequences, frames, image size.
    pub dataset: String,
    /// Held-out sequences.
    pub held_out: Vec<String>,
    /// Distance limit of the figures, metres.
    pub max_distance: f64,
    /// Every detector of every run.
    pub detectors: Vec<DetectorRow>,
    /// The pseudo-label ablation (on the run without 3D ground truth).
    pub labels: Vec<LabelRow>,
    /// The run the ablation is from.
    pub ablation_run: String,
    /// The method's ablation as trained detectors (`demo.detector_ablation`), each row one detector; the
    /// semi-supervised comparison after it.
    #[serde(default)]
    pub detector_ablation: Vec<DetectorRow>,
    /// Wall times.
    pub timings: Vec<StepTiming>,
    /// Total wall time, seconds.
    pub total_seconds: f64,
    /// Pictures, relative to the report, with captions.
    pub pictures: Vec<(String, String)>,
}

fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

impl DemoReport {
    /// The final (last available) detector of each run, in run order.
    pub fn final_detectors(&self) -> Vec<&DetectorRow> {
        let mut fractions: Vec<f64> = Vec::new();
        for d in &self.detectors {
            if !fractions.iter().any(|f| (f - d.gt_fraction).abs() < 1e-12) {
                fractions.push(d.gt_fraction);
            }
        }
        fractions
            .iter()
            .filter_map(|f| {
                let rows: Vec<&DetectorRow> = self
                    .detectors
                    .iter()
                    .filter(|d| (d.gt_fraction - f).abs() < 1e-12)
                    .collect();
                rows.iter()
                    .rev()
                    .find(|d| d.metrics.is_some())
                    .or(rows.last())
                    .copied()
            })
            .collect()
    }

    /// The final detector of the fully supervised run (100 % 3D GT), when it has figures.
    fn full_supervision(&self) -> Option<DetectorMetrics> {
        self.final_detectors()
            .into_iter()
            .find(|d| (d.gt_fraction - 1.0).abs() < 1e-12)
            .and_then(|d| d.metrics.clone())
    }

    /// `d`'s LET-AP and 3D AP@0.5 as fractions of the fully supervised run's final detector: `None` when either
    /// has no figures or the fully supervised detector is below [`NOISE_LET_AP`] (a ratio of noise); a 3D AP
    /// ratio of `None` inside when its 3D AP@0.5 is 0.
    pub fn ratio_to_full(&self, d: &DetectorRow) -> Option<(f64, Option<f64>)> {
        let reference = self.full_supervision()?;
        let m = d.metrics.as_ref()?;
        (reference.let_ap >= NOISE_LET_AP).then(|| {
            (
                m.let_ap / reference.let_ap,
                (reference.ap3d_05 > 0.0).then(|| m.ap3d_05 / reference.ap3d_05),
            )
        })
    }

    /// The report as markdown.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# ba2det demo report\n");
        let _ = writeln!(s, "Made by `{}` in {:.0} s.\n", self.command, self.total_seconds);
        let _ = writeln!(s, "Dataset: {}.\n", self.dataset);
        let _ = writeln!(
            s,
            "## Headline: 3D detection on held-out sequences {:?} (cars within {} m, IoU {REPORT_IOU}, %)\n",
            self.held_out, self.max_distance
        );
        let finals = self.final_detectors();
        let reference = self.full_supervision();
        let _ = writeln!(
            s,
            "| 3D GT | GT videos | detector | 3D AP@0.5 | LET-AP | LET-APL | LET-APH | LET-AP / 100 % GT | 3D AP@0.5 / 100 % GT |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for d in &finals {
            let (let_ratio, ap_ratio) = match (self.ratio_to_full(d), &d.metrics, &reference) {
                (Some((l, a)), _, _) => (format!("{l:.2}"), a.map_or("–".into(), |a| format!("{a:.2}"))),
                (None, Some(_), Some(_)) => ("noise".into(), "noise".into()),
                _ => ("–".into(), "–".into()),
            };
            let _ = writeln!(
                s,
                "| {:.0} % | {}/{} | {} | {} | {let_ratio} | {ap_ratio} |",
                100.0 * d.gt_fraction,
                d.gt_sequences.0,
                d.gt_sequences.1,
                d.detector,
                metric_cells(d)
            );
        }
        if reference.as_ref().is_some_and(|r| r.let_ap < NOISE_LET_AP) {
            let _ = writeln!(
                s,
                "\nThe fully supervised detector itself reaches LET-AP < {:.0} % here: at this training length the \
                 figures and ratios are noise, not a comparison; `--config configs/ba2det_cpu_synth.toml` runs \
                 the same report at benchmark size.",
                100.0 * NOISE_LET_AP
            );
        }
        let _ = writeln!(s, "\n### Every detector\n");
        let _ = writeln!(
            s,
            "| 3D GT | detector | 3D AP@0.5 | LET-AP | LET-APL | LET-APH | predictions | checkpoint |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for d in &self.detectors {
            let _ = writeln!(
                s,
                "| {:.0} % | {} | {} | {} | `{}` |",
                100.0 * d.gt_fraction,
                d.detector,
                metric_cells(d),
                d.metrics
                    .as_ref()
                    .map_or("–".into(), |m| m.predictions.to_string()),
                d.checkpoint
            );
        }
        if !self.detector_ablation.is_empty() {
            let _ = writeln!(
                s,
                "\n### Ablation: one trained detector per row (held-out sequences, as above)\n"
            );
            let _ = writeln!(
                s,
                "| 3D GT | trained on | 3D AP@0.5 | LET-AP | LET-APL | LET-APH | LET-AP / 100 % GT | checkpoint |"
            );
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
            for d in &self.detector_ablation {
                let ratio = self
                    .ratio_to_full(d)
                    .map_or("–".into(), |(l, _)| format!("{l:.2}"));
                let _ = writeln!(
                    s,
                    "| {:.0} % | {} | {} | {ratio} | `{}` |",
                    100.0 * d.gt_fraction,
                    d.detector,
                    metric_cells(d),
                    d.checkpoint
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Pseudo labels per stage, run `{}` (training sequences vs their hidden 3D GT, cars, BEV IoU {REPORT_IOU})\n",
            self.ablation_run
        );
        let far = self
            .labels
            .iter()
            .find_map(|l| l.quality.as_ref().map(|q| q.far_distance))
            .unwrap_or(80.0);
        let _ = writeln!(
            s,
            "Recall, precision and centre error over cars within {} m; the last two columns count every label up to {far} m (where the 74–75 m filter acts).\n",
            self.max_distance
        );
        let _ = writeln!(
            s,
            "| labels | # labels | recall | precision | recall static | recall moving | median centre err (m) | # labels ≤ {far} m | precision ≤ {far} m |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
        for l in &self.labels {
            match (&l.quality, &l.missing) {
                (Some(q), _) => {
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                        l.stage,
                        q.labels,
                        pct(q.recall),
                        pct(q.precision),
                        pct(q.recall_static),
                        pct(q.recall_moving),
                        q.median_center_error_m.map_or("–".into(), |e| format!("{e:.2}")),
                        q.labels_far,
                        pct(q.precision_far)
                    );
                }
                (None, missing) => {
                    let _ = writeln!(
                        s,
                        "| {} | missing: {} | | | | | | | |",
                        l.stage,
                        missing.as_deref().unwrap_or("not produced")
                    );
                }
            }
        }
        if !self.pictures.is_empty() {
            let _ = writeln!(s, "\n## Pictures\n");
            for (path, caption) in &self.pictures {
                let _ = writeln!(s, "![{caption}]({path})\n\n*{caption}*\n");
            }
        }
        let _ = writeln!(s, "## Wall time per step\n");
        let _ = writeln!(s, "| run | step | seconds | outcome |");
        let _ = writeln!(s, "|---|---|---|---|");
        for t in &self.timings {
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} | {} |",
                t.run,
                t.step,
                t.seconds,
                t.outcome.replace('|', "/").replace('\n', " ")
            );
        }
        s
    }
}

/// The four metric cells of a detector row (`missing: …` when it has none).
fn metric_cells(d: &DetectorRow) -> String {
    match &d.metrics {
        Some(m) => format!(
            "{} | {} | {} | {}",
            pct(m.ap3d_05),
            pct(m.let_ap),
            pct(m.let_apl),
            pct(m.let_aph)
        ),
        None => format!(
            "missing: {} | | |",
            d.missing
                .as_deref()
                .unwrap_or("not trained")
                .replace('|', "/")
                .replace('\n', " ")
        ),
    }
}
