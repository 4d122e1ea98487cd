//! Linear layers (`x · W + b`, optionally then ReLU) as one Flex (CPU) operation that writes the
//! product straight into the buffer it returns.
//!
//! Burn's default `linear` on Flex is a matrix product, whose output buffer burn-flex 0.22.1
//! allocates as bytes and then copies once more to realign it, followed by a bias pass (and a
//! ReLU pass). Here the same `gemm` call writes into an `f32` buffer that becomes the result, and
//! the bias and ReLU are applied to it in place while it is in the cache: the same arithmetic,
//! so the same bits, with one buffer and one pass less. Under autodiff the operation is Burn's
//! own (its backward pass included).
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::ops::{ActivationOps, ModuleOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::Dispatch;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::{Bytes, DType, Shape};
use burn_flex::{FlexTensor, Layout};
use rayon::prelude::*;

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

impl LinearBackend for Flex {
    fn fused_linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, with_relu: bool) -> FlexTensor {
        assert!(x.dtype() == DType::F32 && weight.dtype() == DType::F32 && bias.dtype() == DType::F32, "fused linear runs in f32");
        let (x, weight, bias) = (x.to_contiguous(), weight.to_contiguous(), bias.to_contiguous());
        let dims = x.layout().shape().to_vec();
        let d_in = *dims.last().expect("fused linear: x has at least one axis");
        let w_dims = weight.layout().shape();
        assert!(w_dims.num_dims() == 2 && w_dims[0] == d_in, "fused linear: weight must be [{d_in}, d_out], got {w_dims:?}");
        let d_out = w_dims[1];
        assert_eq!(bias.layout().shape().num_elements(), d_out, "fused linear: bias must be [{d_out}]");
        let rows = dims[..dims.len() - 1].iter().product::<usize>();
        let (xs, ws, bs): (&[f32], &[f32], &[f32]) = (x.storage(), weight.storage(), bias.storage());
        let mut out = vec![0.0f32; rows * d_out];
        if rows > 0 && d_out > 0 {
            let parallelism = if rows.saturating_mul(d_out).saturating_mul(d_in) >= PARALLEL_PRODUCT {
                gemm::Parallelism::Rayon(0)
            } else {
                gemm::Parallelism::None
            };
            // SAFETY: `out` is `rows × d_out` (row stride d_out), `xs` at least `rows × d_in`
            // (row stride d_in) and `ws` `d_in × d_out` (row stride d_out), all contiguous; with
            // alpha = 0 the destination is only written.
            unsafe {
                gemm::gemm(
                    rows,
                    d_out,
                    d_in,
                    out.as_mut_ptr(),
                    1,
                    d_out as isize,
                    false,
                    xs.as_ptr(),
                    1,
                    d_in as isize,
                    ws.as_ptr(),
                    1,
                    d_out as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    parallelism,
                );
            }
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
        let mut out_dims = dims;
        *out_dims.last_mut().expect("checked above") = d_out;
        FlexTensor::new(Bytes::from_elems(out), Layout::contiguous(Shape::from(out_dims)), DType::F32)
    }
}

impl<C: CheckpointStrategy> LinearBackend for Autodiff<Flex, C> {
    fn fused_linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self> {
        let y = <Self as ModuleOps<Self>>::linear(x, weight, Some(bias));
        if relu {
            <Self as ActivationOps<Self>>::relu(y)
        } else {
            y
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
    fn the_fused_linear_keeps_burns_gradients_under_autodiff() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let layer = LinearConfig::new(16, 24).init(&device);
        let x = Tensor::<3>::random([2, 9, 16], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let grads = linear(&layer, x.clone(), true).sum().backward();
        let reference = burn::tensor::activation::relu(layer.forward(x.clone())).sum().backward();
        assert_eq!(x.grad(&grads).expect("x has a gradient").into_data(), x.grad(&reference).expect("x has a gradient").into_data());
        let w = layer.weight.val();
        assert_eq!(
            w.grad(&grads).expect("weight has a gradient").into_data(),
            w.grad(&reference).expect("weight has a gradient").into_data()
        );
    }
}
