//! Surface attention for transmatch: `softmax(Q Kᵀ / sqrt(d_head) + log a_j) V` per head
//! (docs/method.md, "Surface attention"), on rows with the heads side by side.
//!
//! [`surface_attention`] is the one entry point the model uses. On the CPU (Burn's Flex backend,
//! with or without autodiff) and where the fused kernel is fast ([`kernel::kernel_path`]), it runs
//! [`kernel`] through the [`extension::SurfaceAttentionBackend`] backend extension: streaming
//! softmax, no `[n_query, n_key]` buffer, a recompute-based backward pass. Everywhere else (GPU
//! backends, other head widths, CPUs with neither AVX-512 nor AVX2, `TRANSMATCH_KERNEL=portable`)
//! it composes Burn's own `attention`.
//!
//! [`linear::linear`] does the same for the network's linear layers: on Flex one operation that
//! writes the product straight into its result, with the bias and ReLU applied in place.
#![warn(missing_docs)]

pub mod extension;
pub mod kernel;
pub mod linear;

use burn::backend::{Dispatch, DispatchDevice};
use burn::prelude::*;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::DType;

use extension::SurfaceAttentionBackend;

/// Which implementation [`surface_attention`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttentionImpl {
    /// The fused CPU kernel (backend extension).
    Fused,
    /// Burn's `attention` with the area bias folded into the keys.
    Composite,
}

/// Whether `device` (or the device under its autodiff) is the Flex CPU backend.
pub fn is_flex(device: &Device) -> bool {
    matches!(device.clone().inner().as_dispatch(), DispatchDevice::Flex(_))
}

/// The implementation [`surface_attention`] picks for tensors on `device` with heads of
/// `d_head` channels: fused on Flex where the kernel has its fast path, composite otherwise.
pub fn attention_impl(device: &Device, d_head: usize, dtype: DType) -> AttentionImpl {
    if is_flex(device) && dtype == DType::F32 && kernel::kernel_path(d_head) != kernel::KernelPath::Portable {
        AttentionImpl::Fused
    } else {
        AttentionImpl::Composite
    }
}

/// Multi-head surface attention on rows.
///
/// # Shapes
/// `query` `[batch, n_query, heads · d_head]`, `key`, `value` `[batch, n_key, heads · d_head]`,
/// `log_areas` `[batch, n_key]` (None: plain attention) → `[batch, n_query, heads · d_head]`.
/// The log areas get no gradient.
pub fn surface_attention(query: Tensor<3>, key: Tensor<3>, value: Tensor<3>, log_areas: Option<Tensor<2>>, heads: usize) -> Tensor<3> {
    let [batch, _, width] = query.dims();
    let n_key = key.dims()[1];
    let d_head = width / heads;
    let scale = 1.0 / (d_head as f64).sqrt();
    match attention_impl(&query.device(), d_head, query.dtype()) {
        AttentionImpl::Fused => {
            let log_areas = match log_areas {
                Some(la) => la.detach(),
                None => Tensor::zeros([batch, n_key], &query.device()),
            };
            let out = <Dispatch as SurfaceAttentionBackend>::surface_attention(
                query.into_dispatch(),
                key.into_dispatch(),
                value.into_dispatch(),
                log_areas.into_dispatch(),
                heads,
                scale,
            );
            Tensor::from_dispatch(out)
        }
        AttentionImpl::Composite => composite_surface_attention_rows(query, key, value, log_areas, heads),
    }
}

/// Rows with the heads side by side, `[batch, n, heads · d_head]`, as `[batch, heads, n, d_head]`.
pub fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [batch, n, width] = x.dims();
    x.reshape([batch, n, heads, width / heads]).swap_dims(1, 2)
}

/// The inverse of [`split_heads`]: `[batch, heads, n, d_head]` → `[batch, n, heads · d_head]`.
pub fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [batch, heads, n, d_head] = x.dims();
    x.swap_dims(1, 2).reshape([batch, n, heads * d_head])
}

/// [`composite_surface_attention`] on rows (shapes as [`surface_attention`]): Burn's path, for
/// the backends and head widths the fused kernel does not cover, and for comparisons.
pub fn composite_surface_attention_rows(
    query: Tensor<3>,
    key: Tensor<3>,
    value: Tensor<3>,
    log_areas: Option<Tensor<2>>,
    heads: usize,
) -> Tensor<3> {
    merge_heads(composite_surface_attention(split_heads(query, heads), split_heads(key, heads), split_heads(value, heads), log_areas))
}

/// Surface attention composed of Burn operations, heads split out.
///
/// The key-only bias is folded into the dot product instead of being materialised as an
/// `[n_query, n_key]` tensor: `Q' = [Q, 1]`, `K' = [K, sqrt(d_head) · log a]`, so that
/// `Q' K'ᵀ / sqrt(d_head) = Q Kᵀ / sqrt(d_head) + log a_j`, and the backend's own attention
/// (flash attention where it has one) runs unchanged.
///
/// # Shapes
/// `query` `[batch, heads, n_query, d_head]`, `key`, `value` `[batch, heads, n_key, d_head]`,
/// `log_areas` `[batch, n_key]` → `[batch, heads, n_query, d_head]`
pub fn composite_surface_attention(query: Tensor<4>, key: Tensor<4>, value: Tensor<4>, log_areas: Option<Tensor<2>>) -> Tensor<4> {
    let [batch, n_heads, n_query, d_head] = query.dims();
    let n_key = key.dims()[2];
    let scale = 1.0 / (d_head as f64).sqrt();
    let options = AttentionModuleOptions { scale: Some(scale), softcap: None, is_causal: false };
    let Some(log_areas) = log_areas else {
        return attention(query, key, value, None, None, options);
    };
    assert_shape!(log_areas, [batch, n_key]);
    let device = query.device();
    let ones = Tensor::<4>::ones([batch, n_heads, n_query, 1], &device);
    let query = Tensor::cat(vec![query, ones], 3); // [b, h, n_q, d_head + 1]
    let bias = (log_areas.detach() / scale).reshape([batch, 1, n_key, 1]).expand([batch, n_heads, n_key, 1]);
    let key = Tensor::cat(vec![key, bias], 3); // [b, h, n_k, d_head + 1]
    attention(query, key, value, None, None, options)
}

#[cfg(test)]
mod tests;
