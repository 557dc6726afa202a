//! The detector's convolutions as im2col + GEMM on plain row-major `f32` slices, forward and backward, with
//! faer's matrix multiply (AVX-512 where the CPU has it; the `gemm` crate under burn's flex backend runs its
//! AVX2 kernel on such CPUs, at about half of faer's rate here, see ARCHITECTURE.md).
//!
//! Per image `n` (`K = c_in · k²` unpacked rows, `P = H_out · W_out` output pixels):
//! - forward: `y_n [c_out, P] = W [c_out, K] × col(x_n) [K, P] + b`,
//! - weight gradient: `dW [c_out, K] = Σ_n dy_n [c_out, P] × col(x_n)ᵀ`,
//! - input gradient: `dx_n = col2im(Wᵀ [K, c_out] × dy_n [c_out, P])`,
//! - bias gradient: `db = Σ_{n, p} dy_n`.
//!
//! A 1 × 1 convolution at stride 1 without padding uses `x_n` itself as its columns. With at least as many
//! images as rayon threads the images run in parallel, one sequential GEMM each (no synchronisation inside a
//! multiply); otherwise the images run one after the other and each GEMM uses every thread. The unpacked
//! columns live in one scratch buffer per thread, reused from call to call (no page faults for a fresh
//! multi-megabyte buffer per image). [`crate::conv::ConvAlgorithm::Gemm`] runs these kernels on the flex
//! backend (its tensors' memory as it is), with their own autodiff backward.

use std::cell::RefCell;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// The shape of one convolution: square kernel, the same stride and zero padding on both axes, dilation 1,
/// one group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    /// Images in the batch.
    pub batch: usize,
    /// Input channels.
    pub c_in: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub k: usize,
    /// Stride on both axes.
    pub stride: usize,
    /// Zero padding on every side.
    pub padding: usize,
    /// Output height.
    pub h_out: usize,
    /// Output width.
    pub w_out: usize,
}

impl ConvShape {
    /// The shape of a convolution of `x: [batch, c_in, H, W]` by `weight: [c_out, c_in, k, k]`, or `None`
    /// when the weight does not fit the input (other input channels, a non-square kernel, a stride of 0, a
    /// padded input smaller than the kernel).
    pub fn new(x: [usize; 4], weight: [usize; 4], stride: usize, padding: usize) -> Option<Self> {
        let [batch, c_in, h, w] = x;
        let [c_out, w_in, kh, kw] = weight;
        let fits = w_in == c_in
            && kh == kw
            && kh > 0
            && stride > 0
            && h + 2 * padding >= kh
            && w + 2 * padding >= kw;
        fits.then(|| Self {
            batch,
            c_in,
            h,
            w,
            c_out,
            k: kh,
            stride,
            padding,
            h_out: (h + 2 * padding - kh) / stride + 1,
            w_out: (w + 2 * padding - kw) / stride + 1,
        })
    }

    /// Rows of the unpacked columns, `c_in · k²`.
    pub fn rows(&self) -> usize {
        self.c_in * self.k * self.k
    }

    /// Output pixels per channel, `H_out · W_out`.
    pub fn pixels(&self) -> usize {
        self.h_out * self.w_out
    }

    /// Input values per image.
    fn image_len(&self) -> usize {
        self.c_in * self.h * self.w
    }

    /// Output values per image.
    fn output_len(&self) -> usize {
        self.c_out * self.pixels()
    }

    /// A 1 × 1 convolution at stride 1 without padding: the input is its own columns.
    fn is_pointwise(&self) -> bool {
        self.k == 1 && self.stride == 1 && self.padding == 0
    }

    /// Whether the images run in parallel (sequential GEMMs) rather than one after the other (parallel GEMMs).
    fn per_image_parallel(&self) -> bool {
        self.batch >= rayon::current_num_threads().max(2)
    }

    /// The GEMMs' parallelism under [`Self::per_image_parallel`].
    fn gemm_par(&self) -> Par {
        if self.per_image_parallel() {
            Par::Seq
        } else {
            Par::rayon(0)
        }
    }

    /// The output range `lo..hi` of one axis whose input index `o · stride + tap − padding` lies in `0..len`.
    fn valid_range(&self, tap: usize, len: usize, out_len: usize) -> (usize, usize) {
        let s = self.stride;
        // o · s + tap ≥ padding  ⇔  o ≥ ⌈(padding − tap) / s⌉
        let lo = self.padding.saturating_sub(tap).div_ceil(s).min(out_len);
        // o · s + tap − padding ≤ len − 1  ⇔  o ≤ ⌊(len − 1 + padding − tap) / s⌋
        let hi = match (len + self.padding).checked_sub(tap + 1) {
            Some(top) => (top / s + 1).min(out_len),
            None => 0,
        };
        (lo, hi.max(lo))
    }
}

thread_local! {
    /// The unpacked columns of the image a thread works on, kept between calls.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's scratch buffer resized to `len` (its contents unspecified). A thread that
/// waits inside `f` for rayon work (parallel im2col or GEMM) may run another convolution meanwhile (work
/// stealing, e.g. when the caller is itself a rayon task); that one gets a buffer of its own.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buffer) => {
            if buffer.len() < len {
                buffer.resize(len, 0.0);
            }
            f(&mut buffer[..len])
        }
        Err(_) => f(&mut vec![0.0; len]),
    })
}

/// Runs `f` on each pair of an `out_len` chunk of `out` and the `in_len` chunk of `input` beside it, in
/// parallel (rayon) or one after the other.
fn zip_chunks(
    parallel: bool,
    (out, out_len): (&mut [f32], usize),
    (input, in_len): (&[f32], usize),
    f: impl Fn(&mut [f32], &[f32]) + Send + Sync,
) {
    if parallel {
        out.par_chunks_exact_mut(out_len)
            .zip(input.par_chunks_exact(in_len))
            .for_each(|(o, i)| f(o, i));
    } else {
        out.chunks_exact_mut(out_len)
            .zip(input.chunks_exact(in_len))
            .for_each(|(o, i)| f(o, i));
    }
}

/// Unpacks one image `x: [c_in, H, W]` into `col: [c_in · k², H_out · W_out]` (zeros where a tap falls in
/// the padding); the channels in parallel when the images are not ([`ConvShape::per_image_parallel`]).
fn im2col(s: &ConvShape, x: &[f32], col: &mut [f32]) {
    let (per_channel, plane) = (s.k * s.k * s.pixels(), s.h * s.w);
    zip_chunks(
        !s.per_image_parallel(),
        (col, per_channel),
        (x, plane),
        |rows, plane| im2col_channel(s, plane, rows),
    );
}

/// [`im2col`] of one channel: `plane: [H, W]` into its `k²` rows `[k², H_out · W_out]`.
fn im2col_channel(s: &ConvShape, plane: &[f32], col: &mut [f32]) {
    let (k, stride, p) = (s.k, s.stride, s.padding);
    let pixels = s.pixels();
    for ki in 0..k {
        let (oh_lo, oh_hi) = s.valid_range(ki, s.h, s.h_out);
        for kj in 0..k {
            let (ow_lo, ow_hi) = s.valid_range(kj, s.w, s.w_out);
            let row = &mut col[(ki * k + kj) * pixels..][..pixels];
            row[..oh_lo * s.w_out].fill(0.0);
            row[oh_hi * s.w_out..].fill(0.0);
            for oh in oh_lo..oh_hi {
                let ih = oh * stride + ki - p;
                let out = &mut row[oh * s.w_out..(oh + 1) * s.w_out];
                out[..ow_lo].fill(0.0);
                out[ow_hi..].fill(0.0);
                if ow_hi == ow_lo {
                    continue;
                }
                let iw0 = ow_lo * stride + kj - p;
                let line = &plane[ih * s.w..(ih + 1) * s.w];
                if stride == 1 {
                    out[ow_lo..ow_hi].copy_from_slice(&line[iw0..iw0 + (ow_hi - ow_lo)]);
                } else {
                    for (o, v) in out[ow_lo..ow_hi]
                        .iter_mut()
                        .zip(line[iw0..].iter().step_by(stride))
                    {
                        *o = *v;
                    }
                }
            }
        }
    }
}

/// Folds `col: [c_in · k², H_out · W_out]` back onto one image `dx: [c_in, H, W]`, adding every tap's value
/// to the input pixel it read (`dx` is overwritten); the channels in parallel when the images are not.
fn col2im(s: &ConvShape, col: &[f32], dx: &mut [f32]) {
    let (per_channel, plane) = (s.k * s.k * s.pixels(), s.h * s.w);
    zip_chunks(
        !s.per_image_parallel(),
        (dx, plane),
        (col, per_channel),
        |plane, rows| col2im_channel(s, rows, plane),
    );
}

/// [`col2im`] of one channel: its `k²` rows onto `plane: [H, W]` (overwritten).
fn col2im_channel(s: &ConvShape, col: &[f32], plane: &mut [f32]) {
    let (k, stride, p) = (s.k, s.stride, s.padding);
    let pixels = s.pixels();
    plane.fill(0.0);
    for ki in 0..k {
        let (oh_lo, oh_hi) = s.valid_range(ki, s.h, s.h_out);
        for kj in 0..k {
            let (ow_lo, ow_hi) = s.valid_range(kj, s.w, s.w_out);
            if ow_hi == ow_lo {
                continue;
            }
            let row = &col[(ki * k + kj) * pixels..][..pixels];
            for oh in oh_lo..oh_hi {
                let ih = oh * stride + ki - p;
                let iw0 = ow_lo * stride + kj - p;
                let src = &row[oh * s.w_out + ow_lo..oh * s.w_out + ow_hi];
                let line = &mut plane[ih * s.w..(ih + 1) * s.w];
                if stride == 1 {
                    for (d, v) in line[iw0..iw0 + src.len()].iter_mut().zip(src) {
                        *d += *v;
                    }
                } else {
                    for (d, v) in line[iw0..].iter_mut().step_by(stride).zip(src) {
                        *d += *v;
                    }
                }
            }
        }
    }
}

/// `dst [m, n] (=|+=) lhs [m, k] × rhs [k, n]`, all views.
fn gemm(dst: MatMut<'_, f32>, accum: Accum, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>, par: Par) {
    matmul(dst, accum, lhs, rhs, 1.0, par);
}

/// The forward convolution: `x: [batch, c_in, H, W]`, `weight: [c_out, c_in, k, k]`, `bias: [c_out]`, all
/// row-major; returns `[batch, c_out, H_out, W_out]`.
///
/// # Panics
/// If a slice's length differs from its shape in `s`.
pub fn forward(s: &ConvShape, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    assert_eq!(
        x.len(),
        s.batch * s.image_len(),
        "gemm_conv::forward: input length"
    );
    assert_eq!(
        weight.len(),
        s.c_out * s.rows(),
        "gemm_conv::forward: weight length"
    );
    let (rows, pixels, par) = (s.rows(), s.pixels(), s.gemm_par());
    let w = MatRef::from_row_major_slice(weight, s.c_out, rows);
    let mut y = vec![0.0f32; s.batch * s.output_len()];
    let image = |y_n: &mut [f32], x_n: &[f32]| {
        let mut dst = MatMut::from_row_major_slice_mut(y_n, s.c_out, pixels);
        if s.is_pointwise() {
            gemm(
                dst.as_mut(),
                Accum::Replace,
                w,
                MatRef::from_row_major_slice(x_n, rows, pixels),
                par,
            );
        } else {
            with_scratch(rows * pixels, |col| {
                im2col(s, x_n, col);
                gemm(
                    dst.as_mut(),
                    Accum::Replace,
                    w,
                    MatRef::from_row_major_slice(col, rows, pixels),
                    par,
                );
            });
        }
        if let Some(b) = bias {
            for (plane, &b) in y_n.chunks_exact_mut(pixels).zip(b) {
                plane.iter_mut().for_each(|v| *v += b);
            }
        }
    };
    zip_chunks(
        s.per_image_parallel(),
        (&mut y, s.output_len()),
        (x, s.image_len()),
        image,
    );
    y
}

/// Which gradients [`backward`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wanted {
    /// The input's.
    pub x: bool,
    /// The weight's.
    pub weight: bool,
    /// The bias'.
    pub bias: bool,
}

/// The gradients [`backward`] computed (row-major, the shapes of the input, the weight and the bias).
#[derive(Debug, Clone, PartialEq)]
pub struct ConvGradients {
    /// The input's, `[batch, c_in, H, W]`.
    pub x: Option<Vec<f32>>,
    /// The weight's, `[c_out, c_in, k, k]`.
    pub weight: Option<Vec<f32>>,
    /// The bias', `[c_out]`.
    pub bias: Option<Vec<f32>>,
}

/// The gradients of the input, the weight and the bias (those `wanted`) of [`forward`] under the output
/// gradient `dy: [batch, c_out, H_out, W_out]`.
///
/// # Panics
/// If a slice's length differs from its shape in `s`.
pub fn backward(s: &ConvShape, x: &[f32], weight: &[f32], dy: &[f32], wanted: Wanted) -> ConvGradients {
    assert_eq!(
        x.len(),
        s.batch * s.image_len(),
        "gemm_conv::backward: input length"
    );
    assert_eq!(
        weight.len(),
        s.c_out * s.rows(),
        "gemm_conv::backward: weight length"
    );
    assert_eq!(
        dy.len(),
        s.batch * s.output_len(),
        "gemm_conv::backward: output gradient length"
    );
    let (rows, pixels, par) = (s.rows(), s.pixels(), s.gemm_par());
    let w_t = MatRef::from_row_major_slice(weight, s.c_out, rows).transpose(); // [K, c_out]

    let db = wanted.bias.then(|| {
        let mut db = vec![0.0f32; s.c_out];
        for dy_n in dy.chunks_exact(s.output_len()) {
            for (acc, plane) in db.iter_mut().zip(dy_n.chunks_exact(pixels)) {
                *acc += plane.iter().sum::<f32>();
            }
        }
        db
    });

    // One image: its input gradient into `dx_n` and its weight gradient added to `dw`.
    let image = |x_n: &[f32], dy_n: &[f32], dx_n: Option<&mut [f32]>, dw: Option<&mut [f32]>| {
        let g = MatRef::from_row_major_slice(dy_n, s.c_out, pixels);
        if s.is_pointwise() {
            if let Some(dw) = dw {
                let cols_t = MatRef::from_row_major_slice(x_n, rows, pixels).transpose();
                gemm(
                    MatMut::from_row_major_slice_mut(dw, s.c_out, rows),
                    Accum::Add,
                    g,
                    cols_t,
                    par,
                );
            }
            if let Some(dx_n) = dx_n {
                gemm(
                    MatMut::from_row_major_slice_mut(dx_n, rows, pixels),
                    Accum::Replace,
                    w_t,
                    g,
                    par,
                );
            }
            return;
        }
        with_scratch(rows * pixels, |col| {
            if let Some(dw) = dw {
                im2col(s, x_n, col);
                let cols_t = MatRef::from_row_major_slice(col, rows, pixels).transpose();
                gemm(
                    MatMut::from_row_major_slice_mut(dw, s.c_out, rows),
                    Accum::Add,
                    g,
                    cols_t,
                    par,
                );
            }
            if let Some(dx_n) = dx_n {
                gemm(
                    MatMut::from_row_major_slice_mut(col, rows, pixels),
                    Accum::Replace,
                    w_t,
                    g,
                    par,
                );
                col2im(s, col, dx_n);
            }
        });
    };

    let mut dx = wanted.x.then(|| vec![0.0f32; s.batch * s.image_len()]);
    let dw_len = s.c_out * rows;
    let mut dw = wanted.weight.then(|| vec![0.0f32; dw_len]);
    let (image_len, output_len) = (s.image_len(), s.output_len());
    let mut dx_images: Vec<Option<&mut [f32]>> = match dx.as_mut() {
        Some(dx) => dx.chunks_exact_mut(image_len).map(Some).collect(),
        None => (0..s.batch).map(|_| None).collect(),
    };
    if s.per_image_parallel() {
        // Each image's weight gradient on its own, summed in image order afterwards: the same sum whichever
        // thread ran which image (training repeats bit for bit).
        let partial: Vec<Option<Vec<f32>>> = x
            .par_chunks_exact(image_len)
            .zip(dy.par_chunks_exact(output_len))
            .zip(dx_images.par_iter_mut())
            .map(|((x_n, dy_n), dx_n)| {
                let mut dw_n = wanted.weight.then(|| vec![0.0f32; dw_len]);
                image(x_n, dy_n, dx_n.as_deref_mut(), dw_n.as_deref_mut());
                dw_n
            })
            .collect();
        if let Some(dw) = dw.as_mut() {
            for dw_n in partial.iter().flatten() {
                dw.iter_mut().zip(dw_n).for_each(|(a, b)| *a += *b);
            }
        }
    } else {
        for ((x_n, dy_n), dx_n) in x
            .chunks_exact(image_len)
            .zip(dy.chunks_exact(output_len))
            .zip(dx_images.iter_mut())
        {
            image(x_n, dy_n, dx_n.as_deref_mut(), dw.as_deref_mut());
        }
    }
    ConvGradients {
        x: dx,
        weight: dw,
        bias: db,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic values in [−1, 1) (also [`crate::fused_norm`]'s tests').
    pub(crate) fn values(len: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 40) as f32 / (1u64 << 23) as f32) - 1.0
            })
            .collect()
    }

    /// The convolution by its definition, in f64.
    fn direct(s: &ConvShape, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f64> {
        let mut y = vec![0.0f64; s.batch * s.output_len()];
        for n in 0..s.batch {
            for o in 0..s.c_out {
                for oh in 0..s.h_out {
                    for ow in 0..s.w_out {
                        let mut acc = bias.map_or(0.0, |b| b[o] as f64);
                        for c in 0..s.c_in {
                            for ki in 0..s.k {
                                for kj in 0..s.k {
                                    let ih = (oh * s.stride + ki) as isize - s.padding as isize;
                                    let iw = (ow * s.stride + kj) as isize - s.padding as isize;
                                    if ih < 0 || iw < 0 || ih >= s.h as isize || iw >= s.w as isize {
                                        continue;
                                    }
                                    let xv = x[((n * s.c_in + c) * s.h + ih as usize) * s.w + iw as usize];
                                    let wv = weight[((o * s.c_in + c) * s.k + ki) * s.k + kj];
                                    acc += xv as f64 * wv as f64;
                                }
                            }
                        }
                        y[((n * s.c_out + o) * s.h_out + oh) * s.w_out + ow] = acc;
                    }
                }
            }
        }
        y
    }

    fn max_difference(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max)
    }

    /// Every shape of the sweep: kernel 1 and 3 (and 5), stride 1 and 2 (and 3), padding 0 to 2, odd, even
    /// and tiny inputs, batches below and above the thread count.
    fn shapes() -> Vec<ConvShape> {
        let mut out = Vec::new();
        let mut case = 0usize;
        for k in [1, 3, 5] {
            for stride in [1, 2, 3] {
                for padding in [0, 1, 2] {
                    for (h, w) in [(7, 10), (8, 5), (4, 4), (1, 6)] {
                        case += 1;
                        let batch = 1 + case % 4;
                        let (c_in, c_out) = (1 + case % 5, 1 + case % 4);
                        if let Some(s) =
                            ConvShape::new([batch, c_in, h, w], [c_out, c_in, k, k], stride, padding)
                        {
                            out.push(s);
                        }
                    }
                }
            }
        }
        out
    }

    /// The im2col + GEMM forward equals the convolution's definition.
    #[test]
    fn forward_equals_the_definition_of_a_convolution() {
        for (i, s) in shapes().iter().enumerate() {
            let x = values(s.batch * s.image_len(), 3 * i as u64);
            let weight = values(s.c_out * s.rows(), 3 * i as u64 + 1);
            let bias = values(s.c_out, 3 * i as u64 + 2);
            for bias in [None, Some(bias.as_slice())] {
                let d = max_difference(&forward(s, &x, &weight, bias), &direct(s, &x, &weight, bias));
                assert!(d < 1e-4, "{s:?}, bias {}: differs by {d}", bias.is_some());
            }
        }
    }

    /// The backward gives the gradients of the linear loss `Σ y · r`, computed here from the definition (`∂L/∂w[o,c,i,j] =
    /// Σ r[n,o,oh,ow] · x[n,c,ih,iw]`, `∂L/∂x` by scattering `r · w`, `∂L/∂b = Σ r`).
    #[test]
    fn backward_gives_the_gradients_of_a_linear_loss() {
        for (i, s) in shapes().iter().enumerate() {
            let x = values(s.batch * s.image_len(), 5 * i as u64);
            let weight = values(s.c_out * s.rows(), 5 * i as u64 + 1);
            let r = values(s.batch * s.output_len(), 5 * i as u64 + 2);
            let mut dx = vec![0.0f64; x.len()];
            let mut dw = vec![0.0f64; weight.len()];
            let mut db = vec![0.0f64; s.c_out];
            for n in 0..s.batch {
                for o in 0..s.c_out {
                    for oh in 0..s.h_out {
                        for ow in 0..s.w_out {
                            let g = r[((n * s.c_out + o) * s.h_out + oh) * s.w_out + ow] as f64;
                            db[o] += g;
                            for c in 0..s.c_in {
                                for ki in 0..s.k {
                                    for kj in 0..s.k {
                                        let ih = (oh * s.stride + ki) as isize - s.padding as isize;
                                        let iw = (ow * s.stride + kj) as isize - s.padding as isize;
                                        if ih < 0 || iw < 0 || ih >= s.h as isize || iw >= s.w as isize {
                                            continue;
                                        }
                                        let xi = ((n * s.c_in + c) * s.h + ih as usize) * s.w + iw as usize;
                                        let wi = ((o * s.c_in + c) * s.k + ki) * s.k + kj;
                                        dw[wi] += g * x[xi] as f64;
                                        dx[xi] += g * weight[wi] as f64;
                                    }
                                }
                            }
                        }
                    }
                }
            }
            let all = Wanted {
                x: true,
                weight: true,
                bias: true,
            };
            let ConvGradients {
                x: gx,
                weight: gw,
                bias: gb,
            } = backward(s, &x, &weight, &r, all);
            for (name, got, want) in [("input", gx, &dx), ("weight", gw, &dw), ("bias", gb, &db)] {
                let got = got.unwrap_or_else(|| panic!("{s:?}: no {name} gradient"));
                let d = max_difference(&got, want);
                assert!(d < 1e-4, "{s:?}: {name} gradient differs by {d}");
            }
            // Only what is asked for is computed, and the same.
            let ConvGradients {
                x: gx,
                weight: gw,
                bias: gb,
            } = backward(
                s,
                &x,
                &weight,
                &r,
                Wanted {
                    x: false,
                    weight: true,
                    bias: false,
                },
            );
            assert!(gx.is_none() && gb.is_none(), "{s:?}: unwanted gradients");
            let d = max_difference(&gw.unwrap_or_default(), &dw);
            assert!(d < 1e-4, "{s:?}: weight gradient alone differs by {d}");
        }
    }

    /// The same inputs give the same bits, whichever thread ran which image (the weight gradient is summed in
    /// image order).
    #[test]
    fn backward_repeats_bit_for_bit() {
        let s = ConvShape::new([8, 6, 9, 11], [5, 6, 3, 3], 1, 1).unwrap_or_else(|| unreachable!("fits"));
        let x = values(s.batch * s.image_len(), 1);
        let weight = values(s.c_out * s.rows(), 2);
        let r = values(s.batch * s.output_len(), 3);
        let all = Wanted {
            x: true,
            weight: true,
            bias: true,
        };
        let first = backward(&s, &x, &weight, &r, all);
        for _ in 0..5 {
            assert_eq!(backward(&s, &x, &weight, &r, all), first);
        }
    }

    /// A convolution run while this thread's scratch buffer is taken (as when rayon hands a waiting thread
    /// another convolution) uses a buffer of its own and gives the same values.
    #[test]
    fn a_reentered_scratch_buffer_gives_way_to_a_fresh_one() {
        let s = ConvShape::new([1, 3, 6, 7], [2, 3, 3, 3], 1, 1).unwrap_or_else(|| unreachable!("fits"));
        let x = values(s.batch * s.image_len(), 8);
        let weight = values(s.c_out * s.rows(), 9);
        let alone = forward(&s, &x, &weight, None);
        let nested = with_scratch(16, |_| forward(&s, &x, &weight, None));
        assert_eq!(nested, alone);
    }

    /// The valid output range of an axis: the first and one past the last output whose tap reads inside.
    #[test]
    fn valid_ranges_are_the_outputs_whose_taps_read_inside_the_input() {
        for (k, stride, padding, len) in [
            (3, 1, 1, 5),
            (3, 2, 1, 6),
            (5, 3, 2, 7),
            (3, 1, 2, 1),
            (1, 2, 0, 5),
        ] {
            let Some(s) = ConvShape::new([1, 1, len, len], [1, 1, k, k], stride, padding) else {
                continue;
            };
            for tap in 0..k {
                let (lo, hi) = s.valid_range(tap, len, s.h_out);
                for o in 0..s.h_out {
                    let i = (o * stride + tap) as isize - padding as isize;
                    let inside = i >= 0 && i < len as isize;
                    assert_eq!(inside, (lo..hi).contains(&o), "{s:?} tap {tap} output {o}");
                }
            }
        }
    }
}
