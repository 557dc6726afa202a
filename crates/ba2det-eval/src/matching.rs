//! Maximum-weight bipartite matching (Hungarian / Kuhn–Munkres, [`max_weight_assignment`]) on quantised weights,
//! as Waymo's matcher does.

use ba2det_geom::assignment::max_weight_assignment;

/// Weights are quantised to integers in `[0, WEIGHT_SCALE]` (Waymo's `kMaxIoU`, 10⁶ per unit IoU).
pub const WEIGHT_SCALE: f64 = 1_000_000.0;

/// The pairs `(row, column)` of a matching that maximises the summed weight over matchable pairs.
///
/// `weight(r, c)` is `Some(w)` (with `w` in `[0, 1]`) for a pair that may be matched and `None` otherwise.
/// Weights are quantised to `round(w · 10⁶)`, and a matchable pair gets at least 1, so that a pair allowed to
/// match is never dropped for a zero weight (Waymo gives it 0 and leaves the tie to the solver). Only
/// matchable pairs are returned.
pub fn max_weight_matching(
    rows: usize,
    columns: usize,
    weight: impl Fn(usize, usize) -> Option<f64>,
) -> Vec<(usize, usize)> {
    let quantised = |r: usize, c: usize| -> i64 {
        weight(r, c).map_or(0, |w| ((w.clamp(0.0, 1.0) * WEIGHT_SCALE).round() as i64).max(1))
    };
    max_weight_assignment(rows, columns, quantised)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_maximises_the_summed_weight_not_the_greedy_choice() {
        // Greedy on the best pair (0,0)=0.9 would leave (1,1)=0.1: total 1.0. Optimal: (0,1)+(1,0) = 1.6.
        let w = [[0.9, 0.8], [0.8, 0.1]];
        let mut pairs = max_weight_matching(2, 2, |r, c| Some(w[r][c]));
        pairs.sort();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn unmatchable_pairs_are_never_returned_and_shapes_may_be_tall() {
        let pairs = max_weight_matching(3, 1, |r, _| (r == 2).then_some(0.0));
        assert_eq!(pairs, vec![(2, 0)]);
        assert!(max_weight_matching(2, 2, |_, _| None).is_empty());
        assert!(max_weight_matching(0, 5, |_, _| Some(1.0)).is_empty());
    }
}
