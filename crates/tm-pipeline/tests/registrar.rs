//! Registrar behaviour at toy sizes: the target cache and the large-source decodings.
use burn::prelude::*;
use tm_geom::fixtures;
use tm_geom::Point;
use tm_model::TransMatchConfig;
use tm_pipeline::{Decoding, Registrar, RegistrarOptions};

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
    let run = |decoding, chunk| {
        registrar(&net, RegistrarOptions { decoding, chunk, ..Default::default() }).register(&source, &target).unwrap().registered
    };
    let exact = run(Decoding::Exact, 100);
    assert_eq!(exact, run(Decoding::Exact, 10_000), "below the chunk size every mode is exact");
    assert!(max_diff(&exact, &run(Decoding::Anchored { anchors: 400 }, 100)) < 1e-4, "all points as anchors is exact");
    for approx in [run(Decoding::Anchored { anchors: 64 }, 100), run(Decoding::Chunked, 100)] {
        assert_eq!(approx.len(), 400);
        assert!(approx.iter().flatten().all(|c| c.is_finite()));
        let d = max_diff(&exact, &approx);
        assert!(d > 0.0 && d < 0.5, "approximation off by {d}");
    }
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
    use tm_pipeline::Matching;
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
