//! The training loop: a [`Trainer`] (one Adam step on the supervised / Chamfer / mixed loss,
//! validation with `tm_eval`'s metrics, checkpoints through its [`RunDir`]) driven by [`train`],
//! which prepares batch k+1 on a second thread while step k runs.
use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};
use tm_eval::report::{evaluate_loaded, load_pairs, LoadedPair, Method};
use tm_geom::rigid::Axis;
use tm_geom::spatial::PointIndex;
use tm_model::bridge::{batch_log_areas, batch_to_tensor};
use tm_model::TransMatch;
use tm_pipeline::registrar::{Registrar, RegistrarOptions};

use crate::config::{LossKind, TrainConfig};
use crate::data::{make_batch, Mixture, PreparedPair, Shapes};
use crate::run_dir::{RunDir, State};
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
    /// Validation mean geodesic error per body region, when the validation set labels them.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub val_regions: BTreeMap<String, f32>,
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
/// the figure does not depend on the batch size), or mean symmetric Chamfer, or both; plus
/// `cycle_weight` times the cycle-consistency term ([`crate::config::TrainConfig::cycle_weight`]).
pub fn batch_loss(
    model: &TransMatch,
    batch: &[PreparedPair],
    kind: LossKind,
    chamfer_weight: f32,
    cycle_weight: f32,
    device: &Device,
) -> Tensor<1> {
    let targets: Vec<&[tm_geom::Point]> = batch.iter().map(|p| p.target.as_slice()).collect();
    let sources: Vec<&[tm_geom::Point]> = batch.iter().map(|p| p.source.as_slice()).collect();
    let ta: Vec<&[f32]> = batch.iter().map(|p| p.target_areas.as_slice()).collect();
    let sa: Vec<&[f32]> = batch.iter().map(|p| p.source_areas.as_slice()).collect();
    let t = batch_to_tensor(&targets, device);
    let s = batch_to_tensor(&sources, device);
    let source_areas = batch_log_areas(&sa, device);
    let out = model.register(s.clone(), Some(source_areas.clone()), t.clone(), Some(batch_log_areas(&ta, device)));
    let n_pairs = batch.len() as f64;
    // Registered source back onto the source (the moved points keep their areas): each point
    // must come home.
    let cycle = || {
        let back = model.register(out.clone(), Some(source_areas.clone()), s.clone(), Some(source_areas.clone()));
        (back - s.clone()).powi_scalar(2).sum().div_scalar(n_pairs)
    };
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
    let loss = match kind {
        LossKind::Supervised => supervised(),
        LossKind::Chamfer => chamfer(),
        LossKind::Mixed => supervised() + chamfer().mul_scalar(chamfer_weight),
    };
    if cycle_weight > 0.0 {
        loss + cycle().mul_scalar(cycle_weight)
    } else {
        loss
    }
}

/// A copy of a model whose parameters keep their ids but are fresh autodiff leaves, so that a
/// graph built on it shares no node with graphs built on the original or on other copies.
struct FreshLeaves;

impl burn::module::ModuleMapper for FreshLeaves {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let id = param.id;
        burn::module::Param::initialized(id, param.val().detach().require_grad())
    }
}

/// [`batch_loss`] of `batch` (its value) and the gradients of the model's parameters.
///
/// On the CPU with two threads or more the pairs are split into up to one group a thread, each
/// group's loss and gradients computed on its own share of the threads
/// ([`tm_model::cpu::side_by_side`]) with its own copy of the parameters ([`FreshLeaves`]: same
/// ids, separate autodiff graphs; shared leaves deadlock burn-autodiff's graph locator), and the
/// gradients summed: at the network's width of 64 most operations are too small to split between
/// threads, so whole pairs per thread use the cores better (`bench --only train_step`). Each
/// group's share of the loss is weighted by its pairs, so the sum is the batch's loss up to
/// float rounding. Deterministic for a given thread count.
pub fn batch_gradients(
    model: &TransMatch,
    batch: &[PreparedPair],
    kind: LossKind,
    chamfer_weight: f32,
    cycle_weight: f32,
    device: &Device,
) -> (f32, GradientsParams) {
    let threads = rayon::current_num_threads();
    let groups = threads.min(batch.len());
    let whole = || {
        let loss = batch_loss(model, batch, kind, chamfer_weight, cycle_weight, device);
        let value = loss.clone().into_scalar::<f32>();
        (value, GradientsParams::from_grads(loss.backward(), model))
    };
    if groups < 2 || !tm_model::cpu::is_flex(device) {
        return whole();
    }
    let per_group = batch.len().div_ceil(groups);
    let n = batch.len() as f64;
    let jobs: Vec<_> = batch
        .chunks(per_group)
        .map(|part| {
            let copy = model.clone().map(&mut FreshLeaves);
            move || {
                let loss = batch_loss(&copy, part, kind, chamfer_weight, cycle_weight, device).mul_scalar(part.len() as f64 / n);
                let value = loss.clone().into_scalar::<f32>();
                (value, GradientsParams::from_grads(loss.backward(), &copy))
            }
        })
        .collect();
    let Some(parts) = tm_model::cpu::side_by_side(jobs, || {}) else {
        return whole();
    };
    let mut sum = burn::optim::GradientsAccumulator::new();
    let mut value = 0.0;
    for (v, grads) in parts {
        value += v;
        sum.accumulate(model, grads);
    }
    (value, sum.grads())
}

/// A run in progress: the model, its optimiser and where it stands, the validation data, the
/// run directory it checkpoints into.
pub struct Trainer<'a> {
    cfg: &'a TrainConfig,
    /// The caller's device (validation runs here, without autodiff).
    device: Device,
    /// The autodiff device the model trains on.
    ad: Device,
    run: RunDir,
    model: TransMatch,
    optim: ModuleOptimizer,
    /// Steps completed.
    step: usize,
    best_val: Option<f32>,
    last_val: Option<f32>,
    elapsed_before: f64,
    started: Instant,
    validation: Vec<LoadedPair>,
    /// The fixed batch of held-out shapes for the validation loss.
    holdout: Option<Vec<PreparedPair>>,
    log: Vec<LogLine>,
}

impl<'a> Trainer<'a> {
    /// Opens the run directory (refusing what would overwrite an earlier run), resumes its
    /// latest checkpoint or builds a fresh model, and loads the validation pairs.
    ///
    /// # Errors
    /// A bad config, an unusable run directory or checkpoint, unreadable validation data.
    pub fn open(cfg: &'a TrainConfig, sources: &[Shapes], device: &Device, resume: bool) -> Result<Trainer<'a>, TrainError> {
        let run = RunDir::open(cfg, resume)?;
        let ad = device.clone().autodiff();
        let mut adam = AdamConfig::new().with_beta_1(cfg.beta1).with_beta_2(cfg.beta2).with_epsilon(cfg.eps);
        if let Some(c) = cfg.clip {
            adam = adam.with_grad_clipping(Some(burn::optim::grad_clipping::GradientClippingConfig::Norm(c)));
        }
        let fresh_optim: ModuleOptimizer = adam.init();
        let (model, optim, step, best_val, elapsed_before) = if run.has_checkpoint {
            let (m, o, s) = run.read_checkpoint(cfg, &ad, fresh_optim)?;
            (m, o, s.step, s.best_val, s.elapsed_s)
        } else {
            (fresh_model(cfg, &ad)?, fresh_optim, 0, None, 0.0)
        };
        let log = run.read_log(step);
        let validation = match &cfg.validation_set {
            Some(set) => load_pairs(set, cfg.validation_pairs.max(1))?,
            None => Vec::new(),
        };
        let split = Split::of(cfg, sources);
        let holdout = split
            .mixture(sources, &split.hold)
            .and_then(|m| make_batch(&m, split.n_pairs.min(8), split.points, cfg.rotation(), cfg.seed ^ 0x7a1, 0).ok());
        Ok(Trainer {
            cfg,
            device: device.clone(),
            ad,
            run,
            model,
            optim,
            step,
            best_val,
            last_val: None,
            elapsed_before,
            started: Instant::now(),
            validation,
            holdout,
            log,
        })
    }

    /// Steps completed so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// One optimiser step on `batch`; returns its log line (loss and learning rate).
    ///
    /// # Errors
    /// A loss that is not finite.
    pub fn step(&mut self, batch: &[PreparedPair]) -> Result<LogLine, TrainError> {
        let cfg = self.cfg;
        let lr = cfg.lr_at(self.step);
        let (value, grads) = batch_gradients(&self.model, batch, cfg.loss, cfg.chamfer_weight, cfg.cycle_weight, &self.ad);
        if !value.is_finite() {
            return Err(TrainError::Diverged { run: self.run.path().to_path_buf(), step: self.step + 1, loss: value });
        }
        self.model = self.optim.step(lr, self.model.clone(), grads);
        self.step += 1;
        Ok(LogLine { step: self.step, loss: value, lr, pairs_per_s: 0.0, val_geodesic: None, val_loss: None, val_regions: BTreeMap::new() })
    }

    /// Validates the current model into `line`: the hold-out loss, and the `eval` metrics on the
    /// validation pairs (saving `best.safetensors` when the mean geodesic error improves).
    ///
    /// # Errors
    /// A validation pair the model fails on; an unwritable `best.safetensors`.
    pub fn validate(&mut self, line: &mut LogLine) -> Result<(), TrainError> {
        let cfg = self.cfg;
        let model = self.model.valid();
        line.val_loss = self
            .holdout
            .as_ref()
            .map(|b| batch_loss(&model, b, cfg.loss, cfg.chamfer_weight, cfg.cycle_weight, &self.device).into_scalar::<f32>());
        if self.validation.is_empty() {
            return Ok(());
        }
        let registrar = Registrar::new(model.clone(), self.device.clone(), RegistrarOptions { seed: cfg.seed, ..Default::default() });
        let set = cfg.validation_set.as_deref().unwrap_or(Path::new(""));
        let agg = evaluate_loaded(&Method::TransMatch(Box::new(registrar)), set, &self.validation, Axis::Y)?;
        let v = agg.mean_geodesic_error;
        line.val_geodesic = Some(v);
        line.val_regions = agg.regions;
        self.last_val = Some(v);
        if self.best_val.is_none_or(|b| v < b) {
            self.best_val = Some(v);
            self.run.save_weights("best", &model, &cfg.model_config())?;
        }
        Ok(())
    }

    /// Records a finished step's line (kept for `log.jsonl`).
    pub fn record(&mut self, line: LogLine) {
        self.log.push(line);
    }

    /// Writes the log, then the checkpoint (model, optimiser, state), then `last.safetensors`:
    /// a resume truncates the log to the checkpoint's step.
    ///
    /// # Errors
    /// I/O failures.
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        let state = State {
            step: self.step,
            seed: self.cfg.seed,
            best_val: self.best_val,
            elapsed_s: self.elapsed_before + self.started.elapsed().as_secs_f64(),
            model_config: self.cfg.model_config(),
        };
        self.run.write_log(&self.log)?;
        self.run.write_checkpoint(&self.model, &self.optim, &state)?;
        self.run.save_weights("last", &self.model.valid(), &self.cfg.model_config())
    }
}

/// A fresh model: seeded initialisation, the config's gains, or the `init` weights.
fn fresh_model(cfg: &TrainConfig, ad: &Device) -> Result<TransMatch, TrainError> {
    ad.seed(cfg.seed);
    let mut m = cfg.model_config().init(ad);
    if cfg.init_gain != 1.0 {
        m = burn::module::Module::map(m, &mut MatrixGain(cfg.init_gain));
    }
    if cfg.residual_gain != 1.0 {
        m = burn::module::Module::map(m, &mut ResidualGain { gain: cfg.residual_gain, path: Vec::new() });
    }
    if let Some(init) = &cfg.init {
        let (loaded, conf) = tm_model::load_checkpoint(init, None, ad)?;
        if conf != cfg.model_config() {
            return Err(TrainError::Config(format!("{}: its network {:?} differs from the config's", init.display(), conf)));
        }
        m = loaded;
    }
    Ok(m.train())
}

/// Per source, which shapes train and which are held out (the last ones), and the batch geometry.
struct Split {
    train: Vec<Vec<usize>>,
    hold: Vec<Vec<usize>>,
    /// Shares of the pairs, per source.
    shares: Vec<f64>,
    /// Points per cloud (the config's, at most the smallest shape's).
    points: usize,
    /// Pairs per batch.
    n_pairs: usize,
}

impl Split {
    fn of(cfg: &TrainConfig, sources: &[Shapes]) -> Split {
        let (mut train, mut hold, mut points) = (Vec::new(), Vec::new(), cfg.points);
        for shapes in sources {
            let n = shapes.len();
            let n_hold = ((n as f64 * cfg.holdout).round() as usize).min(n.saturating_sub(2));
            train.push((0..n - n_hold).collect());
            hold.push((n - n_hold..n).collect());
            points = (0..n.min(64)).map(|i| shapes.points(i).len()).fold(points, usize::min);
        }
        Split { train, hold, shares: cfg.sources().iter().map(|s| s.1).collect(), points, n_pairs: cfg.batch_size / 2 }
    }

    /// The mixture over `ids` (the training or the held-out shapes); a source needs 2 shapes.
    fn mixture<'s>(&self, sources: &'s [Shapes], ids: &'s [Vec<usize>]) -> Option<Mixture<'s>> {
        if let ([shapes], [ids]) = (sources, ids) {
            return (ids.len() >= 2).then(|| Mixture::single(shapes, ids));
        }
        Mixture::new(
            sources.iter().zip(ids).zip(&self.shares).filter(|((_, ids), _)| ids.len() >= 2).map(|((s, ids), &w)| (s, &ids[..], w)),
        )
    }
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
    let sources = cfg.sources().into_iter().map(|(path, _)| Shapes::open(path)).collect::<Result<Vec<_>, _>>()?;
    if matches!(cfg.loss, LossKind::Supervised | LossKind::Mixed) {
        if let Some(((path, _), why)) =
            cfg.sources().into_iter().zip(&sources).find_map(|(p, s)| s.correspondence_problem().map(|w| (p, w)))
        {
            return Err(TrainError::Config(format!(
                "{}: {why}; the `{:?}` loss needs shapes in correspondence: use loss = \"chamfer\" (or `transmatch adapt`)",
                path.display(),
                cfg.loss
            )));
        }
    }
    let mut trainer = Trainer::open(cfg, &sources, device, resume)?;
    if trainer.steps_done() > 0 {
        progress.message(&format!("resuming from step {}", trainer.steps_done()));
    }
    let split = Split::of(cfg, &sources);
    let first = trainer.steps_done();
    // Background batch preparation: batch k+1 is made while step k runs.
    let (tx, rx) = mpsc::sync_channel::<(usize, Result<Vec<PreparedPair>, TrainError>)>(2);
    let mut train_time = 0.0f64;
    let mut trained_pairs = 0usize;
    std::thread::scope(|scope| -> Result<(), TrainError> {
        let (sources, split) = (&sources, &split);
        scope.spawn(move || {
            let Some(mixture) = split.mixture(sources, &split.train) else {
                let _ = tx.send((first, Err(TrainError::Data("every training source needs at least 2 shapes outside the holdout".into()))));
                return;
            };
            for step in first..cfg.steps {
                let batch = make_batch(&mixture, split.n_pairs, split.points, cfg.rotation(), cfg.seed, step);
                if tx.send((step, batch)).is_err() {
                    break;
                }
            }
        });
        let mut last_ckpt = Instant::now();
        let mut window = (Instant::now(), 0usize);
        while trainer.steps_done() < cfg.steps {
            let (step, batch) = rx.recv().map_err(|_| TrainError::Data("batch preparation stopped".into()))?;
            debug_assert_eq!(step, trainer.steps_done());
            let batch = batch?;
            let t0 = Instant::now();
            let mut line = trainer.step(&batch)?;
            train_time += t0.elapsed().as_secs_f64();
            trained_pairs += split.n_pairs;
            let done = trainer.steps_done();
            window.1 += split.n_pairs;
            line.pairs_per_s = window.1 as f32 / window.0.elapsed().as_secs_f32().max(1e-6);
            progress.step(done, cfg.steps, line.loss, line.pairs_per_s);
            let validate_now = cfg.validate_every > 0 && (done % cfg.validate_every == 0 || done == cfg.steps);
            if validate_now {
                trainer.validate(&mut line)?;
                if let Some(v) = line.val_geodesic {
                    progress.message(&format!("step {done}: validation mean geodesic error {v:.4}"));
                }
            }
            if done % cfg.log_every.max(1) == 0 || validate_now || done == cfg.steps {
                window = (Instant::now(), 0);
            }
            trainer.record(line);
            let stopping = stop(done);
            let due = last_ckpt.elapsed() >= Duration::from_secs_f64(cfg.checkpoint_minutes * 60.0)
                || (cfg.checkpoint_every > 0 && done % cfg.checkpoint_every == 0);
            if due || stopping || done == cfg.steps {
                trainer.checkpoint()?;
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
    Ok(RunSummary {
        step: trainer.steps_done(),
        last_val: trainer.last_val,
        best_val: trainer.best_val,
        pairs_per_s: (trained_pairs as f64 / train_time.max(1e-9)) as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tm_model::TransMatchConfig;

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

    /// `layers` + `layers` layers of `width` channels in 2 heads, feed-forward `ff`, `latents` latents.
    fn small_config(layers: usize, width: usize, ff: usize, latents: usize) -> TransMatchConfig {
        TransMatchConfig::new()
            .with_n_encoder_layers(layers)
            .with_n_decoder_layers(layers)
            .with_d_model(width)
            .with_n_heads(2)
            .with_d_ff(ff)
            .with_n_latents(latents)
    }

    #[test]
    fn residual_gain_finds_the_branch_ends() {
        let device = Device::flex().autodiff();
        let m = small_config(1, 16, 32, 4).init(&device);
        let mut p = Paths(Vec::new(), Vec::new());
        let m = burn::module::Module::map(m, &mut p);
        assert!(p.1.iter().any(|x| x == "decoder.decoder_layer.0.ff.linear_2.weight"), "{:?}", p.1);
        let before = expected_weights(&m);
        let m = burn::module::Module::map(m, &mut ResidualGain { gain: 0.5, path: Vec::new() });
        let after = expected_weights(&m);
        let changed = before.iter().zip(&after).filter(|(a, b)| (*a - *b).abs() > 1e-9).count();
        assert_eq!(changed, 4, "linear1 and ff.linear_2 weights of one encoder and one decoder layer");
    }

    /// Every parameter's gradient, flattened, in the model's order.
    fn flat_gradients(m: &TransMatch, grads: &GradientsParams) -> Vec<Vec<f32>> {
        struct Collect<'a>(&'a GradientsParams, Vec<Vec<f32>>);
        impl burn::module::ModuleVisitor for Collect<'_> {
            fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
                let g = self.0.get::<D>(param.id).expect("every parameter gets a gradient");
                self.1.push(g.into_data().try_to_vec::<f32>().unwrap());
            }
        }
        let mut c = Collect(grads, Vec::new());
        burn::module::Module::visit(m, &mut c);
        c.1
    }

    #[test]
    fn split_batch_gradients_equal_the_whole_batch() {
        let device = Device::flex().autodiff();
        // Heads of 16 channels: the fused kernel, as in training.
        let model = small_config(2, 32, 64, 8).init(&device);
        let cloud = |n: usize, seed: u64| -> Vec<tm_geom::Point> {
            tm_geom::fixtures::sphere(n, seed).into_iter().map(|p| [p[0] * 0.25, p[1] * 0.85 + 0.1 * p[0], p[2] * 0.15]).collect()
        };
        let batch: Vec<PreparedPair> = (0..5)
            .map(|k| {
                let (t, s) = (cloud(120, k), cloud(120, 50 + k));
                crate::data::normalise_pair(&t, &s, Some(&t)).unwrap()
            })
            .collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| batch_gradients(&model, &batch, LossKind::Supervised, 1.0, 0.0, &device))
        };
        let (whole_loss, whole) = run(1);
        let whole = flat_gradients(&model, &whole);
        let scale = whole.iter().flatten().fold(0f32, |m, g| m.max(g.abs()));
        assert!(scale > 0.0 && whole_loss > 0.0);
        // Two groups (3 + 2 pairs), then three (2 + 2 + 1).
        for threads in [2, 4] {
            let (loss, grads) = run(threads);
            assert!((loss - whole_loss).abs() <= 1e-5 * whole_loss, "{threads} threads: loss {loss} vs {whole_loss}");
            for (a, b) in flat_gradients(&model, &grads).iter().zip(&whole) {
                let diff = a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs()));
                assert!(diff <= 1e-4 * scale, "{threads} threads: gradient differs by {diff:e} (largest {scale:e})");
            }
            // Deterministic for a thread count.
            let again = flat_gradients(&model, &run(threads).1);
            assert_eq!(again, flat_gradients(&model, &grads), "{threads} threads: not deterministic");
        }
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
