//! Supervised training of 3D-CODED on a set whose shapes share the template's vertex IDs: a
//! generated set (`points.npy` + `meta.json` `ids` + `template.ply`, the template being the
//! generator's default body) or a folder of shapes with one point count (shape 0 is the
//! template). Each step draws `batch_size` shapes, reads `points` of each (random subset,
//! random turn about the up axis, the inference normalisation), and compares the template
//! deformed at `queries` random vertices with where those vertices are on the shape (mean
//! squared distance). Batches are a pure function of (seed, step), checkpoints are atomic,
//! and a resumed run continues exactly. The run directory is [`tm_train::network_run`]'s.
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

use crate::matcher::{CodedMatcher, MatchOptions};
use crate::{CodedConfig, CodedError, CodedModel};

/// A training run (TOML; relative paths are taken relative to the file).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CodedTrainConfig {
    /// The training set.
    pub data: PathBuf,
    /// Where checkpoints, the log and the weights go.
    pub run_dir: PathBuf,
    /// Optimiser steps.
    pub steps: usize,
    /// Shapes per step.
    pub batch_size: usize,
    /// Points of each shape the encoder reads.
    pub points: usize,
    /// Template vertices compared per shape.
    pub queries: usize,
    /// Peak learning rate (Adam).
    pub lr: f64,
    /// Linear warm-up steps, then cosine decay to 1 % of `lr`.
    pub warmup: usize,
    /// Random turn of each shape about the up axis, ± degrees.
    pub rotation_degrees: f32,
    /// Seed of the initialisation and of every batch.
    pub seed: u64,
    /// Network widths.
    pub network: CodedConfig,
    /// Minutes between checkpoints.
    pub checkpoint_minutes: f64,
    /// Steps between validations (0: none).
    pub validate_every: usize,
    /// Pair set for validation (mean geodesic error); `best.safetensors` follows it.
    pub validation_set: Option<PathBuf>,
    /// Pairs of the validation set used.
    pub validation_pairs: usize,
}

impl Default for CodedTrainConfig {
    fn default() -> Self {
        CodedTrainConfig {
            data: PathBuf::from("data/train"),
            run_dir: PathBuf::from("runs/3dcoded"),
            steps: 6000,
            batch_size: 16,
            points: 1000,
            queries: 500,
            lr: 1e-3,
            warmup: 200,
            rotation_degrees: 30.0,
            seed: 1,
            network: CodedConfig::default(),
            checkpoint_minutes: 5.0,
            validate_every: 1000,
            validation_set: None,
            validation_pairs: 8,
        }
    }
}

impl CodedTrainConfig {
    /// Reads a TOML file.
    ///
    /// # Errors
    /// Unreadable file, unknown keys, bad values.
    pub fn from_file(path: &Path) -> Result<CodedTrainConfig, CodedError> {
        let c: CodedTrainConfig = read_config(path, |c: &mut CodedTrainConfig| {
            let mut paths = vec![&mut c.data, &mut c.run_dir];
            paths.extend(c.validation_set.as_mut());
            paths
        })?;
        c.check().map_err(|e| CodedError::Config(format!("{}: {e}", path.display())))?;
        Ok(c)
    }

    /// Refuses values that cannot train.
    ///
    /// # Errors
    /// A sentence naming the key.
    pub fn check(&self) -> Result<(), String> {
        if self.steps == 0 || self.batch_size == 0 || self.points < 16 || self.queries == 0 {
            return Err("steps, batch_size and queries must be positive and points at least 16".into());
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && (0.0..=180.0).contains(&self.rotation_degrees)) {
            return Err("lr must be a positive number and rotation_degrees within 0–180".into());
        }
        if !(self.checkpoint_minutes > 0.0) {
            return Err("checkpoint_minutes must be positive".into());
        }
        self.network.check()?;
        tm_geom::memory::check(
            &format!("a training step of {} shapes × {} points", self.batch_size, self.points),
            self.step_bytes(),
            "lower batch_size, points, queries or the widths",
        )
    }

    /// Bytes a training step holds at its peak, roughly: each layer's activations for the
    /// backward pass (encoder per point, decoder per query), twice over for their gradients,
    /// plus the weights and Adam's two moments.
    pub fn step_bytes(&self) -> u128 {
        let (enc, dec) = self.network.widths_per_point();
        let b = self.batch_size as u128;
        2 * 4 * b * (self.points as u128 * enc + self.queries as u128 * dec) + 16 * self.network.parameters()
    }

    /// Learning rate of step `step` (0-based).
    pub fn lr_at(&self, step: usize) -> f64 {
        let warm = if step < self.warmup { (step + 1) as f64 / self.warmup as f64 } else { 1.0 };
        let t = (step.saturating_sub(self.warmup) as f64 / self.steps.saturating_sub(self.warmup).max(1) as f64).min(1.0);
        self.lr * warm * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
    }
}

/// The training shapes with the template they share vertex IDs with.
pub struct TrainingSet {
    shapes: Shapes,
    /// Pool index → template vertex.
    ids: Vec<usize>,
    /// The template in the model frame.
    template: Vec<Point>,
}

impl TrainingSet {
    /// Opens a generated set (with `meta.json` and `template.ply`) or a corresponding folder.
    ///
    /// # Errors
    /// Missing or inconsistent files, a folder whose shapes have different point counts.
    pub fn open(path: &Path) -> Result<TrainingSet, CodedError> {
        let shapes = Shapes::open(path)?;
        if let Some(why) = shapes.correspondence_problem() {
            return Err(CodedError::Data(format!(
                "{}: {why}; 3D-CODED trains on shapes in correspondence (a generated set, or shapes of one template)",
                path.display()
            )));
        }
        let (ids, template) = if path.join("points.npy").is_file() {
            let meta_path = path.join("meta.json");
            let meta: serde_json::Value =
                serde_json::from_slice(&std::fs::read(&meta_path).map_err(|e| CodedError::Io { path: meta_path.clone(), cause: e })?)
                    .map_err(|e| CodedError::Data(format!("{}: {e}", meta_path.display())))?;
            let ids: Vec<usize> = meta["ids"]
                .as_array()
                .and_then(|a| a.iter().map(|v| v.as_u64().map(|u| u as usize)).collect())
                .ok_or_else(|| CodedError::Data(format!("{}: no `ids` list of vertex IDs", meta_path.display())))?;
            let template = tm_geom::io::read_shape(&path.join("template.ply"))?.points;
            if ids.len() != shapes.points(0).len() || ids.iter().any(|&i| i >= template.len()) {
                return Err(CodedError::Data(format!(
                    "{}: `ids` ({}) do not fit the pool ({}) and template.ply ({} vertices)",
                    meta_path.display(),
                    ids.len(),
                    shapes.points(0).len(),
                    template.len()
                )));
            }
            (ids, template)
        } else {
            let template = shapes.points(0);
            ((0..template.len()).collect(), template)
        };
        let frame =
            Frame::fit(&template, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).map_err(|e| CodedError::Data(format!("template: {e}")))?;
        Ok(TrainingSet { shapes, ids, template: frame.to_model(&template) })
    }

    /// The template in the model frame.
    pub fn template(&self) -> &[Point] {
        &self.template
    }
}

/// One prepared batch: encoder inputs `[b, points, 3]`, template queries and their truth
/// `[b, queries, 3]`.
struct Batch {
    input: Vec<Vec<Point>>,
    queries: Vec<Vec<Point>>,
    truth: Vec<Vec<Point>>,
}

fn make_batch(set: &TrainingSet, cfg: &CodedTrainConfig, step: usize) -> Batch {
    let max_angle = cfg.rotation_degrees.to_radians();
    let items: Vec<(Vec<Point>, Vec<Point>, Vec<Point>)> = (0..cfg.batch_size)
        .into_par_iter()
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(cfg.seed, (step as u64) << 8 | k as u64));
            let shape = set.shapes.points(rng.random_range(0..set.shapes.len()));
            let pick = |n: usize, rng: &mut ChaCha8Rng| tm_geom::sampling::random_subset(shape.len(), n.min(shape.len()), rng);
            let (inputs, queries) = (pick(cfg.points, &mut rng), pick(cfg.queries, &mut rng));
            let mut input: Vec<Point> = inputs.iter().map(|&i| shape[i]).collect();
            let mut truth: Vec<Point> = queries.iter().map(|&i| shape[i]).collect();
            if max_angle > 0.0 {
                let r = rotation(Axis::Y, rng.random_range(-max_angle..max_angle));
                rotate_all(&mut input, &r);
                rotate_all(&mut truth, &r);
            }
            // Shapes::open refused sets with flat or non-finite shapes.
            let frame = Frame::fit(&input, Axis::Y, ScaleMode::Height(MODEL_HEIGHT)).expect("checked shapes normalise");
            let template = queries.iter().map(|&i| set.template[set.ids[i]]).collect();
            (frame.to_model(&input), template, frame.to_model(&truth))
        })
        .collect();
    let mut batch = Batch { input: Vec::new(), queries: Vec::new(), truth: Vec::new() };
    for (i, q, t) in items {
        batch.input.push(i);
        batch.queries.push(q);
        batch.truth.push(t);
    }
    batch
}

/// Mean squared distance between the deformed queries and their truth, `[1]`.
fn batch_loss(net: &crate::Coded, batch: &Batch, device: &Device) -> Tensor<1> {
    let as_slices = |v: &[Vec<Point>]| batch_to_tensor(&v.iter().map(Vec::as_slice).collect::<Vec<_>>(), device);
    let feature = net.encode(as_slices(&batch.input));
    let moved = net.decode(as_slices(&batch.queries), feature);
    (moved - as_slices(&batch.truth)).powi_scalar(2).sum_dim(2).mean()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Key {
    network: CodedConfig,
}

/// The run [`train`] hands to the shared loop.
struct CodedRun<'a> {
    cfg: &'a CodedTrainConfig,
    set: TrainingSet,
    validation: Vec<tm_eval::report::LoadedPair>,
    device: Device,
}

impl CodedRun<'_> {
    fn model(&self, net: &crate::Coded) -> CodedModel {
        CodedModel { net: net.valid(), config: self.cfg.network.clone(), template: self.set.template.clone() }
    }
}

impl NetworkRun for CodedRun<'_> {
    type Net = crate::Coded;
    type Key = Key;
    type Error = CodedError;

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
        Key { network: self.cfg.network.clone() }
    }

    fn init(&self, device: &Device) -> crate::Coded {
        self.cfg.network.init(device)
    }

    fn save(&self, net: &crate::Coded, path: &Path) -> Result<(), CodedError> {
        self.model(net).save(path)
    }

    fn lr(&self, step: usize) -> f64 {
        self.cfg.lr_at(step)
    }

    fn loss(&self, net: &crate::Coded, step: usize, device: &Device) -> Tensor<1> {
        batch_loss(net, &make_batch(&self.set, self.cfg, step), device)
    }

    fn validate(&self, net: &crate::Coded, _done: usize) -> Result<Option<f32>, CodedError> {
        if self.validation.is_empty() {
            return Ok(None);
        }
        let matcher =
            CodedMatcher::new(self.model(net), self.device.clone(), MatchOptions { seed: self.cfg.seed, ..MatchOptions::default() });
        let set_path = self.cfg.validation_set.as_deref().unwrap_or(Path::new(""));
        let report = evaluate_loaded(&Method::Learned(MethodKind::ThreeDCoded, Box::new(matcher)), set_path, &self.validation, Axis::Y)?;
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
    cfg: &CodedTrainConfig,
    device: &Device,
    resume: bool,
    max_steps: Option<usize>,
    progress: &mut dyn NetworkProgress,
) -> Result<NetworkSummary, CodedError> {
    let validation = match (&cfg.validation_set, cfg.validate_every) {
        (Some(v), n) if n > 0 => load_pairs(v, cfg.validation_pairs.max(1))?,
        _ => Vec::new(),
    };
    let trainee = CodedRun { cfg, set: TrainingSet::open(&cfg.data)?, validation, device: device.clone() };
    run_network(&trainee, device, resume, max_steps, progress)
}
