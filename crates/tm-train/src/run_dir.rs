//! A run directory: its lock, the refusals that keep an earlier run safe, atomic checkpoints
//! (model + optimiser state + [`State`]), the log and its curves.
//!
//! ```text
//! run_dir/ .lock  config.toml  log.jsonl  loss.png  best.safetensors  last.safetensors
//!          checkpoints/latest  checkpoints/step-NNNNNNNN/{model.bpk, optim.bpk, state.json}
//! ```
use std::path::{Path, PathBuf};

use burn::optim::{ModuleOptimizer, OptimizerRecord};
use burn::prelude::*;
use burn_store::{BurnpackStore, ModuleSnapshot};
use serde::{Deserialize, Serialize};
use tm_model::{save_checkpoint, TransMatch, TransMatchConfig};

use crate::config::TrainConfig;
use crate::trainer::LogLine;
use crate::TrainError;

/// Checkpoints kept on disk (older ones are removed).
const KEEP_CHECKPOINTS: usize = 2;

/// Publishes checkpoint `step` under `root` (a run's `checkpoints/`): `fill` writes its files
/// into a temporary folder, which is renamed to `step-NNNNNNNN`, then `latest` names it, and all
/// but the newest [`KEEP_CHECKPOINTS`] are removed. A crash at any point leaves `latest` naming a
/// whole checkpoint.
///
/// # Errors
/// `fill`'s errors, I/O failures.
pub fn publish_checkpoint(root: &Path, step: usize, fill: impl FnOnce(&Path) -> Result<(), TrainError>) -> Result<(), TrainError> {
    std::fs::create_dir_all(root).map_err(|e| TrainError::io(root, e))?;
    let name = format!("step-{step:08}");
    let tmp = root.join(format!(".{name}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    fill(&tmp)?;
    let dest = root.join(&name);
    let _ = std::fs::remove_dir_all(&dest);
    std::fs::rename(&tmp, &dest).map_err(|e| TrainError::io(&dest, e))?;
    tm_geom::io::write_atomic(&root.join("latest"), name.as_bytes())?;
    let mut old: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| TrainError::io(root, e))?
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

/// What `state.json` of a checkpoint records (the RNG state is implied by seed and step).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct State {
    pub step: usize,
    pub seed: u64,
    pub best_val: Option<f32>,
    pub elapsed_s: f64,
    pub model_config: TransMatchConfig,
}

/// One trainer per run directory: `run/.lock` holds the owner's process id, created
/// exclusively; a lock whose process is gone is taken over. Removed when dropped. Every trainer
/// (the network's and the competitors') holds one while it writes a run directory.
#[derive(Debug)]
pub struct RunLock(PathBuf);

impl RunLock {
    /// Takes the lock of the existing directory `run`.
    ///
    /// # Errors
    /// Another live trainer holds it; I/O.
    pub fn take(run: &Path) -> Result<RunLock, TrainError> {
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

/// An open run directory, locked for this trainer.
pub(crate) struct RunDir {
    path: PathBuf,
    /// Whether `checkpoints/latest` exists (a run to resume).
    pub has_checkpoint: bool,
    _lock: RunLock,
}

impl RunDir {
    /// Creates or opens `cfg.run_dir`, takes its lock and refuses what would overwrite an
    /// earlier run: a plain start where a checkpoint (or a best/last/log) exists, `resume`
    /// where none does. Writes the effective `config.toml`.
    pub fn open(cfg: &TrainConfig, resume: bool) -> Result<RunDir, TrainError> {
        let run = &cfg.run_dir;
        std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
        let lock = RunLock::take(run)?;
        let has_checkpoint = run.join("checkpoints").join("latest").exists();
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
        if has_checkpoint {
            // The run's own settings, as its first stretch wrote them: a resume with other flags
            // would not continue the same run.
            let earlier = std::fs::read_to_string(run.join("config.toml")).ok().and_then(|t| toml::from_str::<TrainConfig>(&t).ok());
            if let Some(diff) = earlier.map(|e| cfg.resume_differences(&e)).filter(|d| !d.is_empty()) {
                return Err(TrainError::Config(format!(
                    "{}: --resume continues a run with the settings it was started with, but this one has {}; give the same settings, or another run folder",
                    run.display(),
                    diff.join(", ")
                )));
            }
        }
        if !has_checkpoint {
            if let Some(f) = ["best.safetensors", "last.safetensors", "log.jsonl"].iter().find(|f| run.join(f).exists()) {
                return Err(TrainError::Checkpoint(format!(
                    "{} holds {f} of an earlier run but no checkpoint; move it away or choose another run_dir (nothing was overwritten)",
                    run.display()
                )));
            }
        }
        let text = toml::to_string(cfg).map_err(|e| TrainError::Config(e.to_string()))?;
        tm_geom::io::write_atomic(&run.join("config.toml"), text.as_bytes())?;
        Ok(RunDir { path: run.clone(), has_checkpoint, _lock: lock })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn checkpoints(&self) -> PathBuf {
        self.path.join("checkpoints")
    }

    /// Writes `checkpoints/step-N/` (model, optimiser, state) through [`publish_checkpoint`].
    pub fn write_checkpoint(&self, model: &TransMatch, optim: &ModuleOptimizer, state: &State) -> Result<(), TrainError> {
        publish_checkpoint(&self.checkpoints(), state.step, |tmp| {
            let mut store = BurnpackStore::from_file(tmp.join("model.bpk")).overwrite(true);
            model.save_into(&mut store).map_err(|e| TrainError::Checkpoint(format!("{}: {e}", tmp.display())))?;
            optim.to_record().save(tmp.join("optim.bpk")).map_err(|e| TrainError::Checkpoint(format!("{}: {e}", tmp.display())))?;
            let json = serde_json::to_vec_pretty(state).expect("state serialises");
            std::fs::write(tmp.join("state.json"), json).map_err(|e| TrainError::io(tmp, e))
        })
    }

    /// Loads the latest checkpoint: model (with its parameter ids), optimiser, state. Refuses
    /// a checkpoint of another network or seed, and weights that are not all finite.
    pub fn read_checkpoint(
        &self,
        cfg: &TrainConfig,
        device: &Device,
        optim: ModuleOptimizer,
    ) -> Result<(TransMatch, ModuleOptimizer, State), TrainError> {
        let root = self.checkpoints();
        let latest = std::fs::read_to_string(root.join("latest"))
            .map_err(|_| TrainError::Checkpoint(format!("{}: no checkpoint to resume from (no `latest`)", root.display())))?;
        let dir = root.join(latest.trim());
        let bad = |r: String| {
            TrainError::Checkpoint(format!("{}: {r}; refusing to resume (delete the run directory to start over)", dir.display()))
        };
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
        if let Some(name) = tm_model::non_finite_parameter(&model) {
            return Err(bad(format!("model.bpk: parameter `{name}` holds NaN or infinite values")));
        }
        let record = OptimizerRecord::load(dir.join("optim.bpk")).map_err(|e| bad(format!("optim.bpk: {e}")))?;
        Ok((model, optim.load_record(record), state))
    }

    /// The log lines up to `upto` (a resume drops those after its checkpoint).
    pub fn read_log(&self, upto: usize) -> Vec<LogLine> {
        std::fs::read_to_string(self.path.join("log.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<LogLine>(l).ok())
            .filter(|l| l.step <= upto)
            .collect()
    }

    /// Rewrites `log.jsonl` atomically and redraws `loss.png`.
    pub fn write_log(&self, lines: &[LogLine]) -> Result<(), TrainError> {
        let text: String = lines.iter().map(|l| serde_json::to_string(l).expect("log line") + "\n").collect();
        tm_geom::io::write_atomic(&self.path.join("log.jsonl"), text.as_bytes())?;
        let loss: Vec<(f32, f32)> = lines.iter().map(|l| (l.step as f32, l.loss)).collect();
        let val: Vec<(f32, f32)> = lines.iter().filter_map(|l| l.val_geodesic.map(|v| (l.step as f32, v))).collect();
        let img = tm_viz::curve::plot_lines(&[("train loss".into(), loss)], &[("val geodesic error".into(), val)], "training");
        Ok(tm_viz::sheet::save_png(&img, &self.path.join("loss.png"))?)
    }

    /// Saves `best.safetensors` or `last.safetensors` (`which`).
    pub fn save_weights(&self, which: &str, model: &TransMatch, config: &TransMatchConfig) -> Result<(), TrainError> {
        Ok(save_checkpoint(model, config, &self.path.join(format!("{which}.safetensors")))?)
    }
}
