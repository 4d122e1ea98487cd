//! The run configuration: a TOML file whose every key can be overridden by a CLI flag.
//! Missing keys take the paper's defaults (docs/method.md); unknown keys are an error.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tm_model::TransMatchConfig;

use crate::TrainError;

/// docs/method.md: Adam learning rate.
pub const PAPER_LR: f64 = 1e-4;
/// docs/method.md: Adam epsilon.
pub const PAPER_EPS: f32 = 1e-9;
/// docs/method.md: batch of 16 shapes = 8 (target, source) pairs.
pub const PAPER_BATCH: usize = 16;
/// docs/method.md: 1000-point samplings.
pub const PAPER_POINTS: usize = 1000;

/// Largest weight of the Chamfer or cycle term: far above any useful balance, below the weights
/// (1e30) whose loss overflows and whose updates are all dropped.
pub const MAX_LOSS_WEIGHT: f32 = 1000.0;

/// Training loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    /// Squared L2 against the target in correspondence, summed (docs/method.md).
    Supervised,
    /// Symmetric Chamfer (no correspondence needed).
    Chamfer,
    /// `supervised + chamfer_weight · chamfer`.
    Mixed,
}

/// Learning-rate schedule after the warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// Constant.
    Constant,
    /// Cosine decay to 1 % of the base rate at the last step.
    Cosine,
}

/// Another training source mixed into [`TrainConfig::data`]: each pair of a batch is drawn
/// from one source (its shapes correspond among themselves only), this source for `share` of
/// the pairs; `data` takes the remaining share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixSource {
    /// A `data generate --kind train` directory or a folder of shapes.
    pub data: PathBuf,
    /// Share of the pairs drawn from it, in (0, 1).
    pub share: f64,
}

/// Every setting of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Training data: a `data generate --kind train` directory, or a folder of shapes.
    pub data: PathBuf,
    /// Run directory (config copy, log, checkpoints, loss curve).
    pub run_dir: PathBuf,
    /// Optimiser steps.
    pub steps: usize,
    /// Shapes per batch; half are targets, half sources (16 = 8 pairs).
    pub batch_size: usize,
    /// Points per training cloud.
    pub points: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam β1.
    pub beta1: f32,
    /// Adam β2.
    pub beta2: f32,
    /// Adam ε.
    pub eps: f32,
    /// Seed of initialisation and data order.
    pub seed: u64,
    /// Loss.
    pub loss: LossKind,
    /// Weight of the Chamfer term in `mixed`.
    pub chamfer_weight: f32,
    /// Weight of the cycle-consistency term, added to any loss: the registered source is
    /// registered back onto the source and must land on its own points (squared L2 summed over
    /// points, like the supervised loss). Keeps an unsupervised (Chamfer) run from sliding points
    /// along the target. 0: off.
    pub cycle_weight: f32,
    /// Latent probes.
    pub latents: usize,
    /// Model width.
    pub width: usize,
    /// Encoder and decoder layers (each).
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Validate every this many steps (0 = never).
    pub validate_every: usize,
    /// Pair set (authors' layout) for the validation geodesic error.
    pub validation_set: Option<PathBuf>,
    /// Pairs of the validation set used.
    pub validation_pairs: usize,
    /// Fraction of the training shapes held out for the validation loss.
    pub holdout: f64,
    /// `cpu`, `cuda` or `wgpu`.
    pub device: String,
    /// Linear warm-up steps.
    pub warmup: usize,
    /// Schedule after warm-up.
    pub schedule: Schedule,
    /// Clip the gradient norm to this value (none if absent).
    pub clip: Option<f32>,
    /// Random rotation about the up axis.
    pub rotate: bool,
    /// Range of that rotation: uniform in ±this many degrees (docs/method.md: 180).
    pub rotation_degrees: f32,
    /// Minutes between checkpoints.
    pub checkpoint_minutes: f64,
    /// Also checkpoint every this many steps (0 = by time only).
    pub checkpoint_every: usize,
    /// Log every this many steps.
    pub log_every: usize,
    /// Start from these weights (our safetensors) instead of a random init.
    pub init: Option<PathBuf>,
    /// Multiplies every weight matrix of the random init (1 = Burn's/PyTorch's default). A
    /// default-initialised network is almost constant over points; a larger gain gets training
    /// off that plateau sooner.
    pub init_gain: f32,
    /// Multiplies, at a random init, the weights that end each residual branch (the linear after
    /// every cross-attention and the feed-forward's second linear). Below 1, every layer starts
    /// close to the identity, so per-point information is not washed out by the near-constant
    /// attention outputs of an untrained network (a Fixup/ReZero-style init; 1 = default init).
    pub residual_gain: f32,
    /// Other sources mixed into `data` (TOML `[[mix]]` tables with `data` and `share`).
    pub mix: Vec<MixSource>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        let paper = TransMatchConfig::paper();
        TrainConfig {
            data: PathBuf::from("data/train"),
            run_dir: PathBuf::from("runs/default"),
            steps: 100_000,
            batch_size: PAPER_BATCH,
            points: PAPER_POINTS,
            lr: PAPER_LR,
            beta1: 0.9,
            beta2: 0.999,
            eps: PAPER_EPS,
            seed: 0,
            loss: LossKind::Supervised,
            chamfer_weight: 1.0,
            cycle_weight: 0.0,
            latents: paper.n_latents,
            width: paper.d_model,
            layers: paper.n_encoder_layers,
            heads: paper.n_heads,
            ff: paper.d_ff,
            validate_every: 500,
            validation_set: None,
            validation_pairs: 16,
            holdout: 0.05,
            device: "cpu".into(),
            warmup: 0,
            schedule: Schedule::Constant,
            clip: None,
            rotate: true,
            rotation_degrees: 180.0,
            checkpoint_minutes: 5.0,
            checkpoint_every: 0,
            log_every: 10,
            init: None,
            init_gain: 1.0,
            residual_gain: 1.0,
            mix: Vec::new(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML file (relative paths inside it are taken relative to the file).
    ///
    /// # Errors
    /// Unreadable file, bad TOML, unknown keys.
    pub fn from_file(path: &Path) -> Result<TrainConfig, TrainError> {
        crate::network_run::read_config(path, |c: &mut TrainConfig| {
            let mut paths = vec![&mut c.data, &mut c.run_dir];
            paths.extend([&mut c.validation_set, &mut c.init].into_iter().flatten());
            paths.extend(c.mix.iter_mut().map(|m| &mut m.data));
            paths
        })
    }

    /// Rotation augmentation range in degrees (0 when `rotate` is off).
    pub fn rotation(&self) -> f32 {
        if self.rotate {
            self.rotation_degrees
        } else {
            0.0
        }
    }

    /// The network configuration.
    pub fn model_config(&self) -> TransMatchConfig {
        TransMatchConfig::new()
            .with_n_latents(self.latents)
            .with_d_model(self.width)
            .with_n_encoder_layers(self.layers)
            .with_n_decoder_layers(self.layers)
            .with_n_heads(self.heads)
            .with_d_ff(self.ff)
    }

    /// Rejects settings that cannot run.
    ///
    /// # Errors
    /// The first problem found.
    pub fn check(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.batch_size < 2 || !self.batch_size.is_multiple_of(2) {
            return bad(format!("batch_size {} must be even and ≥ 2 (half targets, half sources)", self.batch_size));
        }
        if self.points < 16 {
            return bad(format!("points {} must be at least 16", self.points));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad(format!("lr {} must be positive", self.lr));
        }
        if !(0.0..0.9).contains(&self.holdout) {
            return bad(format!("holdout {} must be in [0, 0.9)", self.holdout));
        }
        if self.steps == 0 {
            return bad("steps must be at least 1".into());
        }
        for (key, v, ok) in [
            ("beta1", self.beta1 as f64, (0.0..1.0).contains(&self.beta1)),
            ("beta2", self.beta2 as f64, (0.0..1.0).contains(&self.beta2)),
            ("eps", self.eps as f64, self.eps > 0.0 && self.eps.is_finite()),
            ("chamfer_weight", self.chamfer_weight as f64, (0.0..=MAX_LOSS_WEIGHT).contains(&self.chamfer_weight)),
            ("cycle_weight", self.cycle_weight as f64, (0.0..=MAX_LOSS_WEIGHT).contains(&self.cycle_weight)),
            ("rotation_degrees", self.rotation_degrees as f64, (0.0..=180.0).contains(&self.rotation_degrees)),
            ("checkpoint_minutes", self.checkpoint_minutes, self.checkpoint_minutes > 0.0 && self.checkpoint_minutes <= 1e6),
            ("init_gain", self.init_gain as f64, self.init_gain > 0.0 && self.init_gain.is_finite()),
            ("residual_gain", self.residual_gain as f64, self.residual_gain >= 0.0 && self.residual_gain.is_finite()),
        ] {
            if !ok {
                return bad(format!(
                    "{key} = {v} is out of range (beta1/beta2 in [0, 1), eps > 0, chamfer_weight/cycle_weight in [0, {MAX_LOSS_WEIGHT}], rotation_degrees in [0, 180], checkpoint_minutes > 0)"
                ));
            }
        }
        if let Some(c) = self.clip {
            if !(c > 0.0 && c.is_finite()) {
                return bad(format!("clip = {c} must be a positive number (leave it out for no clipping)"));
            }
        }
        for m in &self.mix {
            if !(m.share > 0.0 && m.share < 1.0) {
                return bad(format!("mix source {}: share = {} must be in (0, 1)", m.data.display(), m.share));
            }
        }
        let mixed: f64 = self.mix.iter().map(|m| m.share).sum();
        if mixed >= 1.0 {
            return bad(format!(
                "the mix sources' shares add up to {mixed}, leaving nothing for data {}; they must add up to less than 1",
                self.data.display()
            ));
        }
        self.model_config().check().map_err(TrainError::Config)?;
        tm_geom::memory::check(
            &format!("a training step of {} shapes × {} points", self.batch_size, self.points),
            self.step_bytes(),
            "lower batch_size or points",
        )
        .map_err(TrainError::Config)
    }

    /// Bytes a training step holds at its peak, roughly: every layer keeps, for each point of
    /// the batch, its input, attention and feed-forward activations for the backward pass
    /// (`8·width + 2·ff + 2·heads·latents` floats), the cycle term a second pass of them; plus
    /// the weights and Adam's two moments.
    pub fn step_bytes(&self) -> u128 {
        let per_point = (8 * self.width + 2 * self.ff + 2 * self.heads * self.latents) as u128;
        let passes = if self.cycle_weight > 0.0 { 2 } else { 1 };
        let acts = 4 * passes * self.batch_size as u128 * self.points as u128 * 2 * self.layers as u128 * per_point;
        let (d, f) = (self.width as u128, self.ff as u128);
        acts + 16 * 2 * self.layers as u128 * (9 * d * d + 2 * d * f)
    }

    /// The settings of `self` that differ from `earlier`'s and would change the batches or the
    /// updates of a resumed run (data, batch, points, optimiser, loss, augmentation, seed); the
    /// step count, validation, checkpointing and the device may change.
    pub fn resume_differences(&self, earlier: &TrainConfig) -> Vec<String> {
        let same_path = |a: &Path, b: &Path| a == b || matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y);
        let mut out = Vec::new();
        let mut differ = |key: &str, was: String, now: String| {
            if was != now {
                out.push(format!("{key} {now} (the run has {was})"));
            }
        };
        if !same_path(&self.data, &earlier.data) {
            differ("data", earlier.data.display().to_string(), self.data.display().to_string());
        }
        let mix = |c: &TrainConfig| c.mix.iter().map(|m| format!("{}:{}", m.data.display(), m.share)).collect::<Vec<_>>().join(",");
        if self.mix.len() != earlier.mix.len()
            || self.mix.iter().zip(&earlier.mix).any(|(a, b)| a.share != b.share || !same_path(&a.data, &b.data))
        {
            differ("mix", mix(earlier), mix(self));
        }
        differ("batch_size", earlier.batch_size.to_string(), self.batch_size.to_string());
        differ("points", earlier.points.to_string(), self.points.to_string());
        differ("lr", earlier.lr.to_string(), self.lr.to_string());
        differ("beta1", earlier.beta1.to_string(), self.beta1.to_string());
        differ("beta2", earlier.beta2.to_string(), self.beta2.to_string());
        differ("eps", earlier.eps.to_string(), self.eps.to_string());
        differ("seed", earlier.seed.to_string(), self.seed.to_string());
        differ("loss", format!("{:?}", earlier.loss), format!("{:?}", self.loss));
        differ("chamfer_weight", earlier.chamfer_weight.to_string(), self.chamfer_weight.to_string());
        differ("cycle_weight", earlier.cycle_weight.to_string(), self.cycle_weight.to_string());
        differ("warmup", earlier.warmup.to_string(), self.warmup.to_string());
        differ("schedule", format!("{:?}", earlier.schedule), format!("{:?}", self.schedule));
        differ("clip", format!("{:?}", earlier.clip), format!("{:?}", self.clip));
        differ("rotate", earlier.rotate.to_string(), self.rotate.to_string());
        differ("rotation_degrees", earlier.rotation_degrees.to_string(), self.rotation_degrees.to_string());
        differ("holdout", earlier.holdout.to_string(), self.holdout.to_string());
        out
    }

    /// Every source with its share of the pairs: `data` first, then the `mix` sources.
    pub fn sources(&self) -> Vec<(&Path, f64)> {
        let rest = 1.0 - self.mix.iter().map(|m| m.share).sum::<f64>();
        std::iter::once((self.data.as_path(), rest)).chain(self.mix.iter().map(|m| (m.data.as_path(), m.share))).collect()
    }

    /// Learning rate at `step` (0-based): linear warm-up, then the schedule.
    pub fn lr_at(&self, step: usize) -> f64 {
        let warm = if self.warmup > 0 && step < self.warmup { (step + 1) as f64 / self.warmup as f64 } else { 1.0 };
        let after = match self.schedule {
            Schedule::Constant => 1.0,
            Schedule::Cosine => {
                let span = self.steps.saturating_sub(self.warmup).max(1) as f64;
                let t = (step.saturating_sub(self.warmup) as f64 / span).min(1.0);
                0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        };
        self.lr * warm * after
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_refused_and_missing_ones_default() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "steps = 5\nlr = 0.001\n").unwrap();
        let c = TrainConfig::from_file(&p).unwrap();
        assert_eq!(c.steps, 5);
        assert_eq!(c.batch_size, 16);
        assert_eq!(c.eps, 1e-9);
        std::fs::write(&p, "stepz = 5\n").unwrap();
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("stepz"), "{e}");
        // Mix sources: paths relative to the file, round-trip through the run's config copy.
        std::fs::write(&p, "data = \"a\"\nsteps = 5\n[[mix]]\ndata = \"b\"\nshare = 0.4\n").unwrap();
        let c = TrainConfig::from_file(&p).unwrap();
        assert_eq!(c.mix, vec![MixSource { data: dir.path().join("b"), share: 0.4 }]);
        let s = c.sources();
        assert_eq!((s[0].0, s[1].0), (dir.path().join("a").as_path(), dir.path().join("b").as_path()));
        assert!((s[0].1 - 0.6).abs() < 1e-12 && s[1].1 == 0.4);
        let text = toml::to_string(&c).unwrap();
        assert_eq!(toml::from_str::<TrainConfig>(&text).unwrap(), c, "{text}");
        std::fs::write(&p, "[[mix]]\ndata = \"b\"\nweight = 0.4\n").unwrap();
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("weight"), "{e}");
    }

    #[test]
    fn out_of_range_settings_are_refused_by_name() {
        for (key, cfg) in [
            ("checkpoint_minutes", TrainConfig { checkpoint_minutes: -1.0, ..Default::default() }),
            ("checkpoint_minutes", TrainConfig { checkpoint_minutes: f64::NAN, ..Default::default() }),
            ("rotation_degrees", TrainConfig { rotation_degrees: f32::NAN, ..Default::default() }),
            ("beta1", TrainConfig { beta1: 2.0, ..Default::default() }),
            ("clip", TrainConfig { clip: Some(-1.0), ..Default::default() }),
            ("d_model", TrainConfig { width: 1_000_000, ..Default::default() }),
            ("cycle_weight", TrainConfig { cycle_weight: 1e30, ..Default::default() }),
            // A step far larger than any machine's memory is refused before anything is allocated.
            ("needs about", TrainConfig { batch_size: 100_000_000, ..Default::default() }),
            ("share", TrainConfig { mix: vec![MixSource { data: "b".into(), share: 1.5 }], ..Default::default() }),
            (
                "add up to",
                TrainConfig {
                    mix: vec![MixSource { data: "b".into(), share: 0.5 }, MixSource { data: "c".into(), share: 0.5 }],
                    ..Default::default()
                },
            ),
        ] {
            let e = cfg.check().unwrap_err().to_string();
            assert!(e.contains(key), "{key}: {e}");
        }
        assert!(TrainConfig::default().check().is_ok());
    }

    #[test]
    fn a_resume_names_the_settings_that_changed() {
        let run = TrainConfig::default();
        assert!(TrainConfig { steps: 99, validate_every: 7, ..run.clone() }.resume_differences(&run).is_empty());
        let d = TrainConfig { batch_size: 8, lr: 0.5, ..run.clone() }.resume_differences(&run);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(d[0].starts_with("batch_size 8 (the run has 16)") && d[1].starts_with("lr 0.5"), "{d:?}");
    }

    #[test]
    fn schedule_warms_up_and_decays() {
        let c = TrainConfig { steps: 100, warmup: 10, schedule: Schedule::Cosine, lr: 1.0, ..Default::default() };
        assert!((c.lr_at(0) - 0.1).abs() < 1e-12);
        assert!((c.lr_at(10) - 1.0).abs() < 1e-9);
        assert!((c.lr_at(99) - 0.01).abs() < 1e-3);
        assert!(c.lr_at(50) < c.lr_at(20));
    }
}
