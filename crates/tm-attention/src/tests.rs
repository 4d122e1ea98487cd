//! The fused path against Burn's composite attention, values and gradients.
use burn::prelude::*;
use burn::tensor::Distribution;

use super::*;

const HEADS: usize = 4;

fn composite(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, la: Option<Tensor<2>>) -> Tensor<3> {
    composite_surface_attention_rows(q, k, v, la, HEADS)
}

fn inputs(device: &Device, n_query: usize, n_key: usize) -> (Tensor<3>, Tensor<3>, Tensor<3>, Tensor<2>, Tensor<3>) {
    device.seed(7);
    let r = |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.5), device);
    let la = Tensor::<2>::random([2, n_key], Distribution::Uniform(-9.0, -5.0), device);
    (r([2, n_query, 64]), r([2, n_key, 64]), r([2, n_key, 64]), la, r([2, n_query, 64]))
}

/// How far an inference pass may be from f32 arithmetic: the bf16 value products
/// (`TRANSMATCH_KERNEL=avx512-bf16` or `amx`) round the probabilities and values (N(0, 1.5) here)
/// to bf16.
fn forward_tolerance() -> f32 {
    if matches!(kernel::kernel_path(16), kernel::KernelPath::Avx512Bf16 | kernel::KernelPath::Amx) {
        3e-2
    } else {
        2e-5
    }
}

fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}

#[test]
fn fused_forward_matches_composite() {
    let device = Device::flex();
    if attention_impl(&device, 16, DType::F32) != AttentionImpl::Fused {
        eprintln!("no fused path on this CPU; nothing to compare");
        return;
    }
    let (q, k, v, la, _) = inputs(&device, 70, 131);
    for la in [Some(la), None] {
        let fused = surface_attention(q.clone(), k.clone(), v.clone(), la.clone(), HEADS);
        let reference = composite(q.clone(), k.clone(), v.clone(), la);
        assert!(max_diff(fused, reference) < forward_tolerance());
    }
}

#[test]
fn fused_gradients_match_composite() {
    let device = Device::flex().autodiff();
    if attention_impl(&device, 16, DType::F32) != AttentionImpl::Fused {
        eprintln!("no fused path on this CPU; nothing to compare");
        return;
    }
    let (q, k, v, la, w) = inputs(&device, 37, 90);
    let grads_of = |fused: bool| {
        let (q, k, v) = (q.clone().require_grad(), k.clone().require_grad(), v.clone().require_grad());
        let out = if fused {
            surface_attention(q.clone(), k.clone(), v.clone(), Some(la.clone()), HEADS)
        } else {
            composite(q.clone(), k.clone(), v.clone(), Some(la.clone()))
        };
        let grads = (out * w.clone()).sum().backward();
        [q.grad(&grads).unwrap(), k.grad(&grads).unwrap(), v.grad(&grads).unwrap()]
    };
    let (fused, reference) = (grads_of(true), grads_of(false));
    for (name, (a, b)) in ["query", "key", "value"].iter().zip(fused.into_iter().zip(reference)) {
        let scale: f32 = b.clone().abs().max().into_scalar::<f32>();
        let diff: f32 = (a - b).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-4 * scale.max(1.0), "d{name}: {diff} (max {scale})");
    }
}

#[test]
fn other_head_widths_match_the_kernel() {
    // d_head 8 (width 64, 8 heads) and 64 (one head): the fused path where this CPU has it, the
    // composite one elsewhere; either way equal to the kernel's portable implementation. Heads
    // wider than 64 always take the composite path.
    let device = Device::flex();
    assert_eq!(attention_impl(&device, 65, DType::F32), AttentionImpl::Composite);
    let (q, k, v, la, _) = inputs(&device, 20, 30);
    let data = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap();
    let la_data = la.clone().into_data().try_to_vec::<f32>().unwrap();
    for heads in [8, 1] {
        let d_head = 64 / heads;
        let fused = kernel::kernel_path(d_head) != kernel::KernelPath::Portable;
        assert_eq!(attention_impl(&device, d_head, DType::F32) == AttentionImpl::Fused, fused);
        let out = surface_attention(q.clone(), k.clone(), v.clone(), Some(la.clone()), heads);
        let s = kernel::AttentionShape { batch: 2, heads, n_query: 20, n_key: 30, d_head };
        let mut want = vec![0.0; 2 * 20 * 64];
        let scale = 1.0 / (d_head as f32).sqrt();
        kernel::forward_on(
            kernel::KernelPath::Portable,
            s,
            &data(q.clone()),
            &data(k.clone()),
            &data(v.clone()),
            Some(&la_data),
            scale,
            &mut want,
            None,
        );
        let got = data(out);
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(err < forward_tolerance(), "{heads} heads: {err}");
    }
}
