//! Linear layers (`x · W + b`, optionally then ReLU) as one Flex (CPU) operation that writes the
//! product straight into the buffer it returns.
//!
//! Burn's default `linear` on Flex is a matrix product, whose output buffer burn-flex 0.22.1
//! allocates as bytes and then copies once more to realign it, followed by a bias pass (and a
//! ReLU pass). Here the same `gemm` call writes into an `f32` buffer that becomes the result, and
//! the bias and ReLU are applied to it in place while it is in the cache: the same arithmetic,
//! so the same bits, with one buffer and one pass less. Under autodiff its backward pass makes the
//! products Burn's would (`dx = dy · Wᵀ`, `dW = xᵀ · dy` on strided views, the same `gemm` calls)
//! straight into their results, and sums the bias gradient with Burn's own reduction.
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::Dispatch;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::{DType, Shape};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::extension::flex_f32;

/// `layer(x)`, then ReLU when `relu`. On the Flex backend (f32, with a bias) one
/// [`LinearBackend::fused_linear`]; elsewhere Burn's `Linear` and `relu`. Same bits either way.
///
/// # Shapes
/// `x` `[batch, n, d_in]` → `[batch, n, d_out]`
pub fn linear(layer: &Linear, x: Tensor<3>, relu: bool) -> Tensor<3> {
    match &layer.bias {
        Some(bias) if crate::is_flex(&x.device()) && x.dtype() == DType::F32 => {
            Tensor::from_dispatch(<Dispatch as LinearBackend>::fused_linear(
                x.into_dispatch(),
                layer.weight.val().into_dispatch(),
                bias.val().into_dispatch(),
                relu,
            ))
        }
        _ => {
            let y = layer.forward(x);
            if relu {
                burn::tensor::activation::relu(y)
            } else {
                y
            }
        }
    }
}

/// Backends that run a linear layer and its ReLU as one operation.
#[backend_extension(Flex, Autodiff)]
pub trait LinearBackend: Backend {
    /// `x · weight + bias`, then ReLU (NaN kept) when `relu`.
    ///
    /// # Shapes
    /// `x` `[..., d_in]`, `weight` `[d_in, d_out]`, `bias` `[d_out]` → `[..., d_out]`
    fn fused_linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self>;
}

/// burn-flex's rule for a parallel product (`m · n · k` at least 192³), kept so that the products
/// are split as Burn's are.
const PARALLEL_PRODUCT: usize = 192 * 192 * 192;

/// Output values per job of the bias (and ReLU) pass; outputs up to this size take one pass on
/// the calling thread (waking another thread costs more than such a pass).
const VALUES_PER_JOB: usize = 1 << 20;

/// Burn's ReLU on Flex: NaN propagates, everything not above zero becomes 0.
#[inline(always)]
fn relu(x: f32) -> f32 {
    if x.is_nan() || x > 0.0 {
        x
    } else {
        0.0
    }
}

/// `out = lhs · rhs` (`m × k` by `k × n`, `out` row-major, `m × n`, overwritten), the operands
/// read through their column and row strides, on as many threads as burn-flex would use.
///
/// # Safety
/// `lhs` and `rhs` hold every element their strides reach.
#[allow(clippy::too_many_arguments)]
unsafe fn product(
    out: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    lhs: &[f32],
    lhs_cs: isize,
    lhs_rs: isize,
    rhs: &[f32],
    rhs_cs: isize,
    rhs_rs: isize,
) {
    debug_assert_eq!(out.len(), m * n);
    if m == 0 || n == 0 {
        return;
    }
    let parallelism =
        if m.saturating_mul(n).saturating_mul(k) >= PARALLEL_PRODUCT { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    // SAFETY: `out` is `m × n` (row stride n); the operands are the caller's; with alpha = 0 the
    // destination is only written.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            rhs_cs,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// The contiguous inputs of one call and their sizes.
#[derive(Debug, Clone)]
struct LinearInputs {
    x: FlexTensor,
    weight: FlexTensor,
    bias: FlexTensor,
    /// The shape of `x`.
    dims: Vec<usize>,
    rows: usize,
    d_in: usize,
    d_out: usize,
}

impl LinearInputs {
    fn new(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> Self {
        assert!(x.dtype() == DType::F32 && weight.dtype() == DType::F32 && bias.dtype() == DType::F32, "fused linear runs in f32");
        let (x, weight, bias) = (x.to_contiguous(), weight.to_contiguous(), bias.to_contiguous());
        let dims = x.layout().shape().to_vec();
        let d_in = *dims.last().expect("fused linear: x has at least one axis");
        let w_dims = weight.layout().shape();
        assert!(w_dims.num_dims() == 2 && w_dims[0] == d_in, "fused linear: weight must be [{d_in}, d_out], got {w_dims:?}");
        let d_out = w_dims[1];
        assert_eq!(bias.layout().shape().num_elements(), d_out, "fused linear: bias must be [{d_out}]");
        let rows = dims[..dims.len() - 1].iter().product::<usize>();
        LinearInputs { x, weight, bias, dims, rows, d_in, d_out }
    }

    /// `x · W + b`, then ReLU when `with_relu`, shaped as `x` with `d_out` columns.
    fn forward(&self, with_relu: bool) -> FlexTensor {
        let (rows, d_in, d_out) = (self.rows, self.d_in, self.d_out);
        let (xs, ws, bs): (&[f32], &[f32], &[f32]) = (self.x.storage(), self.weight.storage(), self.bias.storage());
        let mut out = vec![0.0f32; rows * d_out];
        // SAFETY: `xs` is `rows × d_in` and `ws` `d_in × d_out`, both row-major.
        unsafe { product(&mut out, rows, d_out, d_in, xs, 1, d_in as isize, ws, 1, d_out as isize) };
        if d_out > 0 {
            let bias_rows = |block: &mut [f32]| {
                for row in block.chunks_exact_mut(d_out) {
                    for (o, &b) in row.iter_mut().zip(bs) {
                        *o += b;
                        if with_relu {
                            *o = relu(*o);
                        }
                    }
                }
            };
            if rows * d_out > VALUES_PER_JOB {
                out.par_chunks_mut(VALUES_PER_JOB.div_ceil(d_out) * d_out).for_each(bias_rows);
            } else {
                bias_rows(&mut out);
            }
        }
        let mut out_dims = self.dims.clone();
        *out_dims.last_mut().expect("checked in new") = d_out;
        flex_f32(out, out_dims)
    }
}

impl LinearBackend for Flex {
    fn fused_linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, with_relu: bool) -> FlexTensor {
        LinearInputs::new(x, weight, bias).forward(with_relu)
    }
}

/// What the backward pass keeps: the inputs and, after a ReLU, the output (its mask).
#[derive(Debug, Clone)]
struct SavedLinear {
    inputs: LinearInputs,
    relu_out: Option<FlexTensor>,
}

#[derive(Debug)]
struct LinearBackward;

impl Backward<Flex, 3> for LinearBackward {
    type State = SavedLinear;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let SavedLinear { inputs: x, relu_out } = ops.state;
        let (rows, d_in, d_out) = (x.rows, x.d_in, x.d_out);
        let dy = grads.consume::<Flex>(&ops.node).to_contiguous();
        // Burn's ReLU backward: the gradient where the output is above zero (or NaN), else 0.
        let dy: Vec<f32> = match &relu_out {
            Some(out) => {
                out.storage::<f32>().iter().zip(dy.storage::<f32>()).map(|(&o, &g)| if o.is_nan() || o > 0.0 { g } else { 0.0 }).collect()
            }
            None => dy.storage::<f32>().to_vec(),
        };
        if let Some(node) = node_x {
            // dx = dy · Wᵀ, Wᵀ read through swapped strides (as Burn's transposed view).
            let mut dx = vec![0.0f32; rows * d_in];
            // SAFETY: `dy` is `rows × d_out` row-major; `W` is `d_in × d_out` row-major, so Wᵀ has
            // column stride d_out and row stride 1.
            unsafe { product(&mut dx, rows, d_in, d_out, &dy, 1, d_out as isize, x.weight.storage(), d_out as isize, 1) };
            grads.register::<Flex>(node.id, flex_f32(dx, x.dims.clone()));
        }
        if let Some(node) = node_w {
            // dW = xᵀ · dy over every row.
            let mut dw = vec![0.0f32; d_in * d_out];
            // SAFETY: `x` is `rows × d_in` row-major, so xᵀ has column stride d_in and row stride 1.
            unsafe { product(&mut dw, d_in, d_out, rows, x.x.storage(), d_in as isize, 1, &dy, 1, d_out as isize) };
            grads.register::<Flex>(node.id, flex_f32(dw, vec![d_in, d_out]));
        }
        if let Some(node) = node_b {
            let sums = <Flex as FloatTensorOps<Flex>>::float_sum_dim(flex_f32(dy, vec![rows, d_out]), 0);
            grads.register::<Flex>(node.id, <Flex as FloatTensorOps<Flex>>::float_reshape(sums, Shape::new([d_out])));
        }
    }
}

impl<C: CheckpointStrategy> LinearBackend for Autodiff<Flex, C> {
    fn fused_linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self> {
        let prep = LinearBackward.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful();
        let inputs = LinearInputs::new(x.into_primitive(), weight.into_primitive(), bias.into_primitive());
        let out = inputs.forward(relu);
        match prep {
            OpsKind::Tracked(prep) => {
                let relu_out = relu.then(|| out.clone());
                prep.finish(SavedLinear { inputs, relu_out }, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::Distribution;

    fn bits(t: Tensor<3>) -> Vec<u32> {
        t.into_data().try_to_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn the_fused_linear_gives_burns_bits() {
        let device = Device::flex();
        device.seed(11);
        // Small and large products (the large ones split between threads), a batch of several,
        // a single row, a padded-looking width, NaN and negative values into the ReLU.
        for (batch, n, d_in, d_out) in
            [(1, 1000, 64, 64), (2, 700, 64, 512), (1, 600, 512, 64), (3, 5, 3, 8), (1, 1, 64, 6), (8, 1000, 64, 64)]
        {
            let layer = LinearConfig::new(d_in, d_out).init(&device);
            let mut x = Tensor::<3>::random([batch, n, d_in], Distribution::Normal(0.0, 1.0), &device);
            if n > 1 {
                x = x.slice_assign(s![0..1, 0..1, 0..1], Tensor::full([1, 1, 1], f32::NAN, &device));
            }
            for relu in [false, true] {
                let fused = linear(&layer, x.clone(), relu);
                assert_eq!(fused.dims(), [batch, n, d_out]);
                let mut reference = layer.forward(x.clone());
                if relu {
                    reference = burn::tensor::activation::relu(reference);
                }
                let (f, r) = (bits(fused), bits(reference));
                assert!(f.iter().any(|&b| f32::from_bits(b) != 0.0), "an all-zero output proves nothing");
                assert!(f == r, "fused linear {batch}×{n}×{d_in}→{d_out} (relu {relu}) differs from Burn's");
            }
        }
    }

    #[test]
    fn the_fused_linear_gives_burns_gradients() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let bits2 = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
        let bits1 = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
        // Small, and a training batch's sizes (the products split between threads).
        for (batch, n, d_in, d_out) in [(2, 9, 16, 24), (8, 1000, 64, 512), (8, 1000, 512, 64), (1, 1, 3, 8)] {
            let layer = LinearConfig::new(d_in, d_out).init(&device);
            for relu in [false, true] {
                let x = Tensor::<3>::random([batch, n, d_in], Distribution::Normal(0.0, 1.0), &device).require_grad();
                let g = Tensor::<3>::random([batch, n, d_out], Distribution::Normal(0.0, 1.0), &device);
                let grads = (linear(&layer, x.clone(), relu) * g.clone()).sum().backward();
                let mut reference = layer.forward(x.clone());
                if relu {
                    reference = burn::tensor::activation::relu(reference);
                }
                let reference = (reference * g).sum().backward();
                let case = format!("{batch}×{n}×{d_in}→{d_out}, relu {relu}");
                let (dx, dx_ref) = (x.grad(&grads).expect("x has a gradient"), x.grad(&reference).expect("x has a gradient"));
                assert!(bits(dx.clone()) == bits(dx_ref), "dx differs ({case})");
                assert!(bits(dx).iter().any(|&b| f32::from_bits(b) != 0.0), "an all-zero gradient proves nothing");
                // dW and db are sums over all rows in one product and one reduction; Burn's
                // autodiff sums a batch of several large matrices in another order. The same to
                // float rounding, and bit for bit on one small batch.
                let w = layer.weight.val();
                let b = layer.bias.as_ref().unwrap().val();
                let close = |ours: Vec<u32>, theirs: Vec<u32>, what: &str| {
                    let (ours, theirs): (Vec<f32>, Vec<f32>) =
                        (ours.into_iter().map(f32::from_bits).collect(), theirs.into_iter().map(f32::from_bits).collect());
                    let scale = theirs.iter().fold(0.0f32, |a, x| a.max(x.abs()));
                    let off = ours.iter().zip(&theirs).fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
                    assert!(off <= 1e-5 * scale, "{what} off by {off} of {scale} ({case})");
                    if batch * n <= 64 {
                        assert!(ours.iter().zip(&theirs).all(|(x, y)| x.to_bits() == y.to_bits()), "{what} differs ({case})");
                    }
                };
                close(bits2(w.grad(&grads).unwrap()), bits2(w.grad(&reference).unwrap()), "dW");
                close(bits1(b.grad(&grads).unwrap()), bits1(b.grad(&reference).unwrap()), "db");
            }
        }
    }
}
