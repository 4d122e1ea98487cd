//! The encoder: `L` learnt probes read the target cloud through surface cross-attention.
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::attention::MultiHeadAttention;
use crate::blocks::{AddNorm, FeedForward, Mlp, PositionalEncoding, UnbiasedNorm};
use crate::config::TransMatchConfig;

/// One encoder layer, with its OWN embedder of the raw target coordinates.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    embedder: Mlp,
    attn1: MultiHeadAttention,
    linear1: Linear,
    ln1: AddNorm,
    attn2: MultiHeadAttention,
    ff: FeedForward,
    ln2: AddNorm,
}

impl EncoderLayer {
    fn new(c: &TransMatchConfig, device: &Device) -> Self {
        EncoderLayer {
            embedder: Mlp::new(3, &c.embedder_widths(), device),
            attn1: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            linear1: LinearConfig::new(c.d_model, c.d_model).init(device),
            ln1: AddNorm::new(c.d_model, device),
            attn2: MultiHeadAttention::new(c.d_model, c.n_heads, c.dropout, device),
            ff: FeedForward::new(c.d_model, c.d_ff, c.dropout, device),
            ln2: AddNorm::new(c.d_model, device),
        }
    }

    /// `z = AddNorm(z, Linear(CrossAttn(z, e, a_T)))`, `z = AddNorm(z, FF(SelfAttn(z)))`.
    ///
    /// # Shapes
    /// `latents` `[batch, n_latents, d]`, `target` `[batch, n_target, 3]`,
    /// `log_areas` `[batch, n_target]` → `[batch, n_latents, d]`
    fn forward(&self, latents: Tensor<3>, target: Tensor<3>, log_areas: Option<Tensor<2>>) -> Tensor<3> {
        let embedded = self.embedder.forward(target); // [b, n_t, d]
        let cross = self.linear1.forward(self.attn1.forward(latents.clone(), embedded, log_areas));
        let latents = self.ln1.forward(latents, cross);
        let own = self.ff.forward(self.attn2.forward(latents.clone(), latents.clone(), None));
        self.ln2.forward(latents, own)
    }
}

/// Encoder: positional table, `N` layers, final [`UnbiasedNorm`].
#[derive(Module, Debug)]
pub struct Encoder {
    pe: PositionalEncoding,
    encoder_layer: Vec<EncoderLayer>,
    norm: UnbiasedNorm,
}

impl Encoder {
    pub(crate) fn new(c: &TransMatchConfig, device: &Device) -> Self {
        Encoder {
            pe: PositionalEncoding::new(c.max_seq_len, c.d_model, device),
            encoder_layer: (0..c.n_encoder_layers).map(|_| EncoderLayer::new(c, device)).collect(),
            norm: UnbiasedNorm::new(c.d_model, device),
        }
    }

    /// The latent description `LS_T` of the target.
    ///
    /// # Shapes
    /// `probes` `[batch, n_latents, d]`, `target` `[batch, n_target, 3]`,
    /// `log_areas` `[batch, n_target]` → `[batch, n_latents, d]`
    pub(crate) fn forward(&self, probes: Tensor<3>, target: Tensor<3>, log_areas: Option<Tensor<2>>) -> Tensor<3> {
        let mut z = self.pe.forward(probes);
        for layer in &self.encoder_layer {
            z = layer.forward(z, target.clone(), log_areas.clone());
        }
        self.norm.forward(z)
    }
}
