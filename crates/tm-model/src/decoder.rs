//! The decoder: source points cross-attend to the latents and self-attend with surface weights.
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::attention::MultiHeadAttention;
use crate::blocks::{AddNorm, FeedForward, Mlp, PositionalEncoding, UnbiasedNorm};
use crate::config::TransMatchConfig;

/// One decoder layer.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    attn1: MultiHeadAttention,
    linear1: Linear,
    ln1: AddNorm,
    attn2: MultiHeadAttention,
    ff: FeedForward,
    ln2: AddNorm,
}

impl DecoderLayer {
    fn new(c: &TransMatchConfig, device: &Device) -> Self {
        DecoderLayer {
            attn1: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            linear1: LinearConfig::new(c.d_model, c.d_model).init(device),
            ln1: AddNorm::new(c.d_model, device),
            attn2: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            ff: FeedForward::new(c.d_model, c.d_ff, c.dropout, device),
            ln2: AddNorm::new(c.d_model, device),
        }
    }

    /// `x = AddNorm(x, Linear(CrossAttn(x, m)))`, `x = AddNorm(x, FF(SelfAttn(x, a_S)))`.
    ///
    /// # Shapes
    /// `x` `[batch, n_source, d]`, `memory` `[batch, n_latents, d]`,
    /// `log_areas` `[batch, n_source]` → `[batch, n_source, d]`
    fn forward(&self, x: Tensor<3>, memory: Tensor<3>, log_areas: Option<Tensor<2>>) -> Tensor<3> {
        let cross = self.linear1.forward(self.attn1.forward(x.clone(), memory, None));
        let x = self.ln1.forward(x, cross);
        let own = self.ff.forward(self.attn2.forward(x.clone(), x.clone(), log_areas));
        self.ln2.forward(x, own)
    }
}

/// Decoder: one point embedder, positional table on the latents, `N` layers, final norm.
/// The output MLP lives on the model (the authors' `out`).
#[derive(Module, Debug)]
pub struct Decoder {
    embedder: Mlp,
    pe: PositionalEncoding,
    decoder_layer: Vec<DecoderLayer>,
    norm: UnbiasedNorm,
}

impl Decoder {
    pub(crate) fn new(c: &TransMatchConfig, device: &Device) -> Self {
        Decoder {
            embedder: Mlp::new(3, &c.embedder_widths(), device),
            pe: PositionalEncoding::new(c.max_seq_len, c.d_model, device),
            decoder_layer: (0..c.n_decoder_layers).map(|_| DecoderLayer::new(c, device)).collect(),
            norm: UnbiasedNorm::new(c.d_model, device),
        }
    }

    /// Decoded features before the output head, plus (when `trace`) each layer's
    /// cross-attention weights `[batch, n_heads, n_source, n_latents]`.
    ///
    /// # Shapes
    /// `source` `[batch, n_source, 3]`, `log_areas` `[batch, n_source]`,
    /// `latents` `[batch, n_latents, d]` → `[batch, n_source, d]`
    pub(crate) fn forward(
        &self,
        source: Tensor<3>,
        log_areas: Option<Tensor<2>>,
        latents: Tensor<3>,
        trace: bool,
    ) -> (Tensor<3>, Vec<Tensor<4>>) {
        let memory = self.pe.forward(latents);
        let mut x = self.embedder.forward(source);
        let mut maps = Vec::new();
        for layer in &self.decoder_layer {
            if trace {
                maps.push(layer.attn1.weights(x.clone(), memory.clone(), None));
            }
            x = layer.forward(x, memory.clone(), log_areas.clone());
        }
        (self.norm.forward(x), maps)
    }
}
