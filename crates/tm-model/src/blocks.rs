//! Building blocks of docs/method.md: feed-forward, add & norm, the final norm with unbiased std,
//! MLPs (point embedder, output head) and the learnt positional table.
use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use tm_attention::linear::linear;

/// docs/method.md, "Norm": epsilon added to the (unbiased) standard deviation.
pub const NORM_EPS: f64 = 1e-6;
/// docs/method.md, "AddNorm": standard LayerNorm epsilon (on the biased variance).
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// `linear(d→d_ff) → ReLU → linear(d_ff→d)`.
#[derive(Module, Debug)]
pub struct FeedForward {
    linear_1: Linear,
    linear_2: Linear,
    dropout: Dropout,
}

impl FeedForward {
    pub fn new(d_model: usize, d_ff: usize, dropout: f64, device: &Device) -> Self {
        FeedForward {
            linear_1: LinearConfig::new(d_model, d_ff).init(device),
            linear_2: LinearConfig::new(d_ff, d_model).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `[batch, n, d_model]` → `[batch, n, d_model]`; above [`FF_BLOCKED_ABOVE`] rows in blocks
    /// of [`FF_ROWS`] (each row's result is the same, bit for bit).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let n = x.dims()[1];
        if n <= FF_BLOCKED_ABOVE {
            return self.rows(x);
        }
        let blocks = (0..n).step_by(FF_ROWS).map(|r| self.rows(x.clone().slice(s![.., r..(r + FF_ROWS).min(n), ..]))).collect();
        Tensor::cat(blocks, 1)
    }

    fn rows(&self, x: Tensor<3>) -> Tensor<3> {
        linear(&self.linear_2, self.dropout.forward(linear(&self.linear_1, x, true)), false)
    }
}

/// Rows of one block of [`FeedForward::forward`]: the `[rows, d_ff]` hidden activations of a
/// block (1 MB at the default width) stay in the cache, where those of a whole full-resolution
/// shape (14 MB at 6 890 points) are a fresh allocation, zeroed, copied and paged in at every
/// layer.
pub const FF_ROWS: usize = 512;
/// Inputs of up to this many rows go through [`FeedForward`] whole: training and refinement
/// batches (1 000 points) keep the gradients' order of summation.
pub const FF_BLOCKED_ABOVE: usize = 2048;

/// `AddNorm(x, y) = LayerNorm(x + y)`.
#[derive(Module, Debug)]
pub struct AddNorm {
    ln: LayerNorm,
}

impl AddNorm {
    pub fn new(d_model: usize, device: &Device) -> Self {
        AddNorm { ln: LayerNormConfig::new(d_model).with_epsilon(LAYER_NORM_EPS).init(device) }
    }

    /// `[batch, n, d_model]` twice → `[batch, n, d_model]`.
    pub fn forward(&self, x: Tensor<3>, y: Tensor<3>) -> Tensor<3> {
        self.ln.forward(x + y)
    }
}

/// `alpha · (x − mean) / (std + 1e-6) + bias` over the last axis, `std` unbiased (÷ (d − 1)).
/// Differs from LayerNorm on purpose: the authors' checkpoints need it exactly.
#[derive(Module, Debug)]
pub struct UnbiasedNorm {
    alpha: Param<Tensor<1>>,
    bias: Param<Tensor<1>>,
}

impl UnbiasedNorm {
    pub fn new(d_model: usize, device: &Device) -> Self {
        UnbiasedNorm {
            alpha: Param::from_tensor(Tensor::ones([d_model], device)),
            bias: Param::from_tensor(Tensor::zeros([d_model], device)),
        }
    }

    /// `[batch, n, d_model]` → `[batch, n, d_model]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let d = x.dims()[2];
        let mean = x.clone().mean_dim(2);
        let std = x.clone().var(2).sqrt();
        let alpha = self.alpha.val().reshape([1, 1, d]);
        let bias = self.bias.val().reshape([1, 1, d]);
        (x - mean) / (std + NORM_EPS) * alpha + bias
    }
}

/// A stack of linears with ReLU between them (none after the last).
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

/// Initial bias of the hidden layers of every [`Mlp`] (keeps their ReLUs alive at the start).
pub const HIDDEN_BIAS_INIT: f32 = 0.1;

impl Mlp {
    /// `d_in → widths[0] → … → widths[last]`.
    ///
    /// Hidden layers start with a small positive bias ([`HIDDEN_BIAS_INIT`]): the output head
    /// narrows to 6 units, and a ReLU that starts (or is pushed) below zero for every input never
    /// recovers — with a few dead units the whole registration collapses onto a line.
    pub fn new(d_in: usize, widths: &[usize], device: &Device) -> Self {
        let mut layers = Vec::with_capacity(widths.len());
        let mut d = d_in;
        for (i, &w) in widths.iter().enumerate() {
            let mut layer = LinearConfig::new(d, w).init(device);
            if i + 1 < widths.len() {
                layer.bias = Some(burn::module::Param::from_tensor(Tensor::full([w], HIDDEN_BIAS_INIT, device)));
            }
            layers.push(layer);
            d = w;
        }
        Mlp { layers }
    }

    /// `[batch, n, d_in]` → `[batch, n, widths[last]]`.
    pub fn forward(&self, mut x: Tensor<3>) -> Tensor<3> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = linear(layer, x, i < last);
        }
        x
    }
}

/// A learnt `[max_seq_len, d_model]` table, initialised to zeros; the first rows are added to
/// the latent vectors.
#[derive(Module, Debug)]
pub struct PositionalEncoding {
    pos: Param<Tensor<2>>,
}

impl PositionalEncoding {
    pub fn new(max_seq_len: usize, d_model: usize, device: &Device) -> Self {
        PositionalEncoding { pos: Param::from_tensor(Tensor::zeros([max_seq_len, d_model], device)) }
    }

    /// `x + pos[:n]`, `[batch, n, d_model]` → `[batch, n, d_model]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, n, d] = x.dims();
        x + self.pos.val().slice(s![0..n, ..]).reshape([1, n, d])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blocked_feed_forward_gives_every_row_the_bits_of_the_whole() {
        let device = Device::flex();
        device.seed(3);
        let ff = FeedForward::new(64, 512, 0.0, &device);
        // Past the threshold, with a last block of fewer rows.
        let n = FF_BLOCKED_ABOVE + FF_ROWS / 2 + 3;
        let x = Tensor::<3>::random([2, n, 64], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let blocked = ff.forward(x.clone());
        assert_eq!(blocked.dims(), [2, n, 64]);
        let (blocked, whole) = (blocked.into_data().try_to_vec::<f32>().unwrap(), ff.rows(x).into_data().try_to_vec::<f32>().unwrap());
        assert!(blocked.iter().zip(&whole).all(|(a, b)| a.to_bits() == b.to_bits()), "a row's result depends on its block");
        assert!(whole.iter().any(|&v| v != 0.0));
    }
}
