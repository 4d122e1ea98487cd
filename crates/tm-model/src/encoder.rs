//! The encoder: `L` learnt probes read the target cloud through surface cross-attention.
use burn::prelude::*;

use crate::blocks::{PositionalEncoding, UnbiasedNorm};
use crate::config::TransMatchConfig;
use crate::layer::SelfKeys;
use crate::layer::TransformerLayer;

/// Encoder: positional table, `N` layers (each with its own embedder), final [`UnbiasedNorm`].
#[derive(Module, Debug)]
pub struct Encoder {
    pe: PositionalEncoding,
    encoder_layer: Vec<TransformerLayer>,
    norm: UnbiasedNorm,
}

impl Encoder {
    pub(crate) fn new(c: &TransMatchConfig, device: &Device) -> Self {
        Encoder {
            pe: PositionalEncoding::new(c.max_seq_len, c.d_model, device),
            encoder_layer: (0..c.n_encoder_layers).map(|_| TransformerLayer::new(c, true, device)).collect(),
            norm: UnbiasedNorm::new(c.d_model, device),
        }
    }

    /// The latent description `LS_T` of the target: per layer, the latents cross-attend to the
    /// embedded target (keys weighted by the target areas), then self-attend (plain).
    ///
    /// # Shapes
    /// `probes` `[batch, n_latents, d]`, `target` `[batch, n_target, 3]`,
    /// `log_areas` `[batch, n_target]` → `[batch, n_latents, d]`
    pub(crate) fn forward(&self, probes: Tensor<3>, target: Tensor<3>, log_areas: Option<Tensor<2>>) -> Tensor<3> {
        let mut z = self.pe.forward(probes);
        for layer in &self.encoder_layer {
            z = layer.forward(z, target.clone(), log_areas.clone(), &SelfKeys::all(None));
        }
        self.norm.forward(z)
    }
}
