//! The decoder: source points cross-attend to the latents and self-attend with surface weights.
use burn::prelude::*;

use crate::blocks::{Mlp, PositionalEncoding, UnbiasedNorm};
use crate::config::TransMatchConfig;
use crate::layer::SelfKeys;
use crate::layer::TransformerLayer;

/// Decoder: one point embedder, positional table on the latents, `N` layers, final norm.
/// The output MLP lives on the model (the authors' `out`).
#[derive(Module, Debug)]
pub struct Decoder {
    embedder: Mlp,
    pe: PositionalEncoding,
    pub(crate) decoder_layer: Vec<TransformerLayer>,
    norm: UnbiasedNorm,
}

impl Decoder {
    pub(crate) fn new(c: &TransMatchConfig, device: &Device) -> Self {
        Decoder {
            embedder: Mlp::new(3, &c.embedder_widths(), device),
            pe: PositionalEncoding::new(c.max_seq_len, c.d_model, device),
            decoder_layer: (0..c.n_decoder_layers).map(|_| TransformerLayer::new(c, false, device)).collect(),
            norm: UnbiasedNorm::new(c.d_model, device),
        }
    }

    /// Decoded features before the output head: per layer, the source points cross-attend to
    /// the latents (plain), then self-attend with keys weighted by their areas (`self_keys`:
    /// every source point, or the anchors). With `trace`, also each layer's cross-attention
    /// weights `[batch, n_heads, n_source, n_latents]`.
    ///
    /// # Shapes
    /// `source` `[batch, n_source, 3]`, `latents` `[batch, n_latents, d]` → `[batch, n_source, d]`
    pub(crate) fn forward(&self, source: Tensor<3>, self_keys: &SelfKeys, latents: Tensor<3>, trace: bool) -> (Tensor<3>, Vec<Tensor<4>>) {
        let memory = self.pe.forward(latents);
        let mut x = self.embedder.forward(source);
        let mut maps = Vec::new();
        for layer in &self.decoder_layer {
            if trace {
                maps.push(layer.cross_weights(x.clone(), memory.clone(), None));
            }
            x = layer.forward(x, memory.clone(), None, self_keys);
        }
        (self.norm.forward(x), maps)
    }
}
