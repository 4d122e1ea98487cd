//! Both implementations against a materialised float64 reference.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

struct Case {
    shape: AttentionShape,
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    la: Option<Vec<f32>>,
    d_out: Vec<f32>,
    scale: f32,
}

fn case(batch: usize, heads: usize, n_query: usize, n_key: usize, d_head: usize, areas: bool, seed: u64) -> Case {
    case_with_spread(batch, heads, n_query, n_key, d_head, areas, seed, 2.0)
}

#[allow(clippy::too_many_arguments)]
fn case_with_spread(batch: usize, heads: usize, n_query: usize, n_key: usize, d_head: usize, areas: bool, seed: u64, spread: f32) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shape = AttentionShape { batch, heads, n_query, n_key, d_head };
    let w = shape.width();
    let mut fill = |n: usize, a: f32| (0..n).map(|_| rng.random_range(-a..a)).collect::<Vec<f32>>();
    // Scores spread over several units so the softmax is far from uniform.
    let q = fill(batch * n_query * w, spread);
    let k = fill(batch * n_key * w, spread);
    let v = fill(batch * n_key * w, 1.0);
    let d_out = fill(batch * n_query * w, 1.0);
    let la = areas.then(|| fill(batch * n_key, 3.0).into_iter().map(|x| x - 6.0).collect());
    Case { shape, q, k, v, la, d_out, scale: 1.0 / (d_head as f32).sqrt() }
}

/// Output, lse and the three gradients by the textbook formulas, in f64.
fn reference(c: &Case) -> (Vec<f64>, Vec<f64>, [Vec<f64>; 3]) {
    let s = c.shape;
    let d = s.d_head;
    let mut out = vec![0.0; c.q.len()];
    let mut lse = vec![0.0; s.batch * s.heads * s.n_query];
    let mut g = [vec![0.0; c.q.len()], vec![0.0; c.k.len()], vec![0.0; c.v.len()]];
    for b in 0..s.batch {
        for h in 0..s.heads {
            for i in 0..s.n_query {
                let qi = s.row(s.n_query, b, i, h);
                let scores: Vec<f64> = (0..s.n_key)
                    .map(|j| {
                        let kj = s.row(s.n_key, b, j, h);
                        let dot: f64 = (0..d).map(|e| c.q[qi + e] as f64 * c.k[kj + e] as f64).sum();
                        c.scale as f64 * dot + c.la.as_ref().map_or(0.0, |la| la[b * s.n_key + j] as f64)
                    })
                    .collect();
                let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let z: f64 = scores.iter().map(|x| (x - m).exp()).sum();
                let p: Vec<f64> = scores.iter().map(|x| (x - m).exp() / z).collect();
                lse[(b * s.heads + h) * s.n_query + i] = m + z.ln();
                for (j, pj) in p.iter().enumerate() {
                    let vj = s.row(s.n_key, b, j, h);
                    for e in 0..d {
                        out[qi + e] += pj * c.v[vj + e] as f64;
                    }
                }
                let delta: f64 = (0..d).map(|e| c.d_out[qi + e] as f64 * out[qi + e]).sum();
                for (j, pj) in p.iter().enumerate() {
                    let r = s.row(s.n_key, b, j, h);
                    let dp: f64 = (0..d).map(|e| c.d_out[qi + e] as f64 * c.v[r + e] as f64).sum();
                    let ds = pj * (dp - delta) * c.scale as f64;
                    for e in 0..d {
                        g[2][r + e] += pj * c.d_out[qi + e] as f64;
                        g[1][r + e] += ds * c.q[qi + e] as f64;
                        g[0][qi + e] += ds * c.k[r + e] as f64;
                    }
                }
            }
        }
    }
    (out, lse, g)
}

fn max_err(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
}

/// The largest difference between two outputs.
fn max_apart(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// A forward pass on `path` that keeps statistics for a backward pass is the f32 AVX-512 pass,
/// bit for bit (the bf16 paths are for inference only).
fn assert_statistics_passes_run_in_f32(path: KernelPath, c: &Case) {
    let (with_stats, stats, _) = run(path, c);
    let (f32_out, f32_stats, _) = run(KernelPath::Avx512, c);
    let same = with_stats.iter().zip(&f32_out).chain(stats.iter().zip(&f32_stats)).all(|(a, b)| a.to_bits() == b.to_bits());
    assert!(same, "{path:?}, {:?}: a statistics pass is not the f32 one", c.shape);
}

/// The paths this CPU runs for heads of `d_head` (the portable one always).
fn paths_here(d_head: usize) -> Vec<KernelPath> {
    KernelPath::ALL.into_iter().filter(|p| p.runs_here(d_head)).collect()
}

/// Output, stats and gradients of `c` on `path`.
fn run(path: KernelPath, c: &Case) -> (Vec<f32>, Vec<f32>, AttentionGradients) {
    let s = c.shape;
    let mut out = vec![f32::NAN; c.q.len()];
    let mut stats = vec![f32::NAN; STATS_PER_ROW * s.batch * s.heads * s.n_query];
    forward_on(path, s, &c.q, &c.k, &c.v, c.la.as_deref(), c.scale, &mut out, Some(&mut stats));
    let g = backward_on(path, s, &c.q, &c.k, &c.v, c.la.as_deref(), c.scale, &out, &stats, &c.d_out);
    (out, stats, g)
}

/// Every path this CPU runs against the reference.
fn check(c: &Case, tol: f64) {
    let (want_out, want_lse, want_g) = reference(c);
    for path in paths_here(c.shape.d_head) {
        let (out, stats, g) = run(path, c);
        let lse = log_sum_exp(path, &stats);
        assert!(max_err(&out, &want_out) < tol, "{path:?}: output off by {} ({:?})", max_err(&out, &want_out), c.shape);
        assert!(max_err(&lse, &want_lse) < tol * 10.0, "{path:?}: lse off by {}", max_err(&lse, &want_lse));
        for (name, got, want) in [("query", &g.query, &want_g[0]), ("key", &g.key, &want_g[1]), ("value", &g.value, &want_g[2])] {
            let scale = want.iter().fold(1.0f64, |a, &x| a.max(x.abs()));
            assert!(max_err(got, want) < tol * scale, "{path:?}: d{name} off by {} (max |g| {scale}, {:?})", max_err(got, want), c.shape);
        }
    }
}

#[test]
fn matches_reference_paper_head_width() {
    // d_head 16: the fused kernel on each instruction set the CPU has, and the portable one.
    // Sizes off the tile grid on purpose.
    check(&case(2, 4, 70, 131, 16, true, 1), 2e-5);
    check(&case(1, 2, 5, 3, 16, false, 2), 2e-5);
    check(&case(1, 1, 300, 4200, 16, true, 3), 2e-5);
}

#[test]
fn matches_reference_with_peaked_softmax() {
    // Latent self-attention: 32 keys (half a tile), scores spread over tens of units.
    check(&case_with_spread(2, 4, 32, 32, 16, false, 7, 4.0), 2e-5);
    check(&case_with_spread(1, 4, 32, 32, 16, false, 8, 1.0), 2e-5);
}

#[test]
fn matches_reference_other_head_widths() {
    // Rows of one, two and four vectors, zero-padded where the head is narrower; 65 and wider
    // run on the portable path only.
    for (i, d) in [8, 5, 24, 32, 48, 64, 65].into_iter().enumerate() {
        let fused = paths_here(d).len() > 1;
        assert_eq!(fused, d <= 64 && paths_here(16).len() > 1, "d_head {d}: fused path where expected");
        check(&case(2, 3, 33, 65, d, true, 4 + i as u64), 2e-5);
        check(&case(1, 2, 17, 9, d, false, 20 + i as u64), 2e-5);
    }
    check(&case(1, 2, 200, 700, 32, true, 30), 2e-5);
}

#[test]
fn portable_and_fast_paths_agree() {
    let c = case(1, 4, 200, 333, 16, true, 6);
    let (slow, _, _) = run(KernelPath::Portable, &c);
    for path in paths_here(16) {
        let (fast, _, _) = run(path, &c);
        let err = max_apart(&fast, &slow);
        assert!(err < 1e-5, "{path:?} and portable differ by {err}");
    }
}

#[test]
fn the_fused_kernel_gives_the_same_bits_on_every_instruction_set() {
    // AVX-512 and AVX2 (other blockings, another exp2 scaling): identical outputs, statistics
    // and gradients, so the golden parity shown on one holds on the other.
    let fused: Vec<KernelPath> = paths_here(16).into_iter().filter(|&p| p != KernelPath::Portable).collect();
    if fused.len() < 2 {
        eprintln!("only {fused:?} runs here: nothing to compare");
        return;
    }
    for c in [
        case(2, 4, 70, 131, 16, true, 11),
        case_with_spread(1, 4, 1000, 257, 16, true, 12, 6.0),
        case(1, 1, 3, 1, 16, false, 13),
        case(1, 2, 70, 131, 27, true, 14),
        case(1, 2, 70, 131, 64, true, 15),
    ] {
        let (out, stats, g) = run(fused[0], &c);
        for &path in &fused[1..] {
            let (o2, s2, g2) = run(path, &c);
            let same = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same(&out, &o2) && same(&stats, &s2), "{path:?}: forward differs from {:?}", fused[0]);
            assert!(same(&g.query, &g2.query) && same(&g.key, &g2.key) && same(&g.value, &g2.value), "{path:?}: gradients differ");
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[test]
fn exp2_of_the_fused_kernel_on_both_instruction_sets() {
    use super::simd::{Avx2, Avx512, Row, EXP2_FLOOR};
    let xs: Vec<f32> = (0..=2600).map(|i| -130.0 + i as f32 * 0.05).chain([f32::NEG_INFINITY, f32::NAN, -0.0, 0.0]).collect();
    #[target_feature(enable = "avx512f")]
    unsafe fn on_avx512(x: &[f32], y: &mut [f32]) {
        unsafe { Avx512::load(x, 0).exp2().store(y, 0) }
    }
    #[target_feature(enable = "avx2,fma")]
    unsafe fn on_avx2(x: &[f32], y: &mut [f32]) {
        unsafe { Avx2::load(x, 0).exp2().store(y, 0) }
    }
    for chunk in xs.chunks(16).filter(|c| c.len() == 16) {
        for path in paths_here(16) {
            let mut y = [0.0f32; 16];
            // SAFETY: `paths_here` checked the instruction set.
            match path {
                KernelPath::Avx512 => unsafe { on_avx512(chunk, &mut y) },
                KernelPath::Avx2 => unsafe { on_avx2(chunk, &mut y) },
                KernelPath::Portable | KernelPath::Avx512Bf16 | KernelPath::Amx => continue,
            }
            for (&x, &got) in chunk.iter().zip(&y) {
                if x.is_nan() || x < EXP2_FLOOR {
                    assert_eq!(got, 0.0, "{path:?}: exp2({x})");
                } else {
                    let want = (x as f64).exp2();
                    assert!(((got as f64 - want) / want).abs() < 2e-7, "{path:?}: exp2({x}) = {got}, want {want}");
                }
            }
        }
    }
}

#[test]
fn the_kernel_can_be_forced() {
    // The process-wide choice: what TRANSMATCH_KERNEL asks for where it runs, else the fastest.
    let path = kernel_path(16);
    match std::env::var(KERNEL_ENV).ok().as_deref() {
        Some(name) if KernelPath::FORCEABLE.iter().any(|p| p.name() == name && p.runs_here(16)) => assert_eq!(path.name(), name),
        _ => assert_eq!(path, paths_here(16)[0]),
    }
    assert_eq!(kernel_path(8), path, "heads up to 64 wide: the same path");
    assert_eq!(kernel_path(64), path);
    assert_eq!(kernel_path(65), KernelPath::Portable, "wider heads: portable");
}

#[test]
fn areas_shift_weight_towards_large_keys() {
    // Two identical keys with different values: the weights split as the areas do.
    let shape = AttentionShape { batch: 1, heads: 1, n_query: 1, n_key: 2, d_head: 16 };
    let q = vec![0.3; 16];
    let k = vec![0.1; 32];
    let v: Vec<f32> = [vec![1.0; 16], vec![0.0; 16]].concat();
    let la = [(0.75f32).ln(), (0.25f32).ln()];
    let mut out = vec![0.0; 16];
    forward(shape, &q, &k, &v, Some(&la), 0.25, &mut out, None);
    assert!(out.iter().all(|&x| (x - 0.75).abs() < 1e-6), "{out:?}");
}

#[test]
fn no_keys_gives_zeros() {
    let shape = AttentionShape { batch: 1, heads: 1, n_query: 3, n_key: 0, d_head: 16 };
    let mut out = vec![f32::NAN; 48];
    forward(shape, &[0.0; 48], &[], &[], None, 0.25, &mut out, None);
    assert!(out.iter().all(|&x| x == 0.0));
}

#[test]
fn the_bf16_value_products_stay_within_bf16_rounding_of_the_reference() {
    if !KernelPath::Avx512Bf16.runs_here(16) {
        eprintln!("no AVX-512 BF16 on this CPU: the bf16 path is not tested here");
        return;
    }
    for (c, d) in [
        (case(2, 4, 70, 131, 16, true, 41), 16),
        (case_with_spread(1, 4, 1000, 257, 16, true, 42, 6.0), 16),
        (case(1, 1, 3, 1, 16, false, 43), 16),
        (case(1, 2, 70, 131, 27, true, 44), 27),
        (case(1, 2, 70, 200, 64, true, 45), 64),
    ] {
        let (want, _, _) = reference(&c);
        let mut out = vec![f32::NAN; c.q.len()];
        forward_on(KernelPath::Avx512Bf16, c.shape, &c.q, &c.k, &c.v, c.la.as_deref(), c.scale, &mut out, None);
        // Each product carries the rounding of a probability and a value to bf16 (2^-9 each,
        // relative; values in [-1, 1]); their weighted mean keeps that bound.
        let err = max_err(&out, &want);
        assert!(err < 2.0 * 2f64.powi(-9), "d_head {d}: bf16 products off by {err}");
        let (f32_out, _, _) = run(KernelPath::Avx512, &c);
        let f32_err = max_err(&f32_out, &want);
        assert!(err > f32_err, "d_head {d}: the bf16 path ({err}) should round more than f32 ({f32_err}): is it running?");
        assert_statistics_passes_run_in_f32(KernelPath::Avx512Bf16, &c);
    }
}

/// The AMX block's output for `c` on the emulated tiles (the kernel's layouts and blocking, with
/// `tdpbf16ps` as specified).
#[cfg(target_arch = "x86_64")]
fn amx_emulated(c: &Case) -> Vec<f32> {
    let mut out = vec![f32::NAN; c.q.len()];
    let inputs = ForwardInputs { shape: c.shape, q: &c.q, k: &c.k, v: &c.v, log_areas: c.la.as_deref(), scale: c.scale };
    // SAFETY: the callers checked AVX-512F and AVX-512 BF16 (`Avx512Bf16.runs_here`); the
    // emulated tiles need nothing more.
    unsafe { fused::forward_amx::<amx::Emulated>(&inputs, &SharedMut::new(&mut out)) };
    out
}

#[cfg(target_arch = "x86_64")]
fn amx_cases() -> Vec<Case> {
    vec![
        case(2, 4, 70, 131, 16, true, 51),
        // Many keys and spread scores: running maxima that move late, several key chunks.
        case_with_spread(1, 4, 1000, 257, 16, true, 52, 6.0),
        case_with_spread(1, 2, 40, 1500, 16, true, 53, 6.0),
        case(1, 1, 3, 1, 16, false, 54),
        case(1, 2, 70, 131, 27, true, 55),
        case(1, 2, 33, 200, 64, true, 56),
    ]
}

#[cfg(target_arch = "x86_64")]
#[test]
fn the_amx_value_products_round_as_the_bf16_path_does() {
    // On emulated tiles wherever AVX-512 BF16 runs: the same probabilities and values in bf16 as
    // the `vdpbf16ps` path, summed in f32 in another order, so within a few f32 roundings of it
    // and within bf16 rounding of the reference.
    if !KernelPath::Avx512Bf16.runs_here(16) {
        eprintln!("no AVX-512 BF16 on this CPU: the AMX block is not tested here");
        return;
    }
    for c in amx_cases() {
        let got = amx_emulated(&c);
        let (want, _, _) = reference(&c);
        let err = max_err(&got, &want);
        assert!(err < 2.0 * 2f64.powi(-9), "{:?}: the AMX block off by {err}", c.shape);
        let mut bf16 = vec![f32::NAN; c.q.len()];
        forward_on(KernelPath::Avx512Bf16, c.shape, &c.q, &c.k, &c.v, c.la.as_deref(), c.scale, &mut bf16, None);
        let apart = max_apart(&got, &bf16);
        assert!(apart < 2e-6, "{:?}: the AMX block and the vdpbf16ps path differ by {apart}", c.shape);
        let (f32_out, _, _) = run(KernelPath::Avx512, &c);
        assert!(err > max_err(&f32_out, &want), "{:?}: the AMX block rounds no more than f32: is it running?", c.shape);
    }
}

#[cfg(target_arch = "x86_64")]
#[test]
fn the_amx_tiles_compute_what_the_emulation_does() {
    if !KernelPath::Amx.runs_here(16) {
        eprintln!("no AMX tiles (amx_tile, amx_bf16) on this CPU, or the OS does not grant them: the AMX path is not tested here");
        return;
    }
    for c in amx_cases() {
        let want = amx_emulated(&c);
        let mut got = vec![f32::NAN; c.q.len()];
        forward_on(KernelPath::Amx, c.shape, &c.q, &c.k, &c.v, c.la.as_deref(), c.scale, &mut got, None);
        // The hardware may sum a pair's two products before adding them: a rounding apart.
        let apart = max_apart(&got, &want);
        assert!(apart < 1e-5, "{:?}: AMX and its emulation differ by {apart}", c.shape);
        assert_statistics_passes_run_in_f32(KernelPath::Amx, &c);
    }
}
