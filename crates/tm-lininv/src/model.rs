//! The two LinInv networks, each a PointNet segmentation network: a shared per-point MLP,
//! max-pooled over the points to a global feature, then a per-point head on
//! `[point feature ‖ global feature]`. The basis network gives `basis` functions per point
//! (the embedding Φ, `[n, k]`), the descriptor network `descriptors` probe functions
//! (G, `[n, q]`). The head's first layer is split into a point part and a global part (the same
//! linear map) so the global share is computed once per shape.
//!
//! Departures from the authors' networks, for a CPU budget: widths are configurable (theirs:
//! 64–64–64–128–128–128–1024, global 256–256, head 512–256–256(–256)), no batch norm, no
//! dropout.
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// Widths of both networks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinInvConfig {
    /// Output widths of the per-point layers (ReLU after each); the last is max-pooled.
    pub encoder: Vec<usize>,
    /// Width of the global feature.
    pub global: usize,
    /// Hidden widths of the per-point head (ReLU after each); a linear to the output follows.
    pub head: Vec<usize>,
    /// Basis functions per point, k.
    pub basis: usize,
    /// Descriptor functions per point, q (at least k, so that the descriptors' coefficients
    /// determine the k × k map).
    pub descriptors: usize,
}

impl Default for LinInvConfig {
    fn default() -> Self {
        LinInvConfig { encoder: vec![64, 128, 256], global: 256, head: vec![256, 128], basis: 20, descriptors: 40 }
    }
}

impl LinInvConfig {
    /// Refuses empty or zero widths and fewer descriptors than basis functions.
    ///
    /// # Errors
    /// A sentence naming the bad width.
    pub fn check(&self) -> Result<(), String> {
        if self.encoder.is_empty() || self.head.is_empty() {
            return Err("encoder and head need at least one layer each".into());
        }
        if self.global == 0 || self.basis == 0 || self.encoder.contains(&0) || self.head.contains(&0) {
            return Err(format!("widths must be positive: {self:?}"));
        }
        if self.descriptors < self.basis {
            return Err(format!("descriptors ({}) must be at least basis ({})", self.descriptors, self.basis));
        }
        let params = self.parameters();
        if params > MAX_PARAMETERS {
            return Err(format!("about {params} parameters, above the limit of {MAX_PARAMETERS}: {self:?}"));
        }
        Ok(())
    }

    /// Weights and biases of both networks (u128: any widths fit).
    pub fn parameters(&self) -> u128 {
        let dense = |w: &[usize]| w.windows(2).map(|p| (p[0] as u128 + 1) * p[1] as u128).sum::<u128>();
        let mut enc = vec![3];
        enc.extend(&self.encoder);
        let last = *self.encoder.last().unwrap_or(&0) as u128;
        let (h0, hl) = (*self.head.first().unwrap_or(&0) as u128, *self.head.last().unwrap_or(&0) as u128);
        let g = self.global as u128;
        let trunk = dense(&enc) + (last + 1) * g + last * h0 + (g + 1) * h0 + dense(&self.head);
        2 * trunk + (hl + 1) * (self.basis + self.descriptors) as u128
    }

    /// Activations kept per point by both networks (floats).
    pub(crate) fn widths_per_point(&self) -> u128 {
        let trunk = self.encoder.iter().chain(&self.head).map(|&w| w as u128).sum::<u128>() + self.global as u128;
        2 * trunk + (self.basis + self.descriptors) as u128
    }

    /// Fresh networks on `device`.
    pub fn init(&self, device: &Device) -> LinInv {
        LinInv { basis: self.network(self.basis, device), descriptors: self.network(self.descriptors, device) }
    }

    fn network(&self, out: usize, device: &Device) -> PointNetSeg {
        let mut widths = vec![3];
        widths.extend(&self.encoder);
        let last = *self.encoder.last().expect("checked: non-empty");
        let h0 = self.head[0];
        PointNetSeg {
            encoder: widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect(),
            to_global: LinearConfig::new(last, self.global).init(device),
            head_point: LinearConfig::new(last, h0).with_bias(false).init(device),
            head_global: LinearConfig::new(self.global, h0).init(device),
            head: self.head.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect(),
            out: LinearConfig::new(*self.head.last().expect("checked: non-empty"), out).init(device),
        }
    }
}

/// Largest pair of networks a configuration may ask for (as the TransMatch configuration's
/// limit).
pub const MAX_PARAMETERS: u128 = 100_000_000;

/// A PointNet segmentation network: per-point outputs that see the whole shape.
#[derive(Module, Debug)]
pub struct PointNetSeg {
    encoder: Vec<Linear>,
    to_global: Linear,
    head_point: Linear,
    head_global: Linear,
    head: Vec<Linear>,
    out: Linear,
}

impl PointNetSeg {
    fn point_features(&self, points: Tensor<3>) -> Tensor<3> {
        let mut x = points;
        for layer in &self.encoder {
            x = relu(layer.forward(x));
        }
        x
    }

    fn head(&self, features: Tensor<3>, global: Tensor<2>) -> Tensor<3> {
        let mut h = relu(self.head_point.forward(features) + self.head_global.forward(global).unsqueeze_dim::<3>(1));
        for layer in &self.head {
            h = relu(layer.forward(h));
        }
        self.out.forward(h)
    }

    /// The global feature of each shape: `[b, n, 3]` → `[b, global]`.
    pub fn global(&self, points: Tensor<3>) -> Tensor<2> {
        let x = self.point_features(points);
        let [b, _, w] = x.dims();
        relu(self.to_global.forward(x.max_dim(1).reshape([b, w])))
    }

    /// Per-point outputs of a batch of shapes: `[b, n, 3]` → `[b, n, out]`.
    pub fn forward(&self, points: Tensor<3>) -> Tensor<3> {
        let x = self.point_features(points);
        let [b, _, w] = x.dims();
        let global = relu(self.to_global.forward(x.clone().max_dim(1).reshape([b, w])));
        self.head(x, global)
    }

    /// Outputs at `queries` `[b, m, 3]` of shapes whose global features are `global`
    /// `[b, global]` (from [`PointNetSeg::global`] of a sample of each shape) → `[b, m, out]`.
    pub fn at(&self, queries: Tensor<3>, global: Tensor<2>) -> Tensor<3> {
        self.head(self.point_features(queries), global)
    }
}

/// The basis and the descriptor networks.
#[derive(Module, Debug)]
pub struct LinInv {
    /// Φ: the learned embedding, `[n, k]` per shape.
    pub basis: PointNetSeg,
    /// G: the probe functions whose coefficients fix the map between two bases, `[n, q]`.
    pub descriptors: PointNetSeg,
}
