//! Parity with the authors' PyTorch code on `shared/golden/` (see its README for how the
//! references were made: torch 2.15.0, CPU, float32, `make_golden.py`, seed 0).
use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use safetensors::SafeTensors;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor, tensor_to_points};
use tm_pipeline::refine::{refine_latents, RefineOptions};

fn golden_dir() -> PathBuf {
    if let Ok(dir) = std::env::var("TRANSMATCH_GOLDEN") {
        return dir.into();
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/golden")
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
    let (model, config) = tm_model::load_checkpoint(&golden_dir().join("weights_authors_naming.safetensors"), None, &device).expect("golden weights load");
    assert_eq!(config, tm_model::TransMatchConfig::paper());
    (model, device)
}

#[test]
fn golden_areas_latents_and_registration() {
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
    let r = Golden::load("reference.safetensors");
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(golden_dir().join("meta.json")).unwrap()).unwrap();
    let expected_losses: Vec<f32> = meta["refine"]["chamfer_losses_before_each_step"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
    let (model, device) = model();
    let source = r.points("source");
    let target = r.points("target");
    let area_s = estimate_areas(&source, AREA_RADIUS);
    let latents = Tensor::<3>::from_data(TensorData::new(r.get("latents").to_vec(), [1, 32, 64]), &device);
    let options = RefineOptions { steps: expected_losses.len(), ..RefineOptions::default() };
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
