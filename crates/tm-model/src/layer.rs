//! One transformer layer of the encoder or the decoder (docs/method.md, "Architecture"):
//!
//! ```text
//! x = AddNorm(x, Linear(CrossAttn(q = x, kv = context, area = a_context)))
//! x = AddNorm(x, FeedForward(SelfAttn(x, area = a_self)))      # no residual inside
//! ```
//!
//! Encoder layers embed the raw target coordinates with their OWN embedder to get the context;
//! decoder layers have no embedder (the context is the latents). Field names are the authors'.
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use tm_attention::linear::linear;

use crate::attention::MultiHeadAttention;
use crate::blocks::{AddNorm, FeedForward, Mlp};
use crate::config::TransMatchConfig;

/// The keys of the decoder's self-attention.
#[derive(Debug, Clone)]
pub struct SelfKeys {
    /// `None`: every source point is a key (exact). `Some(index)` `[n_anchors]`: only these
    /// source rows are (anchored decoding, O(n · m) instead of O(n²)).
    pub anchors: Option<Tensor<1, Int>>,
    /// Log areas of the keys, `[batch, n_keys]`; `None` for plain attention.
    pub log_areas: Option<Tensor<2>>,
}

impl SelfKeys {
    /// Every source point is a key, weighted by `log_areas` `[batch, n_source]`.
    pub fn all(log_areas: Option<Tensor<2>>) -> Self {
        SelfKeys { anchors: None, log_areas }
    }

    /// Only the source rows `index` `[n_anchors]` are keys, weighted by `log_areas`
    /// `[batch, n_anchors]` (areas estimated on the anchors alone).
    pub fn anchors(index: Tensor<1, Int>, log_areas: Option<Tensor<2>>) -> Self {
        SelfKeys { anchors: Some(index), log_areas }
    }
}

/// A layer of cross-attention then self-attention, each followed by add & norm.
#[derive(Module, Debug)]
pub struct TransformerLayer {
    /// Per-layer embedder of raw context coordinates (encoder layers only).
    embedder: Option<Mlp>,
    attn1: MultiHeadAttention,
    linear1: Linear,
    ln1: AddNorm,
    attn2: MultiHeadAttention,
    ff: FeedForward,
    ln2: AddNorm,
}

impl TransformerLayer {
    /// An encoder layer (`with_embedder`) or a decoder layer.
    pub(crate) fn new(c: &TransMatchConfig, with_embedder: bool, device: &Device) -> Self {
        TransformerLayer {
            embedder: with_embedder.then(|| Mlp::new(3, &c.embedder_widths(), device)),
            attn1: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            linear1: LinearConfig::new(c.d_model, c.d_model).init(device),
            ln1: AddNorm::new(c.d_model, device),
            attn2: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            ff: FeedForward::new(c.d_model, c.d_ff, c.dropout, device),
            ln2: AddNorm::new(c.d_model, device),
        }
    }

    /// The cross-attention of `x` over the (embedded) context, for diagnostics:
    /// `[batch, n_heads, n_x, n_context]`.
    pub(crate) fn cross_weights(&self, x: Tensor<3>, context: Tensor<3>, context_log_areas: Option<Tensor<2>>) -> Tensor<4> {
        self.attn1.weights(x, self.embed(context), context_log_areas)
    }

    fn embed(&self, context: Tensor<3>) -> Tensor<3> {
        match &self.embedder {
            Some(e) => e.forward(context),
            None => context,
        }
    }

    /// The self-attention's keys are all of `x`, or only its anchor rows (see [`SelfKeys`]).
    ///
    /// # Shapes
    /// `x` `[batch, n_x, d]`; `context` `[batch, n_context, 3]` with an embedder, else
    /// `[batch, n_context, d]`; `context_log_areas` `[batch, n_context]`; `self_keys` log areas
    /// `[batch, n_x]` (all) or `[batch, n_anchors]` → `[batch, n_x, d]`
    pub(crate) fn forward(
        &self,
        x: Tensor<3>,
        context: Tensor<3>,
        context_log_areas: Option<Tensor<2>>,
        self_keys: &SelfKeys,
    ) -> Tensor<3> {
        let cross = linear(&self.linear1, self.attn1.forward(x.clone(), self.embed(context), context_log_areas), false);
        let x = self.ln1.forward(x, cross);
        let keys = match &self_keys.anchors {
            Some(index) => x.clone().select(1, index.clone()),
            None => x.clone(),
        };
        let own = self.ff.forward(self.attn2.forward(x.clone(), keys, self_keys.log_areas.clone()));
        self.ln2.forward(x, own)
    }
}
