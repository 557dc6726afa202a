//! A symmetric positive-definite matrix stored by its lower envelope (skyline), and its Cholesky factorisation
//! in place: the reduced camera system of a driving sequence is banded (a camera shares points only with the
//! cameras a few dozen frames around it), and the factor of an envelope matrix has no fill outside the envelope.
//! Memory and time grow with the number of cameras times the band (squared for time) instead of the cube of the
//! number of cameras: 1000 cameras with a 30-camera band take ≈ 1.1 M entries (9 MB) and ≈ 0.2 GFLOP per
//! factorisation, where the dense 6000 × 6000 system takes 288 MB and ≈ 72 GFLOP.

/// Lower triangle of a symmetric `n × n` matrix, row `r` stored from column `first[r]` to the diagonal.
pub(crate) struct EnvelopeMatrix {
    first: Vec<usize>,
    start: Vec<usize>,
    values: Vec<f64>,
}

impl EnvelopeMatrix {
    /// Zeros with row `r` covering columns `first[r]..=r` (`first[r] ≤ r` is enforced).
    pub(crate) fn zeros(first: &[usize]) -> Self {
        let first: Vec<usize> = first.iter().enumerate().map(|(r, &f)| f.min(r)).collect();
        let mut start = Vec::with_capacity(first.len() + 1);
        let mut len = 0;
        for (r, &f) in first.iter().enumerate() {
            start.push(len);
            len += r + 1 - f;
        }
        start.push(len);
        Self {
            first,
            start,
            values: vec![0.0; len],
        }
    }

    /// Order of the matrix.
    pub(crate) fn n(&self) -> usize {
        self.first.len()
    }

    /// Stored entries.
    #[cfg(test)]
    pub(crate) fn stored(&self) -> usize {
        self.values.len()
    }

    /// Adds `value` at `(row, col)`, `col ≤ row`, inside the envelope. Entries outside it are ignored (they are
    /// zero by construction of the envelope; a caller bug shows in the tests, never as a panic).
    pub(crate) fn add(&mut self, row: usize, col: usize, value: f64) {
        if col > row || col < self.first[row] {
            return;
        }
        self.values[self.start[row] + col - self.first[row]] += value;
    }

    fn row(&self, r: usize) -> &[f64] {
        &self.values[self.start[r]..self.start[r + 1]]
    }

    /// Cholesky factorisation `A = L Lᵀ` in place. `false` when the matrix is not (numerically) positive definite.
    pub(crate) fn factorise(&mut self) -> bool {
        for i in 0..self.n() {
            let fi = self.first[i];
            for j in fi..i {
                let fj = self.first[j];
                let k0 = fi.max(fj);
                let (head, tail) = self.values.split_at_mut(self.start[i]);
                let row_j = &head[self.start[j]..self.start[j + 1]];
                let row_i = &mut tail[..=i - fi];
                let sum: f64 = row_i[k0 - fi..j - fi]
                    .iter()
                    .zip(&row_j[k0 - fj..j - fj])
                    .map(|(a, b)| a * b)
                    .sum();
                let diag_j = row_j[j - fj];
                row_i[j - fi] = (row_i[j - fi] - sum) / diag_j;
            }
            let row_i = &mut self.values[self.start[i]..self.start[i + 1]];
            let (off, diag) = row_i.split_at_mut(i - fi);
            let d = diag[0] - off.iter().map(|a| a * a).sum::<f64>();
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            diag[0] = d.sqrt();
        }
        true
    }

    /// Solves `L Lᵀ x = b` with the factor of [`EnvelopeMatrix::factorise`]; `b` has length `n`.
    pub(crate) fn solve(&self, b: &[f64]) -> Vec<f64> {
        let n = self.n();
        let mut y = b.to_vec();
        for i in 0..n {
            let fi = self.first[i];
            let row = self.row(i);
            let sum: f64 = row[..i - fi].iter().zip(&y[fi..i]).map(|(a, b)| a * b).sum();
            y[i] = (y[i] - sum) / row[i - fi];
        }
        for i in (0..n).rev() {
            let fi = self.first[i];
            let row = self.row(i);
            let xi = y[i] / row[i - fi];
            y[i] = xi;
            for (yk, l) in y[fi..i].iter_mut().zip(&row[..i - fi]) {
                *yk -= l * xi;
            }
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn envelope_cholesky_solves_like_the_dense_one_on_a_banded_spd_matrix() {
        let n = 60;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // Variable band: row r reaches back 0–9 columns.
        let first: Vec<usize> = (0..n)
            .map(|r: usize| r.saturating_sub(rng.random_range(0..10)))
            .collect();
        let mut dense = DMatrix::<f64>::zeros(n, n);
        for r in 0..n {
            for c in first[r]..r {
                let v = rng.random_range(-1.0..1.0);
                dense[(r, c)] = v;
                dense[(c, r)] = v;
            }
            dense[(r, r)] = 12.0 + rng.random_range(0.0..1.0);
        }
        let mut env = EnvelopeMatrix::zeros(&first);
        for r in 0..n {
            for c in first[r]..=r {
                env.add(r, c, dense[(r, c)]);
            }
        }
        assert!(env.stored() < n * (n + 1) / 2, "{} entries stored", env.stored());
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        assert!(env.factorise());
        let x = env.solve(&b);
        let x_dense = dense
            .clone()
            .cholesky()
            .unwrap()
            .solve(&DVector::from_vec(b.clone()));
        let worst = x
            .iter()
            .zip(x_dense.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "largest difference to the dense solve {worst:e}");
        let residual = (&dense * DVector::from_vec(x) - DVector::from_vec(b)).amax();
        assert!(residual < 1e-12, "residual {residual:e}");
    }

    #[test]
    fn an_indefinite_matrix_fails_to_factorise() {
        let mut env = EnvelopeMatrix::zeros(&[0, 0]);
        env.add(0, 0, 1.0);
        env.add(1, 0, 2.0);
        env.add(1, 1, 1.0);
        assert!(!env.factorise());
    }
}
