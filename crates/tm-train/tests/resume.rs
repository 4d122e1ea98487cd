//! Kill-and-resume gives the same loss curve as an uninterrupted run; bad checkpoints are refused.
use std::path::Path;
use std::sync::Mutex;

use burn::prelude::Device;
use tm_data::dataset::{generate_pairs, generate_train, PairOptions, TrainOptions};
use tm_data::procedural::ProceduralBody;
use tm_train::{train, MixSource, Progress, TrainConfig};

/// Autodiff graphs of concurrent tests interfere; run them one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

struct Quiet;
impl Progress for Quiet {
    fn step(&mut self, _: usize, _: usize, _: f32, _: f32) {}
    fn message(&mut self, _: &str) {}
}

fn tiny(data: &Path, run: &Path) -> TrainConfig {
    TrainConfig {
        data: data.to_path_buf(),
        run_dir: run.to_path_buf(),
        steps: 6,
        batch_size: 4,
        points: 64,
        lr: 1e-3,
        latents: 4,
        width: 16,
        layers: 1,
        heads: 2,
        ff: 32,
        validate_every: 0,
        holdout: 0.0,
        seed: 3,
        ..Default::default()
    }
}

fn losses(run: &Path) -> Vec<f32> {
    std::fs::read_to_string(run.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"].as_f64().unwrap() as f32)
        .collect()
}

fn dataset(dir: &Path) {
    dataset_of(dir, 128, 1);
}

fn dataset_of(dir: &Path, pool: usize, seed: u64) {
    generate_train(&ProceduralBody::new(), dir, &TrainOptions { count: 10, pool, max_yaw: 0.3, seed, ..Default::default() }, &|_| {})
        .unwrap();
}

#[test]
fn interrupted_run_resumes_exactly() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data);
    let device = Device::flex();
    let whole = tiny(&data, &tmp.path().join("whole"));
    train(&whole, &device, false, &mut Quiet, &|_| false).unwrap();
    let split = tiny(&data, &tmp.path().join("split"));
    let s = train(&split, &device, false, &mut Quiet, &|step| step >= 3).unwrap();
    assert_eq!(s.step, 3);
    // Starting again without --resume is refused; with it, the run continues.
    assert!(train(&split, &device, false, &mut Quiet, &|_| false).unwrap_err().to_string().contains("--resume"));
    let s = train(&split, &device, true, &mut Quiet, &|_| false).unwrap();
    assert_eq!(s.step, 6);
    let (a, b) = (losses(&whole.run_dir), losses(&split.run_dir));
    assert_eq!(a.len(), 6);
    assert_eq!(b.len(), 6);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-5 * x.abs().max(1.0), "{a:?} vs {b:?}");
    }
    assert!(split.run_dir.join("loss.png").is_file() && split.run_dir.join("last.safetensors").is_file());
}

#[test]
fn a_mixed_run_resumes_exactly_and_reads_both_sets() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    dataset(&a);
    // Another pool size and other bodies: its vertex ids do not match a's.
    dataset_of(&b, 96, 2);
    let device = Device::flex();
    let mixed = |run: &str| TrainConfig { mix: vec![MixSource { data: b.clone(), share: 0.5 }], ..tiny(&a, &tmp.path().join(run)) };
    let whole = mixed("whole");
    train(&whole, &device, false, &mut Quiet, &|_| false).unwrap();
    let split = mixed("split");
    assert_eq!(train(&split, &device, false, &mut Quiet, &|step| step >= 2).unwrap().step, 2);
    assert_eq!(train(&split, &device, true, &mut Quiet, &|_| false).unwrap().step, 6);
    let (x, y) = (losses(&whole.run_dir), losses(&split.run_dir));
    assert_eq!(x.len(), 6);
    for (p, q) in x.iter().zip(&y) {
        assert!((p - q).abs() <= 1e-5 * p.abs().max(1.0), "{x:?} vs {y:?}");
    }
    // The same seed on a alone draws other batches: b's pairs are in the mixed run.
    let alone = tiny(&a, &tmp.path().join("alone"));
    train(&alone, &device, false, &mut Quiet, &|_| false).unwrap();
    let z = losses(&alone.run_dir);
    assert!(x.iter().chain(&z).all(|l| l.is_finite()));
    assert!(x.iter().zip(&z).filter(|(p, q)| (*p - *q).abs() > 1e-6 * p.abs()).count() >= 3, "{x:?} vs {z:?}");
    // A missing mix set is named before anything is written.
    let missing =
        TrainConfig { mix: vec![MixSource { data: tmp.path().join("nowhere"), share: 0.3 }], ..tiny(&a, &tmp.path().join("missing")) };
    let e = train(&missing, &device, false, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("nowhere"), "{e}");
    assert!(!tmp.path().join("missing").exists(), "no run directory for a run that cannot start");
}

#[test]
fn earlier_outputs_are_never_overwritten() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data);
    let device = Device::flex();
    let cfg = tiny(&data, &tmp.path().join("run"));
    // --resume with nothing to resume from: an error, and the folder stays as it was.
    std::fs::create_dir_all(&cfg.run_dir).unwrap();
    std::fs::write(cfg.run_dir.join("best.safetensors"), b"earlier weights").unwrap();
    let e = train(&cfg, &device, true, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("no checkpoint to resume from"), "{e}");
    // A plain run in a folder holding an earlier run's weights is refused too.
    let e = train(&cfg, &device, false, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("best.safetensors") && e.contains("nothing was overwritten"), "{e}");
    assert_eq!(std::fs::read(cfg.run_dir.join("best.safetensors")).unwrap(), b"earlier weights");
    // A live trainer's lock keeps a second one out; a stale lock is taken over.
    std::fs::remove_file(cfg.run_dir.join("best.safetensors")).unwrap();
    std::fs::write(cfg.run_dir.join(".lock"), std::process::id().to_string()).unwrap();
    let e = train(&cfg, &device, false, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("another trainer"), "{e}");
    std::fs::write(cfg.run_dir.join(".lock"), "4000000000").unwrap();
    train(&cfg, &device, false, &mut Quiet, &|step| step >= 1).unwrap();
    assert!(!cfg.run_dir.join(".lock").exists(), "the lock is released");
}

#[test]
fn corrupt_or_mismatched_checkpoints_are_refused() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    dataset(&data);
    let device = Device::flex();
    let cfg = tiny(&data, &tmp.path().join("run"));
    train(&cfg, &device, false, &mut Quiet, &|step| step >= 2).unwrap();
    let wider = TrainConfig { width: 32, ..cfg.clone() };
    let e = train(&wider, &device, true, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("differs"), "{e}");
    let latest = std::fs::read_to_string(cfg.run_dir.join("checkpoints/latest")).unwrap();
    std::fs::write(cfg.run_dir.join("checkpoints").join(latest.trim()).join("model.bpk"), b"garbage").unwrap();
    let e = train(&cfg, &device, true, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("model.bpk") && e.contains("refusing"), "{e}");
    // Weights that load but hold NaN are refused by name, not reported as a divergence.
    struct Poison;
    impl burn::module::ModuleMapper for Poison {
        fn map_float<const D: usize>(
            &mut self,
            p: burn::module::Param<burn::tensor::Tensor<D>>,
        ) -> burn::module::Param<burn::tensor::Tensor<D>> {
            p.map(|t| t.mul_scalar(f32::NAN))
        }
    }
    let poisoned = burn::module::Module::map(cfg.model_config().init(&device.clone().autodiff()), &mut Poison);
    let mut store =
        burn_store::BurnpackStore::from_file(cfg.run_dir.join("checkpoints").join(latest.trim()).join("model.bpk")).overwrite(true);
    burn_store::ModuleSnapshot::save_into(&poisoned, &mut store).unwrap();
    let e = train(&cfg, &device, true, &mut Quiet, &|_| false).unwrap_err().to_string();
    assert!(e.contains("model.bpk") && e.contains("NaN") && e.contains("parameter `"), "{e}");
}

#[test]
fn short_training_lowers_the_validation_error() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    generate_train(
        &ProceduralBody::new(),
        &data,
        &TrainOptions { count: 24, pool: 256, max_yaw: 0.3, seed: 1, ..Default::default() },
        &|_| {},
    )
    .unwrap();
    let val = tmp.path().join("val");
    generate_pairs(
        &ProceduralBody::new(),
        &val,
        &PairOptions { count: 3, identities: 3, poses: 2, points: Some(200), seed: 5, ..Default::default() },
        tm_geom::shard::Shard::ALL,
        &|_| {},
    )
    .unwrap();
    // Width 64 with 4 heads: the paper's head width, so training runs through the fused
    // attention kernel and its backward pass where the CPU has it.
    let cfg = TrainConfig {
        steps: 500,
        validate_every: 500,
        validation_set: Some(val),
        validation_pairs: 3,
        points: 128,
        width: 64,
        ff: 64,
        latents: 8,
        layers: 2,
        batch_size: 8,
        lr: 2e-3,
        rotation_degrees: 30.0,
        ..tiny(&data, &tmp.path().join("run"))
    };
    let device = Device::flex();
    let untrained = TrainConfig { steps: 1, lr: 1e-12, validate_every: 1, run_dir: tmp.path().join("run0"), ..cfg.clone() };
    let before = train(&untrained, &device, false, &mut Quiet, &|_| false).unwrap().last_val.unwrap();
    let after = train(&cfg, &device, false, &mut Quiet, &|_| false).unwrap().last_val.unwrap();
    assert!(after < 0.9 * before, "validation error {before} → {after}");
}
