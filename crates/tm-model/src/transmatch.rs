//! The whole network: `register(S, T) = Decoder(X_S, a_S, Encoder(X_T, a_T))`.
use burn::module::Param;
use burn::nn::Initializer;
use burn::prelude::*;

use crate::blocks::Mlp;
use crate::config::TransMatchConfig;
use crate::cpu::on_flex_pool;
use crate::decoder::Decoder;
use crate::encoder::Encoder;
use crate::layer::SelfKeys;

/// The TransMatching network (docs/method.md, "Architecture").
#[derive(Module, Debug)]
pub struct TransMatch {
    /// The learnt probes `[n_latents, d_model]` (the authors' `tokens`).
    tokens: Param<Tensor<2>>,
    encoder: Encoder,
    decoder: Decoder,
    out: Mlp,
}

/// What the decoder attended to: per layer, the cross-attention of each source point over the
/// latents, `[batch, n_heads, n_source, n_latents]`.
#[derive(Debug, Clone)]
pub struct DecoderTrace {
    /// One tensor per decoder layer, first to last.
    pub cross_attention: Vec<Tensor<4>>,
}

impl TransMatchConfig {
    /// A freshly initialised network of this configuration.
    ///
    /// # Panics
    /// If [`TransMatchConfig::check`] fails.
    pub fn init(&self, device: &Device) -> TransMatch {
        if let Err(e) = self.check() {
            panic!("invalid TransMatchConfig: {e}");
        }
        TransMatch::new(self, device)
    }
}

impl TransMatch {
    fn new(c: &TransMatchConfig, device: &Device) -> Self {
        TransMatch {
            tokens: Initializer::Normal { mean: 0.0, std: 1.0 }.init([c.n_latents, c.d_model], device),
            encoder: Encoder::new(c, device),
            decoder: Decoder::new(c, device),
            out: Mlp::new(c.d_model, &c.out_widths(), device),
        }
    }

    /// The latents `LS_T` describing each target.
    ///
    /// # Shapes
    /// `target` `[batch, n_target, 3]`, `log_areas` `[batch, n_target]` (None: plain attention)
    /// → `[batch, n_latents, d_model]`
    pub fn encode(&self, target: Tensor<3>, log_areas: Option<Tensor<2>>) -> Tensor<3> {
        on_flex_pool(&target.device(), || {
            let batch = target.dims()[0];
            let [l, d] = self.tokens.dims();
            let probes = self.tokens.val().reshape([1, l, d]).expand([batch, l, d]);
            self.encoder.forward(probes, target, log_areas)
        })
    }

    /// The source points moved onto the target that `latents` describe.
    ///
    /// # Shapes
    /// `source` `[batch, n_source, 3]`, `log_areas` `[batch, n_source]`,
    /// `latents` `[batch, n_latents, d_model]` → `[batch, n_source, 3]`
    pub fn decode(&self, source: Tensor<3>, log_areas: Option<Tensor<2>>, latents: Tensor<3>) -> Tensor<3> {
        self.decode_with_keys(source, &SelfKeys::all(log_areas), latents)
    }

    /// [`TransMatch::decode`] with the self-attention keys given: all source points, or anchors.
    ///
    /// # Shapes
    /// `source` `[batch, n_source, 3]`, `latents` `[batch, n_latents, d_model]` → `[batch, n_source, 3]`
    pub fn decode_with_keys(&self, source: Tensor<3>, keys: &SelfKeys, latents: Tensor<3>) -> Tensor<3> {
        on_flex_pool(&source.device(), || {
            let (features, _) = self.decoder.forward(source, keys, latents, false);
            self.out.forward(features)
        })
    }

    /// [`TransMatch::decode`] plus the decoder's cross-attention maps.
    pub fn decode_with_trace(&self, source: Tensor<3>, log_areas: Option<Tensor<2>>, latents: Tensor<3>) -> (Tensor<3>, DecoderTrace) {
        on_flex_pool(&source.device(), || {
            let (features, maps) = self.decoder.forward(source, &SelfKeys::all(log_areas), latents, true);
            (self.out.forward(features), DecoderTrace { cross_attention: maps })
        })
    }

    /// `register(S, T)`: one forward pass; S's points, in S's order, lying on T.
    ///
    /// # Shapes
    /// `source` `[batch, n_source, 3]`, `source_log_areas` `[batch, n_source]`,
    /// `target` `[batch, n_target, 3]`, `target_log_areas` `[batch, n_target]`
    /// → `[batch, n_source, 3]`
    pub fn register(
        &self,
        source: Tensor<3>,
        source_log_areas: Option<Tensor<2>>,
        target: Tensor<3>,
        target_log_areas: Option<Tensor<2>>,
    ) -> Tensor<3> {
        on_flex_pool(&source.device(), || {
            let latents = self.encode(target, target_log_areas);
            self.decode(source, source_log_areas, latents)
        })
    }

    /// Number of latent vectors L.
    pub fn n_latents(&self) -> usize {
        self.tokens.dims()[0]
    }

    /// Number of decoder layers.
    pub fn decoder_layers(&self) -> usize {
        self.decoder.decoder_layer.len()
    }

    /// Width of the latents and features.
    pub fn d_model(&self) -> usize {
        self.tokens.dims()[1]
    }
}
