//! Multi-head attention with optional surface (area) weighting of the keys.
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;

/// Scaled dot-product attention with keys weighted by their surface area:
/// `softmax(Q Kᵀ / sqrt(d_head) + log a_j) V` (method.md, "Surface attention").
///
/// The key-only bias is folded into the dot product instead of being materialised as an
/// `[n_query, n_key]` tensor: `Q' = [Q, 1]`, `K' = [K, sqrt(d_head) · log a]`, so that
/// `Q' K'ᵀ / sqrt(d_head) = Q Kᵀ / sqrt(d_head) + log a_j`, and the backend's fused
/// (flash) attention runs unchanged. With `log_areas = None` this is plain attention.
///
/// # Shapes
/// - `query`: `[batch, n_heads, n_query, d_head]`
/// - `key`, `value`: `[batch, n_heads, n_key, d_head]`
/// - `log_areas`: `[batch, n_key]`
/// - output: `[batch, n_heads, n_query, d_head]`
pub fn surface_attention(query: Tensor<4>, key: Tensor<4>, value: Tensor<4>, log_areas: Option<Tensor<2>>) -> Tensor<4> {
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

/// The explicit attention weights `softmax(Q Kᵀ / sqrt(d_head) + log a_j)`, for diagnostics.
///
/// # Shapes
/// `[batch, n_heads, n_query, d_head]`, `[batch, n_heads, n_key, d_head]`, `[batch, n_key]`
/// → `[batch, n_heads, n_query, n_key]`
pub fn attention_weights(query: Tensor<4>, key: Tensor<4>, log_areas: Option<Tensor<2>>) -> Tensor<4> {
    let [batch, _, _, d_head] = query.dims();
    let n_key = key.dims()[2];
    let mut scores = query.matmul(key.swap_dims(2, 3)) / (d_head as f64).sqrt();
    if let Some(la) = log_areas {
        scores = scores + la.reshape([batch, 1, 1, n_key]);
    }
    burn::tensor::activation::softmax(scores, 3)
}

/// `MultiHeadAttention(q_in, kv_in)` of method.md: linear `q`, `k`, `v` (d→d), attention per
/// head, concatenation, linear `out` (d→d). All linears have bias.
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    q_linear: Linear,
    k_linear: Linear,
    v_linear: Linear,
    out: Linear,
    dropout: Dropout,
    n_heads: usize,
}

impl MultiHeadAttention {
    pub(crate) fn new(d_model: usize, n_heads: usize, dropout: f64, device: &Device) -> Self {
        let lin = || LinearConfig::new(d_model, d_model).init(device);
        MultiHeadAttention {
            q_linear: lin(),
            k_linear: lin(),
            v_linear: lin(),
            out: lin(),
            dropout: DropoutConfig::new(dropout).init(),
            n_heads,
        }
    }

    fn heads(&self, x: Tensor<3>) -> Tensor<4> {
        let [batch, n, d] = x.dims();
        x.reshape([batch, n, self.n_heads, d / self.n_heads]).swap_dims(1, 2) // [b, h, n, d_head]
    }

    fn projections(&self, query: Tensor<3>, context: Tensor<3>) -> (Tensor<4>, Tensor<4>, Tensor<4>) {
        (
            self.heads(self.q_linear.forward(query)),
            self.heads(self.k_linear.forward(context.clone())),
            self.heads(self.v_linear.forward(context)),
        )
    }

    /// Attention of `query` over `context`, keys weighted by `context_log_areas` when given.
    ///
    /// # Shapes
    /// `query`: `[batch, n_query, d_model]`, `context`: `[batch, n_key, d_model]`,
    /// `context_log_areas`: `[batch, n_key]` → `[batch, n_query, d_model]`
    pub fn forward(&self, query: Tensor<3>, context: Tensor<3>, context_log_areas: Option<Tensor<2>>) -> Tensor<3> {
        let [batch, n_query, d_model] = query.dims();
        let (q, k, v) = self.projections(query, context);
        let heads = surface_attention(q, k, v, context_log_areas); // [b, h, n_q, d_head]
        let merged = heads.swap_dims(1, 2).reshape([batch, n_query, d_model]);
        self.dropout.forward(self.out.forward(merged))
    }

    /// The attention weights this layer would use, `[batch, n_heads, n_query, n_key]`.
    pub fn weights(&self, query: Tensor<3>, context: Tensor<3>, context_log_areas: Option<Tensor<2>>) -> Tensor<4> {
        let (q, k, _) = self.projections(query, context);
        attention_weights(q, k, context_log_areas)
    }
}
