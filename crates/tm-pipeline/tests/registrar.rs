//! Registrar behaviour at toy sizes: the target cache and the large-source decodings.
use burn::prelude::*;
use tm_geom::fixtures;
use tm_geom::Point;
use tm_model::TransMatchConfig;
use tm_pipeline::{Decoding, Matching, Registrar, RegistrarOptions};

/// Seeding and initialising take turns: the device's generator is shared by the tests.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A small network with the paper's head width (64 / 4), so the fused kernel runs where it can.
fn model() -> tm_model::TransMatch {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(11);
    TransMatchConfig::new()
        .with_n_latents(8)
        .with_n_encoder_layers(1)
        .with_n_decoder_layers(2)
        .with_d_ff(64)
        .with_max_seq_len(8)
        .init(&device)
}

fn registrar(model: &tm_model::TransMatch, options: RegistrarOptions) -> Registrar {
    Registrar::new(model.clone(), Device::flex(), options)
}

fn body(n: usize, seed: u64) -> Vec<Point> {
    fixtures::sphere(n, seed).into_iter().map(|p| [p[0] * 0.3, p[1] * 0.8, p[2] * 0.2]).collect()
}

fn max_diff(a: &[Point], b: &[Point]) -> f32 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn one_target_is_prepared_and_encoded_once() {
    let net = model();
    let r = registrar(&net, RegistrarOptions::default());
    let target = body(300, 1);
    let first = r.register(&body(200, 2), &target).unwrap();
    assert_eq!(r.cache_hits(), 0);
    // A second source meets the same target: its frame, areas and latents come from the cache.
    let second = r.register(&body(250, 3), &target).unwrap();
    assert_eq!(r.cache_hits(), 2);
    let fresh = registrar(&net, RegistrarOptions::default()).register(&body(250, 3), &target).unwrap();
    assert_eq!(second.registered, fresh.registered);
    // The target shuffled: its areas are recomputed in the new order, its latents are reused.
    let mut shuffled = target.clone();
    shuffled.reverse();
    let third = r.register(&body(250, 3), &shuffled).unwrap();
    assert_eq!(r.cache_hits(), 3);
    assert!(max_diff(&third.registered, &second.registered) < 1e-4);
    assert_eq!(first.registered.len(), 200);
}

#[test]
fn large_source_decodings() {
    let (source, target) = (body(400, 4), body(300, 5));
    let net = model();
    let run = |decoding, exact_up_to| {
        let options = RegistrarOptions { decoding, exact_up_to, chunk: 150, ..Default::default() };
        registrar(&net, options).register(&source, &target).unwrap().registered
    };
    let exact = run(Decoding::Exact, 100);
    assert_eq!(exact, run(Decoding::Anchored { anchors: 64 }, 400), "up to exact_up_to every mode is exact");
    assert_eq!(exact, run(Decoding::Chunked, 400));
    assert!(max_diff(&exact, &run(Decoding::Anchored { anchors: 400 }, 100)) < 1e-4, "all points as anchors is exact");
    let [few, more] = [64, 200].map(|anchors| run(Decoding::Anchored { anchors }, 100));
    for approx in [&few, &more, &run(Decoding::Chunked, 100)] {
        assert_eq!(approx.len(), 400);
        assert!(approx.iter().flatten().all(|c| c.is_finite()));
        let d = max_diff(&exact, approx);
        assert!(d > 0.0 && d < 0.5, "approximation off by {d}");
    }
    // The anchors' cells are a quadrature of the surface: more anchors, closer to exact.
    let mean_diff =
        |x: &[[f32; 3]]| x.iter().zip(&exact).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt()).sum::<f32>() / 400.0;
    assert!(mean_diff(&more) < mean_diff(&few), "{} against {}", mean_diff(&more), mean_diff(&few));
}

#[test]
fn far_outliers_neither_move_the_result_nor_escape_it() {
    let net = model();
    let r = registrar(&net, RegistrarOptions::default());
    let (s, t) = (body(600, 1), body(700, 2));
    let clean = r.register(&s, &t).unwrap();
    assert_eq!(clean.far_outliers, (0, 0));
    // Stray scan points: one at 1e30, one a few body sizes away; the source has one too.
    let mut t2 = t.clone();
    t2.push([0.0, 1e30, 0.0]);
    t2.insert(10, [40.0, -3.0, 2.0]);
    let mut s2 = s.clone();
    s2.push([1e30, 0.0, 0.0]);
    let noisy = r.register(&s2, &t2).unwrap();
    assert_eq!(noisy.far_outliers, (1, 2));
    assert!(
        noisy.chamfer.is_finite() && (noisy.chamfer - clean.chamfer).abs() <= 0.05 * clean.chamfer,
        "{} vs {}",
        noisy.chamfer,
        clean.chamfer
    );
    let height = tm_geom::frame::extent(&t, 1);
    let moved = max_diff(&clean.registered, &noisy.registered[..600]);
    assert!(moved < 0.02 * height, "the result moved by {moved}");
    // The stray source point is carried onto the registered body.
    let stray = noisy.registered[600];
    assert!(clean.registered.iter().any(|p| (0..3).all(|k| (p[k] - stray[k]).abs() < 0.05 * height)), "{stray:?}");
    let m = r.match_pair(&s2, &t2, false).unwrap();
    assert_eq!(m.a_to_b.len(), s2.len());
    assert!(m.a_to_b.iter().all(|&j| j < t2.len()) && m.chamfer.is_finite());
    // A registration in enormous units keeps a finite Chamfer distance, in those units.
    let huge: Vec<Point> = t.iter().map(|p| p.map(|c| c * 1e37)).collect();
    let h = r.register(&s, &huge).unwrap();
    assert!(h.chamfer.is_finite() && h.chamfer > 1e34, "{}", h.chamfer);
}

/// Exact registrations both ways give back the permutation, whatever the cloud.
#[test]
fn consistent_matching_recovers_exact_maps() {
    let a = body(500, 3);
    // 7919 is prime, so i ↦ 7919 i mod 500 is a permutation.
    let perm: Vec<usize> = (0..a.len()).map(|i| i * 7919 % a.len()).collect();
    // b[perm[i]] = a[i] moved rigidly; the registrations land exactly.
    let mut b = vec![[0.0; 3]; a.len()];
    let mut b_on_a = vec![[0.0; 3]; a.len()];
    for (i, &j) in perm.iter().enumerate() {
        b[j] = [a[i][0] + 2.0, a[i][2], -a[i][1]];
        b_on_a[j] = a[i];
    }
    let a_on_b: Vec<Point> = perm.iter().map(|&j| b[j]).collect();
    // From a map that sends everything to one point, every point finds its own.
    assert_eq!(tm_pipeline::registrar::consistent_map(&a, &b, &a_on_b, &b_on_a, &vec![perm[0]; a.len()], 8), perm);
}

/// A hand resting on a hip: registered onto B, A's hand lands a little nearer B's hip than
/// B's hand, so reading the map one way sends it to the hip; B's hand registered onto A lands on
/// A's hand, and the consistent map takes the hand.
#[test]
fn consistent_matching_separates_touching_parts() {
    // Points: 0 hand, 1 hip, 2 head (A and B share the order; A's hand is away from its hip).
    let a: Vec<Point> = vec![[0.5, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let b: Vec<Point> = vec![[0.22, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let a_on_b: Vec<Point> = vec![[0.205, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let b_on_a: Vec<Point> = vec![[0.49, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let one_way = tm_geom::spatial::nearest_map(&a_on_b, &b);
    assert_eq!(one_way, vec![1, 1, 2], "one way: the hand goes to the hip");
    assert_eq!(tm_pipeline::registrar::consistent_map(&a, &b, &a_on_b, &b_on_a, &one_way, 2), vec![0, 1, 2]);
    // Feet 0 (left) and 1 (right): A onto B swaps them, B onto A does not (1 cm short). The
    // costs nearly tie (0.036 against 0.040), and the base map stays whole, whichever direction
    // it came from.
    let feet: Vec<Point> = vec![[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]];
    let swapped: Vec<Point> = vec![feet[1], feet[0]];
    let short: Vec<Point> = vec![[-0.09, 0.0, 0.0], [0.09, 0.0, 0.0]];
    for base in [vec![1, 0], vec![0, 1]] {
        assert_eq!(tm_pipeline::registrar::consistent_map(&feet, &feet, &swapped, &short, &base, 2), base);
    }
}

/// Both matching rules give a full map through the registrar; the best-direction one is the
/// nearest-neighbour map of the direction it reports.
#[test]
fn matching_rules_through_the_registrar() {
    let net = model();
    let (a, b) = (body(300, 5), body(280, 6));
    let best =
        registrar(&net, RegistrarOptions { matching: Matching::BestDirection, ..Default::default() }).match_pair(&a, &b, false).unwrap();
    let cons =
        registrar(&net, RegistrarOptions { matching: Matching::Consistent, ..Default::default() }).match_pair(&a, &b, false).unwrap();
    assert_eq!((best.a_to_b.len(), cons.a_to_b.len()), (a.len(), a.len()));
    assert!(cons.a_to_b.iter().all(|&j| j < b.len()));
    assert_eq!(best.chamfer, cons.chamfer);
    if !best.used_b_onto_a {
        // A registered onto B (caller's frame = B's): each A point's nearest B point.
        let a_on_b = best.a_on_b.as_ref().unwrap();
        assert_eq!(best.a_to_b, tm_geom::spatial::nearest_map(a_on_b, &b));
    }
}

/// The local step moves a match to where both registrations agree, but only within its
/// match's surroundings: a part sent to the wrong place stays there (the global step's
/// business), a match a few points off its truth reaches it.
#[test]
fn the_local_step_settles_near_its_match_only() {
    use tm_pipeline::registrar::local_consistent_map;
    let grid = fixtures::grid_plane(30, 0.01); // 900 points, 1 cm apart, the truth is the identity
    let n = grid.len();
    let row = |i: usize| i / 30;
    // Rows 0–9: two points off along the row; rows 20–29: sent to the same place in row 0.
    let off = |i: usize| if i % 30 < 28 { i + 2 } else { i - 2 };
    let base: Vec<usize> = (0..n)
        .map(|i| {
            if row(i) < 10 {
                off(i)
            } else if row(i) >= 20 {
                i % 30
            } else {
                i
            }
        })
        .collect();
    let out = local_consistent_map(&grid, &grid, &grid, &grid, None, &base, 48);
    let index = tm_geom::spatial::PointIndex::new(&grid);
    for i in 0..n {
        match row(i) {
            r if r >= 20 => {
                // Among the wrong match's 48 nearest, far from the truth.
                let around: Vec<usize> = index.k_nearest(&grid[base[i]], 48).into_iter().map(|(j, _)| j).collect();
                let dist = tm_geom::mesh::dist_sq(&grid[i], &grid[out[i]]).sqrt();
                assert!(around.contains(&out[i]) && dist > 0.1, "point {i}: to {} from {}", out[i], base[i]);
            }
            _ => assert_eq!(out[i], i, "point {i} from {}", base[i]),
        }
    }
}

/// Two 6 × 6 sheets, 1 cm apart, `z` the height of the upper one; the lower faces up (+z),
/// the upper faces down, onto it (a palm on a hip). Vertices 0–35 the upper, 36–71 the lower.
fn touching_sheets(z: f32) -> (Vec<Point>, Vec<[u32; 3]>) {
    let mut points = Vec::new();
    let mut faces = Vec::new();
    for (sheet, height, facing_up) in [(0u32, z, false), (1, 0.0, true)] {
        for y in 0..6 {
            for x in 0..6 {
                points.push([x as f32 * 0.01, y as f32 * 0.01, height]);
            }
        }
        for y in 0..5u32 {
            for x in 0..5u32 {
                let v = |dx: u32, dy: u32| sheet * 36 + (y + dy) * 6 + x + dx;
                let (t1, t2) = ([v(0, 0), v(1, 0), v(1, 1)], [v(0, 0), v(1, 1), v(0, 1)]);
                if facing_up {
                    faces.extend([t1, t2]);
                } else {
                    faces.extend([[t1[0], t1[2], t1[1]], [t2[0], t2[2], t2[1]]]);
                }
            }
        }
    }
    (points, faces)
}

/// Positions alone send a palm resting on a hip to the hip when both registrations are a little
/// off; the normals (the palm faces the hip, the hip faces out) keep it on the palm.
#[test]
fn normals_tell_a_palm_from_the_hip_it_rests_on() {
    use tm_geom::mesh::vertex_normals;
    use tm_pipeline::registrar::local_consistent_map;
    use tm_pipeline::SurfaceNormals;
    let (a, faces) = touching_sheets(0.1); // A's palm 10 cm above its hip
    let (b, _) = touching_sheets(0.01); // B's palm on its hip
    let shift = |pts: &[Point], upper_z: f32| -> Vec<Point> {
        pts.iter().enumerate().map(|(i, p)| if i < 36 { [p[0], p[1], upper_z] } else { *p }).collect()
    };
    let a_on_b = shift(&a, 0.004); // A's palm lands nearer B's hip than B's palm
    let b_on_a = shift(&b, 0.0); // B's palm lands on A's hip
    let base = tm_geom::spatial::nearest_map(&a_on_b, &b);
    assert!(base[..36].iter().all(|&j| j >= 36), "positions: the palm goes to the hip");
    let plain = local_consistent_map(&a, &b, &a_on_b, &b_on_a, None, &base, 48);
    assert!(plain[..36].iter().all(|&j| j >= 36), "positions alone keep it there");
    let normals = SurfaceNormals {
        a: vertex_normals(&a, &faces),
        b: vertex_normals(&b, &faces),
        a_on_b: vertex_normals(&a_on_b, &faces),
        b_on_a: vertex_normals(&b_on_a, &faces),
    };
    assert!(normals.b[0][2] < -0.99 && normals.b[40][2] > 0.99, "palm faces down, hip up");
    let with = local_consistent_map(&a, &b, &a_on_b, &b_on_a, Some(&normals), &base, 48);
    assert_eq!(&with[..36], &(0..36).collect::<Vec<_>>()[..], "with normals the palm maps onto the palm");
    assert_eq!(&with[36..], &base[36..], "and the hip stays on the hip");
}

/// `match_meshes` without triangles is `match_pair`; a triangle naming a missing vertex is an
/// input error naming the shape.
#[test]
fn meshes_match_like_clouds_and_bad_triangles_are_named() {
    let net = model();
    let r = registrar(&net, RegistrarOptions::default());
    let (a, b) = (body(300, 5), body(280, 6));
    let (ma, mut mb) = (tm_geom::Mesh::from_points(a.clone()), tm_geom::Mesh::from_points(b.clone()));
    assert_eq!(r.match_meshes(&ma, &mb, false).unwrap().a_to_b, r.match_pair(&a, &b, false).unwrap().a_to_b);
    mb.faces = vec![[0, 1, 280]];
    let err = r.match_meshes(&ma, &mb, false).unwrap_err().to_string();
    assert!(err.starts_with("B:") && err.contains("280"), "{err}");
}

#[test]
fn a_refinement_keeps_the_matches_the_registrations_agree_on() {
    use tm_pipeline::registrar::{agreed, AGREED_DISTANCE};
    let d = [0.0, AGREED_DISTANCE, AGREED_DISTANCE * 1.01, 1.0];
    assert_eq!(agreed(&d), vec![true, true, false, false]);
    // The consistent matching measures the disagreement of every match; the best direction does not.
    let net = model();
    let (a, b) = (body(300, 5), body(280, 6));
    let m = registrar(&net, RegistrarOptions::default()).match_pair(&a, &b, false).unwrap();
    let d = m.disagreement.clone().expect("consistent matching measures it");
    assert_eq!(d.len(), a.len());
    assert!(d.iter().all(|x| x.is_finite() && *x >= 0.0));
    let kept = m.agreed().expect("with a disagreement");
    assert_eq!(kept, d.iter().map(|&x| x <= AGREED_DISTANCE).collect::<Vec<_>>());
    let best = RegistrarOptions { matching: Matching::BestDirection, ..Default::default() };
    assert!(registrar(&net, best).match_pair(&a, &b, false).unwrap().disagreement.is_none());
}
