use burn::prelude::*;
use rand::{Rng, SeedableRng};
use tm_eval::report::PairMatcher;
use tm_geom::rigid::Axis;
use tm_geom::Point;
use tm_model::bridge::points_to_tensor;
use tm_train::network_run::{LogLine, NetworkProgress};

use crate::linalg::*;
use crate::*;

fn tiny() -> LinInvConfig {
    LinInvConfig { encoder: vec![32, 64], global: 32, head: vec![64, 32], basis: 10, descriptors: 20 }
}

fn random(rows: usize, cols: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..rows * cols).map(|_| rng.random_range(-1.0..1.0)).collect()
}

fn tensor(values: &[f64], dims: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values.iter().map(|&v| v as f32).collect::<Vec<_>>(), dims), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

/// `a` `[r, m]` times `b` `[m, c]`, in f64.
fn matmul(a: &[f64], b: &[f64], r: usize, m: usize, c: usize) -> Vec<f64> {
    (0..r * c).map(|ij| (0..m).map(|t| a[ij / c * m + t] * b[t * c + ij % c]).sum()).collect()
}

/// Gauss–Jordan inverse in f64, the reference.
fn inverse(a: &[f64], k: usize) -> Vec<f64> {
    let mut m: Vec<f64> = a.to_vec();
    let mut inv: Vec<f64> = (0..k * k).map(|i| if i / k == i % k { 1.0 } else { 0.0 }).collect();
    for col in 0..k {
        let p = (col..k).max_by(|&x, &y| m[x * k + col].abs().total_cmp(&m[y * k + col].abs())).unwrap();
        for j in 0..k {
            m.swap(col * k + j, p * k + j);
            inv.swap(col * k + j, p * k + j);
        }
        let d = m[col * k + col];
        for j in 0..k {
            m[col * k + j] /= d;
            inv[col * k + j] /= d;
        }
        for r in (0..k).filter(|&r| r != col) {
            let f = m[r * k + col];
            for j in 0..k {
                m[r * k + j] -= f * m[col * k + j];
                inv[r * k + j] -= f * inv[col * k + j];
            }
        }
    }
    inv
}

#[test]
fn spd_inverse_matches_gauss_jordan_on_well_and_ill_conditioned_matrices() {
    let device = Device::flex();
    let k = 8;
    for (seed, spread) in [(1, 1.0), (2, 1e-3)] {
        // G = Mᵀ D M with eigen-spread `spread` (condition number about 1/spread).
        let m = random(k, k, seed);
        let mut d = vec![0.0; k * k];
        for i in 0..k {
            d[i * k + i] = spread + (1.0 - spread) * i as f64 / (k - 1) as f64;
        }
        let mt: Vec<f64> = (0..k * k).map(|ij| m[(ij % k) * k + ij / k]).collect();
        let g = matmul(&matmul(&mt, &d, k, k, k), &m, k, k, k);
        let trace: f64 = (0..k).map(|i| g[i * k + i]).sum();
        let mut reg = g.clone();
        for i in 0..k {
            reg[i * k + i] += f64::from(RIDGE) * trace / k as f64;
        }
        let want = inverse(&reg, k);
        let got = values(spd_inverse(tensor(&g, [1, k, k], &device)));
        let scale = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let err = got.iter().zip(&want).fold(0.0f64, |a, (g, w)| a.max((f64::from(*g) - w).abs()));
        assert!(err < 1e-3 * scale, "spread {spread}: max error {err} of {scale}");
    }
}

#[test]
fn least_squares_and_the_map_recover_exact_linear_relations() {
    let device = Device::flex();
    let (n, k, q) = (60, 6, 12);
    let phi_a = random(n, k, 3);
    let c_true = {
        let mut c = random(k, k, 4);
        for i in 0..k {
            c[i * k + i] += 3.0; // well away from singular
        }
        c
    };
    let phi_b = matmul(&phi_a, &c_true, n, k, k);
    let g = random(n, q, 5);
    // Coefficients of Φ_A X are X, up to the ridge's shrinkage: exactly the f64 Tikhonov solution.
    let x = random(k, q, 6);
    let rhs = matmul(&phi_a, &x, n, k, q);
    let got = values(coefficients(tensor(&phi_a, [1, n, k], &device), tensor(&rhs, [1, n, q], &device)));
    let phi_t: Vec<f64> = (0..n * k).map(|ij| phi_a[(ij % n) * k + ij / n]).collect();
    let mut gram = matmul(&phi_t, &phi_a, k, n, k);
    let trace: f64 = (0..k).map(|i| gram[i * k + i]).sum();
    for i in 0..k {
        gram[i * k + i] += f64::from(RIDGE) * trace / k as f64;
    }
    let want = matmul(&inverse(&gram, k), &matmul(&phi_t, &rhs, k, n, q), k, k, q);
    assert!(got.iter().zip(&want).all(|(g, w)| (f64::from(*g) - w).abs() < 1e-4), "{got:?} vs {want:?}");
    assert!(want.iter().zip(&x).all(|(w, x)| (w - x).abs() < 1e-2), "the ridge shrinks little: {want:?} vs {x:?}");
    // Same descriptors on both shapes, Φ_B = Φ_A C: the map from the descriptors is C.
    let (pa, pb, gt) = (tensor(&phi_a, [1, n, k], &device), tensor(&phi_b, [1, n, k], &device), tensor(&g, [1, n, q], &device));
    let c = values(map_from_descriptors(coefficients(pa.clone(), gt.clone()), coefficients(pb.clone(), gt.clone())));
    let err = c.iter().zip(&c_true).fold(0.0f64, |a, (g, w)| a.max((f64::from(*g) - w).abs()));
    assert!(err < 2e-2, "map error {err}");
    // ...so its descriptor loss is ~0, and a wrong descriptor on one side is not.
    let zero = descriptor_loss(pa.clone(), pb.clone(), gt.clone(), gt.clone()).into_scalar::<f32>();
    let other = descriptor_loss(pa, pb, gt, tensor(&random(n, q, 7), [1, n, q], &device)).into_scalar::<f32>();
    assert!(other > 100.0 * zero, "{zero} vs {other}");
}

#[test]
fn nearest_rows_agrees_with_brute_force() {
    let device = Device::flex();
    let (n, m, k) = (1500, 700, 5);
    let (x, y) = (random(n, k, 8), random(m, k, 9));
    let got = nearest_rows(tensor(&x, [1, n, k], &device).reshape([n, k]), tensor(&y, [1, m, k], &device).reshape([m, k]));
    let d = |i: usize, j: usize| (0..k).map(|t| (x[i * k + t] - y[j * k + t]).powi(2)).sum::<f64>();
    for (i, &j) in got.iter().enumerate() {
        let best = (0..m).map(|j| d(i, j)).fold(f64::INFINITY, f64::min);
        assert!(d(i, j) <= best + 1e-5, "row {i}: {} vs {best}", d(i, j));
    }
}

#[test]
fn shapes_and_permutation_equivariance() {
    let device = Device::flex();
    device.seed(3);
    let net = tiny().init(&device);
    let cloud = tm_geom::fixtures::sphere(50, 1);
    let phi = net.basis.forward(points_to_tensor(&cloud, &device));
    assert_eq!(phi.dims(), [1, 50, 10]);
    assert_eq!(net.descriptors.forward(points_to_tensor(&cloud, &device)).dims(), [1, 50, 20]);
    // Reversing the cloud reverses the rows (per-point outputs of a max-pooled global feature).
    let reversed: Vec<Point> = cloud.iter().rev().copied().collect();
    let rev = values(net.basis.forward(points_to_tensor(&reversed, &device)));
    let phi = values(phi);
    for i in 0..50 {
        for t in 0..10 {
            assert!((phi[i * 10 + t] - rev[(49 - i) * 10 + t]).abs() < 1e-5);
        }
    }
    // `at` with the shape's own global feature is `forward`.
    let x = points_to_tensor(&cloud, &device);
    let at = values(net.basis.at(x.clone(), net.basis.global(x)));
    assert!(at.iter().zip(&phi).all(|(a, b)| (a - b).abs() < 1e-5));
}

#[test]
fn save_load_round_trip_and_refusals() {
    let device = Device::flex();
    device.seed(4);
    let model = LinInvModel { net: tiny().init(&device), config: tiny() };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    model.save(&path).unwrap();
    let loaded = LinInvModel::load(&path, &device).unwrap();
    assert_eq!(loaded.config, tiny());
    let x = points_to_tensor(&tm_geom::fixtures::sphere(40, 3), &device);
    let out = |m: &LinInvModel| (values(m.net.basis.forward(x.clone())), values(m.net.descriptors.forward(x.clone())));
    assert_eq!(out(&model), out(&loaded), "the same weights give the same output, bit for bit");
    let tm = dir.path().join("tm.safetensors");
    let cfg = tm_model::TransMatchConfig { n_encoder_layers: 1, n_decoder_layers: 1, d_ff: 8, ..tm_model::TransMatchConfig::paper() };
    tm_model::save_checkpoint(&cfg.init(&device), &cfg, &tm).unwrap();
    let e = LinInvModel::load(&tm, &device).unwrap_err().to_string();
    assert!(e.contains("TransMatching checkpoint") && e.contains("tm.safetensors"), "{e}");
    let coded = dir.path().join("coded.safetensors");
    let cc = tm_coded::CodedConfig { encoder: vec![8], feature: 8, decoder: vec![8] };
    tm_coded::CodedModel { net: cc.init(&device), config: cc, template: tm_geom::fixtures::sphere(10, 1) }.save(&coded).unwrap();
    let e = LinInvModel::load(&coded, &device).unwrap_err().to_string();
    assert!(e.contains("3D-CODED") && e.contains("coded.safetensors"), "{e}");
    std::fs::write(dir.path().join("bad.safetensors"), b"not a model").unwrap();
    let e = LinInvModel::load(&dir.path().join("bad.safetensors"), &device).unwrap_err().to_string();
    assert!(e.contains("bad.safetensors") && e.contains("not a safetensors"), "{e}");
}

struct Quiet(Vec<f32>);
impl NetworkProgress for Quiet {
    fn step(&mut self, line: &LogLine, _total: usize) {
        self.0.push(line.loss);
    }
    fn message(&mut self, _text: &str) {}
}

/// Bent ellipsoids of one icosphere's vertices (so they correspond by index).
fn ellipsoids() -> Vec<Vec<Point>> {
    let sphere = tm_geom::fixtures::icosphere(2).points;
    [[0.5, 1.0, 0.5], [0.9, 1.0, 0.3], [0.3, 1.0, 0.9], [0.7, 1.0, 0.7]]
        .iter()
        .map(|s| sphere.iter().map(|p| [p[0] * s[0] + 0.3 * p[1] * p[1], p[1] * s[1], p[2] * s[2] + 0.2 * p[0]]).collect())
        .collect()
}

#[test]
fn overfits_a_toy_family_in_two_stages_and_matches_it() {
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
    let cfg = LinInvTrainConfig {
        data,
        run_dir: dir.path().join("run"),
        basis_steps: 400,
        descriptor_steps: 400,
        batch_size: 4,
        points: n,
        lr: 1e-3,
        warmup: 20,
        rotation_degrees: 0.0,
        network: tiny(),
        validate_every: 0,
        ..LinInvTrainConfig::default()
    };
    let device = Device::flex();
    let mut quiet = Quiet(Vec::new());
    // Into the second stage, then a resume for the rest (the checkpoint carries Adam's state).
    train(&cfg, &device, false, Some(500), &mut quiet).unwrap();
    assert!(train(&cfg, &device, false, None, &mut quiet).is_err(), "a second plain start is refused");
    {
        // While another live trainer holds the run directory, a resume is refused by name.
        let _held = tm_train::RunLock::take(&cfg.run_dir).unwrap();
        let e = train(&cfg, &device, true, None, &mut quiet).unwrap_err().to_string();
        assert!(e.contains("another trainer"), "{e}");
    }
    let summary = train(&cfg, &device, true, None, &mut quiet).unwrap();
    assert_eq!(summary.step, 800);
    let (b0, b1) = (quiet.0[0], quiet.0[399]);
    let (d0, d1) = (quiet.0[400], quiet.0[799]);
    assert!(b1 < 0.05 * b0, "basis loss {b0} → {b1}");
    assert!(d1 < 0.05 * d0, "descriptor loss {d0} → {d1}");
    let model = LinInvModel::load(&summary.weights, &device).unwrap();
    let matcher = LinInvMatcher::new(model, device, MatchOptions { points: n, ..MatchOptions::default() });
    let out = matcher.match_pair(&shapes[1], &shapes[2], Axis::Y).unwrap();
    // Nearly every point to its partner, far closer than nearest neighbours in space.
    let right = out.a_to_b.iter().enumerate().filter(|&(i, &j)| i == j).count();
    let dist = |i: usize, j: usize| (0..3).map(|t| (shapes[2][i][t] - shapes[2][j][t]).powi(2)).sum::<f32>().sqrt();
    let mean = |map: &[usize]| map.iter().enumerate().map(|(i, &j)| dist(i, j)).sum::<f32>() / n as f32;
    let nn = tm_geom::spatial::PointIndex::new(&shapes[2]).nearest_map(&shapes[1]);
    let (ours, theirs) = (mean(&out.a_to_b), mean(&nn));
    assert!(
        right as f32 > 0.8 * n as f32 && ours < 0.1 * theirs,
        "{right} of {n} exact; mean distance to the partner {ours} (nearest neighbour {theirs})"
    );
    assert_eq!(out.registered[0], shapes[2][out.a_to_b[0]]);
}

#[test]
fn sizes_are_counted_exactly_and_bounded_before_allocation() {
    use burn::module::Module;
    let device = Device::flex();
    for cfg in [tiny(), LinInvConfig::default()] {
        assert_eq!(cfg.parameters(), cfg.init(&device).num_params() as u128, "{cfg:?}");
    }
    let wide = LinInvConfig { encoder: vec![100_000, 100_000], ..LinInvConfig::default() };
    assert!(wide.check().unwrap_err().contains("parameters"));
    let huge = LinInvTrainConfig { batch_size: 100_000_000, ..LinInvTrainConfig::default() };
    assert!(huge.check().unwrap_err().contains("needs about"));
    assert!(LinInvTrainConfig::default().check().is_ok());
}
