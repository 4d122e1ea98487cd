//! Parity with the authors' PyTorch code on `tests/golden/` (see its README for how the
//! references were made: torch 2.15.0, CPU, float32, `make_golden.py`, seed 0).
use std::collections::HashMap;
use std::path::PathBuf;

/// Burn's autodiff graph is shared per device: tests that run the network take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

use burn::prelude::*;
use safetensors::SafeTensors;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor, tensor_to_points};
use tm_pipeline::refine::{refine_latents, RefineOptions, RefineProblem};

fn golden_dir() -> PathBuf {
    if let Ok(dir) = std::env::var("TRANSMATCH_GOLDEN") {
        return dir.into();
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

struct Golden {
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
}

impl Golden {
    fn load(name: &str) -> Golden {
        let path = golden_dir().join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("golden file {} missing ({e}); set TRANSMATCH_GOLDEN", path.display()));
        let st = SafeTensors::deserialize(&bytes).expect("golden safetensors");
        let tensors = st
            .tensors()
            .into_iter()
            .map(|(n, v)| {
                let data: Vec<f32> = v.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
                (n, (v.shape().to_vec(), data))
            })
            .collect();
        Golden { tensors }
    }
    fn get(&self, name: &str) -> &[f32] {
        &self.tensors.get(name).unwrap_or_else(|| panic!("no {name}")).1
    }
    fn points(&self, name: &str) -> Vec<[f32; 3]> {
        self.get(name).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
    }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn flat(points: &[[f32; 3]]) -> Vec<f32> {
    points.iter().flatten().copied().collect()
}

fn model() -> (tm_model::TransMatch, Device) {
    let device = Device::flex();
    let (model, config) =
        tm_model::load_checkpoint(&golden_dir().join("weights_authors_naming.safetensors"), None, &device).expect("golden weights load");
    assert_eq!(config, tm_model::TransMatchConfig::paper());
    (model, device)
}

#[test]
fn golden_areas_latents_and_registration() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let r = Golden::load("reference.safetensors");
    let (model, device) = model();
    for (suffix, with_plain) in [("", true), ("_b", false)] {
        let source = r.points(&format!("source{suffix}"));
        let target = r.points(&format!("target{suffix}"));
        let area_s = estimate_areas(&source, AREA_RADIUS);
        let area_t = estimate_areas(&target, AREA_RADIUS);
        assert_eq!(area_s, r.get(&format!("area_source{suffix}")), "source areas{suffix} differ");
        assert_eq!(area_t, r.get(&format!("area_target{suffix}")), "target areas{suffix} differ");
        let latents = model.encode(points_to_tensor(&target, &device), Some(log_areas_to_tensor(&area_t, &device)));
        let latents_v = latents.clone().into_data().try_to_vec::<f32>().unwrap();
        let d = max_abs_diff(&latents_v, r.get(&format!("latents{suffix}")));
        assert!(d <= 2e-5, "latents{suffix}: max abs diff {d}");
        let registered = model.decode(points_to_tensor(&source, &device), Some(log_areas_to_tensor(&area_s, &device)), latents);
        let d = max_abs_diff(&flat(&tensor_to_points(registered, 0)), r.get(&format!("registered{suffix}")));
        assert!(d <= 2e-5, "registered{suffix}: max abs diff {d}");
        eprintln!("pair{suffix}: registered max abs diff {d:.2e}");
        if with_plain {
            let plain = model.register(points_to_tensor(&source, &device), None, points_to_tensor(&target, &device), None);
            let d = max_abs_diff(&flat(&tensor_to_points(plain, 0)), r.get("registered_plain_attention"));
            assert!(d <= 2e-5, "registered_plain_attention: max abs diff {d}");
        }
    }
}

#[test]
fn golden_refinement() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let r = Golden::load("reference.safetensors");
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(golden_dir().join("meta.json")).unwrap()).unwrap();
    let expected_losses: Vec<f32> =
        meta["refine"]["chamfer_losses_before_each_step"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
    let (model, device) = model();
    let source = r.points("source");
    let target = r.points("target");
    let area_s = estimate_areas(&source, AREA_RADIUS);
    let latents = Tensor::<3>::from_data(TensorData::new(r.get("latents").to_vec(), [1, 32, 64]), &device);
    let options = RefineOptions { steps: expected_losses.len(), tear_guard: None, ..RefineOptions::default() };
    let out = refine_latents(&model, &source, Some(&area_s), &target, latents, &options, &mut |_, _| {});
    for (step, (ours, theirs)) in out.losses.iter().zip(&expected_losses).enumerate() {
        assert!((ours - theirs).abs() <= 1e-4, "step {step}: loss {ours} vs {theirs}");
    }
    let d = max_abs_diff(&out.latents.clone().into_data().try_to_vec::<f32>().unwrap(), r.get("refined_latents"));
    assert!(d <= 1e-3, "refined_latents: max abs diff {d}");
    let registered = model.decode(points_to_tensor(&source, &device), Some(log_areas_to_tensor(&area_s, &device)), out.latents);
    let d = max_abs_diff(&flat(&tensor_to_points(registered, 0)), r.get("refined_registered"));
    assert!(d <= 1e-3, "refined_registered: max abs diff {d}");
}

#[test]
fn the_tear_guard_returns_the_last_check_that_passed() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let r = Golden::load("reference.safetensors");
    let (model, device) = model();
    let (source, target) = (r.points("source"), r.points("target"));
    let area_s = estimate_areas(&source, AREA_RADIUS);
    let latents = || Tensor::<3>::from_data(TensorData::new(r.get("latents").to_vec(), [1, 32, 64]), &device);
    let run = |guard| {
        let options = RefineOptions { steps: 12, tear_guard: guard, ..RefineOptions::default() };
        refine_latents(&model, &source, Some(&area_s), &target, latents(), &options, &mut |_, _| {})
    };
    let plain = run(None);
    assert_eq!(plain.kept_steps, 12);
    // A guard that never fires changes nothing.
    let loose = run(Some(1e6));
    assert_eq!((loose.kept_steps, &loose.losses), (12, &plain.losses));
    let values = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(values(loose.latents), values(plain.latents.clone()));
    // A bound below the start's own distortion rejects every check: the unrefined latents come
    // back, though every step ran.
    let strict = run(Some(0.5));
    assert_eq!((strict.kept_steps, strict.losses.len()), (0, 12));
    assert_eq!(values(strict.latents), values(latents()));
}

/// Replaces every parameter by its gradient, so burn-store names the gradients for us.
struct GradsAsParams<'a>(&'a burn::optim::GradientsParams);

impl burn::module::ModuleMapper for GradsAsParams<'_> {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let grad = self.0.get::<D>(param.id).unwrap_or_else(|| panic!("parameter {:?} got no gradient", param.id));
        burn::module::Param::initialized(param.id, grad)
    }
}

#[test]
fn golden_training_gradients() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use burn::module::Module;
    use burn_store::{ModuleSnapshot, SafetensorsStore};
    let r = Golden::load("reference.safetensors");
    let g = Golden::load("gradients.safetensors");
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(golden_dir().join("meta.json")).unwrap()).unwrap();
    let device = Device::flex().autodiff();
    let (model, _) = tm_model::load_checkpoint(&golden_dir().join("weights_authors_naming.safetensors"), None, &device).unwrap();
    let (targets, sources) = (r.get("train_targets").to_vec(), r.get("train_sources").to_vec());
    let clouds = |flat: &[f32]| -> Vec<Vec<[f32; 3]>> {
        flat.chunks_exact(3000).map(|c| c.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()).collect()
    };
    let (t_clouds, s_clouds) = (clouds(&targets), clouds(&sources));
    let areas = |cs: &[Vec<[f32; 3]>]| -> Vec<Vec<f32>> { cs.iter().map(|c| estimate_areas(c, AREA_RADIUS)).collect() };
    let (ta, sa) = (areas(&t_clouds), areas(&s_clouds));
    let ta_refs: Vec<&[f32]> = ta.iter().map(Vec::as_slice).collect();
    let sa_refs: Vec<&[f32]> = sa.iter().map(Vec::as_slice).collect();
    let t_refs: Vec<&[[f32; 3]]> = t_clouds.iter().map(Vec::as_slice).collect();
    let s_refs: Vec<&[[f32; 3]]> = s_clouds.iter().map(Vec::as_slice).collect();
    let target = tm_model::bridge::batch_to_tensor(&t_refs, &device);
    let source = tm_model::bridge::batch_to_tensor(&s_refs, &device);
    assert_eq!(target.dims(), [2, 1000, 3]);
    let out = model.register(
        source,
        Some(tm_model::bridge::batch_log_areas(&sa_refs, &device)),
        target.clone(),
        Some(tm_model::bridge::batch_log_areas(&ta_refs, &device)),
    );
    let loss = (out - target).powi_scalar(2).sum();
    let loss_value = loss.clone().into_scalar::<f32>();
    let expected_loss = meta["train_loss"].as_f64().unwrap() as f32;
    assert!((loss_value - expected_loss).abs() <= 1e-4 * expected_loss, "loss {loss_value} vs {expected_loss}");
    let grads = burn::optim::GradientsParams::from_grads(loss.backward(), &model);
    let grad_model = model.clone().map(&mut GradsAsParams(&grads));
    let mut store = SafetensorsStore::from_bytes(None);
    grad_model.save_into(&mut store).unwrap();
    let bytes = store.get_bytes().unwrap();
    let ours = SafeTensors::deserialize(&bytes).unwrap();
    let mut compared = Vec::new();
    for (name, (shape, reference)) in &g.tensors {
        let authors = name.strip_prefix("grad.").expect("grad. prefix");
        let (our_name, transpose) = tm_model::checkpoint::authors_to_ours(authors);
        let view = ours.tensor(&our_name).unwrap_or_else(|_| panic!("no gradient for {our_name}"));
        let mut value: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        if transpose && shape.len() == 2 {
            let (rows, cols) = (shape[0], shape[1]);
            value = (0..rows * cols).map(|k| value[(k % cols) * rows + k / cols]).collect();
        }
        let diff = value.iter().zip(reference).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt();
        let norm = reference.iter().map(|b| (*b as f64).powi(2)).sum::<f64>().sqrt();
        compared.push((authors.to_string(), diff, norm));
    }
    assert_eq!(compared.len(), ours.names().len(), "every parameter's gradient compared");
    // All gradients together within 1e-4 relative (measured: 9e-6). Each parameter within 2e-3
    // relative, plus an absolute floor at 1e-8 of the largest gradient: float32 round-off of the
    // whole backward pass reaches the small gradients of the first encoder layers (norm ~6,
    // against ~1e4 for the largest) at ~1e-3 of their norm, and where depends on the summation
    // order of the matrix products, which differs between instruction sets (AVX-512: every
    // parameter under 1e-3; AVX2: encoder layer 1's latent self-attention at 1.1e-3, on either
    // attention path). The k_linear biases have exactly zero gradient (adding q·b_k to a whole
    // softmax row changes nothing), so theirs and ours are pure round-off (~1e-6 .. 2e-5) and
    // only the floor bounds them.
    let total = |f: fn(&(String, f64, f64)) -> f64| compared.iter().map(|c| f(c).powi(2)).sum::<f64>().sqrt();
    let (diff_all, norm_all) = (total(|c| c.1), total(|c| c.2));
    assert!(diff_all <= 1e-4 * norm_all, "all gradients: |ours - ref| = {diff_all:.3e}, |ref| = {norm_all:.3e}");
    let floor = 1e-8 * compared.iter().map(|c| c.2).fold(0.0, f64::max);
    for (authors, diff, norm) in compared {
        assert!(diff <= 2e-3 * norm + floor, "{authors}: |ours - ref| = {diff:.3e}, |ref| = {norm:.3e}");
    }
}

#[test]
fn refining_both_directions_together_equals_two_refinements() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let r = Golden::load("reference.safetensors");
    let (model, device) = model();
    let (source, target) = (r.points("source"), r.points("target"));
    let (area_s, area_t) = (estimate_areas(&source, AREA_RADIUS), estimate_areas(&target, AREA_RADIUS));
    let encode = |pts: &[[f32; 3]], areas: &[f32]| model.encode(points_to_tensor(pts, &device), Some(log_areas_to_tensor(areas, &device)));
    let options = RefineOptions { steps: 12, ..RefineOptions::default() };
    let one = |s: &[[f32; 3]], sa: &[f32], t: &[[f32; 3]], ta: &[f32]| {
        refine_latents(&model, s, Some(sa), t, encode(t, ta), &options, &mut |_, _| {})
    };
    let separate = [one(&source, &area_s, &target, &area_t), one(&target, &area_t, &source, &area_s)];
    let values = |t: &Tensor<3>| t.clone().into_data().try_to_vec::<f32>().unwrap();
    // One thread: one batched decoding a step; two: the directions side by side, one thread each.
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let problems = vec![
            RefineProblem { source: &source, source_areas: Some(&area_s), target: &target, latents: encode(&target, &area_t) },
            RefineProblem { source: &target, source_areas: Some(&area_t), target: &source, latents: encode(&source, &area_s) },
        ];
        let mut reported = Vec::new();
        let together =
            pool.install(|| tm_pipeline::refine_latents_batch(&model, problems, &options, &mut |step, loss| reported.push((step, loss))));
        for (b, s) in together.iter().zip(&separate) {
            assert_eq!(b.kept_steps, s.kept_steps, "{threads} threads");
            assert!(max_abs_diff(&b.losses, &s.losses) < 1e-4, "{threads} threads: {:?} vs {:?}", b.losses, s.losses);
            assert!(max_abs_diff(&values(&b.latents), &values(&s.latents)) < 1e-3, "{threads} threads");
        }
        // Progress: each step once, in order, with the two directions' summed loss.
        assert_eq!(reported.iter().map(|r| r.0).collect::<Vec<_>>(), (0..options.steps).collect::<Vec<_>>(), "{threads} threads");
        for (step, loss) in reported {
            let sum = together[0].losses[step] + together[1].losses[step];
            assert!((loss - sum).abs() <= 1e-5 * sum.abs(), "{threads} threads, step {step}: {loss} vs {sum}");
        }
    }
}
