use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use tm_eval::report::PairMatcher;
use tm_geom::fixtures::icosphere;
use tm_geom::rigid::{rotate_all, rotation, Axis};
use tm_geom::{Mesh, Point};
use tm_train::network_run::{LogLine, NetworkProgress};

use crate::fmap::*;
use crate::matcher::prepare;
use crate::model::*;
use crate::operators::*;
use crate::*;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

fn tiny() -> DiffNetConfig {
    DiffNetConfig { width: 16, blocks: 2, features: 16, eigenpairs: 40, fmap: 12, ..DiffNetConfig::default() }
}

fn random(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// A bent, uneven ellipsoid (distinct eigenvalues) as a cloud.
fn ellipsoid(scale: [f32; 3], levels: usize) -> Vec<Point> {
    icosphere(levels).points.iter().map(|p| [p[0] * scale[0] + 0.3 * p[1] * p[1], p[1] * scale[1], p[2] * scale[2] + 0.2 * p[0]]).collect()
}

#[test]
fn gauss_jordan_solves_spd_systems_as_f64_elimination_does() {
    let device = Device::flex();
    let (s, k) = (3, 12);
    let (mut a, mut rhs) = (Vec::new(), Vec::new());
    for t in 0..s {
        let m = random(k * k, t as u64);
        // MᵀM + I/10: symmetric positive definite.
        for i in 0..k {
            for j in 0..k {
                a.push((0..k).map(|r| m[r * k + i] * m[r * k + j]).sum::<f64>() + if i == j { 0.1 } else { 0.0 });
            }
        }
        rhs.extend(random(k, 10 + t as u64));
    }
    let at = Tensor::<3>::from_data(TensorData::new(a.iter().map(|&v| v as f32).collect(), [s, k, k]), &device);
    let bt = Tensor::<2>::from_data(TensorData::new(rhs.iter().map(|&v| v as f32).collect(), [s, k]), &device);
    let x = values(solve_spd(at, bt));
    for t in 0..s {
        // The residual of the f32 solution, measured in f64.
        for i in 0..k {
            let r: f64 = (0..k).map(|j| a[t * k * k + i * k + j] * x[t * k + j] as f64).sum::<f64>() - rhs[t * k + i];
            assert!(r.abs() < 1e-3, "system {t} row {i}: residual {r}");
        }
    }
}

#[test]
fn a_shape_maps_to_itself_by_the_identity() {
    let device = Device::flex();
    let pts = ellipsoid([0.6, 1.0, 0.4], 3);
    let ops = operators(&pts, &[], 30).unwrap();
    // Any descriptors: the same on both sides give C = I, the exact minimiser (D_ii = 0).
    let f: Vec<f32> = random(ops.n * 20, 3).iter().map(|&v| v as f32).collect();
    let batch = Batch::new(&[(&ops, &f)], 20, &device);
    let coef = spectral(batch.basis(10), batch.mass.clone(), batch.input.clone());
    let c = values(functional_map(coef.clone(), coef, batch.eigenvalues(10), batch.eigenvalues(10), 1e-3));
    for i in 0..10 {
        for j in 0..10 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((c[i * 10 + j] - want).abs() < 1e-3, "C[{i}][{j}] = {}", c[i * 10 + j]);
        }
    }
    // The ground truth of the identity map is the identity too (Φᵀ M Φ = I).
    let truth = values(map_of_correspondence(batch.basis(10), batch.mass.clone(), batch.basis(10)));
    assert!((0..100).all(|e| (truth[e] - if e / 10 == e % 10 { 1.0 } else { 0.0 }).abs() < 1e-4));
}

/// The heat equation on the unit sphere: `z` is an eigenfunction with eigenvalue 2, so heat
/// diffusion for a time t gives `e^{−2t} z`.
#[test]
fn the_diffusion_layer_is_the_heat_kernel_and_learns_its_time() {
    let device = Device::flex();
    let sphere = icosphere(3);
    let ops = operators(&sphere.points, &sphere.faces, 16).unwrap();
    assert!((ops.values[1] - 2.0).abs() < 0.05 && (ops.values[3] - 2.0).abs() < 0.05, "l = 1 eigenvalues {:?}", &ops.values[..4]);
    let z: Vec<f32> = sphere.points.iter().map(|p| p[2]).collect();
    let batch = Batch::new(&[(&ops, &z)], 1, &device);
    let cfg = DiffNetConfig { width: 1, blocks: 1, features: 1, ..tiny() };
    let exact = |t: f32| z.iter().map(|v| v * (-2.0 * t).exp()).collect::<Vec<f32>>();
    // With its time set, the layer matches the analytic kernel.
    let net = cfg.init(&device);
    let set = net.blocks()[0].clone().with_times(Tensor::from_data(TensorData::new(vec![0.3f32], [1]), &device));
    let got = values(set.diffuse(batch.input.clone(), &batch));
    let err = got.iter().zip(exact(0.3)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(err < 0.02, "max error {err} against e^(-0.6) z");
    // From time 0 (the initial value), fitting the output to e^{−2·0.25} z learns t = 0.25.
    let ad = device.clone().autodiff();
    let batch = Batch::new(&[(&ops, &z)], 1, &ad);
    let target = Tensor::<3>::from_data(TensorData::new(exact(0.25), [1, z.len(), 1]), &ad);
    let mut block = cfg.init(&ad).blocks()[0].clone();
    let mut optim = AdamConfig::new().init();
    for _ in 0..300 {
        let loss = (block.diffuse(batch.input.clone(), &batch) - target.clone()).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &block);
        block = optim.step(0.01, block, grads);
    }
    let t = values(block.times())[0];
    assert!((t - 0.25).abs() < 0.01, "learned time {t}");
}

#[test]
fn the_gradient_of_a_linear_function_has_its_tangent_length() {
    // On a flat grid (cloud) and a sphere (mesh), |∇f| for f = x is the length of e_x's
    // tangent part: 1 on the plane, sqrt(1 − x²) on the unit sphere.
    let grid: Vec<Point> = (0..900).map(|i| [(i % 30) as f32 * 0.1, 0.0, (i / 30) as f32 * 0.1]).collect();
    let ops = operators(&grid, &[], 20).unwrap();
    let g = ops.gradient(&grid.iter().map(|p| p[0]).collect::<Vec<_>>());
    for (i, gi) in g.iter().enumerate() {
        let (r, c) = (i / 30, i % 30);
        if (2..28).contains(&r) && (2..28).contains(&c) {
            let len = (gi[0] * gi[0] + gi[1] * gi[1]).sqrt();
            assert!((len - 1.0).abs() < 1e-3, "point {i}: |∇x| = {len}");
        }
    }
    let sphere = icosphere(4);
    let ops = operators(&sphere.points, &sphere.faces, 20).unwrap();
    let g = ops.gradient(&sphere.points.iter().map(|p| p[0]).collect::<Vec<_>>());
    let worst = g
        .iter()
        .zip(&sphere.points)
        .map(|(gi, p)| ((gi[0] * gi[0] + gi[1] * gi[1]).sqrt() - (1.0 - p[0] * p[0]).max(0.0).sqrt()).abs())
        .fold(0.0, f32::max);
    assert!(worst < 0.03, "worst |∇x| error on the sphere {worst}");
}

#[test]
fn features_and_maps_follow_a_permutation_and_hks_ignores_rotation() {
    let device = Device::flex();
    device.seed(3);
    let model = DiffNetModel { net: tiny().init(&device), config: tiny() };
    let matcher = DiffNetMatcher::new(model, device.clone());
    let a = ellipsoid([0.6, 1.0, 0.4], 3);
    let b = ellipsoid([0.7, 1.0, 0.35], 3);
    let map = matcher.map(&Mesh::from_points(a.clone()), &Mesh::from_points(b.clone()), Axis::Y).unwrap();
    // Reversing A's points reverses the map (eigenvectors change sign at most; C absorbs it).
    let reversed: Vec<Point> = a.iter().rev().copied().collect();
    let rev = matcher.map(&Mesh::from_points(reversed), &Mesh::from_points(b), Axis::Y).unwrap();
    let n = a.len();
    let same = (0..n).filter(|&i| map[i] == rev[n - 1 - i]).count();
    assert!(same as f32 > 0.97 * n as f32, "{same} of {n} rows follow the permutation");
    // The heat kernel signature does not see a rigid motion.
    let h = prepare(&a, &[], Axis::Y, 40, InputFeatures::Hks).unwrap().input;
    let mut turned = a.clone();
    rotate_all(&mut turned, &rotation(Axis::Y, 1.1));
    let ht = prepare(&turned, &[], Axis::Y, 40, InputFeatures::Hks).unwrap().input;
    let worst = h.iter().zip(&ht).map(|(x, y)| (x - y).abs() / x.abs().max(1e-3)).fold(0.0, f32::max);
    assert!(worst < 0.01, "relative HKS change under a turn {worst}");
}

#[test]
fn save_load_round_trip_and_refusals() {
    let device = Device::flex();
    device.seed(4);
    let model = DiffNetModel { net: tiny().init(&device), config: tiny() };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    model.save(&path).unwrap();
    let loaded = DiffNetModel::load(&path, &device).unwrap();
    assert_eq!(loaded.config, tiny());
    let pts = ellipsoid([0.6, 1.0, 0.4], 2);
    let ops = operators(&pts, &[], 40).unwrap();
    let x: Vec<f32> = pts.iter().flatten().copied().collect();
    let batch = Batch::new(&[(&ops, &x)], 3, &device);
    assert_eq!(values(model.net.forward(&batch)), values(loaded.net.forward(&batch)), "the same weights, the same output");
    let tm = dir.path().join("tm.safetensors");
    let cfg = tm_model::TransMatchConfig { n_encoder_layers: 1, n_decoder_layers: 1, d_ff: 8, ..tm_model::TransMatchConfig::paper() };
    tm_model::save_checkpoint(&cfg.init(&device), &cfg, &tm).unwrap();
    let e = DiffNetModel::load(&tm, &device).unwrap_err().to_string();
    assert!(e.contains("TransMatching checkpoint") && e.contains("tm.safetensors"), "{e}");
    let lininv = dir.path().join("lininv.safetensors");
    let lc = tm_lininv::LinInvConfig { encoder: vec![8], global: 8, head: vec![8], basis: 4, descriptors: 8 };
    tm_lininv::LinInvModel { net: lc.init(&device), config: lc }.save(&lininv).unwrap();
    let e = DiffNetModel::load(&lininv, &device).unwrap_err().to_string();
    assert!(e.contains("LinInv") && e.contains("--method lininv"), "{e}");
    std::fs::write(dir.path().join("bad.safetensors"), b"not a model").unwrap();
    let e = DiffNetModel::load(&dir.path().join("bad.safetensors"), &device).unwrap_err().to_string();
    assert!(e.contains("bad.safetensors") && e.contains("not a safetensors"), "{e}");
}

#[test]
fn sizes_are_counted_exactly_and_bad_settings_refused() {
    let device = Device::flex();
    for cfg in [tiny(), DiffNetConfig::default(), DiffNetConfig { input: InputFeatures::Hks, ..tiny() }] {
        assert_eq!(cfg.parameters(), cfg.init(&device).num_params() as u128, "{cfg:?}");
    }
    assert!(DiffNetConfig { width: 100_000, ..DiffNetConfig::default() }.check().unwrap_err().contains("parameters"));
    assert!(DiffNetConfig { fmap: 200, ..DiffNetConfig::default() }.check().unwrap_err().contains("eigenpairs"));
    assert!(DiffNetConfig { lambda: f32::NAN, ..DiffNetConfig::default() }.check().unwrap_err().contains("lambda"));
    let huge = DiffNetTrainConfig { batch_size: 100_000_000, ..DiffNetTrainConfig::default() };
    assert!(huge.check().unwrap_err().contains("needs about"));
    assert!(DiffNetTrainConfig { points: 100, ..DiffNetTrainConfig::default() }.check().unwrap_err().contains("eigenpairs"));
    assert!(DiffNetTrainConfig::default().check().is_ok());
}

struct Quiet(Vec<f32>);
impl NetworkProgress for Quiet {
    fn step(&mut self, line: &LogLine, _total: usize) {
        self.0.push(line.loss);
    }
    fn message(&mut self, _text: &str) {}
}

#[test]
fn overfits_a_toy_family_resumes_exactly_and_matches_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("shapes");
    std::fs::create_dir(&data).unwrap();
    let shapes: Vec<Vec<Point>> =
        [[0.5, 1.0, 0.5], [0.9, 1.0, 0.3], [0.3, 1.0, 0.9], [0.7, 1.0, 0.7]].iter().map(|&s| ellipsoid(s, 2)).collect();
    for (i, s) in shapes.iter().enumerate() {
        tm_geom::io::write_shape(&data.join(format!("s{i}.ply")), &Mesh::from_points(s.clone())).unwrap();
    }
    std::fs::write(data.join(tm_train::data::CORRESPONDENCE_MARKER), b"").unwrap();
    let n = shapes[0].len();
    let cfg = DiffNetTrainConfig {
        data,
        run_dir: dir.path().join("run"),
        shapes: 4,
        steps: 400,
        batch_size: 2,
        points: n,
        lr: 3e-3,
        warmup: 10,
        rotation_degrees: 0.0,
        network: tiny(),
        validate_every: 0,
        ..DiffNetTrainConfig::default()
    };
    let device = Device::flex();
    let mut first = Quiet(Vec::new());
    train(&cfg, &device, false, Some(200), &mut first).unwrap();
    assert!(train(&cfg, &device, false, None, &mut first).is_err(), "a second plain start is refused");
    let summary = train(&cfg, &device, true, None, &mut first).unwrap();
    assert_eq!(summary.step, 400);
    let (l0, l1) = (first.0[..10].iter().sum::<f32>(), first.0[390..].iter().sum::<f32>());
    assert!(l1 < 0.3 * l0, "loss {l0} → {l1} (sums of 10 steps)");
    // The same run without the stop gives the same last losses: the resume was exact.
    let straight = DiffNetTrainConfig { run_dir: dir.path().join("straight"), ..cfg.clone() };
    let mut second = Quiet(Vec::new());
    train(&straight, &device, false, None, &mut second).unwrap();
    assert_eq!(first.0[399], second.0[399], "resumed and uninterrupted runs agree");
    let matcher = DiffNetMatcher::new(DiffNetModel::load(&summary.weights, &device).unwrap(), device);
    let out = matcher.match_pair(&shapes[1], &shapes[2], Axis::Y).unwrap();
    let dist = |i: usize, j: usize| (0..3).map(|t| (shapes[2][i][t] - shapes[2][j][t]).powi(2)).sum::<f32>().sqrt();
    let mean = |map: &[usize]| map.iter().enumerate().map(|(i, &j)| dist(i, j)).sum::<f32>() / n as f32;
    let nn = tm_geom::spatial::PointIndex::new(&shapes[2]).nearest_map(&shapes[1]);
    let (ours, theirs) = (mean(&out.a_to_b), mean(&nn));
    assert!(ours < 0.6 * theirs, "mean distance to the partner {ours} (nearest neighbour {theirs})");
    assert_eq!(out.registered[0], shapes[2][out.a_to_b[0]]);
}
