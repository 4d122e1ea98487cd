//! The shared run loop of the competitor networks on a one-weight problem: a split run with a
//! resume is the uninterrupted run to the bit, validation keeps the best weights, and every
//! refusal (held run, nothing to resume, other widths, divergence) is an error naming the run.
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};
use tm_train::network_run::{run_network, LogLine, NetworkProgress, NetworkRun, RunSettings};
use tm_train::TrainError;

/// Autodiff graphs of concurrent tests interfere; run them one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// Fits `y = 2x` with one linear layer; `width` is the key a checkpoint must match, `nan_at`
/// poisons one step's loss, validation (every `validate_every` steps, the loop's cadence) is the weight's distance
/// from 2.
struct Toy {
    run_dir: PathBuf,
    width: usize,
    nan_at: Option<usize>,
    validate_every: usize,
}

impl NetworkRun for Toy {
    type Net = Linear;
    type Key = usize;
    type Error = TrainError;

    fn settings(&self) -> RunSettings {
        RunSettings {
            run_dir: self.run_dir.clone(),
            steps: 12,
            seed: 7,
            checkpoint_minutes: 1e-9,
            validate_every: self.validate_every,
            config_toml: "steps = 12\n".into(),
        }
    }
    fn key(&self) -> usize {
        self.width
    }
    fn init(&self, device: &Device) -> Linear {
        LinearConfig::new(1, 1).with_bias(false).init(device)
    }
    fn save(&self, net: &Linear, path: &Path) -> Result<(), TrainError> {
        let mut store = SafetensorsStore::from_file(path).overwrite(true);
        net.valid().save_into(&mut store).map_err(|e| TrainError::Checkpoint(e.to_string()))
    }
    fn lr(&self, step: usize) -> f64 {
        0.3 / (1.0 + 0.2 * step as f64)
    }
    fn loss(&self, net: &Linear, step: usize, device: &Device) -> Tensor<1> {
        let x: Vec<f32> = (0..4).map(|i| ((step * 4 + i) % 7) as f32 / 7.0 - 0.4).collect();
        let input = Tensor::<1>::from_floats(x.as_slice(), device).reshape([4, 1]);
        let loss = (net.forward(input.clone()) - input * 2.0).powi_scalar(2).mean();
        match self.nan_at {
            Some(s) if s == step => loss * f32::NAN,
            _ => loss,
        }
    }
    fn validate(&self, net: &Linear, done: usize) -> Result<Option<f32>, TrainError> {
        assert!(self.validate_every > 0 && done.is_multiple_of(self.validate_every), "validated at step {done} only when due");
        let w = net.weight.val().into_data().try_to_vec::<f32>().expect("f32 weight")[0];
        Ok(Some((w - 2.0).abs()))
    }
}

#[derive(Default)]
struct Lines(Vec<LogLine>);
impl NetworkProgress for Lines {
    fn step(&mut self, line: &LogLine, _total: usize) {
        self.0.push(line.clone());
    }
    fn message(&mut self, _: &str) {}
}

fn toy(run_dir: &Path) -> Toy {
    Toy { run_dir: run_dir.to_path_buf(), width: 1, nan_at: None, validate_every: 0 }
}

fn weight(path: &Path) -> f32 {
    let mut net = toy(Path::new("")).init(&Device::flex());
    net.load_from(&mut SafetensorsStore::from_file(path).allow_partial(false)).unwrap();
    net.weight.val().into_data().try_to_vec::<f32>().unwrap()[0]
}

#[test]
fn a_resumed_run_is_the_uninterrupted_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    let (straight, split) = (dir.path().join("straight"), dir.path().join("split"));
    let mut all = Lines::default();
    let summary = run_network(&toy(&straight), &device, false, None, &mut all).unwrap();
    assert_eq!(summary.step, 12);
    let mut parts = Lines::default();
    assert_eq!(run_network(&toy(&split), &device, false, Some(5), &mut parts).unwrap().step, 5);
    assert_eq!(run_network(&toy(&split), &device, true, None, &mut parts).unwrap().step, 12);
    let bits = |l: &Lines| l.0.iter().map(|x| (x.step, x.loss.to_bits())).collect::<Vec<_>>();
    assert_eq!(bits(&all), bits(&parts), "losses and Adam's state carried through the checkpoint");
    assert!(all.0[11].loss < 0.2 * all.0[0].loss, "it learns: {} → {}", all.0[0].loss, all.0[11].loss);
    assert_eq!(weight(&straight.join("last.safetensors")).to_bits(), weight(&split.join("last.safetensors")).to_bits());
    let log = std::fs::read_to_string(split.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 12, "the log holds each step once");
}

#[test]
fn validation_keeps_the_best_weights() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut lines = Lines::default();
    let trainee = Toy { validate_every: 4, ..toy(dir.path()) };
    let summary = run_network(&trainee, &Device::flex(), false, None, &mut lines).unwrap();
    let vals: Vec<(usize, f32)> = lines.0.iter().filter_map(|l| l.val_geodesic.map(|v| (l.step, v))).collect();
    assert_eq!(vals.iter().map(|v| v.0).collect::<Vec<_>>(), vec![4, 8, 12]);
    let best = vals.iter().map(|v| v.1).fold(f32::INFINITY, f32::min);
    assert_eq!(summary.best_val, Some(best));
    assert!(((weight(&dir.path().join("best.safetensors")) - 2.0).abs() - best).abs() < 1e-6);
}

#[test]
fn refusals_name_the_run_and_change_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    let run = dir.path().join("run");
    let mut quiet = Lines::default();
    let e = run_network(&toy(&run), &device, true, None, &mut quiet).unwrap_err().to_string();
    assert!(e.contains("no checkpoint to resume from") && e.contains("run"), "{e}");
    assert!(!run.exists(), "a refused resume creates nothing");
    run_network(&toy(&run), &device, false, Some(3), &mut quiet).unwrap();
    let before = std::fs::read(run.join("log.jsonl")).unwrap();
    let e = run_network(&toy(&run), &device, false, None, &mut quiet).unwrap_err().to_string();
    assert!(e.contains("already holds a run"), "{e}");
    let other = Toy { width: 2, ..toy(&run) };
    let e = run_network(&other, &device, true, None, &mut quiet).unwrap_err().to_string();
    assert!(e.contains("refusing to resume") && e.contains("step-00000003"), "{e}");
    {
        let _held = tm_train::RunLock::take(&run).unwrap();
        let e = run_network(&toy(&run), &device, true, None, &mut quiet).unwrap_err().to_string();
        assert!(e.contains("another trainer"), "{e}");
    }
    assert_eq!(std::fs::read(run.join("log.jsonl")).unwrap(), before, "the refusals left the log alone");
    let poisoned = Toy { nan_at: Some(5), ..toy(&run) };
    let e = run_network(&poisoned, &device, true, None, &mut quiet).unwrap_err().to_string();
    assert!(e.contains("diverged at step 6") && e.contains("run"), "{e}");
    assert_eq!(std::fs::read_to_string(run.join("checkpoints/latest")).unwrap().trim(), "step-00000005", "the last good checkpoint stays");
}
