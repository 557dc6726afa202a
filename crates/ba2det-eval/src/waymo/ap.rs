//! Waymo's AP integration over a precision/recall curve.

/// Waymo's `ComputeMeanAveragePrecision` (in `f64`): area under the monotone PR curve, with points inserted
/// every `max_recall_delta` of recall and the trapezoid rule.
pub fn mean_average_precision(precisions: &[f64], recalls: &[f64], max_recall_delta: f64) -> f64 {
    if precisions.is_empty() {
        return 0.0;
    }
    // recall → max precision at that recall, with the fake (0, 1) point.
    let mut recall_precision: Vec<(f64, f64)> = vec![(0.0, 1.0)];
    recall_precision.extend(recalls.iter().copied().zip(precisions.iter().copied()));
    recall_precision.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut merged: Vec<(f64, f64)> = Vec::with_capacity(recall_precision.len());
    for (r, p) in recall_precision {
        match merged.last_mut() {
            Some(last) if last.0 == r => last.1 = last.1.max(p),
            _ => merged.push((r, p)),
        }
    }
    const K_ERROR: f64 = 1e-6;
    // (precision, recall), recall descending.
    let mut pr: Vec<(f64, f64)> = Vec::new();
    let mut last_recall = merged.last().map_or(0.0, |m| m.0);
    let mut max_precision: f64 = 0.0;
    for &(r, p) in merged.iter().rev() {
        while last_recall - r > max_recall_delta + K_ERROR {
            last_recall -= max_recall_delta;
            pr.push((max_precision, last_recall));
        }
        max_precision = max_precision.max(p);
        pr.push((max_precision, r));
        last_recall = r;
    }
    let n = pr.len();
    if n >= 2 {
        pr[n - 1].0 = pr[n - 2].0;
    }
    pr.windows(2)
        .map(|w| 0.5 * (w[0].1 - w[1].1) * (w[0].0 + w[1].0))
        .sum()
}
