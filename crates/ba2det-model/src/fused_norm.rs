//! Training-mode batch norm (with an optional ReLU after it) on plain row-major `f32` slices, forward and
//! backward, two passes over the activation each. burn's batch norm composes it from tensor operations:
//! transposed copies for the per-channel means, then one operation (and one buffer) per term, about a dozen
//! passes forward and backward; [`crate::conv::ConvAlgorithm::Gemm`] runs these kernels on the flex backend
//! instead (`crate::flex_conv`).
//!
//! Per channel `c` over its `M = batch · H · W` values: `mean`, the biased `var` (as burn's), `x̂ = (x − mean) /
//! √(var + ε)`, `y = γ x̂ + β` (then `max(y, 0)` with the ReLU). Backward, with `g = dy` (masked where the ReLU's
//! output is 0): `dβ = Σ g`, `dγ = Σ g x̂`, `dx = γ / √(var + ε) · (g − dβ / M − x̂ · dγ / M)`. Sums run in f64,
//! one channel at a time in a fixed order (the same bits whichever thread ran which channel).

use rayon::prelude::*;

/// The shape of a batch norm's input `[batch, channels, H, W]` (any trailing dimensions as one plane).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NormShape {
    /// Images in the batch.
    pub batch: usize,
    /// Channels (one mean and variance each).
    pub channels: usize,
    /// Values per image and channel, `H · W`.
    pub plane: usize,
}

impl NormShape {
    /// Values per channel, `batch · plane`.
    fn per_channel(&self) -> usize {
        self.batch * self.plane
    }

    /// Values in all.
    fn len(&self) -> usize {
        self.batch * self.channels * self.plane
    }

    /// The planes of channel `c` in `v`, image by image.
    fn planes<'a>(&self, v: &'a [f32], c: usize) -> impl Iterator<Item = &'a [f32]> + 'a {
        let (channels, plane) = (self.channels, self.plane);
        (0..self.batch).map(move |n| &v[(n * channels + c) * plane..][..plane])
    }
}

/// The forward pass's results: the output and the batch's per-channel mean and (biased) variance.
#[derive(Debug, Clone, PartialEq)]
pub struct NormForward {
    /// `[batch, channels, H, W]`.
    pub output: Vec<f32>,
    /// `[channels]`.
    pub mean: Vec<f32>,
    /// `[channels]`.
    pub variance: Vec<f32>,
}

/// Batch norm over the batch's statistics (then a ReLU where `relu`).
///
/// # Panics
/// If a slice's length differs from its shape in `s`.
pub fn forward(
    s: &NormShape,
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    epsilon: f64,
    relu: bool,
) -> NormForward {
    assert_eq!(x.len(), s.len(), "fused_norm::forward: input length");
    assert!(
        gamma.len() == s.channels && beta.len() == s.channels,
        "fused_norm::forward: γ / β length"
    );
    let m = s.per_channel() as f64;
    let (mean, variance): (Vec<f32>, Vec<f32>) = (0..s.channels)
        .into_par_iter()
        .map(|c| {
            let (mut sum, mut sum_sq) = (0.0f64, 0.0f64);
            for plane in s.planes(x, c) {
                // f32 partial sums per plane (a few thousand values), accumulated in f64.
                let (a, b) = plane
                    .iter()
                    .fold((0.0f32, 0.0f32), |(a, b), &v| (a + v, b + v * v));
                sum += a as f64;
                sum_sq += b as f64;
            }
            let mean = sum / m;
            ((mean) as f32, (sum_sq / m - mean * mean).max(0.0) as f32)
        })
        .unzip();
    let mut output = vec![0.0f32; s.len()];
    output
        .par_chunks_exact_mut(s.plane)
        .zip(x.par_chunks_exact(s.plane))
        .enumerate()
        .for_each(|(i, (y, x))| {
            let c = i % s.channels;
            let scale = gamma[c] / (variance[c] as f64 + epsilon).sqrt() as f32;
            let shift = beta[c] - mean[c] * scale;
            if relu {
                y.iter_mut()
                    .zip(x)
                    .for_each(|(y, &x)| *y = (x * scale + shift).max(0.0));
            } else {
                y.iter_mut().zip(x).for_each(|(y, &x)| *y = x * scale + shift);
            }
        });
    NormForward {
        output,
        mean,
        variance,
    }
}

/// The gradients of the input, γ and β under the output gradient `dy`; `output` is the forward's output,
/// needed (for the ReLU's mask) only where `relu`.
///
/// # Panics
/// If a slice's length differs from its shape in `s`, or `relu` without the output.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    s: &NormShape,
    x: &[f32],
    gamma: &[f32],
    mean: &[f32],
    variance: &[f32],
    epsilon: f64,
    output: Option<&[f32]>,
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    assert!(
        x.len() == s.len() && dy.len() == s.len(),
        "fused_norm::backward: input / gradient length"
    );
    let inv_std: Vec<f32> = variance
        .iter()
        .map(|&v| (1.0 / (v as f64 + epsilon).sqrt()) as f32)
        .collect();
    let masked = |g: f32, y: Option<f32>| match y {
        Some(y) if y <= 0.0 => 0.0,
        _ => g,
    };
    let (d_beta, d_gamma): (Vec<f32>, Vec<f32>) = (0..s.channels)
        .into_par_iter()
        .map(|c| {
            let (mut sum_g, mut sum_gx) = (0.0f64, 0.0f64);
            let (mu, is) = (mean[c], inv_std[c]);
            for n in 0..s.batch {
                let at = (n * s.channels + c) * s.plane;
                let (xs, gs) = (&x[at..at + s.plane], &dy[at..at + s.plane]);
                let ys = output.map(|y| &y[at..at + s.plane]);
                let (mut a, mut b) = (0.0f32, 0.0f32);
                for (i, (&xv, &gv)) in xs.iter().zip(gs).enumerate() {
                    let g = masked(gv, ys.map(|y| y[i]));
                    a += g;
                    b += g * (xv - mu) * is;
                }
                sum_g += a as f64;
                sum_gx += b as f64;
            }
            (sum_g as f32, sum_gx as f32)
        })
        .unzip();
    let m = s.per_channel() as f32;
    let mut dx = vec![0.0f32; s.len()];
    dx.par_chunks_exact_mut(s.plane).enumerate().for_each(|(i, dx)| {
        let c = i % s.channels;
        let at = i * s.plane;
        let (xs, gs) = (&x[at..at + s.plane], &dy[at..at + s.plane]);
        let ys = output.map(|y| &y[at..at + s.plane]);
        let (mu, is) = (mean[c], inv_std[c]);
        let (mean_g, mean_gx) = (d_beta[c] / m, d_gamma[c] / m);
        let scale = gamma[c] * is;
        for (j, (d, (&xv, &gv))) in dx.iter_mut().zip(xs.iter().zip(gs)).enumerate() {
            let g = masked(gv, ys.map(|y| y[j]));
            *d = scale * (g - mean_g - (xv - mu) * is * mean_gx);
        }
    });
    (dx, d_gamma, d_beta)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic values in [−1.5, 2.5): a mean away from 0, as activations have.
    fn values(len: usize, seed: u64) -> Vec<f32> {
        crate::gemm_conv::tests::values(len, seed)
            .into_iter()
            .map(|v| 2.0 * v + 0.5)
            .collect()
    }

    /// The loss `Σ r · y` of the forward, in f64, for finite differences.
    fn loss(s: &NormShape, x: &[f32], gamma: &[f32], beta: &[f32], relu: bool, r: &[f32]) -> f64 {
        let y = forward(s, x, gamma, beta, 1e-5, relu).output;
        y.iter().zip(r).map(|(y, r)| *y as f64 * *r as f64).sum()
    }

    /// The statistics are the batch's, and the output normalises with them.
    #[test]
    fn forward_normalises_each_channel_by_its_batch_statistics() {
        let s = NormShape {
            batch: 3,
            channels: 4,
            plane: 10,
        };
        let x = values(s.len(), 1);
        let (gamma, beta) = (values(4, 2), values(4, 3));
        let out = forward(&s, &x, &gamma, &beta, 1e-5, false);
        for c in 0..s.channels {
            let vals: Vec<f64> = s.planes(&x, c).flatten().map(|&v| v as f64).collect();
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64;
            assert!((out.mean[c] as f64 - mean).abs() < 1e-6, "mean of channel {c}");
            assert!(
                (out.variance[c] as f64 - var).abs() < 1e-5,
                "variance of channel {c}"
            );
            for n in 0..s.batch {
                for p in 0..s.plane {
                    let i = (n * s.channels + c) * s.plane + p;
                    let want = (x[i] as f64 - mean) / (var + 1e-5).sqrt() * gamma[c] as f64 + beta[c] as f64;
                    assert!((out.output[i] as f64 - want).abs() < 1e-5, "output {i}");
                }
            }
        }
        let with_relu = forward(&s, &x, &gamma, &beta, 1e-5, true);
        for (a, b) in with_relu.output.iter().zip(&out.output) {
            assert_eq!(*a, b.max(0.0));
        }
    }

    /// The backward's gradients match central finite differences of `Σ r · y` (in f32, so loose), with and
    /// without the ReLU.
    #[test]
    fn backward_matches_finite_differences() {
        let s = NormShape {
            batch: 2,
            channels: 3,
            plane: 5,
        };
        let x = values(s.len(), 4);
        let (gamma, beta) = (values(3, 5), values(3, 6));
        let r = values(s.len(), 7);
        for relu in [false, true] {
            let out = forward(&s, &x, &gamma, &beta, 1e-5, relu);
            let (dx, dg, db) = backward(
                &s,
                &x,
                &gamma,
                &out.mean,
                &out.variance,
                1e-5,
                relu.then_some(out.output.as_slice()),
                &r,
            );
            let h = 1e-3f32;
            let check = |name: &str, i: usize, analytic: f32, perturb: &dyn Fn(f32) -> f64| {
                let numeric = (perturb(h) - perturb(-h)) / (2.0 * h as f64);
                let tolerance = 2e-2 * (1.0 + numeric.abs());
                assert!(
                    (analytic as f64 - numeric).abs() < tolerance,
                    "relu {relu}: d{name}[{i}] analytic {analytic}, numeric {numeric}"
                );
            };
            for i in 0..s.len() {
                check("x", i, dx[i], &|e| {
                    let mut x2 = x.clone();
                    x2[i] += e;
                    loss(&s, &x2, &gamma, &beta, relu, &r)
                });
            }
            for c in 0..s.channels {
                check("gamma", c, dg[c], &|e| {
                    let mut g2 = gamma.clone();
                    g2[c] += e;
                    loss(&s, &x, &g2, &beta, relu, &r)
                });
                check("beta", c, db[c], &|e| {
                    let mut b2 = beta.clone();
                    b2[c] += e;
                    loss(&s, &x, &gamma, &b2, relu, &r)
                });
            }
        }
    }
}
