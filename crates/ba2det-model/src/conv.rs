//! A 2D convolution written as im2col + matrix multiply in burn's tensor operations, so that the autodiff
//! backward of its weight is one matrix multiply too.
//!
//! burn's CPU backend (flex) computes a convolution's weight gradient as another convolution whose kernel is
//! the whole output gradient and whose output is the 3×3 kernel: per input channel a GEMM of
//! `channels_out × (batch · H · W) × 9`, which re-reads the output gradient once per input channel. Here the
//! input is unpacked into its `kernel²` shifted taps (zero padding, strided slices) and the convolution is
//! `weight [c_out, c_in·k²] × columns [c_in·k², H_out·W_out]` per image; its weight gradient is
//! `grad [c_out, H_out·W_out] × columnsᵀ` and its input gradient `weightᵀ × grad` folded back through the
//! slices, all well-shaped GEMMs. [`ConvAlgorithm`] picks it or burn's own convolution.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::prelude::*;
use burn::tensor::module::conv2d;
use burn::tensor::ops::{ConvOptions, PadMode};
use serde::{Deserialize, Serialize};

/// How the detector's convolutions are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConvAlgorithm {
    /// burn's `conv2d` (the backend's kernel, and its default backward).
    Burn,
    /// [`conv2d_im2col`]: the taps unpacked with tensor operations and one batched matrix multiply.
    Im2col,
    /// [`crate::gemm_conv`]: im2col + faer's GEMM on the flex backend's memory, with its own backward (a
    /// backend extension, `crate::flex_conv`); on another backend, or built without the `flex` feature,
    /// burn's `conv2d`. The default: ×1.5–4.2 burn's speed per layer forward + backward on 2 cores
    /// (`examples/conv_paths.rs`).
    #[default]
    Gemm,
}

/// A square-kernel convolution with symmetric zero padding, dilation 1 and one group, computed as im2col +
/// matrix multiply; the same values as burn's `conv2d` with those options (to rounding).
///
/// # Shapes
/// - `x`: `[batch, c_in, H, W]`
/// - `weight`: `[c_out, c_in, k, k]`
/// - `bias`: `[c_out]`
/// - output: `[batch, c_out, (H + 2·padding − k) / stride + 1, (W + 2·padding − k) / stride + 1]`
///
/// # Panics
/// If the weight's input channels differ from `x`'s, the kernel is not square, or the padded input is
/// smaller than the kernel.
pub fn conv2d_im2col(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: usize,
    padding: usize,
) -> Tensor<4> {
    let [batch, c_in, h, w] = x.dims();
    let [c_out, w_in, kh, kw] = weight.dims();
    assert!(
        w_in == c_in && kh == kw && h + 2 * padding >= kh && w + 2 * padding >= kw && stride > 0,
        "conv2d_im2col: input [{batch}, {c_in}, {h}, {w}], weight [{c_out}, {w_in}, {kh}, {kw}], stride {stride}, \
         padding {padding}"
    );
    let h_out = (h + 2 * padding - kh) / stride + 1;
    let w_out = (w + 2 * padding - kw) / stride + 1;
    let columns = if kh == 1 && stride == 1 && padding == 0 {
        x.reshape([batch, c_in, h_out * w_out]) // [batch, c_in, H·W]
    } else {
        let padded = if padding > 0 {
            x.pad([(padding, padding), (padding, padding)], PadMode::Constant(0.0))
        } else {
            x
        }; // [batch, c_in, H + 2p, W + 2p]
        let (h_span, w_span) = (stride * (h_out - 1) + 1, stride * (w_out - 1) + 1);
        let step = stride as isize;
        let taps: Vec<Tensor<4>> = (0..kh)
            .flat_map(|i| (0..kw).map(move |j| (i, j)))
            .map(|(i, j)| {
                padded
                    .clone()
                    .slice(s![.., .., i..i + h_span;step, j..j + w_span;step])
            })
            .collect(); // k² × [batch, c_in, H_out, W_out]
        Tensor::stack::<5>(taps, 2).reshape([batch, c_in * kh * kw, h_out * w_out]) // [batch, c_in·k², H_out·W_out]
    };
    let weight = weight.reshape([1, c_out, c_in * kh * kw]); // [1, c_out, c_in·k²]
    let y = weight.matmul(columns); // [batch, c_out, H_out·W_out]
    let y = match bias {
        Some(b) => y + b.reshape([1, c_out, 1]),
        None => y,
    };
    y.reshape([batch, c_out, h_out, w_out])
}

/// A convolution with the options of the detector's layers (square kernel, symmetric zero padding, dilation 1,
/// one group) by `algorithm`.
///
/// # Shapes
/// As [`conv2d_im2col`].
pub fn conv2d_by(
    algorithm: ConvAlgorithm,
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: usize,
    padding: usize,
) -> Tensor<4> {
    match algorithm {
        ConvAlgorithm::Burn => conv2d(
            x,
            weight,
            bias,
            ConvOptions::new([stride, stride], [padding, padding], [1, 1], 1),
        ),
        ConvAlgorithm::Im2col => conv2d_im2col(x, weight, bias, stride, padding),
        ConvAlgorithm::Gemm => {
            #[cfg(feature = "flex")]
            if crate::flex_conv::is_flex(&x.device()) {
                return crate::flex_conv::gemm_conv2d(x, weight, bias, stride, padding);
            }
            conv2d(
                x,
                weight,
                bias,
                ConvOptions::new([stride, stride], [padding, padding], [1, 1], 1),
            )
        }
    }
}

/// Runs `conv` by `algorithm`. The detector's convolutions have a square kernel `k`, padding `k / 2` on every
/// side (none for `k = 1`), the same stride on both axes, dilation 1 and one group.
///
/// # Shapes
/// - `x`: `[batch, c_in, H, W]`
/// - output: `[batch, c_out, H_out, W_out]` as `conv.forward(x)`
///
/// With [`ConvAlgorithm::Gemm`], a convolution with other options runs as burn's.
///
/// # Panics
/// With [`ConvAlgorithm::Im2col`], if `conv` has other options than those above.
pub fn forward_conv(conv: &Conv2d, x: Tensor<4>, algorithm: ConvAlgorithm) -> Tensor<4> {
    match algorithm {
        ConvAlgorithm::Burn => conv.forward(x),
        ConvAlgorithm::Im2col | ConvAlgorithm::Gemm => {
            let [k, kw] = conv.kernel_size;
            let p = k / 2;
            // Only explicit padding by k / 2 on every side, or none for k = 1: `Same` pads by k / 2 too at
            // stride 1 and odd k, but asymmetrically otherwise.
            let padding = match conv.padding {
                PaddingConfig2d::Explicit(top, left, bottom, right) => Some((top, left, bottom, right)),
                PaddingConfig2d::Valid => Some((0, 0, 0, 0)),
                PaddingConfig2d::Same => None,
            };
            let supported = k == kw
                && conv.stride[0] == conv.stride[1]
                && conv.dilation == [1, 1]
                && conv.groups == 1
                && padding == Some((p, p, p, p));
            if !supported && algorithm == ConvAlgorithm::Gemm {
                return conv.forward(x);
            }
            assert!(
                supported,
                "forward_conv: {algorithm:?} takes square kernels padded by k / 2, one stride, dilation 1 and \
                 one group; got kernel {:?}, stride {:?}, dilation {:?}, groups {}, padding {padding:?}",
                conv.kernel_size, conv.stride, conv.dilation, conv.groups
            );
            conv2d_by(
                algorithm,
                x,
                conv.weight.val(),
                conv.bias.as_ref().map(|b| b.val()),
                conv.stride[0],
                p,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tensor of deterministic pseudo-random values in [−1, 1) from `seed` (a linear congruential stream):
    /// the tests do not read or reseed the device's random stream, which tests running beside them share.
    fn pseudo_random<const D: usize>(shape: [usize; D], seed: u64, device: &Device) -> Tensor<D> {
        let mut state = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let values: Vec<f32> = (0..shape.iter().product::<usize>())
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                ((state >> 40) as f32 / (1u64 << 23) as f32) - 1.0
            })
            .collect();
        Tensor::<1>::from_floats(values.as_slice(), device).reshape(shape)
    }

    /// Largest absolute difference of two tensors, relative to the first one's largest magnitude.
    fn relative_difference<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f64 {
        let scale = (a.clone().abs().max().into_scalar::<f32>() as f64).max(1e-6);
        (a - b).abs().max().into_scalar::<f32>() as f64 / scale
    }

    /// The output of a convolution by `algorithm` and, under the loss `Σ output · r`, the gradients of the
    /// input, the weight and the bias, each from its own autodiff graph.
    fn output_and_gradients(
        algorithm: ConvAlgorithm,
        [x, weight, r]: [&Tensor<4>; 3],
        bias: Option<&Tensor<1>>,
        stride: usize,
        padding: usize,
    ) -> (Tensor<4>, Tensor<4>, Tensor<4>, Option<Tensor<1>>) {
        let device = x.device().autodiff();
        let x = Tensor::from_data(x.to_data(), &device).require_grad();
        let weight = Tensor::from_data(weight.to_data(), &device).require_grad();
        let bias = bias.map(|b| Tensor::from_data(b.to_data(), &device).require_grad());
        let y = conv2d_by(
            algorithm,
            x.clone(),
            weight.clone(),
            bias.clone(),
            stride,
            padding,
        );
        let grads = (y.clone() * Tensor::from_data(r.to_data(), &device))
            .sum()
            .backward();
        let grad = |t: &Tensor<4>| {
            t.grad(&grads)
                .unwrap_or_else(|| unreachable!("a leaf requiring its gradient"))
        };
        let (gx, gw) = (grad(&x), grad(&weight));
        let gb = bias.map(|b| {
            b.grad(&grads)
                .unwrap_or_else(|| unreachable!("a leaf requiring its gradient"))
        });
        (y.inner(), gx, gw, gb)
    }

    /// A deterministic sweep over the convolutions the detector has (kernel 1 and 3, stride 1 and 2,
    /// padding 0 and `k / 2`, with and without bias) and some it has not (padding 2, kernel 3 unpadded), on
    /// odd, even and square inputs: the im2col convolution gives burn's values, and the same gradients of the
    /// input, the weight and the bias under a random linear loss.
    #[test]
    fn im2col_matches_burns_convolution_and_its_gradients() {
        let device = Device::default();
        // With the `flex` feature the GEMM path runs its own kernels (not burn's convolution as elsewhere).
        #[cfg(feature = "flex")]
        assert!(crate::flex_conv::is_flex(&device), "the tests' device is flex's");
        let mut case = 0u64;
        for kernel in [1, 3] {
            for stride in [1, 2] {
                for padding in [0, 1, 2] {
                    for (h, w) in [(7, 10), (8, 5), (4, 4)] {
                        for with_bias in [false, true] {
                            case += 1;
                            let batch = 1 + (case % 3) as usize;
                            let (c_in, c_out) = (1 + (case % 5) as usize, 2 + (case % 4) as usize);
                            let x = pseudo_random([batch, c_in, h, w], 4 * case, &device);
                            let weight = pseudo_random([c_out, c_in, kernel, kernel], 4 * case + 1, &device);
                            let bias = with_bias.then(|| pseudo_random([c_out], 4 * case + 2, &device));
                            let (h_out, w_out) = (
                                (h + 2 * padding - kernel) / stride + 1,
                                (w + 2 * padding - kernel) / stride + 1,
                            );
                            let r = pseudo_random([batch, c_out, h_out, w_out], 4 * case + 3, &device);
                            let what = format!(
                                "kernel {kernel}, stride {stride}, padding {padding}, input [{batch}, {c_in}, {h}, {w}], \
                                 {c_out} out, bias {with_bias}"
                            );
                            let run = |algorithm| {
                                output_and_gradients(
                                    algorithm,
                                    [&x, &weight, &r],
                                    bias.as_ref(),
                                    stride,
                                    padding,
                                )
                            };
                            let (y0, gx0, gw0, gb0) = run(ConvAlgorithm::Burn);
                            for algorithm in [ConvAlgorithm::Im2col, ConvAlgorithm::Gemm] {
                                let what = format!("{algorithm:?}, {what}");
                                let (y1, gx1, gw1, gb1) = run(algorithm);
                                assert_eq!(y1.dims(), [batch, c_out, h_out, w_out], "{what}");
                                for (name, d) in [
                                    ("values", relative_difference(y0.clone(), y1)),
                                    ("input gradients", relative_difference(gx0.clone(), gx1)),
                                    ("weight gradients", relative_difference(gw0.clone(), gw1)),
                                ] {
                                    assert!(d < 1e-5, "{what}: {name} differ by {d}");
                                }
                                if let (Some(a), Some(b)) = (gb0.clone(), gb1) {
                                    let d = relative_difference(a, b);
                                    assert!(d < 1e-5, "{what}: bias gradients differ by {d}");
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
