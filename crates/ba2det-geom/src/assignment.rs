//! Maximum-weight assignment of rows to columns (the Hungarian / Kuhn–Munkres algorithm of
//! `pathfinding::kuhn_munkres`) on integer weights, for matrices of any shape.
//!
//! `kuhn_munkres` needs at least as many columns as rows; [`max_weight_assignment`] transposes a tall problem
//! and transposes the answer back, so callers (the 3D tracker's association, the evaluation's matchers) state
//! their problem as it is. Weights are integers so that the optimum is exact: callers quantise their scores.

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;

/// The pairs `(row, column)` of an assignment of `rows` to `columns` that maximises the summed `weight(row,
/// column)`, keeping only the pairs of positive weight.
///
/// A weight of 0 (or less) marks a pair that may not be matched: the solver may still pair it to complete its
/// assignment, and such pairs are dropped from the answer. Ties between optimal assignments are broken as
/// `kuhn_munkres` breaks them on the matrix `weight(r, c)` at row `r`, column `c` when `rows <= columns`, and on
/// its transpose (rows are the columns) otherwise.
///
/// The pairs come ordered by the index on the shorter side: by row when `rows <= columns`, by column otherwise.
/// Empty when either side is empty or no weight is positive.
///
/// ```
/// use ba2det_geom::assignment::max_weight_assignment;
///
/// // Greedy on the largest weight (0, 0) would leave (1, 1): 9 + 1. The optimum pairs across: 8 + 8.
/// let w = [[9, 8], [8, 1]];
/// assert_eq!(max_weight_assignment(2, 2, |r, c| w[r][c]), vec![(0, 1), (1, 0)]);
/// ```
pub fn max_weight_assignment(
    rows: usize,
    columns: usize,
    weight: impl Fn(usize, usize) -> i64,
) -> Vec<(usize, usize)> {
    if rows == 0 || columns == 0 {
        return Vec::new();
    }
    // kuhn_munkres needs rows ≤ columns: put the smaller side on the rows.
    let transpose = rows > columns;
    let (n_rows, n_cols) = if transpose {
        (columns, rows)
    } else {
        (rows, columns)
    };
    let matrix = Matrix::from_fn(n_rows, n_cols, |(i, j)| {
        if transpose { weight(j, i) } else { weight(i, j) }
    });
    if matrix.values().all(|&w| w <= 0) {
        return Vec::new();
    }
    let (_, assignment) = kuhn_munkres(&matrix);
    assignment
        .into_iter()
        .enumerate()
        .filter(|&(i, j)| matrix[(i, j)] > 0)
        .map(|(i, j)| if transpose { (j, i) } else { (i, j) })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(w: &[Vec<i64>], pairs: &[(usize, usize)]) -> i64 {
        pairs.iter().map(|&(r, c)| w[r][c]).sum()
    }

    #[test]
    fn a_square_problem_gets_its_known_optimum_not_the_greedy_choice() {
        // Greedy: (0,0)=9 then (1,1)=1, (2,2)=1 → 11. Optimum: (0,1)+(1,2)+(2,0) = 8+7+6 = 21.
        let w = vec![vec![9, 8, 1], vec![1, 1, 7], vec![6, 1, 1]];
        let pairs = max_weight_assignment(3, 3, |r, c| w[r][c]);
        assert_eq!(pairs, vec![(0, 1), (1, 2), (2, 0)]);
        assert_eq!(total(&w, &pairs), 21);
    }

    #[test]
    fn a_wide_problem_assigns_every_row_ordered_by_row() {
        let w = vec![vec![1, 5, 2, 0], vec![4, 6, 1, 3]];
        let pairs = max_weight_assignment(2, 4, |r, c| w[r][c]);
        assert_eq!(pairs, vec![(0, 1), (1, 0)], "total {}", total(&w, &pairs));
    }

    #[test]
    fn a_tall_problem_assigns_every_column_ordered_by_column() {
        // The transpose of the wide problem: the same pairs, swapped, ordered by column.
        let w = vec![vec![1, 4], vec![5, 6], vec![2, 1], vec![0, 3]];
        let pairs = max_weight_assignment(4, 2, |r, c| w[r][c]);
        assert_eq!(pairs, vec![(1, 0), (0, 1)], "total {}", total(&w, &pairs));
    }

    #[test]
    fn pairs_of_zero_weight_are_never_returned() {
        // Row 1 can only pair with column 0 at weight 0: dropped, though the solver assigns it.
        let w = [[3, 0], [0, 0], [0, 2]];
        assert_eq!(max_weight_assignment(3, 2, |r, c| w[r][c]), vec![(0, 0), (2, 1)]);
        assert!(max_weight_assignment(2, 3, |_, _| 0).is_empty());
    }

    #[test]
    fn an_empty_side_gives_no_pairs() {
        assert!(max_weight_assignment(0, 5, |_, _| 1).is_empty());
        assert!(max_weight_assignment(5, 0, |_, _| 1).is_empty());
        assert!(max_weight_assignment(0, 0, |_, _| 1).is_empty());
    }
}
