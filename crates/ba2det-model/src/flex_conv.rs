//! [`crate::gemm_conv`] and [`crate::fused_norm`] as a burn backend extension on the flex backend, each with
//! its own autodiff backward: burn's default backward of a convolution on flex computes the input gradient as
//! a transposed convolution and the weight gradient as a convolution whose kernel is the whole output
//! gradient; here both are the GEMMs of [`crate::gemm_conv::backward`]. Its batch norm is a composite of
//! tensor operations; here two passes each way.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{
    Autodiff, Backend, DType, DispatchDevice, Flex, TensorData, TensorMetadata, backend_extension,
};
use burn::prelude::*;
use burn::tensor::ops::ConvOptions;

use crate::fused_norm::{self, NormShape};
use crate::gemm_conv::{self, ConvShape, Wanted};

/// The GEMM convolution and the fused batch norm as backend operations (flex only; [`crate::conv::conv2d_by`]
/// and `ConvBn` check the device and the dtype).
#[backend_extension(Flex, Autodiff)]
pub trait FlexKernels: Backend {
    /// A convolution with a square kernel, the same `stride` and zero `padding` on both axes, dilation 1
    /// and one group, without bias.
    fn gemm_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;

    /// Training-mode batch norm over the batch's statistics, then a ReLU where `relu`
    /// ([`crate::fused_norm`]): the output and the batch's per-channel mean and biased variance (the last
    /// two outside the autodiff graph).
    fn fused_batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// [`Self::gemm_conv2d`] plus a bias per output channel (the extension macro takes no optional tensor).
    fn gemm_conv2d_biased(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;
}

/// Whether `device` (or the device under its autodiff) is flex's.
pub fn is_flex(device: &Device) -> bool {
    matches!(device.as_dispatch().clone().inner(), DispatchDevice::Flex(_))
}

/// Training-mode batch norm (then a ReLU where `relu`) by [`crate::fused_norm`] through the backend
/// extension: the output and the batch's mean and variance (detached).
pub fn fused_batch_norm_train(
    x: Tensor<4>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    epsilon: f64,
    relu: bool,
) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    let (output, mean, variance) = <burn::backend::Dispatch as FlexKernels>::fused_batch_norm_train(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon,
        relu,
    );
    (
        Tensor::from_dispatch(output),
        Tensor::from_dispatch(mean),
        Tensor::from_dispatch(variance),
    )
}

/// The convolution by the GEMM kernels through the backend extension.
pub fn gemm_conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: usize,
    padding: usize,
) -> Tensor<4> {
    type D = burn::backend::Dispatch;
    let (x, weight) = (x.into_dispatch(), weight.into_dispatch());
    Tensor::from_dispatch(match bias {
        Some(bias) => {
            <D as FlexKernels>::gemm_conv2d_biased(x, weight, bias.into_dispatch(), stride, padding)
        }
        None => <D as FlexKernels>::gemm_conv2d(x, weight, stride, padding),
    })
}

/// The shape of the convolution of `x` by `weight`, when both are f32 and the kernels take it.
fn shape_of(x: &FlexTensor, weight: &FlexTensor, stride: usize, padding: usize) -> Option<ConvShape> {
    let dims = |t: &FlexTensor| <[usize; 4]>::try_from(t.shape().as_slice()).ok();
    if x.dtype() != DType::F32 || weight.dtype() != DType::F32 {
        return None;
    }
    ConvShape::new(dims(x)?, dims(weight)?, stride, padding)
}

/// `values` as a flex tensor of `shape`.
fn flex_tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// The f32 values of a contiguous flex tensor.
fn values(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>()
        .unwrap_or_else(|| unreachable!("a contiguous f32 tensor (the callers check the dtype)"))
}

impl FlexKernels for Flex {
    fn gemm_conv2d(x: FlexTensor, weight: FlexTensor, stride: usize, padding: usize) -> FlexTensor {
        flex_forward(x, weight, None, stride, padding)
    }

    fn gemm_conv2d_biased(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        flex_forward(x, weight, Some(bias), stride, padding)
    }

    fn fused_batch_norm_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
        relu: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, gamma, beta) = (x.to_contiguous(), gamma.to_contiguous(), beta.to_contiguous());
        let s = norm_shape(&x);
        let out = fused_norm::forward(&s, values(&x), values(&gamma), values(&beta), epsilon, relu);
        (
            flex_tensor(out.output, x.shape().to_vec()),
            flex_tensor(out.mean, vec![s.channels]),
            flex_tensor(out.variance, vec![s.channels]),
        )
    }
}

/// The batch-norm shape of `x: [batch, channels, …]`.
fn norm_shape(x: &FlexTensor) -> NormShape {
    let dims = x.shape().to_vec();
    NormShape {
        batch: dims[0],
        channels: dims[1],
        plane: dims[2..].iter().product(),
    }
}

/// The forward on flex tensors.
fn flex_forward(
    x: FlexTensor,
    weight: FlexTensor,
    bias: Option<FlexTensor>,
    stride: usize,
    padding: usize,
) -> FlexTensor {
    let Some(s) = shape_of(&x, &weight, stride, padding) else {
        // Another dtype: flex's own convolution.
        let options = ConvOptions::new([stride, stride], [padding, padding], [1, 1], 1);
        return Flex::conv2d(x, weight, bias, options);
    };
    forward_by_kernels(&s, &x, &weight, bias.as_ref())
}

/// The forward by [`gemm_conv::forward`], of shape `s` (checked by [`shape_of`]).
fn forward_by_kernels(
    s: &ConvShape,
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: Option<&FlexTensor>,
) -> FlexTensor {
    let (x, weight) = (x.to_contiguous(), weight.to_contiguous());
    let bias = bias.map(FlexTensor::to_contiguous);
    let y = gemm_conv::forward(s, values(&x), values(&weight), bias.as_ref().map(values));
    flex_tensor(y, vec![s.batch, s.c_out, s.h_out, s.w_out])
}

/// The backward of [`FlexKernels::gemm_conv2d`]; parents: input, weight and (with `N = 3`) bias.
#[derive(Debug)]
struct GemmConvBackward<const N: usize>;

impl<const N: usize> Backward<Flex, N> for GemmConvBackward<N> {
    /// The input and the weight of the forward, and its shape.
    type State = (FlexTensor, FlexTensor, ConvShape);

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let (x, weight, s) = ops.state;
        let grad = grads.consume::<Flex>(&ops.node).to_contiguous();
        let node = |i: usize| ops.parents.get(i).cloned().flatten();
        let (node_x, node_w, node_b) = (node(0), node(1), node(2));
        let wanted = Wanted {
            x: node_x.is_some(),
            weight: node_w.is_some(),
            bias: node_b.is_some(),
        };
        let gemm_conv::ConvGradients {
            x: dx,
            weight: dw,
            bias: db,
        } = gemm_conv::backward(&s, values(&x), values(&weight), values(&grad), wanted);
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, flex_tensor(dx, vec![s.batch, s.c_in, s.h, s.w]));
        }
        if let (Some(node), Some(dw)) = (node_w, dw) {
            grads.register::<Flex>(node.id, flex_tensor(dw, vec![s.c_out, s.c_in, s.k, s.k]));
        }
        if let (Some(node), Some(db)) = (node_b, db) {
            grads.register::<Flex>(node.id, flex_tensor(db, vec![s.c_out]));
        }
    }
}

impl<C: CheckpointStrategy> FlexKernels for Autodiff<Flex, C> {
    fn gemm_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        autodiff_forward::<C>(x, weight, None, stride, padding)
    }

    fn gemm_conv2d_biased(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        autodiff_forward::<C>(x, weight, Some(bias), stride, padding)
    }

    fn fused_batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let (x_p, g_p) = (x.primitive().to_contiguous(), gamma.primitive().to_contiguous());
        let (output, mean, variance) =
            Flex::fused_batch_norm_train(x_p.clone(), g_p.clone(), beta.primitive().clone(), epsilon, relu);
        let state = NormState {
            x: x_p,
            gamma: g_p,
            mean: mean.clone(),
            variance: variance.clone(),
            epsilon,
            output: relu.then(|| output.clone()),
        };
        let output = match FusedNormBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(state, output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        };
        (
            output,
            FloatTensor::<Self>::new(mean),
            FloatTensor::<Self>::new(variance),
        )
    }
}

/// What the batch norm's backward needs of its forward.
#[derive(Debug, Clone)]
struct NormState {
    x: FlexTensor,
    gamma: FlexTensor,
    mean: FlexTensor,
    variance: FlexTensor,
    epsilon: f64,
    /// The output, for the ReLU's mask (with the ReLU only).
    output: Option<FlexTensor>,
}

/// The backward of [`FlexKernels::fused_batch_norm_train`]; parents: input, γ, β.
#[derive(Debug)]
struct FusedNormBackward;

impl Backward<Flex, 3> for FusedNormBackward {
    type State = NormState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let st = ops.state;
        let grad = grads.consume::<Flex>(&ops.node).to_contiguous();
        let [node_x, node_g, node_b] = ops.parents;
        let s = norm_shape(&st.x);
        let (dx, dg, db) = fused_norm::backward(
            &s,
            values(&st.x),
            values(&st.gamma),
            values(&st.mean),
            values(&st.variance),
            st.epsilon,
            st.output.as_ref().map(values),
            values(&grad),
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, flex_tensor(dx, st.x.shape().to_vec()));
        }
        if let Some(node) = node_g {
            grads.register::<Flex>(node.id, flex_tensor(dg, vec![s.channels]));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex_tensor(db, vec![s.channels]));
        }
    }
}

/// The forward on autodiff tensors over flex, registering [`GemmConvBackward`].
fn autodiff_forward<C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<Flex, C>>,
    weight: FloatTensor<Autodiff<Flex, C>>,
    bias: Option<FloatTensor<Autodiff<Flex, C>>>,
    stride: usize,
    padding: usize,
) -> FloatTensor<Autodiff<Flex, C>> {
    let (x_p, w_p) = (x.primitive().to_contiguous(), weight.primitive().to_contiguous());
    let Some(s) = shape_of(&x_p, &w_p, stride, padding) else {
        let options = ConvOptions::new([stride, stride], [padding, padding], [1, 1], 1);
        return <Autodiff<Flex, C> as ModuleOps<Autodiff<Flex, C>>>::conv2d(x, weight, bias, options);
    };
    let output = forward_by_kernels(&s, &x_p, &w_p, bias.as_ref().map(|b| b.primitive()));
    let state = (x_p, w_p, s);
    match bias {
        Some(bias) => match GemmConvBackward::<3>
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(state, output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        },
        None => match GemmConvBackward::<2>
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(state, output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        },
    }
}
