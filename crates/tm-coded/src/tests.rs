use burn::prelude::*;
use tm_eval::report::PairMatcher;
use tm_geom::rigid::Axis;
use tm_geom::Point;
use tm_model::bridge::{points_to_tensor, tensor_to_points};

use crate::*;
use tm_train::network_run::{LogLine, NetworkProgress};

fn tiny() -> CodedConfig {
    CodedConfig { encoder: vec![16, 32], feature: 16, decoder: vec![32, 32] }
}

/// Ellipsoids of one icosphere's vertices (so they correspond by index), stretched differently.
fn ellipsoids() -> Vec<Vec<Point>> {
    let sphere = tm_geom::fixtures::icosphere(2).points;
    [[0.5, 1.0, 0.5], [0.9, 1.0, 0.3], [0.3, 1.0, 0.9], [0.7, 1.0, 0.7]]
        .iter()
        .map(|s| sphere.iter().map(|p| [p[0] * s[0] + 0.3 * p[1] * p[1], p[1] * s[1], p[2] * s[2]]).collect())
        .collect()
}

fn close(a: &[Point], b: &[Point], tol: f32) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| (0..3).all(|k| (p[k] - q[k]).abs() <= tol))
}

struct Quiet(Vec<f32>);
impl NetworkProgress for Quiet {
    fn step(&mut self, line: &LogLine, _total: usize) {
        self.0.push(line.loss);
    }
    fn message(&mut self, _text: &str) {}
}

#[test]
fn shapes_and_permutation_invariance() {
    let device = Device::flex();
    device.seed(3);
    let net = tiny().init(&device);
    let cloud = tm_geom::fixtures::sphere(50, 1);
    let f = net.encode(points_to_tensor(&cloud, &device));
    assert_eq!(f.dims(), [1, 16]);
    // The encoder max-pools over points: any order of the cloud gives the same feature.
    let reversed: Vec<Point> = cloud.iter().rev().copied().collect();
    let g = net.encode(points_to_tensor(&reversed, &device));
    let (f, g) = (f.into_data().try_to_vec::<f32>().unwrap(), g.into_data().try_to_vec::<f32>().unwrap());
    assert!(f.iter().zip(&g).all(|(a, b)| (a - b).abs() < 1e-5), "{f:?} vs {g:?}");
    // The decoder moves each template point on its own: reordering the template reorders the output.
    let feature = Tensor::<2>::from_data(TensorData::new(f, [1, 16]), &device);
    let template = tm_geom::fixtures::sphere(30, 2);
    let moved = tensor_to_points(net.decode(points_to_tensor(&template, &device), feature.clone()), 0);
    let rev_t: Vec<Point> = template.iter().rev().copied().collect();
    let moved_rev = tensor_to_points(net.decode(points_to_tensor(&rev_t, &device), feature.clone()), 0);
    let back: Vec<Point> = moved_rev.into_iter().rev().collect();
    assert!(close(&moved, &back, 1e-5));
    // A batch of two features against one template: [2, t, 3].
    let two = Tensor::cat(vec![feature.clone(), feature], 0);
    assert_eq!(net.decode(points_to_tensor(&template, &device), two).dims(), [2, 30, 3]);
}

#[test]
fn save_load_round_trip_and_refusals() {
    let device = Device::flex();
    device.seed(4);
    let template = tm_geom::fixtures::sphere(40, 3);
    let model = CodedModel { net: tiny().init(&device), config: tiny(), template: template.clone() };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    model.save(&path).unwrap();
    let loaded = CodedModel::load(&path, &device).unwrap();
    assert_eq!(loaded.config, tiny());
    assert_eq!(loaded.template, template);
    let x = points_to_tensor(&template, &device);
    let out = |m: &CodedModel| tensor_to_points(m.net.decode(x.clone(), m.net.encode(x.clone())), 0);
    assert_eq!(out(&model), out(&loaded), "the same weights give the same output, bit for bit");
    // Given where a TransMatching checkpoint is expected, the file is named for what it is.
    let e = tm_model::load_checkpoint(&path, None, &device).unwrap_err().to_string();
    assert!(e.contains("3D-CODED model") && e.contains("--method 3dcoded"), "{e}");
    // A TransMatching checkpoint is named as such; garbage is refused with the file's name.
    let tm = dir.path().join("tm.safetensors");
    let cfg = tm_model::TransMatchConfig { n_encoder_layers: 1, n_decoder_layers: 1, d_ff: 8, ..tm_model::TransMatchConfig::paper() };
    tm_model::save_checkpoint(&cfg.init(&device), &cfg, &tm).unwrap();
    let e = CodedModel::load(&tm, &device).unwrap_err().to_string();
    assert!(e.contains("TransMatching checkpoint") && e.contains("tm.safetensors"), "{e}");
    std::fs::write(dir.path().join("bad.safetensors"), b"not a model").unwrap();
    let e = CodedModel::load(&dir.path().join("bad.safetensors"), &device).unwrap_err().to_string();
    assert!(e.contains("bad.safetensors") && e.contains("not a safetensors"), "{e}");
}

#[test]
fn overfits_a_toy_family_and_matches_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("shapes");
    std::fs::create_dir(&data).unwrap();
    let shapes = ellipsoids();
    for (i, s) in shapes.iter().enumerate() {
        tm_geom::io::write_shape(&data.join(format!("s{i}.ply")), &tm_geom::mesh::Mesh::from_points(s.clone())).unwrap();
    }
    // Clouds of one icosphere's vertices: point i is one surface point in all of them.
    std::fs::write(data.join(tm_train::data::CORRESPONDENCE_MARKER), b"").unwrap();
    let n = shapes[0].len();
    let cfg = CodedTrainConfig {
        data,
        run_dir: dir.path().join("run"),
        steps: 1000,
        batch_size: 4,
        points: n,
        queries: n,
        lr: 5e-3,
        warmup: 20,
        rotation_degrees: 0.0,
        network: tiny(),
        validate_every: 0,
        ..CodedTrainConfig::default()
    };
    let device = Device::flex();
    let mut quiet = Quiet(Vec::new());
    // Half the steps, then a resume for the rest (the checkpoint carries Adam's state).
    train(&cfg, &device, false, Some(500), &mut quiet).unwrap();
    assert!(train(&cfg, &device, false, None, &mut quiet).is_err(), "a second plain start is refused");
    let summary = train(&cfg, &device, true, None, &mut quiet).unwrap();
    assert_eq!(summary.step, 1000);
    let (first, last) = (quiet.0[0], *quiet.0.last().unwrap());
    assert!(last < 0.02 * first, "loss {first} → {last}");
    // Each shape matched to another by way of the template: nearly every point to its partner.
    let model = CodedModel::load(&summary.weights, &device).unwrap();
    let matcher = CodedMatcher::new(model, device, MatchOptions { points: n, ..MatchOptions::default() });
    let out = matcher.match_pair(&shapes[1], &shapes[2], Axis::Y).unwrap();
    let right = out.a_to_b.iter().enumerate().filter(|&(i, &j)| i == j).count();
    assert!(right as f32 > 0.8 * n as f32, "{right} of {n} points matched to their partner");
    // Refinement lowers the Chamfer loss it optimises, on a shape the model has not seen.
    let unseen: Vec<Point> = tm_geom::fixtures::icosphere(2).points.iter().map(|p| [p[0] * 0.6 + 0.2 * p[1], p[1], p[2] * 0.45]).collect();
    let refining = CodedMatcher::new(
        CodedModel::load(&summary.weights, &Device::flex()).unwrap(),
        Device::flex(),
        MatchOptions { points: n, refine: 30, refine_lr: 1e-3, ..MatchOptions::default() },
    );
    let d = refining.deform(&unseen, Axis::Y).unwrap();
    assert!(d.losses.last().unwrap() < &d.losses[0], "{:?}", d.losses);
}

#[test]
fn sizes_are_counted_exactly_and_bounded_before_allocation() {
    use burn::module::Module;
    let device = Device::flex();
    for cfg in [tiny(), CodedConfig::default()] {
        assert_eq!(cfg.parameters(), cfg.init(&device).num_params() as u128, "{cfg:?}");
    }
    let wide = CodedConfig { encoder: vec![100_000, 100_000], ..CodedConfig::default() };
    assert!(wide.check().unwrap_err().contains("parameters"));
    let huge = CodedTrainConfig { batch_size: 100_000_000, ..CodedTrainConfig::default() };
    assert!(huge.check().unwrap_err().contains("needs about"));
    assert!(CodedTrainConfig::default().check().is_ok());
}
