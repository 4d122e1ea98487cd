//! Supervised training of LinInv in the authors' two stages, on a set whose shapes correspond
//! by index (a generated set, or a folder of shapes with one point count). Each step draws
//! `batch_size` pairs of different shapes and one random subset of `points` indices shared by
//! the pair (so rows correspond), turns each shape at random about the up axis and normalises it
//! as inference does. Steps `1..=basis_steps` train the basis network by
//! [`basis_loss`](crate::linalg::basis_loss); the following `descriptor_steps` train the
//! descriptor network by [`descriptor_loss`](crate::linalg::descriptor_loss) with the basis
//! fixed. Each stage has its own warm-up and cosine decay. Batches are a pure function of
//! (seed, step), checkpoints are atomic, and a resumed run continues exactly.
//!
//! ```text
//! run_dir/ config.toml  log.jsonl  last.safetensors  best.safetensors
//!          checkpoints/latest  checkpoints/step-NNNNNNNN/{model.safetensors, optim.bpk, state.json}
//! ```
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tm_coded::train::{LogLine, TrainProgress, TrainSummary};
use tm_eval::report::{evaluate_loaded, load_pairs, Method, MethodKind};
use tm_geom::frame::{Frame, ScaleMode, MODEL_HEIGHT};
use tm_geom::rigid::{rotate_all, rotation, Axis};
use tm_geom::sampling::mix_seed;
use tm_geom::Point;
use tm_model::bridge::batch_to_tensor;
use tm_train::data::Shapes;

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
        let text = std::fs::read_to_string(path).map_err(|e| LinInvError::Io { path: path.into(), cause: e })?;
        let mut c: LinInvTrainConfig = toml::from_str(&text).map_err(|e| LinInvError::Config(format!("{}: {e}", path.display())))?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [Some(&mut c.data), Some(&mut c.run_dir), c.validation_set.as_mut()].into_iter().flatten() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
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
        self.network.check()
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

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    step: usize,
    seed: u64,
    basis_steps: usize,
    best_val: Option<f32>,
    elapsed_s: f64,
    network: LinInvConfig,
}

fn checkpoint(run: &Path, model: &LinInvModel, optim: &ModuleOptimizer, state: &State) -> Result<(), LinInvError> {
    let failed = |e: String| tm_train::TrainError::Checkpoint(e);
    Ok(tm_train::publish_checkpoint(&run.join("checkpoints"), state.step, |tmp| {
        model.save(&tmp.join("model.safetensors")).map_err(|e| failed(e.to_string()))?;
        optim.to_record().save(tmp.join("optim.bpk")).map_err(|e| failed(format!("{}: {e}", tmp.display())))?;
        std::fs::write(tmp.join("state.json"), serde_json::to_vec_pretty(state).expect("state serialises"))
            .map_err(|e| failed(format!("{}: {e}", tmp.display())))
    })?)
}

/// Trains (or, with `resume`, continues) the run `cfg` describes on `device` for at most
/// `max_steps` more steps (all of them when `None`); writes checkpoints, `log.jsonl`,
/// `best.safetensors` (when validating) and `last.safetensors`.
///
/// # Errors
/// Bad data, a run directory that holds another run (without `resume`) or none (with it),
/// divergence, I/O.
pub fn train(
    cfg: &LinInvTrainConfig,
    device: &Device,
    resume: bool,
    max_steps: Option<usize>,
    progress: &mut dyn TrainProgress,
) -> Result<TrainSummary, LinInvError> {
    let shapes = Shapes::open(&cfg.data)?;
    if !shapes.corresponding() || shapes.len() < 2 {
        return Err(LinInvError::Config(format!(
            "{}: LinInv trains on at least two shapes in correspondence (a generated set, or shapes with one point count)",
            cfg.data.display()
        )));
    }
    let run = cfg.run_dir.as_path();
    let io = |p: &Path, e| LinInvError::Io { path: p.into(), cause: e };
    let latest = run.join("checkpoints").join("latest");
    if latest.exists() && !resume {
        return Err(LinInvError::Config(format!(
            "{} already holds a run; pass --resume to continue it, or choose another run_dir",
            run.display()
        )));
    }
    if resume && !latest.exists() {
        return Err(LinInvError::Config(format!("{}: no checkpoint to resume from; nothing was changed", run.display())));
    }
    std::fs::create_dir_all(run).map_err(|e| io(run, e))?;
    let _lock = tm_train::RunLock::take(run)?;
    tm_geom::io::write_atomic(&run.join("config.toml"), toml::to_string(cfg).map_err(|e| LinInvError::Config(e.to_string()))?.as_bytes())?;
    let ad = device.clone().autodiff();
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let (mut net, mut state) = if resume {
        let dir = run.join("checkpoints").join(std::fs::read_to_string(&latest).map_err(|e| io(&latest, e))?.trim());
        let bad = |r: String| LinInvError::Config(format!("{}: {r}; refusing to resume", dir.display()));
        let state: State = serde_json::from_slice(&std::fs::read(dir.join("state.json")).map_err(|e| io(&dir, e))?)
            .map_err(|e| bad(format!("state.json: {e}")))?;
        if state.network != cfg.network || state.seed != cfg.seed || state.basis_steps != cfg.basis_steps {
            return Err(bad("the checkpoint's network, seed or basis_steps differs from the config's".into()));
        }
        let model = LinInvModel::load(&dir.join("model.safetensors"), &ad)?;
        let record = OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| bad(format!("optim.bpk: {e}")))?;
        optim = optim.load_record(record);
        (model.net, state)
    } else {
        ad.seed(cfg.seed);
        let state =
            State { step: 0, seed: cfg.seed, basis_steps: cfg.basis_steps, best_val: None, elapsed_s: 0.0, network: cfg.network.clone() };
        (cfg.network.init(&ad).train(), state)
    };
    let log_path = run.join("log.jsonl");
    let mut log: Vec<String> = std::fs::read_to_string(&log_path)
        .unwrap_or_default()
        .lines()
        .filter(|l| serde_json::from_str::<LogLine>(l).is_ok_and(|x| x.step <= state.step))
        .map(str::to_string)
        .collect();
    let validation = match (&cfg.validation_set, cfg.validate_every) {
        (Some(v), n) if n > 0 => load_pairs(v, cfg.validation_pairs.max(1))?,
        _ => Vec::new(),
    };
    let model_of = |net: &LinInv| LinInvModel { net: net.valid(), config: cfg.network.clone() };
    let end = max_steps.map_or(cfg.steps(), |m| (state.step + m).min(cfg.steps()));
    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut last_checkpoint = Instant::now();
    let save_log = |log: &[String]| tm_geom::io::write_atomic(&log_path, (log.join("\n") + "\n").as_bytes());
    while state.step < end {
        let batch = make_batch(&shapes, cfg, state.step);
        let lr = cfg.lr_at(state.step);
        let loss = batch_loss(&net, &batch, cfg.is_basis_step(state.step), &ad, device);
        let value = loss.clone().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(LinInvError::Diverged { step: state.step + 1, loss: value });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(lr, net, grads);
        state.step += 1;
        let mut line = LogLine { step: state.step, loss: value, lr, val_geodesic: None };
        let in_descriptor_stage = state.step > cfg.basis_steps;
        if !validation.is_empty() && in_descriptor_stage && (state.step % cfg.validate_every == 0 || state.step == cfg.steps()) {
            let model = model_of(&net);
            let matcher = LinInvMatcher::new(model.clone(), device.clone(), MatchOptions { seed: cfg.seed, ..MatchOptions::default() });
            let set_path = cfg.validation_set.as_deref().unwrap_or(Path::new(""));
            let v = evaluate_loaded(&Method::Learned(MethodKind::LinInv, Box::new(matcher)), set_path, &validation, Axis::Y)?
                .mean_geodesic_error;
            line.val_geodesic = Some(v);
            let better = state.best_val.is_none_or(|b| v < b);
            progress.message(&format!("step {}: validation geodesic error {v:.4}{}", state.step, if better { " (best)" } else { "" }));
            if better {
                state.best_val = Some(v);
                model.save(&run.join("best.safetensors"))?;
            }
        }
        progress.step(&line, cfg.steps());
        log.push(serde_json::to_string(&line).expect("log line"));
        if last_checkpoint.elapsed().as_secs_f64() >= cfg.checkpoint_minutes * 60.0 || state.step == end {
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            save_log(&log)?;
            checkpoint(run, &model_of(&net), &optim, &state)?;
            last_checkpoint = Instant::now();
            progress.message(&format!("checkpoint at step {}", state.step));
        }
    }
    let weights = run.join("last.safetensors");
    model_of(&net).save(&weights)?;
    Ok(TrainSummary { step: state.step, best_val: state.best_val, weights })
}
