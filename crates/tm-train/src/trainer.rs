//! The training loop: Adam on the (supervised / Chamfer / mixed) loss, validation by mean
//! geodesic error, atomic checkpoints with optimiser state, exact resume.
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::prelude::*;
use burn_store::{BurnpackStore, ModuleSnapshot};
use serde::{Deserialize, Serialize};
use tm_eval::pairs::{list_pairs, Pair, PairGeodesics};
use tm_geom::spatial::PointIndex;
use tm_model::bridge::{batch_log_areas, batch_to_tensor};
use tm_model::{save_checkpoint, TransMatch, TransMatchConfig};
use tm_pipeline::registrar::{Registrar, RegistrarOptions};

use crate::config::{LossKind, TrainConfig};
use crate::data::{make_batch, PreparedPair, Shapes};
use crate::TrainError;

/// Scales the weight matrices (rank-2 parameters) of a fresh model.
struct MatrixGain(f32);

impl burn::module::ModuleMapper for MatrixGain {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let gain = self.0;
        if D == 2 {
            param.map(|t| (t * gain).detach().require_grad())
        } else {
            param
        }
    }
}

/// Scales the last weight of each residual branch (`linear1`, `ff.linear_2`) of a fresh model.
struct ResidualGain {
    gain: f32,
    path: Vec<String>,
}

impl burn::module::ModuleMapper for ResidualGain {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let path = self.path.join(".");
        let branch_end = path.ends_with(".linear1.weight") || path.ends_with(".ff.linear_2.weight");
        if D == 2 && branch_end {
            let gain = self.gain;
            param.map(|t| (t * gain).detach().require_grad())
        } else {
            param
        }
    }
}

/// Checkpoints kept on disk (older ones are removed).
const KEEP_CHECKPOINTS: usize = 2;

/// One line of `log.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LogLine {
    /// 1-based step.
    pub step: usize,
    /// Training loss of the step (per pair).
    pub loss: f32,
    /// Learning rate used.
    pub lr: f64,
    /// Pairs per second over the last logging window.
    pub pairs_per_s: f32,
    /// Validation mean geodesic error, when validated at this step.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub val_geodesic: Option<f32>,
    /// Validation loss on held-out training shapes, when validated.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub val_loss: Option<f32>,
}

/// What `state.json` of a checkpoint records (the RNG state is implied by seed and step).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    step: usize,
    seed: u64,
    best_val: Option<f32>,
    elapsed_s: f64,
    model_config: TransMatchConfig,
}

/// Progress callbacks of a run.
pub trait Progress {
    /// After every step.
    fn step(&mut self, step: usize, total: usize, loss: f32, pairs_per_s: f32);
    /// A message (validation results, checkpoints).
    fn message(&mut self, text: &str);
}

/// Summary of a finished (or stopped) run.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Last completed step.
    pub step: usize,
    /// Last validation geodesic error.
    pub last_val: Option<f32>,
    /// Best validation geodesic error.
    pub best_val: Option<f32>,
    /// Pairs per second over the run (excluding validation).
    pub pairs_per_s: f32,
}

/// Loss of a batch, `[1]`: supervised squared L2 summed over points, averaged over pairs (so
/// the figure does not depend on the batch size), or mean symmetric Chamfer, or both.
pub fn batch_loss(model: &TransMatch, batch: &[PreparedPair], kind: LossKind, chamfer_weight: f32, device: &Device) -> Tensor<1> {
    let targets: Vec<&[tm_geom::Point]> = batch.iter().map(|p| p.target.as_slice()).collect();
    let sources: Vec<&[tm_geom::Point]> = batch.iter().map(|p| p.source.as_slice()).collect();
    let ta: Vec<&[f32]> = batch.iter().map(|p| p.target_areas.as_slice()).collect();
    let sa: Vec<&[f32]> = batch.iter().map(|p| p.source_areas.as_slice()).collect();
    let t = batch_to_tensor(&targets, device);
    let s = batch_to_tensor(&sources, device);
    let out = model.register(s, Some(batch_log_areas(&sa, device)), t.clone(), Some(batch_log_areas(&ta, device)));
    let n_pairs = batch.len() as f64;
    let supervised = || {
        let truth: Vec<&[tm_geom::Point]> =
            batch.iter().map(|p| p.truth.as_deref().expect("supervised loss needs correspondence")).collect();
        let truth = batch_to_tensor(&truth, device);
        (out.clone() - truth).powi_scalar(2).sum().div_scalar(n_pairs)
    };
    let chamfer = || {
        let mut total: Option<Tensor<1>> = None;
        for (b, p) in batch.iter().enumerate() {
            let y = out.clone().slice(b..b + 1);
            let tb = t.clone().slice(b..b + 1);
            let index = PointIndex::new(&p.target);
            let l = tm_pipeline::loss::chamfer_loss(y, &tb, &p.target, &index) / 2.0;
            total = Some(match total {
                None => l,
                Some(acc) => acc + l,
            });
        }
        total.expect("non-empty batch").div_scalar(n_pairs)
    };
    match kind {
        LossKind::Supervised => supervised(),
        LossKind::Chamfer => chamfer(),
        LossKind::Mixed => supervised() + chamfer().mul_scalar(chamfer_weight),
    }
}

/// A loaded validation pair with its geodesics.
struct ValPair {
    pair: Pair,
    geo: PairGeodesics,
}

fn load_validation(cfg: &TrainConfig) -> Result<Vec<ValPair>, TrainError> {
    let Some(set) = &cfg.validation_set else { return Ok(Vec::new()) };
    let dirs = list_pairs(set)?;
    dirs.iter()
        .take(cfg.validation_pairs.max(1))
        .map(|d| {
            let pair = Pair::load(d)?;
            let geo = PairGeodesics::for_pair(&pair, true)?;
            Ok(ValPair { pair, geo })
        })
        .collect()
}

/// Mean geodesic error of a model on validation pairs (B registered onto A, docs/method.md's map).
fn validate(model: &TransMatch, device: &Device, pairs: &[ValPair], seed: u64) -> Result<f32, TrainError> {
    let registrar = Registrar::new(model.clone(), device.clone(), RegistrarOptions { seed, ..Default::default() });
    let mut all = Vec::new();
    for vp in pairs {
        let m = registrar
            .match_pair(&vp.pair.a.points, &vp.pair.b.points, true)
            .map_err(|e| TrainError::Data(format!("{}: {e}", vp.pair.dir.display())))?;
        all.extend(vp.geo.errors(&vp.pair, &m.a_to_b)?);
    }
    Ok(tm_eval::mean(&all))
}

/// One trainer per run directory: `run/.lock` holds the owner's process id, created
/// exclusively; a lock whose process is gone is taken over. Removed when dropped.
struct RunLock(PathBuf);

impl RunLock {
    fn take(run: &Path) -> Result<RunLock, TrainError> {
        let path = run.join(".lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write as _;
                    let _ = write!(f, "{}", std::process::id());
                    return Ok(RunLock(path));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = std::fs::read_to_string(&path).unwrap_or_default();
                    // Where /proc is missing, a lock is taken as held.
                    let alive = owner
                        .trim()
                        .parse::<u32>()
                        .is_ok_and(|pid| Path::new(&format!("/proc/{pid}")).exists() || !Path::new("/proc/self").exists());
                    if alive {
                        return Err(TrainError::Checkpoint(format!(
                            "{}: another trainer (process {}) is using this run directory",
                            run.display(),
                            owner.trim()
                        )));
                    }
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(TrainError::io(&path, e)),
            }
        }
        Err(TrainError::Checkpoint(format!("{}: cannot take the run lock", path.display())))
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn checkpoint_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

fn write_checkpoint(run: &Path, model: &TransMatch, optim: &ModuleOptimizer, state: &State) -> Result<(), TrainError> {
    let root = checkpoint_dir(run);
    std::fs::create_dir_all(&root).map_err(|e| TrainError::io(&root, e))?;
    let name = format!("step-{:08}", state.step);
    let tmp = root.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    let mut store = BurnpackStore::from_file(tmp.join("model.bpk")).overwrite(true);
    model.save_into(&mut store).map_err(|e| TrainError::Checkpoint(format!("{}: {e}", tmp.display())))?;
    optim.to_record().save(tmp.join("optim.bpk")).map_err(|e| TrainError::Checkpoint(format!("{}: {e}", tmp.display())))?;
    let json = serde_json::to_vec_pretty(state).expect("state serialises");
    std::fs::write(tmp.join("state.json"), json).map_err(|e| TrainError::io(&tmp, e))?;
    let dest = root.join(&name);
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest).map_err(|e| TrainError::io(&dest, e))?;
    tm_geom::io::write_atomic(&root.join("latest"), name.as_bytes())?;
    // Prune old checkpoints.
    let mut old: Vec<PathBuf> = std::fs::read_dir(&root)
        .map_err(|e| TrainError::io(&root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("step-")))
        .collect();
    old.sort();
    let n = old.len();
    for p in old.into_iter().take(n.saturating_sub(KEEP_CHECKPOINTS)) {
        let _ = std::fs::remove_dir_all(p);
    }
    Ok(())
}

/// Loads the latest checkpoint of a run: model (with its parameter ids), optimiser, state.
fn read_checkpoint(
    run: &Path,
    cfg: &TrainConfig,
    device: &Device,
    optim: ModuleOptimizer,
) -> Result<(TransMatch, ModuleOptimizer, State), TrainError> {
    let root = checkpoint_dir(run);
    let latest = std::fs::read_to_string(root.join("latest"))
        .map_err(|_| TrainError::Checkpoint(format!("{}: no checkpoint to resume from (no `latest`)", root.display())))?;
    let dir = root.join(latest.trim());
    let bad =
        |r: String| TrainError::Checkpoint(format!("{}: {r}; refusing to resume (delete the run directory to start over)", dir.display()));
    let state: State = serde_json::from_slice(&std::fs::read(dir.join("state.json")).map_err(|e| bad(format!("state.json: {e}")))?)
        .map_err(|e| bad(format!("state.json: {e}")))?;
    let expected = cfg.model_config();
    if state.model_config != expected {
        return Err(bad(format!("the checkpoint's network ({:?}) differs from the config's ({:?})", state.model_config, expected)));
    }
    if state.seed != cfg.seed {
        return Err(bad(format!("checkpoint seed {} differs from the config's {}", state.seed, cfg.seed)));
    }
    let mut model = expected.init(device);
    let mut store = BurnpackStore::from_file(dir.join("model.bpk")).allow_partial(false).validate(true);
    model.load_from(&mut store).map_err(|e| bad(format!("model.bpk: {e}")))?;
    let record = OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| bad(format!("optim.bpk: {e}")))?;
    Ok((model, optim.load_record(record), state))
}

fn read_log(path: &Path, upto: usize) -> Vec<LogLine> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<LogLine>(l).ok())
        .filter(|l| l.step <= upto)
        .collect()
}

fn write_log(path: &Path, lines: &[LogLine]) -> Result<(), TrainError> {
    let text: String = lines.iter().map(|l| serde_json::to_string(l).expect("log line") + "\n").collect();
    Ok(tm_geom::io::write_atomic(path, text.as_bytes())?)
}

/// Draws the loss (and validation) curves into `loss.png`.
fn plot_curves(run: &Path, log: &[LogLine]) -> Result<(), TrainError> {
    let loss: Vec<(f32, f32)> = log.iter().map(|l| (l.step as f32, l.loss)).collect();
    let val: Vec<(f32, f32)> = log.iter().filter_map(|l| l.val_geodesic.map(|v| (l.step as f32, v))).collect();
    let img = tm_viz::curve::plot_lines(&[("train loss".into(), loss)], &[("val geodesic error".into(), val)], "training");
    Ok(tm_viz::sheet::save_png(&img, &run.join("loss.png"))?)
}

/// Runs (or resumes) training. `stop` is polled every step: when it returns true, a checkpoint
/// is written and the run returns early (used for Ctrl-C and tests).
///
/// # Errors
/// Bad config or data, unreadable checkpoints, I/O failures.
pub fn train(
    cfg: &TrainConfig,
    device: &Device,
    resume: bool,
    progress: &mut dyn Progress,
    stop: &dyn Fn(usize) -> bool,
) -> Result<RunSummary, TrainError> {
    cfg.check()?;
    let shapes = Shapes::open(&cfg.data)?;
    if matches!(cfg.loss, LossKind::Supervised | LossKind::Mixed) && !shapes.corresponding() {
        return Err(TrainError::Config(format!(
            "{}: shapes have different point counts, so there is no correspondence for the `{:?}` loss; use loss = \"chamfer\"",
            cfg.data.display(),
            cfg.loss
        )));
    }
    let run = &cfg.run_dir;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
    let _lock = RunLock::take(run)?;
    let has_checkpoint = checkpoint_dir(run).join("latest").exists();
    if has_checkpoint && !resume {
        return Err(TrainError::Checkpoint(format!(
            "{} already holds a run; pass --resume to continue it, or choose another run_dir",
            run.display()
        )));
    }
    if resume && !has_checkpoint {
        return Err(TrainError::Checkpoint(format!(
            "{}: no checkpoint to resume from (no checkpoints/latest); nothing was changed",
            run.display()
        )));
    }
    if !has_checkpoint {
        if let Some(f) = ["best.safetensors", "last.safetensors", "log.jsonl"].iter().find(|f| run.join(f).exists()) {
            return Err(TrainError::Checkpoint(format!(
                "{} holds {f} of an earlier run but no checkpoint; move it away or choose another run_dir (nothing was overwritten)",
                run.display()
            )));
        }
    }
    tm_geom::io::write_atomic(&run.join("config.toml"), toml::to_string(cfg).map_err(|e| TrainError::Config(e.to_string()))?.as_bytes())?;

    // Train / hold-out split (the last shapes are held out).
    let n = shapes.len();
    let n_hold = ((n as f64 * cfg.holdout).round() as usize).min(n.saturating_sub(2));
    let train_ids: Vec<usize> = (0..n - n_hold).collect();
    let hold_ids: Vec<usize> = (n - n_hold..n).collect();
    let min_len = (0..n.min(64)).map(|i| shapes.points(i).len()).min().unwrap_or(cfg.points);
    let points = cfg.points.min(min_len);
    let n_pairs = cfg.batch_size / 2;

    let ad = device.clone().autodiff();
    let mut adam = AdamConfig::new().with_beta_1(cfg.beta1).with_beta_2(cfg.beta2).with_epsilon(cfg.eps);
    if let Some(c) = cfg.clip {
        adam = adam.with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(c)));
    }
    let fresh_optim: ModuleOptimizer = adam.init();
    let (mut model, mut optim, mut start, mut best_val, elapsed_before) = if has_checkpoint {
        let (m, o, s) = read_checkpoint(run, cfg, &ad, fresh_optim)?;
        progress.message(&format!("resuming from step {}", s.step));
        (m, o, s.step, s.best_val, s.elapsed_s)
    } else {
        ad.seed(cfg.seed);
        let mut m = cfg.model_config().init(&ad);
        if cfg.init_gain != 1.0 {
            m = burn::module::Module::map(m, &mut MatrixGain(cfg.init_gain));
        }
        if cfg.residual_gain != 1.0 {
            m = burn::module::Module::map(m, &mut ResidualGain { gain: cfg.residual_gain, path: Vec::new() });
        }
        if let Some(init) = &cfg.init {
            let (loaded, conf) = tm_model::load_checkpoint(init, None, &ad)?;
            if conf != cfg.model_config() {
                return Err(TrainError::Config(format!("{}: its network {:?} differs from the config's", init.display(), conf)));
            }
            m = loaded;
        }
        (m.train(), fresh_optim, 0, None, 0.0)
    };
    let log_path = run.join("log.jsonl");
    let mut log = read_log(&log_path, start);
    let validation = load_validation(cfg)?;
    let val_loss = |model: &TransMatch| -> Option<f32> {
        if hold_ids.len() < 2 {
            return None;
        }
        let batch = make_batch(&shapes, &hold_ids, n_pairs.min(8), points, cfg.rotation(), cfg.seed ^ 0x7a1, 0).ok()?;
        let m = model.valid();
        Some(batch_loss(&m, &batch, cfg.loss, cfg.chamfer_weight, device).into_scalar::<f32>())
    };

    // Background batch preparation: batch k+1 is made while step k runs.
    let (tx, rx) = mpsc::sync_channel::<(usize, Result<Vec<PreparedPair>, TrainError>)>(2);
    let mut last_val = None;
    let mut train_time = 0.0f64;
    let mut trained_pairs = 0usize;
    std::thread::scope(|scope| -> Result<(), TrainError> {
        let shapes = &shapes;
        let train_ids = &train_ids;
        scope.spawn(move || {
            for step in start..cfg.steps {
                let batch = make_batch(shapes, train_ids, n_pairs, points, cfg.rotation(), cfg.seed, step);
                if tx.send((step, batch)).is_err() {
                    break;
                }
            }
        });
        let mut last_ckpt = Instant::now();
        let run_started = Instant::now();
        let mut window = (Instant::now(), 0usize);
        while start < cfg.steps {
            let (step, batch) = rx.recv().map_err(|_| TrainError::Data("batch preparation stopped".into()))?;
            let batch = batch?;
            debug_assert_eq!(step, start);
            let t0 = Instant::now();
            let lr = cfg.lr_at(step);
            let loss = batch_loss(&model, &batch, cfg.loss, cfg.chamfer_weight, &ad);
            let value = loss.clone().into_scalar::<f32>();
            if !value.is_finite() {
                return Err(TrainError::Diverged { step: step + 1, loss: value });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
            train_time += t0.elapsed().as_secs_f64();
            trained_pairs += n_pairs;
            start = step + 1;
            window.1 += n_pairs;
            let rate = window.1 as f32 / window.0.elapsed().as_secs_f32().max(1e-6);
            progress.step(start, cfg.steps, value, rate);
            let mut line = LogLine { step: start, loss: value, lr, pairs_per_s: rate, val_geodesic: None, val_loss: None };
            let validate_now = cfg.validate_every > 0 && (start % cfg.validate_every == 0 || start == cfg.steps);
            if validate_now {
                line.val_loss = val_loss(&model);
                if !validation.is_empty() {
                    let v = validate(&model.valid(), device, &validation, cfg.seed)?;
                    line.val_geodesic = Some(v);
                    last_val = Some(v);
                    progress.message(&format!("step {start}: validation mean geodesic error {v:.4}"));
                    if best_val.is_none_or(|b| v < b) {
                        best_val = Some(v);
                        save_checkpoint(&model.valid(), &cfg.model_config(), &run.join("best.safetensors"))?;
                    }
                }
            }
            if start % cfg.log_every.max(1) == 0 || validate_now || start == cfg.steps {
                window = (Instant::now(), 0);
            }
            log.push(line);
            let stopping = stop(start);
            let due = last_ckpt.elapsed() >= Duration::from_secs_f64(cfg.checkpoint_minutes * 60.0)
                || (cfg.checkpoint_every > 0 && start % cfg.checkpoint_every == 0);
            if due || stopping || start == cfg.steps {
                let state = State {
                    step: start,
                    seed: cfg.seed,
                    best_val,
                    elapsed_s: elapsed_before + run_started.elapsed().as_secs_f64(),
                    model_config: cfg.model_config(),
                };
                // Log first, then the checkpoint: a resume truncates the log to the checkpoint's step.
                write_log(&log_path, &log)?;
                write_checkpoint(run, &model, &optim, &state)?;
                save_checkpoint(&model.valid(), &cfg.model_config(), &run.join("last.safetensors"))?;
                plot_curves(run, &log)?;
                last_ckpt = Instant::now();
                if stopping {
                    break;
                }
            }
        }
        drop(rx);
        Ok(())
    })?;
    let _ = std::io::stderr().flush();
    Ok(RunSummary { step: start, last_val, best_val, pairs_per_s: (trained_pairs as f64 / train_time.max(1e-9)) as f32 })
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Paths(Vec<String>, Vec<String>);
    impl burn::module::ModuleMapper for Paths {
        fn enter_module(&mut self, name: &str, _c: &str) {
            self.0.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _c: &str) {
            self.0.pop();
        }
        fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
            self.1.push(self.0.join("."));
            param
        }
    }

    #[test]
    fn residual_gain_finds_the_branch_ends() {
        let device = Device::flex().autodiff();
        let cfg = TransMatchConfig::new()
            .with_n_encoder_layers(1)
            .with_n_decoder_layers(1)
            .with_d_model(16)
            .with_n_heads(2)
            .with_d_ff(32)
            .with_n_latents(4);
        let m = cfg.init(&device);
        let mut p = Paths(Vec::new(), Vec::new());
        let m = burn::module::Module::map(m, &mut p);
        assert!(p.1.iter().any(|x| x == "decoder.decoder_layer.0.ff.linear_2.weight"), "{:?}", p.1);
        let before = expected_weights(&m);
        let m = burn::module::Module::map(m, &mut ResidualGain { gain: 0.5, path: Vec::new() });
        let after = expected_weights(&m);
        let changed = before.iter().zip(&after).filter(|(a, b)| (*a - *b).abs() > 1e-9).count();
        assert_eq!(changed, 4, "linear1 and ff.linear_2 weights of one encoder and one decoder layer");
    }

    fn expected_weights(m: &TransMatch) -> Vec<f32> {
        struct Sum(Vec<f32>);
        impl burn::module::ModuleVisitor for Sum {
            fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
                self.0.push(param.val().abs().sum().into_scalar::<f32>());
            }
        }
        let mut s = Sum(Vec::new());
        burn::module::Module::visit(m, &mut s);
        s.0
    }
}
