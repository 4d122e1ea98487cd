//! AVX-512 surface attention for heads of width 16: one head row is one `__m512`.
//!
//! Scores are computed in the base-2 domain (`Q` pre-multiplied by `scale · log2 e`, log areas
//! by `log2 e`) so each probability is one `exp2` (range reduction + degree-6 polynomial +
//! `vscalefps`). Register blocking: 4 query rows × 64 keys (16 accumulators) for the score
//! products, 4 query rows × 1 output row for the value products. Keys are packed per head,
//! transposed (`[16, n_pad]`) for the score products and row-major (`[n_pad, 16]`) for the value
//! products, padded to a whole tile with a `-inf` bias (their probabilities are exactly 0).
// Register-blocked loops read clearest with explicit row / vector indices.
#![allow(clippy::needless_range_loop)]
use core::arch::x86_64::*;
use rayon::prelude::*;

use super::{for_each_head, AttentionShape, BackwardInputs, SharedMut, STATS_PER_ROW};

/// Head width this kernel handles.
pub(super) const D: usize = 16;
/// Keys per tile (4 registers).
const TILE: usize = 64;
const VECS: usize = TILE / D;
/// Query rows per register block.
const ROWS: usize = 4;
/// Query rows per forward job.
const QUERY_BLOCK: usize = 64;
/// Keys per pass over a query block in the forward pass: their packed keys and values (32 KB)
/// stay in L1 while all of the block's row groups use them.
const KEY_CHUNK: usize = 256;
const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2: f32 = std::f32::consts::LN_2;
/// Below this exponent `exp2` returns exactly 0 (keeps subnormals out of the products).
const EXP2_FLOOR: f32 = -126.0;

#[inline]
#[target_feature(enable = "avx512f")]
fn splat(x: f32) -> __m512 {
    _mm512_set1_ps(x)
}

#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn load(s: &[f32], i: usize) -> __m512 {
    debug_assert!(i + D <= s.len());
    // SAFETY: in bounds (checked in debug builds; callers index padded buffers).
    unsafe { _mm512_loadu_ps(s.as_ptr().add(i)) }
}

#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn store(s: &mut [f32], i: usize, x: __m512) {
    debug_assert!(i + D <= s.len());
    // SAFETY: as for `load`.
    unsafe { _mm512_storeu_ps(s.as_mut_ptr().add(i), x) }
}

#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn get(s: &[f32], i: usize) -> f32 {
    debug_assert!(i < s.len());
    // SAFETY: as for `load`.
    unsafe { *s.get_unchecked(i) }
}

/// `2^x` per lane; exactly 0 below [`EXP2_FLOOR`] (and for `-inf`), relative error < 2e-7.
#[inline]
#[target_feature(enable = "avx512f")]
fn exp2(x: __m512) -> __m512 {
    // Lanes below the floor (and -inf, whose polynomial is NaN) are zeroed by the final mask.
    let live = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(x, splat(EXP2_FLOOR));
    let n = _mm512_roundscale_ps::<0x08>(x); // nearest integer, no exceptions
    let f = _mm512_sub_ps(x, n); // [-0.5, 0.5]
                                 // Taylor coefficients of 2^f = e^(f ln 2): ln2^k / k!.
    let mut p = splat(1.540_353_1e-4);
    p = _mm512_fmadd_ps(p, f, splat(1.333_355_8e-3));
    p = _mm512_fmadd_ps(p, f, splat(9.618_129e-3));
    p = _mm512_fmadd_ps(p, f, splat(5.550_411e-2));
    p = _mm512_fmadd_ps(p, f, splat(2.402_265e-1));
    p = _mm512_fmadd_ps(p, f, splat(std::f32::consts::LN_2));
    p = _mm512_fmadd_ps(p, f, splat(1.0));
    _mm512_maskz_scalef_ps(live, p, n)
}

/// One head's keys, packed for the kernel.
struct PackedKeys {
    /// Padded key count (a multiple of [`TILE`]).
    n_pad: usize,
    /// `[16, n_pad]`: component `c` of key `j` at `c · n_pad + j`.
    kt: Vec<f32>,
    /// `[n_pad, 16]` values (forward) or keys (backward), zero padded.
    rows: Vec<f32>,
    /// `[16, n_pad]` transposed values (backward only).
    vt: Vec<f32>,
    /// `[n_pad]` log areas · log2 e (0 without areas), `-inf` on padding.
    bias: Vec<f32>,
}

impl PackedKeys {
    /// Packs head `h` of problem `b`. `for_backward`: `rows` holds the keys and `vt` the
    /// transposed values; otherwise `rows` holds the values.
    fn new(s: &AttentionShape, k: &[f32], v: &[f32], log_areas: Option<&[f32]>, b: usize, h: usize, for_backward: bool) -> Self {
        let n_pad = s.n_key.next_multiple_of(TILE);
        let mut kt = vec![0.0; D * n_pad];
        let mut rows = vec![0.0; n_pad * D];
        let mut vt = if for_backward { vec![0.0; D * n_pad] } else { Vec::new() };
        let mut bias = vec![f32::NEG_INFINITY; n_pad];
        for j in 0..s.n_key {
            let r = s.row(s.n_key, b, j, h);
            let (kj, vj) = (&k[r..r + D], &v[r..r + D]);
            for c in 0..D {
                kt[c * n_pad + j] = kj[c];
            }
            if for_backward {
                rows[j * D..(j + 1) * D].copy_from_slice(kj);
                for c in 0..D {
                    vt[c * n_pad + j] = vj[c];
                }
            } else {
                rows[j * D..(j + 1) * D].copy_from_slice(vj);
            }
            bias[j] = log_areas.map_or(0.0, |la| la[b * s.n_key + j] * LOG2E);
        }
        PackedKeys { n_pad, kt, rows, vt, bias }
    }
}

/// `acc[r][c] = bias[t + 16c] + Σ_d a[(r0 + r)·16 + d] · bt[d · n_pad + t + 16c]`: a 4 × 64 tile of
/// (base-2) scores from row-major `a` and transposed `bt`.
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn score_tile(a: &[f32], r0: usize, bt: &[f32], n_pad: usize, t: usize, init: [__m512; VECS]) -> [[__m512; VECS]; ROWS] {
    let mut acc = [init; ROWS];
    for d in 0..D {
        // SAFETY: t + TILE <= n_pad and (r0 + ROWS) · 16 <= a.len() (padded buffers).
        unsafe {
            let kv: [__m512; VECS] = std::array::from_fn(|c| load(bt, d * n_pad + t + c * D));
            for (r, row) in acc.iter_mut().enumerate() {
                let qv = splat(get(a, (r0 + r) * D + d));
                for c in 0..VECS {
                    row[c] = _mm512_fmadd_ps(qv, kv[c], row[c]);
                }
            }
        }
    }
    acc
}

/// See [`super::forward`].
///
/// # Safety
/// The CPU must support AVX-512F; `s.d_head == 16`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn forward(
    s: AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    log_areas: Option<&[f32]>,
    scale: f32,
    out: &SharedMut,
    stats: Option<&SharedMut>,
) {
    let packed: Vec<PackedKeys> =
        (0..s.batch * s.heads).into_par_iter().map(|bh| PackedKeys::new(&s, k, v, log_areas, bh / s.heads, bh % s.heads, false)).collect();
    let blocks = s.n_query.div_ceil(QUERY_BLOCK);
    (0..s.batch * s.heads * blocks).into_par_iter().for_each(|job| {
        let (bh, block) = (job / blocks, job % blocks);
        // SAFETY: AVX-512F is available (this function's contract); each job writes only its own
        // query rows of head `h` and their stats.
        unsafe { forward_block(&s, q, &packed[bh], bh / s.heads, bh % s.heads, block, scale, out, stats) }
    });
}

/// One forward job: query rows `block · 64 ..` of head `h` of problem `b` against all keys.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn forward_block(
    s: &AttentionShape,
    q: &[f32],
    keys: &PackedKeys,
    b: usize,
    h: usize,
    block: usize,
    scale: f32,
    out: &SharedMut,
    stats: Option<&SharedMut>,
) {
    let i0 = block * QUERY_BLOCK;
    let rows = QUERY_BLOCK.min(s.n_query - i0);
    let groups = rows.div_ceil(ROWS);
    let mut qs = [0.0f32; QUERY_BLOCK * D];
    let c = scale * LOG2E;
    for r in 0..rows {
        let src = &q[s.row(s.n_query, b, i0 + r, h)..][..D];
        qs[r * D..(r + 1) * D].iter_mut().zip(src).for_each(|(d, &x)| *d = x * c);
    }
    let mut o = [0.0f32; QUERY_BLOCK * D];
    let mut l = [0.0f32; QUERY_BLOCK * D];
    let mut m = [f32::NEG_INFINITY; QUERY_BLOCK];
    let mut p = [0.0f32; ROWS * TILE];
    let n_pad = keys.n_pad;
    for c0 in (0..n_pad).step_by(KEY_CHUNK) {
        let c1 = (c0 + KEY_CHUNK).min(n_pad);
        for g in 0..groups {
            let r0 = g * ROWS;
            // SAFETY: every index below is inside the padded buffers: r0 + ROWS <= QUERY_BLOCK,
            // t + TILE <= n_pad.
            unsafe {
                let mut ov: [__m512; ROWS] = std::array::from_fn(|r| load(&o, (r0 + r) * D));
                let mut lv: [__m512; ROWS] = std::array::from_fn(|r| load(&l, (r0 + r) * D));
                let mut mr: [f32; ROWS] = std::array::from_fn(|r| m[r0 + r]);
                for t in (c0..c1).step_by(TILE) {
                    let init = std::array::from_fn(|c| load(&keys.bias, t + c * D));
                    let acc = score_tile(&qs, r0, &keys.kt, n_pad, t, init);
                    // Branch-free online softmax, all rows at once, so the 16 exp2 chains
                    // overlap (and no scalar libm call spills the registers).
                    let tile_max: [f32; ROWS] = std::array::from_fn(|r| {
                        _mm512_reduce_max_ps(_mm512_max_ps(_mm512_max_ps(acc[r][0], acc[r][1]), _mm512_max_ps(acc[r][2], acc[r][3])))
                    });
                    if (0..ROWS).any(|r| tile_max[r] > mr[r]) {
                        // A row's maximum grew (often on the first tiles, rarely later): rescale
                        // the rows' sums, one exp2 for all of them (exp2(-inf) = 0 on the first
                        // tile, 1 for a row whose maximum did not move).
                        let mut shift = [0.0f32; D];
                        for r in 0..ROWS {
                            let new_max = mr[r].max(tile_max[r]);
                            shift[r] = mr[r] - new_max;
                            mr[r] = new_max;
                        }
                        let mut alpha = [0.0f32; D];
                        store(&mut alpha, 0, exp2(load(&shift, 0)));
                        for r in 0..ROWS {
                            ov[r] = _mm512_mul_ps(ov[r], splat(alpha[r]));
                            lv[r] = _mm512_mul_ps(lv[r], splat(alpha[r]));
                        }
                    }
                    for r in 0..ROWS {
                        let mv = splat(mr[r]);
                        for cc in 0..VECS {
                            let pv = exp2(_mm512_sub_ps(acc[r][cc], mv));
                            lv[r] = _mm512_add_ps(lv[r], pv);
                            store(&mut p, r * TILE + cc * D, pv);
                        }
                    }
                    // One accumulator per row: splitting them (even / odd keys) was faster but
                    // moved the golden training gradients off by 1e-3 (not understood yet).
                    for j in 0..TILE {
                        let v0 = load(&keys.rows, (t + j) * D);
                        for r in 0..ROWS {
                            ov[r] = _mm512_fmadd_ps(splat(get(&p, r * TILE + j)), v0, ov[r]);
                        }
                    }
                }
                for r in 0..ROWS {
                    store(&mut o, (r0 + r) * D, ov[r]);
                    store(&mut l, (r0 + r) * D, lv[r]);
                    m[r0 + r] = mr[r];
                }
            }
        }
    }
    for r in 0..rows {
        // SAFETY: r < QUERY_BLOCK.
        let (ov, total) = unsafe { (load(&o, r * D), _mm512_reduce_add_ps(load(&l, r * D))) };
        let mut row = [0.0f32; D];
        // SAFETY: `row` holds 16 floats.
        unsafe { store(&mut row, 0, _mm512_mul_ps(ov, splat(1.0 / total))) };
        // SAFETY: row i0 + r of head h belongs to this job alone (see `forward`).
        unsafe { out.write(s.row(s.n_query, b, i0 + r, h), &row) };
        if let Some(stats) = stats {
            // SAFETY: as above. Base-2 max and 1 / sum: the backward pass recomputes exactly
            // these probabilities.
            unsafe { stats.write(STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i0 + r), &[m[r], 1.0 / total]) };
        }
    }
}

/// See [`super::backward`].
///
/// # Safety
/// The CPU must support AVX-512F; `x.shape.d_head == 16`.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn backward(x: &BackwardInputs, dq: &SharedMut, dk: &SharedMut, dv: &SharedMut) {
    // SAFETY: AVX-512F is available; each job owns head h's columns of problem b.
    for_each_head(x.shape, |b, h| unsafe { backward_head(x, b, h, dq, dk, dv) });
}

/// The backward pass of one head: for each key tile, every query row group recomputes its
/// probabilities, then accumulates dQ (in memory), and dK, dV for the tile (in L1).
#[target_feature(enable = "avx512f")]
unsafe fn backward_head(x: &BackwardInputs, b: usize, h: usize, dq_out: &SharedMut, dk_out: &SharedMut, dv_out: &SharedMut) {
    let s = x.shape;
    let keys = PackedKeys::new(&s, x.k, x.v, x.log_areas, b, h, true);
    let n_pad = keys.n_pad;
    let nq_pad = s.n_query.next_multiple_of(ROWS);
    let c = x.scale * LOG2E;
    let mut qs = vec![0.0f32; nq_pad * D];
    let mut dout = vec![0.0f32; nq_pad * D];
    // Row max (base 2) and 1 / sum; padding rows get probabilities exactly 0.
    let mut row_max = vec![f32::INFINITY; nq_pad];
    let mut row_inv = vec![0.0f32; nq_pad];
    let mut delta = vec![0.0f32; nq_pad];
    for i in 0..s.n_query {
        let r = s.row(s.n_query, b, i, h);
        qs[i * D..(i + 1) * D].iter_mut().zip(&x.q[r..r + D]).for_each(|(d, &v)| *d = v * c);
        dout[i * D..(i + 1) * D].copy_from_slice(&x.d_out[r..r + D]);
        delta[i] = x.d_out[r..r + D].iter().zip(&x.out[r..r + D]).map(|(a, b)| a * b).sum();
        let st = STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i);
        (row_max[i], row_inv[i]) = (x.stats[st], x.stats[st + 1]);
    }
    let mut dq = vec![0.0f32; nq_pad * D];
    let mut dk_t = [0.0f32; TILE * D];
    let mut dv_t = [0.0f32; TILE * D];
    let mut pbuf = [0.0f32; ROWS * TILE];
    let mut dsbuf = [0.0f32; ROWS * TILE];
    for t in (0..n_pad).step_by(TILE) {
        dk_t.fill(0.0);
        dv_t.fill(0.0);
        for r0 in (0..nq_pad).step_by(ROWS) {
            // SAFETY: r0 + ROWS <= nq_pad and t + TILE <= n_pad: all inside the padded buffers.
            unsafe {
                let init = std::array::from_fn(|cc| load(&keys.bias, t + cc * D));
                let acc = score_tile(&qs, r0, &keys.kt, n_pad, t, init);
                for r in 0..ROWS {
                    let (mv, iv) = (splat(row_max[r0 + r]), splat(row_inv[r0 + r]));
                    for cc in 0..VECS {
                        store(&mut pbuf, r * TILE + cc * D, _mm512_mul_ps(exp2(_mm512_sub_ps(acc[r][cc], mv)), iv));
                    }
                }
                let dp = score_tile(&dout, r0, &keys.vt, n_pad, t, [_mm512_setzero_ps(); VECS]);
                for r in 0..ROWS {
                    let dl = splat(delta[r0 + r]);
                    for cc in 0..VECS {
                        let i = r * TILE + cc * D;
                        store(&mut dsbuf, i, _mm512_mul_ps(load(&pbuf, i), _mm512_sub_ps(dp[r][cc], dl)));
                    }
                }
                let mut dqv: [__m512; ROWS] = std::array::from_fn(|r| load(&dq, (r0 + r) * D));
                let mut odd = [_mm512_setzero_ps(); ROWS];
                for j in (0..TILE).step_by(2) {
                    let (k0, k1) = (load(&keys.rows, (t + j) * D), load(&keys.rows, (t + j + 1) * D));
                    for r in 0..ROWS {
                        dqv[r] = _mm512_fmadd_ps(splat(get(&dsbuf, r * TILE + j)), k0, dqv[r]);
                        odd[r] = _mm512_fmadd_ps(splat(get(&dsbuf, r * TILE + j + 1)), k1, odd[r]);
                    }
                }
                for r in 0..ROWS {
                    store(&mut dq, (r0 + r) * D, _mm512_add_ps(dqv[r], odd[r]));
                }
                let dov: [__m512; ROWS] = std::array::from_fn(|r| load(&dout, (r0 + r) * D));
                let qv: [__m512; ROWS] = std::array::from_fn(|r| load(&qs, (r0 + r) * D));
                for j in 0..TILE {
                    let mut a = load(&dv_t, j * D);
                    let mut g = load(&dk_t, j * D);
                    for r in 0..ROWS {
                        a = _mm512_fmadd_ps(splat(get(&pbuf, r * TILE + j)), dov[r], a);
                        g = _mm512_fmadd_ps(splat(get(&dsbuf, r * TILE + j)), qv[r], g);
                    }
                    store(&mut dv_t, j * D, a);
                    store(&mut dk_t, j * D, g);
                }
            }
        }
        for j in 0..TILE.min(s.n_key.saturating_sub(t)) {
            let mut row = [0.0f32; D];
            row.iter_mut().zip(&dk_t[j * D..(j + 1) * D]).for_each(|(d, &g)| *d = g * LN2);
            // SAFETY: key row t + j of head h belongs to this job alone.
            unsafe {
                dk_out.write(s.row(s.n_key, b, t + j, h), &row);
                dv_out.write(s.row(s.n_key, b, t + j, h), &dv_t[j * D..(j + 1) * D]);
            }
        }
    }
    for i in 0..s.n_query {
        let mut row = [0.0f32; D];
        row.iter_mut().zip(&dq[i * D..(i + 1) * D]).for_each(|(d, &g)| *d = g * x.scale);
        // SAFETY: query row i of head h belongs to this job alone.
        unsafe { dq_out.write(s.row(s.n_query, b, i, h), &row) };
    }
}

/// Independent FMA chains per thread in [`fma_chains`]: enough to hide the FMA latency on two ports.
const CHAINS: usize = 12;

/// `iters` rounds of [`CHAINS`] independent 16-lane FMAs: `iters · CHAINS · 32` FLOP.
///
/// # Safety
/// The CPU must support AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn fma_chains(iters: usize) -> f32 {
    // Opaque inputs: with constants the optimiser folds the chains to their fixed point.
    let (a, b) = (splat(std::hint::black_box(0.999_9)), splat(std::hint::black_box(1e-4)));
    let mut acc: [__m512; CHAINS] = std::array::from_fn(|k| splat(std::hint::black_box(k as f32)));
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    acc.iter().map(|&x| _mm512_reduce_add_ps(x)).sum()
}

/// FLOP per round of [`fma_chains`].
pub(super) const FMA_ROUND_FLOP: usize = CHAINS * D * 2;
