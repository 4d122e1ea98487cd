//! Multi-head attention with optional surface (area) weighting of the keys.
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig};
use burn::prelude::*;
use tm_attention::linear::linear;
use tm_attention::{split_heads, surface_attention};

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

/// `MultiHeadAttention(q_in, kv_in)` of docs/method.md: linear `q`, `k`, `v` (d→d), attention per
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

    /// Attention of `query` over `context`, keys weighted by `context_log_areas` when given.
    ///
    /// # Shapes
    /// `query`: `[batch, n_query, d_model]`, `context`: `[batch, n_key, d_model]`,
    /// `context_log_areas`: `[batch, n_key]` → `[batch, n_query, d_model]`
    pub fn forward(&self, query: Tensor<3>, context: Tensor<3>, context_log_areas: Option<Tensor<2>>) -> Tensor<3> {
        // Heads stay side by side in the rows: the fused kernel reads them in place.
        let q = linear(&self.q_linear, query, false);
        let k = linear(&self.k_linear, context.clone(), false);
        let v = linear(&self.v_linear, context, false);
        let merged = surface_attention(q, k, v, context_log_areas, self.n_heads); // [b, n_q, d]
        self.dropout.forward(linear(&self.out, merged, false))
    }

    /// The attention weights this layer would use, `[batch, n_heads, n_query, n_key]`.
    pub fn weights(&self, query: Tensor<3>, context: Tensor<3>, context_log_areas: Option<Tensor<2>>) -> Tensor<4> {
        let q = split_heads(linear(&self.q_linear, query, false), self.n_heads);
        let k = split_heads(linear(&self.k_linear, context, false), self.n_heads);
        attention_weights(q, k, context_log_areas)
    }
}
