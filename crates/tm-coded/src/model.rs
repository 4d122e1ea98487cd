//! The 3D-CODED network: a PointNet encoder (a shared per-point MLP, max-pooled over the
//! points, then a linear to the shape feature) and a decoder MLP that moves each template point
//! given that feature. The decoder's first layer acts on `[template point ‖ feature]`; it is
//! split into a point part and a feature part (the same linear map), so the feature's share is
//! computed once per shape instead of once per template point.
//!
//! Departures from the authors' network, for a CPU budget: widths are configurable (theirs:
//! encoder 64–128–1024, feature 1024, decoder 1024–512–256), no batch norm, and the decoder
//! predicts a displacement of the template point (theirs: the position, through a tanh).
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// Widths of the network.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodedConfig {
    /// Output widths of the encoder's per-point layers (ReLU after each), the last one
    /// max-pooled over the points.
    pub encoder: Vec<usize>,
    /// Width of the shape feature.
    pub feature: usize,
    /// Hidden widths of the decoder (ReLU after each); a linear to 3 follows.
    pub decoder: Vec<usize>,
}

impl Default for CodedConfig {
    fn default() -> Self {
        CodedConfig { encoder: vec![64, 128, 512], feature: 256, decoder: vec![512, 256, 128] }
    }
}

impl CodedConfig {
    /// Refuses empty or zero widths.
    ///
    /// # Errors
    /// A sentence naming the bad width.
    pub fn check(&self) -> Result<(), String> {
        if self.encoder.is_empty() || self.decoder.is_empty() {
            return Err("encoder and decoder need at least one layer each".into());
        }
        if self.feature == 0 || self.encoder.contains(&0) || self.decoder.contains(&0) {
            return Err(format!("widths must be positive: {self:?}"));
        }
        let params = self.parameters();
        if params > MAX_PARAMETERS {
            return Err(format!("about {params} parameters, above the limit of {MAX_PARAMETERS}: {self:?}"));
        }
        Ok(())
    }

    /// Weights and biases in all (u128: any widths fit).
    pub fn parameters(&self) -> u128 {
        let dense = |w: &[usize]| w.windows(2).map(|p| (p[0] as u128 + 1) * p[1] as u128).sum::<u128>();
        let mut enc = vec![3];
        enc.extend(&self.encoder);
        let (last, d0, out) = (
            *self.encoder.last().unwrap_or(&0) as u128,
            *self.decoder.first().unwrap_or(&0) as u128,
            *self.decoder.last().unwrap_or(&0) as u128,
        );
        dense(&enc) + (last + 1) * self.feature as u128 + 3 * d0 + (self.feature as u128 + 1) * d0 + dense(&self.decoder) + (out + 1) * 3
    }

    /// Activations kept per point by the encoder and per query by the decoder (floats).
    pub(crate) fn widths_per_point(&self) -> (u128, u128) {
        (
            self.encoder.iter().map(|&w| w as u128).sum::<u128>() + self.feature as u128,
            self.decoder.iter().map(|&w| w as u128).sum::<u128>() + 3,
        )
    }

    /// A fresh network on `device`.
    pub fn init(&self, device: &Device) -> Coded {
        let mut widths = vec![3];
        widths.extend(&self.encoder);
        let encoder = widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        let last = *self.encoder.last().expect("checked: non-empty");
        let d0 = self.decoder[0];
        let decoder = self.decoder.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        Coded {
            encoder,
            to_feature: LinearConfig::new(last, self.feature).init(device),
            decoder_point: LinearConfig::new(3, d0).with_bias(false).init(device),
            decoder_feature: LinearConfig::new(self.feature, d0).init(device),
            decoder,
            out: LinearConfig::new(*self.decoder.last().expect("checked: non-empty"), 3).init(device),
        }
    }
}

/// Largest network a configuration may ask for (as the TransMatch configuration's limit).
pub const MAX_PARAMETERS: u128 = 100_000_000;

/// The network (its template travels beside it, in [`crate::CodedModel`]).
#[derive(Module, Debug)]
pub struct Coded {
    encoder: Vec<Linear>,
    to_feature: Linear,
    decoder_point: Linear,
    decoder_feature: Linear,
    decoder: Vec<Linear>,
    out: Linear,
}

impl Coded {
    /// Shape features of a batch of clouds: `[batch, n, 3]` → `[batch, feature]`.
    pub fn encode(&self, points: Tensor<3>) -> Tensor<2> {
        let mut x = points;
        for layer in &self.encoder {
            x = relu(layer.forward(x));
        }
        let [batch, _, width] = x.dims();
        self.to_feature.forward(x.max_dim(1).reshape([batch, width]))
    }

    /// The template moved by each feature: template `[1 or batch, t, 3]`, features
    /// `[batch, feature]` → `[batch, t, 3]`.
    pub fn decode(&self, template: Tensor<3>, feature: Tensor<2>) -> Tensor<3> {
        let [batch, _] = feature.dims();
        let from_feature = self.decoder_feature.forward(feature).unsqueeze_dim::<3>(1);
        let mut h = relu(self.decoder_point.forward(template.clone()) + from_feature);
        for layer in &self.decoder {
            h = relu(layer.forward(h));
        }
        let [b_t, t, _] = template.dims();
        let template = if b_t == batch { template } else { template.expand([batch, t, 3]) };
        template + self.out.forward(h)
    }
}
