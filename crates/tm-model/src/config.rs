//! Sizes of the network; the defaults are the paper's configuration (method.md).
use burn::prelude::*;

use crate::transmatch::TransMatch;

/// Configuration of [`TransMatch`]. Every size of method.md is a field.
#[derive(Config, Debug, PartialEq)]
pub struct TransMatchConfig {
    /// L in the paper: number of latent probes (default 32).
    #[config(default = 32)]
    pub n_latents: usize,
    /// d in the paper: latent and channel width (default 64).
    #[config(default = 64)]
    pub d_model: usize,
    /// N, encoder layers (default 8).
    #[config(default = 8)]
    pub n_encoder_layers: usize,
    /// N, decoder layers (default 8).
    #[config(default = 8)]
    pub n_decoder_layers: usize,
    /// h, attention heads (default 4, so d_head = 16).
    #[config(default = 4)]
    pub n_heads: usize,
    /// Feed-forward width (default 512).
    #[config(default = 512)]
    pub d_ff: usize,
    /// Rows of the learnt positional tables (default 100, the authors' `max_seq_len`).
    #[config(default = 100)]
    pub max_seq_len: usize,
    /// Dropout probability in attention outputs and feed-forward (default 0).
    #[config(default = 0.0)]
    pub dropout: f64,
}

impl TransMatchConfig {
    /// method.md, "Architecture (paper configuration)": L = 32, d = 64, 8 + 8 layers, 4 heads,
    /// feed-forward 512, positional tables of 100 rows, dropout 0.
    pub fn paper() -> Self {
        TransMatchConfig::new()
    }

    /// Width of one attention head, `d_model / n_heads`.
    pub fn d_head(&self) -> usize {
        self.d_model / self.n_heads
    }

    /// Widths of the point embedder after its 3 inputs: `d/8, d/4, d/2, d` (3→8→16→32→64 at d = 64).
    pub fn embedder_widths(&self) -> Vec<usize> {
        [8, 4, 2, 1].iter().map(|&k| (self.d_model / k).max(1)).collect()
    }

    /// Widths of the output MLP after its `d` inputs: `3d/4, 3d/8, 3d/16, 3d/32, 3`
    /// (64→48→24→12→6→3 at d = 64).
    pub fn out_widths(&self) -> Vec<usize> {
        let mut w: Vec<usize> = [4, 8, 16, 32].iter().map(|&k| (3 * self.d_model / k).max(1)).collect();
        w.push(3);
        w
    }

    /// Checks the sizes fit together.
    ///
    /// # Errors
    /// A sentence naming the first inconsistent field.
    pub fn check(&self) -> Result<(), String> {
        if self.n_heads == 0 || self.d_model % self.n_heads != 0 {
            return Err(format!("d_model {} is not a multiple of n_heads {}", self.d_model, self.n_heads));
        }
        if self.n_latents == 0 || self.n_latents > self.max_seq_len {
            return Err(format!("n_latents {} must be in 1..={} (max_seq_len)", self.n_latents, self.max_seq_len));
        }
        if self.d_model < 8 {
            return Err(format!("d_model {} is below the minimum of 8", self.d_model));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout {} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }

    /// Builds a randomly initialised network on `device`.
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
