//! Model properties at toy sizes (d_model = 16, 2 heads, 1 + 1 layers, 16–40 points).
use burn::prelude::*;
use tm_geom::area::{estimate_areas, AREA_RADIUS};
use tm_geom::fixtures;
use tm_model::bridge::{log_areas_to_tensor, points_to_tensor, tensor_to_points};
use tm_model::{load_checkpoint, save_checkpoint, TransMatchConfig};

/// Burn's autodiff graph is shared per device: tests that run the network take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn toy() -> TransMatchConfig {
    TransMatchConfig::new()
        .with_n_latents(4)
        .with_d_model(32)
        .with_n_encoder_layers(1)
        .with_n_decoder_layers(1)
        .with_n_heads(2)
        .with_d_ff(32)
        .with_max_seq_len(8)
}

/// Scales every weight up so the toy network's output depends clearly on its input (a random
/// init is almost constant over points, as the golden README notes for the paper model).
struct Gain(f32);
impl burn::module::ModuleMapper for Gain {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let gain = self.0;
        if D == 1 {
            return param;
        }
        param.map(|t| (t * gain).detach())
    }
}

fn sensitive(config: &TransMatchConfig, device: &Device) -> tm_model::TransMatch {
    burn::module::Module::map(config.init(device), &mut Gain(2.5))
}

fn cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
    fixtures::sphere(n, seed).into_iter().map(|p| p.map(|c| c * 0.3)).collect()
}

fn max_diff(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn flat(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn shapes_and_permutation_equivariance() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(1);
    let model = sensitive(&toy(), &device);
    let (s, t) = (cloud(24, 1), cloud(40, 2));
    let (sa, ta) = (estimate_areas(&s, AREA_RADIUS), estimate_areas(&t, AREA_RADIUS));
    let latents = model.encode(points_to_tensor(&t, &device), Some(log_areas_to_tensor(&ta, &device)));
    assert_eq!(latents.dims(), [1, 4, 32]);
    let out = tensor_to_points(model.decode(points_to_tensor(&s, &device), Some(log_areas_to_tensor(&sa, &device)), latents.clone()), 0);
    assert_eq!(out.len(), 24);
    // Permuting the source permutes the output the same way.
    let perm: Vec<usize> = (0..24).rev().collect();
    let (sp, sap): (Vec<_>, Vec<_>) = perm.iter().map(|&i| (s[i], sa[i])).unzip();
    let outp = tensor_to_points(model.decode(points_to_tensor(&sp, &device), Some(log_areas_to_tensor(&sap, &device)), latents.clone()), 0);
    let back: Vec<[f32; 3]> = perm.iter().map(|&i| out[i]).collect();
    assert!(max_diff(&outp, &back) < 1e-5);
    // Permuting the target leaves the latents unchanged.
    let tperm: Vec<usize> = (0..40).map(|i| (i * 7) % 40).collect();
    let (tp, tap): (Vec<_>, Vec<_>) = tperm.iter().map(|&i| (t[i], ta[i])).unzip();
    let latents_p = model.encode(points_to_tensor(&tp, &device), Some(log_areas_to_tensor(&tap, &device)));
    let d = flat(latents).iter().zip(flat(latents_p)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(d < 1e-5, "latents changed by {d}");
}

#[test]
fn uniform_areas_equal_plain_attention_and_areas_matter() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(2);
    let model = sensitive(&toy(), &device);
    let (s, t) = (cloud(30, 3), cloud(30, 4));
    let run = |sa: Option<&[f32]>, ta: Option<&[f32]>| {
        tensor_to_points(
            model.register(
                points_to_tensor(&s, &device),
                sa.map(|a| log_areas_to_tensor(a, &device)),
                points_to_tensor(&t, &device),
                ta.map(|a| log_areas_to_tensor(a, &device)),
            ),
            0,
        )
    };
    let plain = run(None, None);
    let uniform = vec![0.37f32; 30];
    assert!(max_diff(&plain, &run(Some(&uniform), Some(&uniform))) < 1e-5);
    let varied: Vec<f32> = (0..30).map(|i| 1.0 / (1 + i % 5) as f32).collect();
    let d = max_diff(&plain, &run(Some(&varied), Some(&varied)));
    assert!(d > 1e-4, "area weights have no effect ({d})");
}

#[test]
fn same_seed_same_model() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    let (s, t) = (cloud(16, 5), cloud(16, 6));
    let run = || {
        device.seed(7);
        let m = sensitive(&toy(), &device);
        flat(m.register(points_to_tensor(&s, &device), None, points_to_tensor(&t, &device), None))
    };
    assert_eq!(run(), run());
}

#[test]
fn backward_reaches_every_parameter() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex().autodiff();
    device.seed(8);
    let model = toy().init(&device);
    let (s, t) = (cloud(16, 5), cloud(16, 6));
    let (sa, ta) = (estimate_areas(&s, AREA_RADIUS), estimate_areas(&t, AREA_RADIUS));
    let out = model.register(
        points_to_tensor(&s, &device),
        Some(log_areas_to_tensor(&sa, &device)),
        points_to_tensor(&t, &device),
        Some(log_areas_to_tensor(&ta, &device)),
    );
    let grads = burn::optim::GradientsParams::from_grads((out - points_to_tensor(&t, &device)).powi_scalar(2).sum().backward(), &model);
    struct Count<'a>(&'a burn::optim::GradientsParams, usize);
    impl burn::module::ModuleVisitor for Count<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.0.get::<D>(param.id).is_some_and(|g| g.abs().sum().into_scalar::<f32>() > 0.0) {
                self.1 += 1;
            }
        }
    }
    let mut count = Count(&grads, 0);
    burn::module::Module::visit(&model, &mut count);
    assert_eq!(count.1, tm_model::checkpoint::expected_shapes(&model).len(), "some parameters got no gradient");
}

#[test]
fn checkpoint_round_trip_is_bit_identical_and_mismatch_is_named() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(4);
    let config = toy();
    let model = config.init(&device);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    save_checkpoint(&model, &config, &path).unwrap();
    assert!(path.with_extension("json").is_file(), "config travels beside the weights");
    let (loaded, loaded_config) = load_checkpoint(&path, None, &device).unwrap();
    assert_eq!(loaded_config, config);
    let (s, t) = (cloud(20, 8), cloud(20, 9));
    let run = |m: &tm_model::TransMatch| flat(m.register(points_to_tensor(&s, &device), None, points_to_tensor(&t, &device), None));
    assert_eq!(run(&model), run(&loaded));
    // Loading with a config that does not fit names the first mismatching tensor.
    let err = load_checkpoint(&path, Some(config.clone().with_d_ff(64)), &device).unwrap_err().to_string();
    assert!(err.contains("m.safetensors") && err.contains("ff.linear_1") && err.contains("shape"), "{err}");
    let err = load_checkpoint(&path, Some(config.clone().with_n_decoder_layers(2)), &device).unwrap_err().to_string();
    assert!(err.contains("decoder.decoder_layer.1") && err.contains("missing"), "{err}");
    // Weights with a NaN load as a clear refusal naming the tensor, not as NaN results.
    let poisoned = burn::module::Module::map(config.init(&device), &mut Gain(f32::NAN));
    let nan_path = dir.path().join("nan.safetensors");
    save_checkpoint(&poisoned, &config, &nan_path).unwrap();
    let err = load_checkpoint(&nan_path, None, &device).unwrap_err().to_string();
    assert!(err.contains("nan.safetensors") && err.contains("NaN") && err.contains("tensor "), "{err}");
}

#[test]
fn authors_names_map_to_ours() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use tm_model::checkpoint::authors_to_ours;
    assert_eq!(
        authors_to_ours("encoder.encoder_layer.3.embedder.4.weight"),
        ("encoder.encoder_layer.3.embedder.layers.2.weight".into(), true)
    );
    assert_eq!(authors_to_ours("out.8.bias"), ("out.layers.4.bias".into(), false));
    assert_eq!(authors_to_ours("decoder.decoder_layer.0.ln2.ln.weight"), ("decoder.decoder_layer.0.ln2.ln.gamma".into(), false));
    assert_eq!(authors_to_ours("encoder.norm.alpha"), ("encoder.norm.alpha".into(), false));
    assert_eq!(authors_to_ours("tokens"), ("tokens".into(), false));
}

#[test]
fn anchored_decoding_with_every_point_as_anchor_is_exact() {
    // Paper head width (d_model 64, 4 heads) so the fused kernel is the one exercised on CPUs
    // that have it.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(3);
    let config =
        TransMatchConfig::new().with_n_latents(4).with_n_encoder_layers(1).with_n_decoder_layers(2).with_d_ff(32).with_max_seq_len(8);
    let model = sensitive(&config, &device);
    let (s, t) = (cloud(60, 4), cloud(50, 5));
    let (sa, ta) = (estimate_areas(&s, AREA_RADIUS), estimate_areas(&t, AREA_RADIUS));
    let latents = model.encode(points_to_tensor(&t, &device), Some(log_areas_to_tensor(&ta, &device)));
    let exact = tensor_to_points(model.decode(points_to_tensor(&s, &device), Some(log_areas_to_tensor(&sa, &device)), latents.clone()), 0);
    // Every point, in another order, is an anchor: the same keys, so the same output.
    let order: Vec<i64> = (0..60).rev().collect();
    let anchor_areas: Vec<f32> = order.iter().map(|&i| sa[i as usize]).collect();
    let keys = tm_model::SelfKeys::anchors(
        Tensor::from_data(TensorData::new(order, [60]), &device),
        Some(log_areas_to_tensor(&anchor_areas, &device)),
    );
    let all = tensor_to_points(model.decode_with_keys(points_to_tensor(&s, &device), &keys, latents.clone()), 0);
    assert!(max_diff(&exact, &all) < 1e-4, "{}", max_diff(&exact, &all));
    // A proper subset of anchors changes the output, but every point is still decoded.
    let few: Vec<i64> = (0..60).step_by(3).collect();
    let few_areas = estimate_areas(&few.iter().map(|&i| s[i as usize]).collect::<Vec<_>>(), AREA_RADIUS);
    let keys =
        tm_model::SelfKeys::anchors(Tensor::from_data(TensorData::new(few, [20]), &device), Some(log_areas_to_tensor(&few_areas, &device)));
    let anchored = tensor_to_points(model.decode_with_keys(points_to_tensor(&s, &device), &keys, latents), 0);
    assert_eq!(anchored.len(), 60);
    assert!(max_diff(&exact, &anchored) > 1e-4);
}

#[test]
fn checkpoints_of_other_dtypes_or_absurd_sizes_are_refused_before_building() {
    use safetensors::tensor::{Dtype, TensorView};
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    for (dtype, bytes) in [(Dtype::F16, 2usize), (Dtype::F64, 8), (Dtype::I32, 4)] {
        let data = vec![0u8; 4 * 32 * bytes];
        let view = TensorView::new(dtype, vec![4, 32], &data).unwrap();
        let path = dir.path().join(format!("{dtype:?}.safetensors"));
        std::fs::write(&path, safetensors::serialize([("tokens", view)], None).unwrap()).unwrap();
        let e = load_checkpoint(&path, None, &device).expect_err("refused").to_string();
        assert!(e.contains(&format!("{dtype:?}")) && e.contains("F32"), "{e}");
        assert!(e.len() < 400, "a {}-byte message: {e}", e.len());
    }
    // A config asking for a 1e6-wide network fails its check instead of allocating.
    let data = vec![0u8; 4 * 32 * 4];
    let view = TensorView::new(Dtype::F32, vec![4, 32], &data).unwrap();
    let path = dir.path().join("huge.safetensors");
    let meta = std::collections::HashMap::from([(
        tm_model::checkpoint::CONFIG_METADATA_KEY.to_string(),
        serde_json::to_string(&TransMatchConfig::new().with_d_model(1_000_000)).unwrap(),
    )]);
    std::fs::write(&path, safetensors::serialize([("tokens", view)], Some(meta)).unwrap()).unwrap();
    let e = load_checkpoint(&path, None, &device).expect_err("refused").to_string();
    assert!(e.contains("d_model 1000000"), "{e}");
}
