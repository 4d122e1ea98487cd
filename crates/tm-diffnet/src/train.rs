//! Supervised training of DiffNet on a set whose shapes correspond by index (a generated set, or
//! a folder of shapes of one template), as the authors train it: the loss is the mean squared
//! difference between the predicted functional map and the ground-truth one.
//!
//! Each of the first `shapes` shapes is read once at its own seeded random subset of `points`
//! indices and normalised as inference does; its operators (eigenbasis, mass, gradient, HKS)
//! are computed then and kept for the whole run, since they are the expensive part. Each step
//! draws `batch_size` pairs of different shapes; the ground truth of A's point (index p of the
//! set) is B's sampled point nearest to B's point p, and with `xyz` input each shape is turned at
//! random about the up axis (the operators do not change under the turn). Batches are a pure
//! function of (seed, step), checkpoints are atomic, a resumed run continues exactly; the run
//! directory is [`tm_train::network_run`]'s.
use std::path::{Path, PathBuf};

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tm_eval::report::{evaluate_loaded, load_pairs, Method, MethodKind};
use tm_geom::rigid::{rotate_all, rotation, Axis};
use tm_geom::sampling::mix_seed;
use tm_geom::spatial::PointIndex;
use tm_geom::Point;
use tm_train::data::Shapes;
use tm_train::network_run::{read_config, run_network, NetworkProgress, NetworkRun, NetworkSummary, RunSettings};

use crate::fmap::{functional_map, map_loss, spectral};
use crate::matcher::{prepare, DiffNetMatcher, Prepared};
use crate::model::{Batch, DiffNetConfig, DiffusionNet, InputFeatures};
use crate::operators::CLOUD_GRADIENT_NEIGHBOURS;
use crate::{DiffNetError, DiffNetModel};

/// A training run (TOML; relative paths are taken relative to the file).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DiffNetTrainConfig {
    /// The training set.
    pub data: PathBuf,
    /// Where checkpoints, the log and the weights go.
    pub run_dir: PathBuf,
    /// Shapes of the set used (each one's operators are kept in memory).
    pub shapes: usize,
    /// Steps.
    pub steps: usize,
    /// Pairs per step.
    pub batch_size: usize,
    /// Points each shape is read at.
    pub points: usize,
    /// Peak learning rate (Adam).
    pub lr: f64,
    /// Linear warm-up steps, then cosine decay to 1 % of `lr`.
    pub warmup: usize,
    /// Random turn of each shape about the up axis, ± degrees (xyz input).
    pub rotation_degrees: f32,
    /// Seed of the initialisation, the samples and every batch.
    pub seed: u64,
    /// Network widths and the map's settings.
    pub network: DiffNetConfig,
    /// Minutes between checkpoints.
    pub checkpoint_minutes: f64,
    /// Steps between validations (0: none).
    pub validate_every: usize,
    /// Pair set for validation (mean geodesic error); `best.safetensors` follows it.
    pub validation_set: Option<PathBuf>,
    /// Pairs of the validation set used.
    pub validation_pairs: usize,
}

impl Default for DiffNetTrainConfig {
    fn default() -> Self {
        DiffNetTrainConfig {
            data: PathBuf::from("data/train"),
            run_dir: PathBuf::from("runs/diffnet"),
            shapes: 2000,
            steps: 4000,
            batch_size: 4,
            points: 1000,
            lr: 1e-3,
            warmup: 100,
            rotation_degrees: 15.0,
            seed: 1,
            network: DiffNetConfig::default(),
            checkpoint_minutes: 5.0,
            validate_every: 500,
            validation_set: None,
            validation_pairs: 8,
        }
    }
}

impl DiffNetTrainConfig {
    /// Reads a TOML file.
    ///
    /// # Errors
    /// Unreadable file, unknown keys, bad values.
    pub fn from_file(path: &Path) -> Result<DiffNetTrainConfig, DiffNetError> {
        let c: DiffNetTrainConfig = read_config(path, |c: &mut DiffNetTrainConfig| {
            let mut paths = vec![&mut c.data, &mut c.run_dir];
            paths.extend(c.validation_set.as_mut());
            paths
        })?;
        c.check().map_err(|e| DiffNetError::Config(format!("{}: {e}", path.display())))?;
        Ok(c)
    }

    /// Refuses values that cannot train.
    ///
    /// # Errors
    /// A sentence naming the key.
    pub fn check(&self) -> Result<(), String> {
        if self.steps == 0 || self.batch_size == 0 || self.shapes < 2 {
            return Err("steps and batch_size must be positive and shapes at least 2".into());
        }
        if self.points <= self.network.eigenpairs {
            return Err(format!("points ({}) must exceed eigenpairs ({})", self.points, self.network.eigenpairs));
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && (0.0..=180.0).contains(&self.rotation_degrees)) {
            return Err("lr must be a positive number and rotation_degrees within 0–180".into());
        }
        if !(self.checkpoint_minutes > 0.0) {
            return Err("checkpoint_minutes must be positive".into());
        }
        self.network.check()?;
        tm_geom::memory::check(
            &format!("a training step of {} pairs × {} points with {} cached shapes", self.batch_size, self.points, self.shapes),
            self.step_bytes(),
            "lower batch_size, points, shapes, eigenpairs or the widths",
        )
    }

    /// Bytes the run holds at its peak, roughly: the cached operators of every shape, the
    /// activations of both shapes of each pair kept for the backward pass and their gradients,
    /// the map's systems, the weights and Adam's two moments.
    pub fn step_bytes(&self) -> u128 {
        let n = &self.network;
        let slots = CLOUD_GRADIENT_NEIGHBOURS + 1;
        let cache = self.shapes as u128 * self.points as u128 * (n.eigenpairs + 3 * slots + 20) as u128 * 4;
        let shapes = 2 * self.batch_size as u128;
        let activations = shapes * self.points as u128 * n.floats_per_point(slots);
        let systems = self.batch_size as u128 * (n.fmap as u128).pow(3);
        cache + 2 * 4 * (activations + systems) + 16 * n.parameters()
    }

    /// Learning rate of step `step` (0-based).
    pub fn lr_at(&self, step: usize) -> f64 {
        let warm = if step < self.warmup { (step + 1) as f64 / self.warmup as f64 } else { 1.0 };
        let t = (step.saturating_sub(self.warmup) as f64 / self.steps.saturating_sub(self.warmup).max(1) as f64).min(1.0);
        self.lr * warm * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
    }
}

/// A training shape as read once: the set indices of its sample, the sample as read, the
/// prepared operators.
struct Cached {
    ids: Vec<usize>,
    index: PointIndex,
    model_points: Vec<Point>,
    prepared: Prepared,
}

fn cache_shapes(shapes: &Shapes, cfg: &DiffNetTrainConfig) -> Result<Vec<Cached>, DiffNetError> {
    let count = cfg.shapes.min(shapes.len());
    (0..count)
        .into_par_iter()
        .map(|s| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(cfg.seed ^ 0xd1ff, s as u64));
            let pool = shapes.points(s);
            let ids = tm_geom::sampling::random_subset(pool.len(), cfg.points.min(pool.len()), &mut rng);
            let sample: Vec<Point> = ids.iter().map(|&i| pool[i]).collect();
            let prepared = prepare(&sample, &[], Axis::Y, cfg.network.eigenpairs, InputFeatures::Xyz)
                .map_err(|e| DiffNetError::Config(format!("{} shape {s}: {e}", cfg.data.display())))?;
            let model_points = prepared.input.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            Ok(Cached { ids, index: PointIndex::new(&sample), model_points, prepared })
        })
        .collect()
}

struct PairBatch {
    shapes: Vec<(usize, Vec<f32>)>,
    truth: Vec<Vec<usize>>,
}

fn make_batch(shapes: &Shapes, cache: &[Cached], cfg: &DiffNetTrainConfig, step: usize) -> PairBatch {
    let max_angle = cfg.rotation_degrees.to_radians();
    // Per pair: A, B, their input features, the truth.
    type Pick = (usize, usize, Vec<f32>, Vec<f32>, Vec<usize>);
    let picks: Vec<Pick> = (0..cfg.batch_size)
        .into_par_iter()
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(cfg.seed, (step as u64) << 8 | k as u64));
            let ia = rng.random_range(0..cache.len());
            let ib = (ia + rng.random_range(1..cache.len())) % cache.len();
            let pool_b = shapes.points(ib);
            let truth = cache[ia].ids.iter().map(|&p| cache[ib].index.nearest(&pool_b[p]).0).collect();
            let mut input = |s: usize| -> Vec<f32> {
                match cfg.network.input {
                    InputFeatures::Hks => cache[s].prepared.operators.hks.clone(),
                    InputFeatures::Xyz => {
                        let mut p = cache[s].model_points.clone();
                        if max_angle > 0.0 {
                            rotate_all(&mut p, &rotation(Axis::Y, rng.random_range(-max_angle..max_angle)));
                        }
                        p.into_iter().flatten().collect()
                    }
                }
            };
            let (xa, xb) = (input(ia), input(ib));
            (ia, ib, xa, xb, truth)
        })
        .collect();
    let mut shapes_out = Vec::with_capacity(2 * picks.len());
    let mut truth = Vec::with_capacity(picks.len());
    let mut b_side = Vec::with_capacity(picks.len());
    for (ia, ib, xa, xb, t) in picks {
        shapes_out.push((ia, xa));
        b_side.push((ib, xb));
        truth.push(t);
    }
    shapes_out.extend(b_side);
    PairBatch { shapes: shapes_out, truth }
}

/// The loss of one batch (its first half A, its second half B), `[1]`.
fn batch_loss(net: &DiffusionNet, cfg: &DiffNetConfig, cache: &[Cached], pairs: &PairBatch, device: &Device) -> Tensor<1> {
    let members: Vec<(&crate::operators::Operators, &[f32])> =
        pairs.shapes.iter().map(|(s, x)| (&cache[*s].prepared.operators, x.as_slice())).collect();
    let batch = Batch::new(&members, cfg.input.channels(), device);
    let b = pairs.truth.len();
    let k = cfg.fmap;
    let features = net.forward(&batch);
    let phi = batch.basis(k);
    let coefficients = spectral(phi.clone(), batch.mass.clone(), features);
    let mu = batch.eigenvalues(k);
    let c = functional_map(
        coefficients.clone().narrow(0, 0, b),
        coefficients.narrow(0, b, b),
        mu.clone().narrow(0, 0, b),
        mu.narrow(0, b, b),
        cfg.lambda,
    );
    // C_gt = Φ_Aᵀ M_A Φ_B[T], constants computed on the CPU.
    let n = batch.n;
    let truth: Vec<f32> = (0..b)
        .flat_map(|p| {
            let a = &cache[pairs.shapes[p].0].prepared.operators;
            let bo = &cache[pairs.shapes[b + p].0].prepared.operators;
            let t = &pairs.truth[p];
            let mut m = vec![0.0f64; k * k];
            for (i, &ti) in t.iter().enumerate().take(n) {
                let w = a.mass[i] as f64;
                for r in 0..k {
                    let ar = w * a.vectors[i * a.k + r] as f64;
                    for c in 0..k {
                        m[r * k + c] += ar * bo.vectors[ti * bo.k + c] as f64;
                    }
                }
            }
            m.into_iter().map(|v| v as f32)
        })
        .collect();
    map_loss(c, Tensor::<3>::from_data(TensorData::new(truth, [b, k, k]), device))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Key {
    network: DiffNetConfig,
    shapes: usize,
    points: usize,
}

struct DiffNetRun<'a> {
    cfg: &'a DiffNetTrainConfig,
    shapes: Shapes,
    cache: Vec<Cached>,
    validation: Vec<tm_eval::report::LoadedPair>,
    device: Device,
}

impl DiffNetRun<'_> {
    fn model(&self, net: &DiffusionNet) -> DiffNetModel {
        DiffNetModel { net: net.valid(), config: self.cfg.network.clone() }
    }
}

impl NetworkRun for DiffNetRun<'_> {
    type Net = DiffusionNet;
    type Key = Key;
    type Error = DiffNetError;

    fn settings(&self) -> RunSettings {
        RunSettings {
            run_dir: self.cfg.run_dir.clone(),
            steps: self.cfg.steps,
            seed: self.cfg.seed,
            checkpoint_minutes: self.cfg.checkpoint_minutes,
            validate_every: self.cfg.validate_every,
            config_toml: toml::to_string(self.cfg).expect("the config serialises"),
        }
    }

    fn key(&self) -> Key {
        Key { network: self.cfg.network.clone(), shapes: self.cfg.shapes, points: self.cfg.points }
    }

    fn init(&self, device: &Device) -> DiffusionNet {
        self.cfg.network.init(device)
    }

    fn save(&self, net: &DiffusionNet, path: &Path) -> Result<(), DiffNetError> {
        self.model(net).save(path)
    }

    fn lr(&self, step: usize) -> f64 {
        self.cfg.lr_at(step)
    }

    fn loss(&self, net: &DiffusionNet, step: usize, device: &Device) -> Tensor<1> {
        let pairs = make_batch(&self.shapes, &self.cache, self.cfg, step);
        batch_loss(net, &self.cfg.network, &self.cache, &pairs, device)
    }

    fn validate(&self, net: &DiffusionNet, _done: usize) -> Result<Option<f32>, DiffNetError> {
        if self.validation.is_empty() {
            return Ok(None);
        }
        let matcher = DiffNetMatcher::new(self.model(net), self.device.clone());
        let set_path = self.cfg.validation_set.as_deref().unwrap_or(Path::new(""));
        let report = evaluate_loaded(&Method::Learned(MethodKind::DiffNet, Box::new(matcher)), set_path, &self.validation, Axis::Y)?;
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
    cfg: &DiffNetTrainConfig,
    device: &Device,
    resume: bool,
    max_steps: Option<usize>,
    progress: &mut dyn NetworkProgress,
) -> Result<NetworkSummary, DiffNetError> {
    let shapes = Shapes::open(&cfg.data)?;
    if let Some(why) = shapes.correspondence_problem().or_else(|| (shapes.len() < 2).then(|| "fewer than two shapes".to_string())) {
        return Err(DiffNetError::Config(format!(
            "{}: {why}; DiffNet trains on at least two shapes in correspondence (a generated set, or shapes of one template)",
            cfg.data.display()
        )));
    }
    let validation = match (&cfg.validation_set, cfg.validate_every) {
        (Some(v), n) if n > 0 => load_pairs(v, cfg.validation_pairs.max(1))?,
        _ => Vec::new(),
    };
    let started = std::time::Instant::now();
    let cache = cache_shapes(&shapes, cfg)?;
    progress.message(&format!(
        "operators of {} shapes × {} points ({} eigenpairs) in {:.1} s",
        cache.len(),
        cfg.points,
        cfg.network.eigenpairs,
        started.elapsed().as_secs_f64()
    ));
    run_network(&DiffNetRun { cfg, shapes, cache, validation, device: device.clone() }, device, resume, max_steps, progress)
}
