//! DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov: "DiffusionNet: discretization agnostic
//! learning on surfaces", ToG 2022): a linear to `width` channels, `blocks` diffusion blocks, a
//! linear to `features` outputs. Each block
//! 1. diffuses every channel for its own learned time through the spectral basis,
//!    `x_d = Φ (e^{−λ t} ⊙ Φᵀ M x)`;
//! 2. takes the diffused channels' spatial gradients `(∇ₓ x_d, ∇ᵧ x_d)` in per-point tangent
//!    frames and turns them into the rotation-invariant features `tanh(Re(conj(g) ⊙ A g))`
//!    with a learned complex linear map `A` (so the arbitrary choice of frame cancels);
//! 3. runs a per-point MLP `3w → w → w → w` on `[x ‖ x_d ‖ gradient features]` and adds `x`.
//!
//! Published defaults: width 128, 4 blocks, MLP hidden widths [128, 128], 128 output features,
//! 128 eigenpairs. Departures: no dropout (the authors' MLPs drop half of each hidden layer in
//! training), and a learned time below 1e-8 is held there in the forward pass with its gradient
//! passed straight through (the authors clamp the stored value after each step).
use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::operators::{Operators, HKS_SCALES};

/// What a shape's points feed the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InputFeatures {
    /// Coordinates in the model frame (trained with turns about the up axis).
    Xyz,
    /// The heat kernel signature (intrinsic: invariant to any rigid motion).
    Hks,
}

impl InputFeatures {
    /// Channels.
    pub fn channels(self) -> usize {
        match self {
            InputFeatures::Xyz => 3,
            InputFeatures::Hks => HKS_SCALES,
        }
    }
}

/// Widths of the network and of its functional-map head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffNetConfig {
    /// Input features.
    pub input: InputFeatures,
    /// Channels inside the blocks.
    pub width: usize,
    /// Diffusion blocks.
    pub blocks: usize,
    /// Output features per point (the descriptors of the functional map).
    pub features: usize,
    /// Eigenpairs of each shape's operator the diffusion uses.
    pub eigenpairs: usize,
    /// Eigenfunctions of the functional map, k.
    pub fmap: usize,
    /// Weight of the Laplacian-commutativity term in the map's least squares.
    pub lambda: f32,
}

impl Default for DiffNetConfig {
    fn default() -> Self {
        DiffNetConfig { input: InputFeatures::Xyz, width: 128, blocks: 4, features: 128, eigenpairs: 128, fmap: 30, lambda: 1e-3 }
    }
}

/// Largest network a configuration may ask for.
pub const MAX_PARAMETERS: u128 = 100_000_000;

impl DiffNetConfig {
    /// Refuses zero widths, more map functions than eigenpairs, a negative or non-finite λ.
    ///
    /// # Errors
    /// A sentence naming the bad value.
    pub fn check(&self) -> Result<(), String> {
        if self.width == 0 || self.blocks == 0 || self.features == 0 || self.fmap == 0 {
            return Err(format!("width, blocks, features and fmap must be positive: {self:?}"));
        }
        if self.fmap > self.eigenpairs {
            return Err(format!("fmap ({}) must be at most eigenpairs ({})", self.fmap, self.eigenpairs));
        }
        if self.eigenpairs > 1024 {
            return Err(format!("eigenpairs ({}) above 1024", self.eigenpairs));
        }
        if !(self.lambda >= 0.0 && self.lambda.is_finite()) {
            return Err(format!("lambda must be a non-negative number, not {}", self.lambda));
        }
        let params = self.parameters();
        if params > MAX_PARAMETERS {
            return Err(format!("about {params} parameters, above the limit of {MAX_PARAMETERS}: {self:?}"));
        }
        Ok(())
    }

    /// Weights, biases and diffusion times (u128: any widths fit).
    pub fn parameters(&self) -> u128 {
        let (w, c) = (self.width as u128, self.input.channels() as u128);
        let block = w + 2 * w * w + (3 * w + 1) * w + 2 * (w + 1) * w;
        (c + 1) * w + self.blocks as u128 * block + (w + 1) * self.features as u128
    }

    /// Floats kept per point for the backward pass, roughly (activations of every block,
    /// `slots` gradient entries per point).
    pub(crate) fn floats_per_point(&self, slots: usize) -> u128 {
        let w = self.width as u128;
        self.blocks as u128 * w * (12 + 2 * slots as u128) + self.features as u128
    }

    /// A fresh network on `device`.
    pub fn init(&self, device: &Device) -> DiffusionNet {
        let w = self.width;
        DiffusionNet {
            first: LinearConfig::new(self.input.channels(), w).init(device),
            blocks: (0..self.blocks)
                .map(|_| Block {
                    time: Param::from_tensor(Tensor::zeros([w], device)),
                    a_re: LinearConfig::new(w, w).with_bias(false).init(device),
                    a_im: LinearConfig::new(w, w).with_bias(false).init(device),
                    mlp: vec![
                        LinearConfig::new(3 * w, w).init(device),
                        LinearConfig::new(w, w).init(device),
                        LinearConfig::new(w, w).init(device),
                    ],
                })
                .collect(),
            last: LinearConfig::new(w, self.features).init(device),
        }
    }
}

/// One diffusion block.
#[derive(Module, Debug)]
pub struct Block {
    /// Diffusion time of each channel, `[w]`.
    time: Param<Tensor<1>>,
    /// Real part of the complex map on gradients.
    a_re: Linear,
    /// Imaginary part.
    a_im: Linear,
    /// The per-point MLP.
    mlp: Vec<Linear>,
}

/// A batch of shapes with the same number of points, their operators as tensors.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Shapes.
    pub b: usize,
    /// Points per shape.
    pub n: usize,
    /// Input features, `[b, n, c]`.
    pub input: Tensor<3>,
    /// Eigenvalues, `[b, k, 1]`.
    pub values: Tensor<3>,
    /// Eigenfunctions, `[b, n, k]`.
    pub vectors: Tensor<3>,
    /// Mass, `[b, n, 1]`.
    pub mass: Tensor<3>,
    /// Gradient columns into the flattened `[b·n]` points, `[b·n·slots]`.
    pub columns: Tensor<1, Int>,
    /// Gradient x-weights, `[b·n, slots, 1]`.
    pub grad_x: Tensor<3>,
    /// Gradient y-weights, `[b·n, slots, 1]`.
    pub grad_y: Tensor<3>,
}

impl Batch {
    /// `shapes` (operators and input features, `[n, c]` row-major each) on `device`; all must
    /// have the same `n`, `k` and number of gradient slots (pad before).
    pub fn new(shapes: &[(&Operators, &[f32])], channels: usize, device: &Device) -> Batch {
        let b = shapes.len();
        let (n, k) = (shapes[0].0.n, shapes[0].0.k);
        let slots = shapes.iter().map(|s| s.0.slots).max().unwrap_or(1);
        let cat = |f: &dyn Fn(&Operators) -> Vec<f32>| shapes.iter().flat_map(|s| f(s.0)).collect::<Vec<f32>>();
        let input: Vec<f32> = shapes.iter().flat_map(|s| s.1.iter().copied()).collect();
        let (mut columns, mut grad_x, mut grad_y) = (Vec::new(), Vec::new(), Vec::new());
        for (s, (ops, _)) in shapes.iter().enumerate() {
            for i in 0..n {
                for t in 0..slots {
                    let (c, wx, wy) = if t < ops.slots {
                        let e = i * ops.slots + t;
                        (ops.columns[e], ops.grad_x[e], ops.grad_y[e])
                    } else {
                        (i as u32, 0.0, 0.0)
                    };
                    columns.push((s * n) as i64 + c as i64);
                    grad_x.push(wx);
                    grad_y.push(wy);
                }
            }
        }
        let t3 = |v: Vec<f32>, d: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, d), device);
        Batch {
            b,
            n,
            input: t3(input, [b, n, channels]),
            values: t3(cat(&|o| o.values.clone()), [b, k, 1]),
            vectors: t3(cat(&|o| o.vectors.clone()), [b, n, k]),
            mass: t3(cat(&|o| o.mass.clone()), [b, n, 1]),
            columns: Tensor::<1, Int>::from_data(TensorData::new(columns, [b * n * slots]), device),
            grad_x: t3(grad_x, [b * n, slots, 1]),
            grad_y: t3(grad_y, [b * n, slots, 1]),
        }
    }

    /// The first `k` eigenfunctions, `[b, n, k]`.
    pub fn basis(&self, k: usize) -> Tensor<3> {
        self.vectors.clone().narrow(2, 0, k)
    }

    /// The first `k` eigenvalues, `[b, k, 1]`.
    pub fn eigenvalues(&self, k: usize) -> Tensor<3> {
        self.values.clone().narrow(1, 0, k)
    }
}

impl Block {
    /// The block with its diffusion times set to `times` `[w]`.
    pub fn with_times(mut self, times: Tensor<1>) -> Block {
        self.time = Param::from_tensor(times);
        self
    }

    /// The diffusion time of each channel, held at 1e-8 or above (gradient passed straight
    /// through), `[w]`.
    pub fn times(&self) -> Tensor<1> {
        let t = self.time.val();
        t.clone() + (t.clone().clamp_min(1e-8) - t).detach()
    }

    /// `x` `[b, n, w]` diffused for each channel's time through the batch's basis.
    pub fn diffuse(&self, x: Tensor<3>, batch: &Batch) -> Tensor<3> {
        let w = x.dims()[2];
        let spectrum = batch.vectors.clone().swap_dims(1, 2).matmul(x * batch.mass.clone()); // [b, k, w]
        let decay = (batch.values.clone() * self.times().reshape([1, 1, w]).neg()).exp(); // [b, k, w]
        batch.vectors.clone().matmul(decay * spectrum)
    }

    fn forward(&self, x: Tensor<3>, batch: &Batch) -> Tensor<3> {
        let [b, n, w] = x.dims();
        let diffused = self.diffuse(x.clone(), batch);
        let slots = batch.grad_x.dims()[1];
        let gathered = diffused.clone().reshape([b * n, w]).select(0, batch.columns.clone()).reshape([b * n, slots, w]);
        let gx = (gathered.clone() * batch.grad_x.clone()).sum_dim(1).reshape([b, n, w]);
        let gy = (gathered * batch.grad_y.clone()).sum_dim(1).reshape([b, n, w]);
        let re = self.a_re.forward(gx.clone()) - self.a_im.forward(gy.clone());
        let im = self.a_re.forward(gy.clone()) + self.a_im.forward(gx.clone());
        let gradient_features = (gx * re + gy * im).tanh();
        let mut h = Tensor::cat(vec![x.clone(), diffused, gradient_features], 2);
        let last = self.mlp.len() - 1;
        for (i, layer) in self.mlp.iter().enumerate() {
            h = layer.forward(h);
            if i < last {
                h = relu(h);
            }
        }
        x + h
    }
}

/// The network.
#[derive(Module, Debug)]
pub struct DiffusionNet {
    first: Linear,
    blocks: Vec<Block>,
    last: Linear,
}

impl DiffusionNet {
    /// Per-point features of a batch of shapes, `[b, n, features]`.
    pub fn forward(&self, batch: &Batch) -> Tensor<3> {
        let mut x = self.first.forward(batch.input.clone());
        for block in &self.blocks {
            x = block.forward(x, batch);
        }
        self.last.forward(x)
    }

    /// The blocks (their diffusion layers, for tests).
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }
}
