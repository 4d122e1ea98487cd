//! Sizes of the network; the defaults are the paper's configuration (docs/method.md).
use burn::prelude::*;

/// Largest sizes a configuration may ask for (a checkpoint's metadata or a training flag):
/// far above any useful network, far below an allocation that would abort the process.
pub const LIMITS: SizeLimits =
    SizeLimits { d_model: 4096, layers: 128, heads: 256, d_ff: 65_536, latents_or_rows: 65_536, parameters: 100_000_000 };

/// See [`LIMITS`].
#[derive(Debug, Clone, Copy)]
pub struct SizeLimits {
    /// Width.
    pub d_model: usize,
    /// Encoder or decoder layers.
    pub layers: usize,
    /// Heads.
    pub heads: usize,
    /// Feed-forward width.
    pub d_ff: usize,
    /// Latents and positional rows.
    pub latents_or_rows: usize,
    /// Parameters in all.
    pub parameters: usize,
}

/// Configuration of [`crate::TransMatch`]. Every size of docs/method.md is a field.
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
    /// docs/method.md, "Architecture (paper configuration)": L = 32, d = 64, 8 + 8 layers, 4 heads,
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
        if self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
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
        let l = LIMITS;
        for (name, v, max) in [
            ("d_model", self.d_model, l.d_model),
            ("n_encoder_layers", self.n_encoder_layers, l.layers),
            ("n_decoder_layers", self.n_decoder_layers, l.layers),
            ("n_heads", self.n_heads, l.heads),
            ("d_ff", self.d_ff, l.d_ff),
            ("n_latents", self.n_latents, l.latents_or_rows),
            ("max_seq_len", self.max_seq_len, l.latents_or_rows),
        ] {
            if v > max {
                return Err(format!("{name} {v} is above the limit of {max}"));
            }
        }
        if self.d_ff == 0 {
            return Err("d_ff must be at least 1".into());
        }
        // Per layer: 2 attentions (4 d² each), a linear (d²), the feed-forward (2 d·d_ff).
        let (d, f) = (self.d_model as u128, self.d_ff as u128);
        let per_layer = 9 * d * d + 2 * d * f;
        let total = per_layer * (self.n_encoder_layers + self.n_decoder_layers) as u128 + (self.n_latents + self.max_seq_len) as u128 * d;
        if total > l.parameters as u128 {
            return Err(format!("about {total} parameters, above the limit of {}", l.parameters));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_bounded_before_anything_is_allocated() {
        assert!(TransMatchConfig::paper().check().is_ok());
        let huge = TransMatchConfig::new().with_d_model(1_000_000).with_n_heads(4);
        assert!(huge.check().unwrap_err().contains("d_model 1000000"), "{:?}", huge.check());
        let deep = TransMatchConfig::new().with_n_encoder_layers(100_000_000);
        assert!(deep.check().unwrap_err().contains("n_encoder_layers"));
        let latents = TransMatchConfig::new().with_n_latents(100_000_000_000).with_max_seq_len(100_000_000_000);
        assert!(latents.check().is_err());
        // Within every single bound, but too many parameters together.
        let wide = TransMatchConfig::new().with_d_model(4096).with_d_ff(65_536).with_n_encoder_layers(128).with_n_decoder_layers(128);
        assert!(wide.check().unwrap_err().contains("parameters"));
    }
}
