//! The run of a network trained by one loss a step (the competitors' trainers): the run
//! directory's refusals and lock, the step loop with its divergence check, validation and best
//! weights, the log, atomic checkpoints (weights + Adam + state) every few minutes, and exact
//! resume. The network's own trainer ([`crate::trainer`]) keeps its richer loop.
//!
//! ```text
//! run_dir/ .lock  config.toml  log.jsonl  last.safetensors  best.safetensors
//!          checkpoints/latest  checkpoints/step-NNNNNNNN/{model.bpk, optim.bpk, state.json}
//! ```
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::prelude::*;
use burn_store::{BurnpackStore, ModuleSnapshot};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{publish_checkpoint, RunLock, TrainError};

/// What the loop needs to know of a run, besides the network.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// The run directory.
    pub run_dir: PathBuf,
    /// All steps of the run.
    pub steps: usize,
    /// Seed of the initialisation (batches are the trainee's pure function of seed and step).
    pub seed: u64,
    /// Minutes between checkpoints.
    pub checkpoint_minutes: f64,
    /// Steps between validations, and the last step (0: none).
    pub validate_every: usize,
    /// The configuration as written to `config.toml`.
    pub config_toml: String,
}

/// A network and its data, as the loop of [`run_network`] drives them.
pub trait NetworkRun {
    /// The network (on the autodiff device while it trains).
    type Net: Module;
    /// What a checkpoint must share with the configuration to be resumed (the widths, stage
    /// lengths), kept in `state.json` beside the step.
    type Key: Serialize + DeserializeOwned + PartialEq;
    /// The trainer's error.
    type Error: From<TrainError> + std::fmt::Display;

    /// The run's directory, length, seed and checkpoint cadence.
    fn settings(&self) -> RunSettings;
    /// See [`NetworkRun::Key`].
    fn key(&self) -> Self::Key;
    /// A fresh network on `device` (the device is seeded first).
    fn init(&self, device: &Device) -> Self::Net;
    /// Writes the network's inference weights (`best`, `last`) to `path`, atomically.
    ///
    /// # Errors
    /// I/O.
    fn save(&self, net: &Self::Net, path: &Path) -> Result<(), Self::Error>;
    /// Learning rate of step `step` (0-based).
    fn lr(&self, step: usize) -> f64;
    /// The loss of step `step` (0-based), `[1]`, with its graph on `device` (autodiff).
    fn loss(&self, net: &Self::Net, step: usize, device: &Device) -> Tensor<1>;
    /// The validation error after `done` steps (called every [`RunSettings::validate_every`] steps
    /// and after the last), or `None` when the trainee does not validate now.
    ///
    /// # Errors
    /// Evaluation errors.
    fn validate(&self, net: &Self::Net, done: usize) -> Result<Option<f32>, Self::Error>;
}

/// One line of `log.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LogLine {
    /// 1-based step.
    pub step: usize,
    /// The step's loss.
    pub loss: f32,
    /// Learning rate used.
    pub lr: f64,
    /// Validation mean geodesic error, when validated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_geodesic: Option<f32>,
}

/// What [`run_network`] reports.
pub trait NetworkProgress {
    /// After every step.
    fn step(&mut self, line: &LogLine, total: usize);
    /// Validations and checkpoints.
    fn message(&mut self, text: &str);
}

/// Summary of a finished or stopped run.
#[derive(Debug, Clone)]
pub struct NetworkSummary {
    /// Steps completed.
    pub step: usize,
    /// Best validation error.
    pub best_val: Option<f32>,
    /// `last.safetensors`.
    pub weights: PathBuf,
}

/// `state.json` of a checkpoint (the batches are implied by seed and step).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct State<K> {
    step: usize,
    seed: u64,
    best_val: Option<f32>,
    elapsed_s: f64,
    key: K,
}

/// Trains (or, with `resume`, continues) `trainee`'s run on `device` for at most `max_steps`
/// more steps (all of them when `None`); writes checkpoints, `log.jsonl`, `best.safetensors`
/// (when validating) and `last.safetensors`.
///
/// # Errors
/// A run directory that holds another run (without `resume`), none (with it), or one whose
/// checkpoint was made for other widths or another seed; a live trainer holding its lock;
/// divergence; the trainee's and I/O errors.
pub fn run_network<R: NetworkRun>(
    trainee: &R,
    device: &Device,
    resume: bool,
    max_steps: Option<usize>,
    progress: &mut dyn NetworkProgress,
) -> Result<NetworkSummary, R::Error> {
    let settings = trainee.settings();
    let run = settings.run_dir.as_path();
    let latest = run.join("checkpoints").join("latest");
    if latest.exists() && !resume {
        let held = format!("{} already holds a run; pass --resume to continue it, or choose another run_dir", run.display());
        return Err(TrainError::Config(held).into());
    }
    if resume && !latest.exists() {
        return Err(TrainError::Config(format!("{}: no checkpoint to resume from; nothing was changed", run.display())).into());
    }
    std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
    let _lock = RunLock::take(run)?;
    tm_geom::io::write_atomic(&run.join("config.toml"), settings.config_toml.as_bytes()).map_err(TrainError::from)?;
    let ad = device.clone().autodiff();
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let (mut net, mut state) = if resume {
        let name = std::fs::read_to_string(&latest).map_err(|e| TrainError::io(&latest, e))?;
        let dir = run.join("checkpoints").join(name.trim());
        let bad = |r: String| TrainError::Checkpoint(format!("{}: {r}; refusing to resume", dir.display()));
        let state_path = dir.join("state.json");
        let text = std::fs::read(&state_path).map_err(|e| TrainError::io(&state_path, e))?;
        let state: State<R::Key> = serde_json::from_slice(&text).map_err(|e| bad(format!("state.json: {e}")))?;
        if state.key != trainee.key() || state.seed != settings.seed {
            return Err(bad("the checkpoint was made for another network, seed or stage length than the config's".into()).into());
        }
        // Burnpack keeps the parameters' ids, which Adam's state is keyed by.
        let mut net = trainee.init(&ad);
        let mut store = BurnpackStore::from_file(dir.join("model.bpk")).allow_partial(false).validate(true);
        net.load_from(&mut store).map_err(|e| bad(format!("model.bpk: {e}")))?;
        if let Some(name) = tm_model::non_finite_parameter(&net) {
            return Err(bad(format!("model.bpk: parameter `{name}` holds NaN or infinite values")).into());
        }
        let record = OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| bad(format!("optim.bpk: {e}")))?;
        optim = optim.load_record(record);
        (net, state)
    } else {
        ad.seed(settings.seed);
        (trainee.init(&ad).train(), State { step: 0, seed: settings.seed, best_val: None, elapsed_s: 0.0, key: trainee.key() })
    };
    let log_path = run.join("log.jsonl");
    let mut log: Vec<String> = std::fs::read_to_string(&log_path)
        .unwrap_or_default()
        .lines()
        .filter(|l| serde_json::from_str::<LogLine>(l).is_ok_and(|x| x.step <= state.step))
        .map(str::to_string)
        .collect();
    let end = max_steps.map_or(settings.steps, |m| (state.step + m).min(settings.steps));
    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut last_checkpoint = Instant::now();
    while state.step < end {
        let lr = trainee.lr(state.step);
        let loss = trainee.loss(&net, state.step, &ad);
        let value = loss.clone().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(TrainError::Diverged { run: run.to_path_buf(), step: state.step + 1, loss: value }.into());
        }
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(lr, net, grads);
        state.step += 1;
        let mut line = LogLine { step: state.step, loss: value, lr, val_geodesic: None };
        let due = settings.validate_every > 0 && (state.step.is_multiple_of(settings.validate_every) || state.step == settings.steps);
        if let Some(v) = if due { trainee.validate(&net, state.step)? } else { None } {
            line.val_geodesic = Some(v);
            let better = state.best_val.is_none_or(|b| v < b);
            progress.message(&format!("step {}: validation geodesic error {v:.4}{}", state.step, if better { " (best)" } else { "" }));
            if better {
                state.best_val = Some(v);
                trainee.save(&net, &run.join("best.safetensors"))?;
            }
        }
        progress.step(&line, settings.steps);
        log.push(serde_json::to_string(&line).expect("log line"));
        if last_checkpoint.elapsed().as_secs_f64() >= settings.checkpoint_minutes * 60.0 || state.step == end {
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            tm_geom::io::write_atomic(&log_path, (log.join("\n") + "\n").as_bytes()).map_err(TrainError::from)?;
            checkpoint::<R>(run, &net, &optim, &state)?;
            last_checkpoint = Instant::now();
            progress.message(&format!("checkpoint at step {}", state.step));
        }
    }
    let weights = run.join("last.safetensors");
    trainee.save(&net, &weights)?;
    Ok(NetworkSummary { step: state.step, best_val: state.best_val, weights })
}

fn checkpoint<R: NetworkRun>(run: &Path, net: &R::Net, optim: &ModuleOptimizer, state: &State<R::Key>) -> Result<(), TrainError> {
    publish_checkpoint(&run.join("checkpoints"), state.step, |tmp| {
        let failed = |e: String| TrainError::Checkpoint(format!("{}: {e}", tmp.display()));
        let mut store = BurnpackStore::from_file(tmp.join("model.bpk")).overwrite(true);
        net.save_into(&mut store).map_err(|e| failed(e.to_string()))?;
        optim.to_record().save(tmp.join("optim.bpk")).map_err(|e| failed(e.to_string()))?;
        std::fs::write(tmp.join("state.json"), serde_json::to_vec_pretty(state).expect("state serialises"))
            .map_err(|e| failed(e.to_string()))
    })
}

/// Reads a TOML configuration and makes the paths `paths` picks relative to the file's folder.
///
/// # Errors
/// An unreadable file, bad TOML or unknown keys (the message names the file).
pub fn read_config<T: DeserializeOwned>(path: &Path, paths: impl FnOnce(&mut T) -> Vec<&mut PathBuf>) -> Result<T, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    let mut cfg: T = toml::from_str(&text).map_err(|e| TrainError::Config(format!("{}: {}", path.display(), e.to_string().trim())))?;
    let base = path.parent().unwrap_or(Path::new("."));
    for p in paths(&mut cfg) {
        if p.is_relative() {
            *p = base.join(&*p);
        }
    }
    Ok(cfg)
}
