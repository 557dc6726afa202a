//! The demo's smoke run (`ba2det-cli demo --quick`, i.e. `configs/ba2det_quick.toml`) end to end: dataset,
//! gba → lba → retrain at 0 %, 10 % and 100 % 3D GT, held-out evaluation and the report. About 2 minutes in
//! release on 2 cores.

use std::path::Path;

use ba2det_train::StageOptions;
use ba2det_train::demo::DemoRunConfig;

/// The numeric cells of the headline table's rows (`| 0 % | 0/3 | round 1 | a | b | c | d | ratio |`).
fn headline_rows(report: &str) -> Vec<Vec<String>> {
    report
        .lines()
        .skip_while(|l| !l.starts_with("## Headline"))
        .skip(1)
        .take_while(|l| !l.starts_with('#'))
        .filter(|l| l.starts_with("| ") && l.contains(" % |"))
        .map(|l| l.split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

#[test]
fn the_quick_demo_writes_a_report_with_a_finite_headline_table() {
    let config_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/ba2det_quick.toml");
    let config = DemoRunConfig::from_toml_file(&config_path).expect("the quick config parses");
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("demo");
    let report = ba2det_train::demo::run_demo(
        &out,
        &config,
        "demo --quick (test)",
        &ba2det_train::default_device(),
        &StageOptions::default(),
    )
    .expect("the demo runs");
    let failed: Vec<_> = report
        .timings
        .iter()
        .filter(|t| t.outcome != "done" && t.outcome != "reused")
        .collect();
    assert!(failed.is_empty(), "steps that did not run: {failed:#?}");

    let text = std::fs::read_to_string(out.join("report.md")).expect("report.md written");
    assert!(out.join("metrics.json").is_file(), "metrics.json written");
    let rows = headline_rows(&text);
    assert_eq!(
        rows.len(),
        config.demo.gt_fractions.len(),
        "one headline row per GT fraction:\n{text}"
    );
    for row in &rows {
        // Cells: "", GT %, GT videos, detector, 3D AP, LET-AP, LET-APL, LET-APH, ratio, "".
        for cell in &row[4..8] {
            let v: f64 = cell
                .parse()
                .unwrap_or_else(|_| panic!("headline cell {cell:?} is not a number in row {row:?}\n{text}"));
            assert!(v.is_finite() && (0.0..=100.0).contains(&v), "{v} in {row:?}");
        }
    }
    for d in report.final_detectors() {
        let m = d.metrics.as_ref().expect("every run has a scored detector");
        assert!(m.is_finite() && m.frames > 0, "{d:?}");
    }
    assert!(
        report.labels.iter().any(|l| l.quality.is_some()),
        "the pseudo-label ablation scored some label set: {:#?}",
        report.labels
    );
    // The detector ablation: box-fit labels, gba labels, lba labels, the retrain round, and 10 % GT alone
    // against 10 % GT + pseudo labels; each a scored detector.
    let trained: Vec<&str> = report
        .detector_ablation
        .iter()
        .map(|d| d.detector.as_str())
        .collect();
    assert!(
        trained.len() >= 6 && trained.iter().any(|d| d.contains("alone")),
        "{trained:?}"
    );
    for d in &report.detector_ablation {
        let m = d
            .metrics
            .as_ref()
            .unwrap_or_else(|| panic!("ablation row {} missing: {:?}", d.detector, d.missing));
        assert!(m.is_finite() && m.frames > 0, "{d:?}");
    }
    assert!(
        text.contains("### Ablation: one trained detector per row"),
        "{text}"
    );
    assert!(
        report.pictures.iter().any(|(p, _)| out.join(p).is_file()),
        "{:?}",
        report.pictures
    );
}
