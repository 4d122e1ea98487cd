//! Supervised training of LinInv in the authors' two stages, on a set whose shapes correspond
//! by index (a generated set, or a folder of shapes with one point count). Each step draws
//! `batch_size` pairs of different shapes and one random subset of `points` indices shared by
//! the pair (so rows correspond), turns each shape at random about the up axis and normalises it
//! as inference does. Steps `1..=basis_steps` train the basis network by
//! [`basis_loss`](crate::linalg::basis_loss); the following `descriptor_steps` train the
//! descriptor network by [`descriptor_loss`](crate::linalg::descriptor_loss) with the basis
//! fixed. Each stage has its own warm-up and cosine decay. Batches are a pure function of
//! (seed, step), checkpoints are atomic, and a resumed run continues exactly. The run directory
//! is [`tm_train::network_run`]'s.
use std::path::{Path, PathBuf};

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tm_eval::report::{evaluate_loaded, load_pairs, Method, MethodKind};
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::{rotate_all, rotation, Axis};
use tm_geom::sampling::mix_seed;
use tm_geom::Point;
use tm_model::bridge::batch_to_tensor;
use tm_train::data::Shapes;
use tm_train::network_run::{read_config, run_network, NetworkProgress, NetworkRun, NetworkSummary, RunSettings};

use crate::linalg::{basis_loss, descriptor_loss};
use crate::matcher::{LinInvMatcher, MatchOptions};
use crate::{LinInv, LinInvConfig, LinInvError, LinInvModel};

/// A training run (TOML; relative paths are taken relative to the file).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LinInvTrainConfig {
    /// The training set.
    pub data: PathBuf,
    /// Where checkpoints, the log and the weights go.
    pub run_dir: PathBuf,
    /// Steps of the basis stage.
    pub basis_steps: usize,
    /// Steps of the descriptor stage that follows.
    pub descriptor_steps: usize,
    /// Pairs per step.
    pub batch_size: usize,
    /// Points of each shape (one index subset per pair).
    pub points: usize,
    /// Peak learning rate of each stage (Adam).
    pub lr: f64,
    /// Linear warm-up steps at the start of each stage, then cosine decay to 1 % of `lr`.
    pub warmup: usize,
    /// Random turn of each shape about the up axis, ± degrees.
    pub rotation_degrees: f32,
    /// Seed of the initialisation and of every batch.
    pub seed: u64,
    /// Network widths.
    pub network: LinInvConfig,
    /// Minutes between checkpoints.
    pub checkpoint_minutes: f64,
    /// Steps between validations in the descriptor stage (0: none).
    pub validate_every: usize,
    /// Pair set for validation (mean geodesic error); `best.safetensors` follows it.
    pub validation_set: Option<PathBuf>,
    /// Pairs of the validation set used.
    pub validation_pairs: usize,
}

impl Default for LinInvTrainConfig {
    fn default() -> Self {
        LinInvTrainConfig {
            data: PathBuf::from("data/train"),
            run_dir: PathBuf::from("runs/lininv"),
            basis_steps: 3000,
            descriptor_steps: 3000,
            batch_size: 8,
            points: 1000,
            lr: 1e-3,
            warmup: 100,
            rotation_degrees: 15.0,
            seed: 1,
            network: LinInvConfig::default(),
            checkpoint_minutes: 5.0,
            validate_every: 500,
            validation_set: None,
            validation_pairs: 8,
        }
    }
}

impl LinInvTrainConfig {
    /// Reads a TOML file.
    ///
    /// # Errors
    /// Unreadable file, unknown keys, bad values.
    pub fn from_file(path: &Path) -> Result<LinInvTrainConfig, LinInvError> {
        let c: LinInvTrainConfig = read_config(path, |c: &mut LinInvTrainConfig| {
            let mut paths = vec![&mut c.data, &mut c.run_dir];
            paths.extend(c.validation_set.as_mut());
            paths
        })?;
        c.check().map_err(|e| LinInvError::Config(format!("{}: {e}", path.display())))?;
        Ok(c)
    }

    /// Refuses values that cannot train.
    ///
    /// # Errors
    /// A sentence naming the key.
    pub fn check(&self) -> Result<(), String> {
        if self.basis_steps + self.descriptor_steps == 0 || self.batch_size == 0 {
            return Err("basis_steps + descriptor_steps and batch_size must be positive".into());
        }
        if self.points < 2 * self.network.descriptors {
            return Err(format!("points ({}) must be at least twice the descriptors ({})", self.points, self.network.descriptors));
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && (0.0..=180.0).contains(&self.rotation_degrees)) {
            return Err("lr must be a positive number and rotation_degrees within 0–180".into());
        }
        if !(self.checkpoint_minutes > 0.0) {
            return Err("checkpoint_minutes must be positive".into());
        }
        self.network.check()?;
        tm_geom::memory::check(
            &format!("a training step of {} pairs × {} points", self.batch_size, self.points),
            self.step_bytes(),
            "lower batch_size, points, basis, descriptors or the widths",
        )
    }

    /// Bytes a training step holds at its peak, roughly: both shapes of each pair through both
    /// networks, activations kept for the backward pass and their gradients, the per-pair
    /// k × k and q × k systems, plus the weights and Adam's two moments.
    pub fn step_bytes(&self) -> u128 {
        let n = &self.network;
        let b = self.batch_size as u128;
        let systems = b * 2 * (n.basis as u128) * (n.basis + n.descriptors) as u128;
        2 * 4 * (b * 2 * self.points as u128 * n.widths_per_point() + systems) + 16 * n.parameters()
    }

    /// All steps of both stages.
    pub fn steps(&self) -> usize {
        self.basis_steps + self.descriptor_steps
    }

    /// Whether step `step` (0-based) trains the basis network.
    pub fn is_basis_step(&self, step: usize) -> bool {
        step < self.basis_steps
    }

    /// Learning rate of step `step` (0-based), each stage with its own schedule.
    pub fn lr_at(&self, step: usize) -> f64 {
        let (s, n) = if self.is_basis_step(step) { (step, self.basis_steps) } else { (step - self.basis_steps, self.descriptor_steps) };
        let warm = if s < self.warmup { (s + 1) as f64 / self.warmup as f64 } else { 1.0 };
        let t = (s.saturating_sub(self.warmup) as f64 / n.saturating_sub(self.warmup).max(1) as f64).min(1.0);
        self.lr * warm * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
    }
}

/// One prepared batch of pairs whose rows correspond, both `[b, points, 3]` in their model frames.
struct Batch {
    a: Vec<Vec<Point>>,
    b: Vec<Vec<Point>>,
}

fn make_batch(shapes: &Shapes, cfg: &LinInvTrainConfig, step: usize) -> Batch {
    let max_angle = cfg.rotation_degrees.to_radians();
    let pairs: Vec<(Vec<Point>, Vec<Point>)> = (0..cfg.batch_size)
        .into_par_iter()
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(cfg.seed, (step as u64) << 8 | k as u64));
            let ia = rng.random_range(0..shapes.len());
            let ib = if shapes.len() > 1 { (ia + rng.random_range(1..shapes.len())) % shapes.len() } else { ia };
            let (sa, sb) = (shapes.points(ia), shapes.points(ib));
            let ids = tm_geom::sampling::random_subset(sa.len(), cfg.points.min(sa.len()), &mut rng);
            let mut side = |shape: &[Point]| {
                let mut p: Vec<Point> = ids.iter().map(|&i| shape[i]).collect();
                if max_angle > 0.0 {
                    rotate_all(&mut p, &rotation(Axis::Y, rng.random_range(-max_angle..max_angle)));
                }
                // Shapes::open refused sets with flat or non-finite shapes.
                Frame::fit(&p, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).expect("checked shapes normalise").to_model(&p)
            };
            let a = side(&sa);
            (a, side(&sb))
        })
        .collect();
    let (a, b) = pairs.into_iter().unzip();
    Batch { a, b }
}

/// The loss of the stage `basis` says, `[1]`, on the autodiff device `ad` (`device` its
/// inner one). In the descriptor stage the bases come from a plain forward pass on `device`:
/// fixed values, no graph kept.
fn batch_loss(net: &LinInv, batch: &Batch, basis: bool, ad: &Device, device: &Device) -> Tensor<1> {
    let as_tensor = |v: &[Vec<Point>], d: &Device| batch_to_tensor(&v.iter().map(Vec::as_slice).collect::<Vec<_>>(), d);
    let (a, b) = (as_tensor(&batch.a, ad), as_tensor(&batch.b, ad));
    if basis {
        basis_loss(net.basis.forward(a), net.basis.forward(b.clone()), b)
    } else {
        let fixed = net.basis.valid();
        let phi = |x: &[Vec<Point>]| Tensor::<3>::from_data(fixed.forward(as_tensor(x, device)).into_data(), ad);
        descriptor_loss(phi(&batch.a), phi(&batch.b), net.descriptors.forward(a), net.descriptors.forward(b))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Key {
    basis_steps: usize,
    network: LinInvConfig,
}

/// The run [`train`] hands to the shared loop.
struct LinInvRun<'a> {
    cfg: &'a LinInvTrainConfig,
    shapes: Shapes,
    validation: Vec<tm_eval::report::LoadedPair>,
    device: Device,
}

impl LinInvRun<'_> {
    fn model(&self, net: &LinInv) -> LinInvModel {
        LinInvModel { net: net.valid(), config: self.cfg.network.clone() }
    }
}

impl NetworkRun for LinInvRun<'_> {
    type Net = LinInv;
    type Key = Key;
    type Error = LinInvError;

    fn settings(&self) -> RunSettings {
        RunSettings {
            run_dir: self.cfg.run_dir.clone(),
            steps: self.cfg.steps(),
            seed: self.cfg.seed,
            checkpoint_minutes: self.cfg.checkpoint_minutes,
            validate_every: self.cfg.validate_every,
            config_toml: toml::to_string(self.cfg).expect("the config serialises"),
        }
    }

    fn key(&self) -> Key {
        Key { basis_steps: self.cfg.basis_steps, network: self.cfg.network.clone() }
    }

    fn init(&self, device: &Device) -> LinInv {
        self.cfg.network.init(device)
    }

    fn save(&self, net: &LinInv, path: &Path) -> Result<(), LinInvError> {
        self.model(net).save(path)
    }

    fn lr(&self, step: usize) -> f64 {
        self.cfg.lr_at(step)
    }

    fn loss(&self, net: &LinInv, step: usize, device: &Device) -> Tensor<1> {
        batch_loss(net, &make_batch(&self.shapes, self.cfg, step), self.cfg.is_basis_step(step), device, &self.device)
    }

    /// Validates in the descriptor stage only (the basis alone matches nothing).
    fn validate(&self, net: &LinInv, done: usize) -> Result<Option<f32>, LinInvError> {
        if self.validation.is_empty() || done <= self.cfg.basis_steps {
            return Ok(None);
        }
        let matcher =
            LinInvMatcher::new(self.model(net), self.device.clone(), MatchOptions { seed: self.cfg.seed, ..MatchOptions::default() });
        let set_path = self.cfg.validation_set.as_deref().unwrap_or(Path::new(""));
        let report = evaluate_loaded(&Method::Learned(MethodKind::LinInv, Box::new(matcher)), set_path, &self.validation, Axis::Y)?;
        Ok(Some(report.mean_geodesic_error))
    }
}

/// Trains (or, with `resume`, continues) the run `cfg` describes on `device` for at most
/// `max_steps` more steps (all of them when `None`); writes checkpoints, `log.jsonl`,
/// `best.safetensors` (when validating) and `last.safetensors` (see [`run_network`]).
///
/// # Errors
/// Bad data, a run directory that holds another run (without `resume`) or none (with it),
/// divergence, I/O.
pub fn train(
    cfg: &LinInvTrainConfig,
    device: &Device,
    resume: bool,
    max_steps: Option<usize>,
    progress: &mut dyn NetworkProgress,
) -> Result<NetworkSummary, LinInvError> {
    let shapes = Shapes::open(&cfg.data)?;
    if let Some(why) = shapes.correspondence_problem().or_else(|| (shapes.len() < 2).then(|| "fewer than two shapes".to_string())) {
        return Err(LinInvError::Config(format!(
            "{}: {why}; LinInv trains on at least two shapes in correspondence (a generated set, or shapes of one template)",
            cfg.data.display()
        )));
    }
    let validation = match (&cfg.validation_set, cfg.validate_every) {
        (Some(v), n) if n > 0 => load_pairs(v, cfg.validation_pairs.max(1))?,
        _ => Vec::new(),
    };
    run_network(&LinInvRun { cfg, shapes, validation, device: device.clone() }, device, resume, max_steps, progress)
}
