//! The fused kernel for heads of up to 64 channels, written once and compiled for AVX-512 and
//! for AVX2 + FMA. A head row is kept `D` = 16, 32 or 64 wide ([`padded_width`]: one to four
//! 16-lane [`Row`]s), zero-padded when the head is narrower: the padding adds exact zeros to
//! every dot product, so the results are those of the head's own width.
//!
//! Scores are computed in the base-2 domain (`Q` pre-multiplied by `scale · log2 e`, log areas
//! by `log2 e`) so each probability is one `exp2`. Keys are packed per head, transposed
//! (`[D, n_pad]`, each row a cache line longer) for the score products and row-major
//! (`[n_pad, D]`) for the value products, padded to a whole tile with a `-inf` bias (their
//! probabilities are exactly 0).
//!
//! Register blocking, per instruction set ([`Blocking`]): scores in blocks of `SR` query rows ×
//! 64 keys, value and gradient products over groups of `G` query rows (`G` independent
//! accumulator chains), the backward pass's dK and dV tiles transposed (keys in the lanes, the
//! probabilities and their gradients read as stored). Every sum runs over the keys (or the query
//! rows) in the same order whatever the blocking is, so both instruction sets and every blocking
//! give the same bits.
// Register-blocked loops read clearest with explicit row / vector indices.
#![allow(clippy::needless_range_loop)]
use rayon::prelude::*;

use super::amx::Tiles;
use super::simd::{Avx2, Avx512, Row};
use super::{for_each_head, AttentionShape, BackwardInputs, ForwardInputs, SharedMut, STATS_PER_ROW};

/// Lanes of a [`Row`].
const L: usize = 16;
/// Widest head this kernel handles.
pub(super) const MAX_D: usize = 64;
/// Keys per tile.
const TILE: usize = 64;
/// Vectors of keys per tile.
const VECS: usize = TILE / L;
/// Query rows per forward job.
const QUERY_BLOCK: usize = 64;
/// Largest row group of any blocking.
const MAX_G: usize = 16;
/// Keys per pass over a query block in the forward pass: their packed keys and values (32 KB)
/// stay in L1 while all of the block's row groups use them.
const KEY_CHUNK: usize = 256;
const LOG2E: f32 = std::f32::consts::LOG2_E;
/// How far (base 2) a score may pass its row's running maximum before the maximum moves.
const MAX_SLACK: f32 = 8.0;
const LN2: f32 = std::f32::consts::LN_2;

/// The kernel's row width for heads of `d_head` channels (1 ..= [`MAX_D`]): 16, 32 or 64.
pub(super) const fn padded_width(d_head: usize) -> usize {
    if d_head <= 16 {
        16
    } else if d_head <= 32 {
        32
    } else {
        64
    }
}

/// The instruction sets with a fused kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Isa {
    Avx512,
    Avx2,
}

/// Register blocking of one instruction set. Forward pass: score blocks of `SR` rows × 64 keys
/// computed `PASS` 16-key vectors at a time (`SR × PASS` accumulators), value products over row
/// groups of `G` (`G` chains). Backward pass: the same with `BSR`, `BPASS` and row groups of
/// `BG`, dQ in sub-blocks of `QB` rows, the transposed dK, dV tiles in blocks of `CB` components
/// × `KB` 16-key vectors. Row groups are multiples of their `SR` (and `BG` of `QB`), at most
/// [`MAX_G`]; `G` divides [`QUERY_BLOCK`].
pub(super) trait Blocking {
    const SR: usize;
    const PASS: usize;
    const G: usize;
    const BSR: usize;
    const BPASS: usize;
    const BG: usize;
    const QB: usize;
    const CB: usize;
    const KB: usize;
}

/// 32 registers of 16 lanes: 16 score accumulators, 8 value chains (16 for rows of one vector,
/// chosen in [`forward`]'s table: its FMAs each read a broadcast probability, and more chains
/// keep both FMA pipes busy), 16 dK / dV accumulators. The backward pass's row groups are 16
/// rows, as on AVX2: each dK / dV accumulator block is loaded and stored once per 16 rows' products
/// (8 rows ran its transposed products about 1.5× slower than its score products).
impl Blocking for Avx512 {
    const SR: usize = 4;
    const PASS: usize = 4;
    const G: usize = 8;
    const BSR: usize = 4;
    const BPASS: usize = 4;
    const BG: usize = 16;
    const QB: usize = 8;
    const CB: usize = 4;
    const KB: usize = 4;
}

/// 16 registers of 8 lanes (a row is two): 8 accumulators in each product, so none spills and an
/// FMA needs at most one load. The forward pass's score blocks are 4 rows × 16 keys: 6 loads
/// (two key vectors, four broadcasts) per 8 FMAs, where 1 row × 64 keys needs 9.
impl Blocking for Avx2 {
    const SR: usize = 4;
    const PASS: usize = 1;
    const G: usize = 4;
    const BSR: usize = 2;
    const BPASS: usize = 2;
    const BG: usize = 16;
    const QB: usize = 2;
    const CB: usize = 2;
    const KB: usize = 2;
}

#[inline(always)]
unsafe fn get(s: &[f32], i: usize) -> f32 {
    debug_assert!(i < s.len());
    // SAFETY: callers index padded buffers (checked in debug builds).
    unsafe { *s.get_unchecked(i) }
}

/// One head's keys, packed for the kernel at row width `D` (zero components past `d_head`).
struct PackedKeys {
    /// Padded key count (a multiple of [`TILE`]).
    n_pad: usize,
    /// Row stride of the transposed buffers: `n_pad` plus one cache line, so the `D` rows read
    /// together never fall into one L1 set (at `n_pad` a multiple of 1 024 they would, 4 KB
    /// apart, and conflict).
    stride: usize,
    /// `[D, stride]`: component `c` of key `j` at `c · stride + j`.
    kt: Vec<f32>,
    /// `[n_pad, D]` values (forward) or keys (backward), zero padded.
    rows: Vec<f32>,
    /// `[D, stride]` transposed values (backward only).
    vt: Vec<f32>,
    /// `[n_pad]` log areas · log2 e (0 without areas), `-inf` on padding.
    bias: Vec<f32>,
    /// `[n_pad / 2, D]` (bf16 value products only, else empty): component `c` of the values of
    /// keys `2p` and `2p + 1` rounded to bf16 and paired in one lane at `p · D + c`, as the bits
    /// of an `f32`.
    pairs: Vec<f32>,
}

/// `x` rounded to bf16, to nearest, ties to even (NaN stays a quiet NaN), as in `vcvtne2ps2bf16`.
fn bf16_bits(x: f32) -> u32 {
    if x.is_nan() {
        0x7fc0
    } else {
        let b = x.to_bits();
        (b + 0x7fff + ((b >> 16) & 1)) >> 16
    }
}

impl PackedKeys {
    /// Packs head `h` of problem `b` at row width `d` (≥ `d_head`). `for_backward`: `rows` holds
    /// the keys and `vt` the transposed values; otherwise `rows` holds the values.
    #[allow(clippy::too_many_arguments)]
    fn new(s: &AttentionShape, d: usize, k: &[f32], v: &[f32], log_areas: Option<&[f32]>, b: usize, h: usize, for_backward: bool) -> Self {
        Self::with_pairs(s, d, k, v, log_areas, b, h, for_backward, false)
    }

    /// [`PackedKeys::new`], with the bf16 value pairs when `pairs` (forward only).
    #[allow(clippy::too_many_arguments)]
    fn with_pairs(
        s: &AttentionShape,
        d: usize,
        k: &[f32],
        v: &[f32],
        log_areas: Option<&[f32]>,
        b: usize,
        h: usize,
        for_backward: bool,
        pairs: bool,
    ) -> Self {
        let n_pad = s.n_key.next_multiple_of(TILE);
        let stride = n_pad + L;
        let dh = s.d_head;
        let mut kt = vec![0.0; d * stride];
        let mut rows = vec![0.0; n_pad * d];
        let mut vt = if for_backward { vec![0.0; d * stride] } else { Vec::new() };
        let mut bias = vec![f32::NEG_INFINITY; n_pad];
        for j in 0..s.n_key {
            let r = s.row(s.n_key, b, j, h);
            let (kj, vj) = (&k[r..r + dh], &v[r..r + dh]);
            for c in 0..dh {
                kt[c * stride + j] = kj[c];
            }
            if for_backward {
                rows[j * d..j * d + dh].copy_from_slice(kj);
                for c in 0..dh {
                    vt[c * stride + j] = vj[c];
                }
            } else {
                rows[j * d..j * d + dh].copy_from_slice(vj);
            }
            bias[j] = log_areas.map_or(0.0, |la| la[b * s.n_key + j] * LOG2E);
        }
        let pairs = if pairs && !for_backward {
            (0..n_pad / 2 * d)
                .map(|i| {
                    let (p, c) = (i / d, i % d);
                    f32::from_bits(bf16_bits(rows[2 * p * d + c]) | (bf16_bits(rows[(2 * p + 1) * d + c]) << 16))
                })
                .collect()
        } else {
            Vec::new()
        };
        PackedKeys { n_pad, stride, kt, rows, vt, bias, pairs }
    }
}

/// `acc[r][c] = bias[t + 16c] + Σ_d a[(r0 + r)·D + d] · bt[d · stride + t + 16c]`: an `SR` × 64
/// tile of (base-2) scores from row-major `a` and transposed `bt`, `PASS` vectors of 16 keys at
/// a time.
#[inline(always)]
unsafe fn score_tile<V: Row, const D: usize, const SR: usize, const PASS: usize>(
    a: &[f32],
    r0: usize,
    bt: &[f32],
    stride: usize,
    t: usize,
    init: [V; VECS],
) -> [[V; VECS]; SR] {
    const { assert!(VECS.is_multiple_of(PASS)) };
    let mut out = [init; SR];
    for c0 in (0..VECS).step_by(PASS) {
        let mut acc = [[init[c0]; PASS]; SR];
        for r in 0..SR {
            acc[r].copy_from_slice(&init[c0..c0 + PASS]);
        }
        for d in 0..D {
            // SAFETY: t + TILE <= stride and (r0 + SR) · D <= a.len() (padded buffers).
            unsafe {
                let mut kv = [init[0]; PASS];
                for c in 0..PASS {
                    kv[c] = V::load(bt, d * stride + t + (c0 + c) * L);
                }
                for r in 0..SR {
                    let qv = V::splat(get(a, (r0 + r) * D + d));
                    for c in 0..PASS {
                        acc[r][c] = V::fmadd(qv, kv[c], acc[r][c]);
                    }
                }
            }
        }
        for r in 0..SR {
            out[r][c0..c0 + PASS].copy_from_slice(&acc[r]);
        }
    }
    out
}

/// `acc[(c0 + c)·64 + 16(v0 + v) + l] += Σ_r w[r·64 + 16(v0 + v) + l] · x[(r0 + r)·D + c0 + c]`
/// over the `G` rows in order: a `CB` × `16·KB` block of a transposed (`[D, 64]`) dK or dV tile,
/// with the keys in the lanes.
#[inline(always)]
unsafe fn accumulate_transposed<V: Row, const D: usize, const G: usize, const CB: usize, const KB: usize>(
    acc: &mut [f32],
    w: &[f32],
    x: &[f32],
    r0: usize,
    c0: usize,
    v0: usize,
) {
    // SAFETY: c0 + CB <= D, v0 + KB <= 4, r0 + G rows of `x` and G rows of `w` (the caller's
    // padded buffers); the instruction set is the caller's.
    unsafe {
        let zero = V::splat(0.0);
        let mut a = [[zero; KB]; CB];
        for c in 0..CB {
            for v in 0..KB {
                a[c][v] = V::load(acc, (c0 + c) * TILE + (v0 + v) * L);
            }
        }
        for r in 0..G {
            let mut wv = [zero; KB];
            for v in 0..KB {
                wv[v] = V::load(w, r * TILE + (v0 + v) * L);
            }
            for c in 0..CB {
                let xv = V::splat(get(x, (r0 + r) * D + c0 + c));
                for v in 0..KB {
                    a[c][v] = V::fmadd(wv[v], xv, a[c][v]);
                }
            }
        }
        for c in 0..CB {
            for v in 0..KB {
                a[c][v].store(acc, (c0 + c) * TILE + (v0 + v) * L);
            }
        }
    }
}

#[inline(always)]
unsafe fn load_vecs<V: Row>(s: &[f32], t: usize) -> [V; VECS] {
    // SAFETY: t + TILE <= s.len() (the caller's padded buffer).
    unsafe { [V::load(s, t), V::load(s, t + L), V::load(s, t + 2 * L), V::load(s, t + 3 * L)] }
}

/// The entry of `table` for `isa` (rows: AVX-512, AVX2) and heads of `d_head` (columns: row
/// widths 16, 32, 64).
fn for_width<F: Copy>(isa: Isa, d_head: usize, table: [[F; 3]; 2]) -> F {
    let row = match isa {
        Isa::Avx512 => 0,
        Isa::Avx2 => 1,
    };
    table[row][width_index(d_head)]
}

/// The column of heads of `d_head` in a table by row width (16, 32, 64).
fn width_index(d_head: usize) -> usize {
    padded_width(d_head).trailing_zeros() as usize - 4
}

/// See [`super::forward`].
///
/// # Safety
/// The CPU must support `isa`; `1 <= s.d_head <= MAX_D`.
pub(super) unsafe fn forward(isa: Isa, x: &ForwardInputs, out: &SharedMut, stats: Option<&SharedMut>) {
    let block: BlockFn = for_width(
        isa,
        x.shape.d_head,
        [
            // Row groups: 16 value chains for one-vector rows, `Avx512::G` for wider ones.
            [forward_block_avx512::<16, 1, 16>, forward_block_avx512::<32, 2, { Avx512::G }>, forward_block_avx512::<64, 4, { Avx512::G }>],
            [forward_block_avx2::<16, 1>, forward_block_avx2::<32, 2>, forward_block_avx2::<64, 4>],
        ],
    );
    // SAFETY: the CPU supports `isa` (this function's contract).
    unsafe { forward_with(block, padded_width(x.shape.d_head), x, out, stats, false) }
}

/// [`forward`] on AVX-512 with the value products in bf16 (`vdpbf16ps`: probabilities and values
/// rounded to bf16, sums in f32); the scores and the softmax stay f32. Inference only: no
/// statistics are kept.
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512 BF16; `1 <= s.d_head <= MAX_D`.
pub(super) unsafe fn forward_bf16(x: &ForwardInputs, out: &SharedMut) {
    let table: [BlockFn; 3] = [forward_block_avx512_bf16::<16, 1>, forward_block_avx512_bf16::<32, 2>, forward_block_avx512_bf16::<64, 4>];
    // SAFETY: the CPU supports AVX-512 BF16 (this function's contract).
    unsafe { forward_with(table[width_index(x.shape.d_head)], padded_width(x.shape.d_head), x, out, None, true) }
}

/// [`forward_bf16`] with the value products on AMX tiles through `T` ([`super::amx`]): the
/// probabilities of a row group of 16 and a tile's 64 keys go to bf16 as in [`forward_bf16`], and
/// two `tdpbf16ps` a 16-channel accumulator multiply them by the keys' values.
///
/// # Safety
/// The CPU must support AVX-512F, AVX-512 BF16 and what `T` runs on; `1 <= s.d_head <= MAX_D`.
pub(super) unsafe fn forward_amx<T: Tiles>(x: &ForwardInputs, out: &SharedMut) {
    let table: [BlockFn; 3] = [forward_block_amx::<T, 16, 1>, forward_block_amx::<T, 32, 2>, forward_block_amx::<T, 64, 4>];
    // SAFETY: the CPU supports the instruction sets (this function's contract).
    unsafe { forward_with(table[width_index(x.shape.d_head)], padded_width(x.shape.d_head), x, out, None, true) }
}

/// One forward job of [`forward_amx`]: query rows `block · 64 ..` of head `h` of problem `b`, in
/// row groups of 16 (the tiles' rows), at row width `D` = `M` accumulator tiles.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn forward_block_amx<T: Tiles, const D: usize, const M: usize>(a: BlockArgs) {
    const G: usize = 16;
    const SR: usize = Avx512::SR;
    const { assert!(G.is_multiple_of(SR) && QUERY_BLOCK.is_multiple_of(G) && D == M * L && D <= MAX_D) };
    let (s, q, keys, b, h, block, scale, out, _) = a;
    let i0 = block * QUERY_BLOCK;
    let rows = QUERY_BLOCK.min(s.n_query - i0);
    let qs = scaled_queries::<D>(s, q, b, h, i0, rows, scale);
    // Output rows (D wide, the accumulator tiles' home between key chunks), the per-lane
    // running sums and maxima of the block.
    let mut o = [0.0f32; QUERY_BLOCK * MAX_D];
    let mut l = [0.0f32; QUERY_BLOCK * L];
    let mut m = [f32::NEG_INFINITY; QUERY_BLOCK];
    // A group's probabilities as bf16 pairs of consecutive keys: 16 rows of 32 pairs.
    let mut pb = [0.0f32; G * TILE / 2];
    let (row_bytes, pair_bytes) = (D * 4, TILE / 2 * 4);
    // SAFETY (whole body): every index is inside the padded buffers (group rows < QUERY_BLOCK,
    // t + TILE <= n_pad); the instruction sets are the caller's.
    unsafe {
        let mut tiles = T::begin();
        let zero = Avx512::splat(0.0);
        for c0 in (0..keys.n_pad).step_by(KEY_CHUNK) {
            let c1 = (c0 + KEY_CHUNK).min(keys.n_pad);
            for r0 in (0..rows).step_by(G) {
                for v in 0..M {
                    tiles.load_acc(v, o.as_ptr().add(r0 * D + v * L), row_bytes);
                }
                let mut lv = [zero; G];
                let mut mr = [0.0f32; G];
                for r in 0..G {
                    (lv[r], mr[r]) = (Avx512::load(&l, (r0 + r) * L), m[r0 + r]);
                }
                for t in (c0..c1).step_by(TILE) {
                    // The exact running maximum (as in the bf16 path: a row's largest probability
                    // is exactly 1); rows whose maximum moved rescale their sums once per tile.
                    let mut alpha = [1.0f32; G];
                    let mut grew_any = false;
                    for sb in (0..G).step_by(SR) {
                        let acc =
                            score_tile::<Avx512, D, SR, { Avx512::PASS }>(&qs, r0 + sb, &keys.kt, keys.stride, t, load_vecs(&keys.bias, t));
                        if let Some(factors) = raised_maxima::<Avx512, SR>(&acc, &mut mr[sb..sb + SR], 0.0) {
                            for r in 0..SR {
                                lv[sb + r] = lv[sb + r].mul(Avx512::splat(factors[r]));
                                alpha[sb + r] = factors[r];
                            }
                            grew_any = true;
                        }
                        for r in 0..SR {
                            tile_probabilities::<Avx512, true>(&acc[r], mr[sb + r], &mut lv[sb + r], &mut [], &mut pb, sb + r);
                        }
                    }
                    if grew_any {
                        // The accumulators through `o`, their rows rescaled.
                        for v in 0..M {
                            tiles.store_acc(v, o.as_mut_ptr().add(r0 * D + v * L), row_bytes);
                        }
                        for r in 0..G {
                            let f = Avx512::splat(alpha[r]);
                            for v in 0..M {
                                Avx512::load(&o, (r0 + r) * D + v * L).mul(f).store(&mut o, (r0 + r) * D + v * L);
                            }
                        }
                        for v in 0..M {
                            tiles.load_acc(v, o.as_ptr().add(r0 * D + v * L), row_bytes);
                        }
                    }
                    // 32 keys a product: the A tile holds their probabilities, B their values.
                    for half in 0..2 {
                        tiles.load_a(pb.as_ptr().add(half * L), pair_bytes);
                        for v in 0..M {
                            tiles.dot(v, keys.pairs.as_ptr().add((t / 2 + half * L) * D + v * L), row_bytes);
                        }
                    }
                }
                for v in 0..M {
                    tiles.store_acc(v, o.as_mut_ptr().add(r0 * D + v * L), row_bytes);
                }
                for r in 0..G {
                    lv[r].store(&mut l, (r0 + r) * L);
                    m[r0 + r] = mr[r];
                }
            }
        }
        drop(tiles);
        finish_rows::<Avx512, D, M>(s, &o, &l, &m, (b, h, i0, rows), out, None);
    }
}

/// One forward job of an instruction set, row width and blocking.
type BlockFn = unsafe fn(BlockArgs);

/// [`forward`] with the jobs of `block`, whose row width is `d`.
///
/// # Safety
/// The CPU must support `block`'s instruction set.
unsafe fn forward_with(block: BlockFn, d: usize, x: &ForwardInputs, out: &SharedMut, stats: Option<&SharedMut>, pairs: bool) {
    let ForwardInputs { shape: s, q, k, v, log_areas, scale } = *x;
    let packed: Vec<PackedKeys> = (0..s.batch * s.heads)
        .into_par_iter()
        .map(|bh| PackedKeys::with_pairs(&s, d, k, v, log_areas, bh / s.heads, bh % s.heads, false, pairs))
        .collect();
    let blocks = s.n_query.div_ceil(QUERY_BLOCK);
    (0..s.batch * s.heads * blocks).into_par_iter().for_each(|job| {
        let (bh, block_index) = (job / blocks, job % blocks);
        let args = (&s, q, &packed[bh], bh / s.heads, bh % s.heads, block_index, scale, out, stats);
        // SAFETY: the CPU supports the instruction set (this function's contract); each job
        // writes only its own query rows of head `h` and their stats.
        unsafe { block(args) }
    });
}

type BlockArgs<'a> = (&'a AttentionShape, &'a [f32], &'a PackedKeys, usize, usize, usize, f32, &'a SharedMut, Option<&'a SharedMut>);

/// Online softmax with a lazy maximum: where a score of the block's rows (`acc`, `SR` × 64)
/// passes its row's running maximum (`mr`, `SR`) by more than `slack` (so every probability stays
/// below `2^slack` before the division), every row of the block takes its maximum so far, and the
/// factors its sums are rescaled by come back (lane `r` for row `r`: `exp2(old - new)`); `None`
/// when no score passed. The exponentials wait on this one compare, not on the tile's maximum.
///
/// # Safety
/// The CPU must support `V`'s instruction set.
#[inline(always)]
unsafe fn raised_maxima<V: Row, const SR: usize>(acc: &[[V; VECS]; SR], mr: &mut [f32], slack: f32) -> Option<[f32; L]> {
    // SAFETY: the instruction set is the caller's.
    unsafe {
        let mut top = [V::splat(0.0); SR];
        let mut grew = false;
        for r in 0..SR {
            top[r] = acc[r][0].max(acc[r][1]).max(acc[r][2].max(acc[r][3]));
            grew |= top[r].any_gt(V::splat(mr[r] + slack));
        }
        if !grew {
            return None;
        }
        let mut shift = [0.0f32; L];
        for r in 0..SR {
            let new_max = mr[r].max(top[r].reduce_max());
            shift[r] = mr[r] - new_max;
            mr[r] = new_max;
        }
        let mut alpha = [0.0f32; L];
        V::load(&shift, 0).exp2().store(&mut alpha, 0);
        Some(alpha)
    }
}

/// Row `r` of a score tile (`acc`: 64 base-2 scores) as probabilities `exp2(acc − m)`, added
/// to the row's lane sums `lv` in key order and kept for the value products: in row `r` of `p`
/// (64 f32), or with `BF` in row `r` of `pb` as 32 bf16 pairs of consecutive keys.
///
/// # Safety
/// The CPU must support `V`'s instruction set (and AVX-512 BF16 with `BF`); row `r` must lie in
/// `p` (`pb` with `BF`).
#[inline(always)]
unsafe fn tile_probabilities<V: Row, const BF: bool>(acc: &[V; VECS], m: f32, lv: &mut V, p: &mut [f32], pb: &mut [f32], r: usize) {
    // SAFETY: the instruction set and the rows are the caller's.
    unsafe {
        let mv = V::splat(m);
        let pvs = V::exp2_each(core::array::from_fn::<V, VECS, _>(|cc| acc[cc].sub(mv)));
        for cc in 0..VECS {
            *lv = lv.add(pvs[cc]);
            if !BF {
                pvs[cc].store(p, r * TILE + cc * L);
            }
        }
        if BF {
            for half in 0..VECS / 2 {
                // Keys 32·half .. + 32 as bf16 pairs of consecutive keys.
                V::bf16_pairs(pvs[2 * half], pvs[2 * half + 1]).store(pb, r * TILE / 2 + half * L);
            }
        }
    }
}

/// A forward job on AVX-512 with row groups of `G`.
#[target_feature(enable = "avx512f")]
unsafe fn forward_block_avx512<const D: usize, const M: usize, const G: usize>(a: BlockArgs) {
    // SAFETY: AVX-512F is enabled here.
    unsafe { forward_block::<Avx512, D, M, { Avx512::SR }, { Avx512::PASS }, G, false>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8) }
}

#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn forward_block_avx512_bf16<const D: usize, const M: usize>(a: BlockArgs) {
    // SAFETY: AVX-512F and AVX-512 BF16 are enabled here.
    unsafe {
        forward_block::<Avx512, D, M, { Avx512::SR }, { Avx512::PASS }, { Avx512::G }, true>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8)
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn forward_block_avx2<const D: usize, const M: usize>(a: BlockArgs) {
    // SAFETY: AVX2 and FMA are enabled here.
    unsafe { forward_block::<Avx2, D, M, { Avx2::SR }, { Avx2::PASS }, { Avx2::G }, false>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8) }
}

/// One forward job: query rows `block · 64 ..` of head `h` of problem `b` against all keys, at
/// row width `D` = `M` vectors; the value products in bf16 when `BF`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn forward_block<V: Row, const D: usize, const M: usize, const SR: usize, const PASS: usize, const G: usize, const BF: bool>(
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
    const { assert!(G.is_multiple_of(SR) && G <= MAX_G && QUERY_BLOCK.is_multiple_of(G) && D == M * L && D <= MAX_D) };
    let i0 = block * QUERY_BLOCK;
    let rows = QUERY_BLOCK.min(s.n_query - i0);
    let groups = rows.div_ceil(G);
    let qs = scaled_queries::<D>(s, q, b, h, i0, rows, scale);
    // Output rows (D wide) and the per-lane running sums (16 wide) of the block.
    let mut o = [0.0f32; QUERY_BLOCK * MAX_D];
    let mut l = [0.0f32; QUERY_BLOCK * L];
    let mut m = [f32::NEG_INFINITY; QUERY_BLOCK];
    let mut p = [0.0f32; MAX_G * TILE];
    // The probabilities as bf16 pairs of consecutive keys (BF only).
    let mut pb = [0.0f32; MAX_G * TILE / 2];
    let n_pad = keys.n_pad;
    // How far a score may pass its row's running maximum before the maximum moves. The bf16
    // products keep the exact maximum: a row's largest probability is then exactly 1, which bf16
    // holds without rounding.
    let slack = if BF { 0.0 } else { MAX_SLACK };
    // SAFETY (whole body): every index is inside the padded buffers: group rows < QUERY_BLOCK,
    // t + TILE <= n_pad; the instruction set is the caller's.
    unsafe {
        let zero = V::splat(0.0);
        for c0 in (0..n_pad).step_by(KEY_CHUNK) {
            let c1 = (c0 + KEY_CHUNK).min(n_pad);
            for g in 0..groups {
                let r0 = g * G;
                let mut ov = [[zero; M]; G];
                let mut lv = [zero; G];
                let mut mr = [0.0f32; G];
                for r in 0..G {
                    for v in 0..M {
                        ov[r][v] = V::load(&o, (r0 + r) * D + v * L);
                    }
                    (lv[r], mr[r]) = (V::load(&l, (r0 + r) * L), m[r0 + r]);
                }
                for t in (c0..c1).step_by(TILE) {
                    for sb in (0..G).step_by(SR) {
                        let acc = score_tile::<V, D, SR, PASS>(&qs, r0 + sb, &keys.kt, keys.stride, t, load_vecs(&keys.bias, t));
                        // Online softmax with a lazy maximum (`MAX_SLACK`): often on the first
                        // tiles, rarely later, the block's rows take their maxima so far and
                        // their sums are rescaled (by 0 on the first tile, exactly 1 for a row
                        // whose maximum did not move).
                        if let Some(alpha) = raised_maxima::<V, SR>(&acc, &mut mr[sb..sb + SR], slack) {
                            for r in 0..SR {
                                for v in 0..M {
                                    ov[sb + r][v] = ov[sb + r][v].mul(V::splat(alpha[r]));
                                }
                                lv[sb + r] = lv[sb + r].mul(V::splat(alpha[r]));
                            }
                        }
                        for r in 0..SR {
                            tile_probabilities::<V, BF>(&acc[r], mr[sb + r], &mut lv[sb + r], &mut p, &mut pb, sb + r);
                        }
                    }
                    if BF {
                        // Two keys a lane: half the products, on bf16 probabilities and values.
                        for v in 0..M {
                            for jp in 0..TILE / 2 {
                                let v0 = V::load(&keys.pairs, (t / 2 + jp) * D + v * L);
                                for r in 0..G {
                                    ov[r][v] = ov[r][v].dot_bf16(v0, V::splat(get(&pb, r * TILE / 2 + jp)));
                                }
                            }
                        }
                    } else {
                        // One vector of the rows at a time: G chains.
                        for v in 0..M {
                            for j in 0..TILE {
                                let v0 = V::load(&keys.rows, (t + j) * D + v * L);
                                for r in 0..G {
                                    ov[r][v] = V::fmadd(V::splat(get(&p, r * TILE + j)), v0, ov[r][v]);
                                }
                            }
                        }
                    }
                }
                for r in 0..G {
                    for v in 0..M {
                        ov[r][v].store(&mut o, (r0 + r) * D + v * L);
                    }
                    lv[r].store(&mut l, (r0 + r) * L);
                    m[r0 + r] = mr[r];
                }
            }
        }
        finish_rows::<V, D, M>(s, &o, &l, &m, (b, h, i0, rows), out, stats);
    }
}

/// Query rows `i0 .. i0 + rows` of head `h` of problem `b`, `D` wide (zero-padded), times
/// `scale · log2 e`: the base-2 score units.
#[inline(always)]
fn scaled_queries<const D: usize>(
    s: &AttentionShape,
    q: &[f32],
    b: usize,
    h: usize,
    i0: usize,
    rows: usize,
    scale: f32,
) -> [f32; QUERY_BLOCK * MAX_D] {
    let (dh, c) = (s.d_head, scale * LOG2E);
    let mut qs = [0.0f32; QUERY_BLOCK * MAX_D];
    for r in 0..rows {
        let src = &q[s.row(s.n_query, b, i0 + r, h)..][..dh];
        qs[r * D..r * D + dh].iter_mut().zip(src).for_each(|(d, &x)| *d = x * c);
    }
    qs
}

/// A forward job's last step: each of its `rows` output rows (`o`, `D` wide) divided by its sum
/// (the lanes of `l`) into `out`, and with `stats` its base-2 maximum (`m`) and 1 / sum, from
/// which the backward pass recomputes exactly these probabilities.
///
/// # Safety
/// The CPU must support `V`'s instruction set; rows `i0 .. i0 + rows` of head `h` of problem `b`
/// belong to the calling job alone.
#[inline(always)]
unsafe fn finish_rows<V: Row, const D: usize, const M: usize>(
    s: &AttentionShape,
    o: &[f32],
    l: &[f32],
    m: &[f32],
    (b, h, i0, rows): (usize, usize, usize, usize),
    out: &SharedMut,
    stats: Option<&SharedMut>,
) {
    // SAFETY: the instruction set and the rows' ownership are the caller's.
    unsafe {
        for r in 0..rows {
            let total = V::load(l, r * L).reduce_add();
            let mut row = [0.0f32; D];
            let inv = V::splat(1.0 / total);
            for v in 0..M {
                V::load(o, r * D + v * L).mul(inv).store(&mut row, v * L);
            }
            out.write(s.row(s.n_query, b, i0 + r, h), &row[..s.d_head]);
            if let Some(stats) = stats {
                stats.write(STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i0 + r), &[m[r], 1.0 / total]);
            }
        }
    }
}

/// See [`super::backward`].
///
/// # Safety
/// The CPU must support `isa`; `1 <= x.fwd.shape.d_head <= MAX_D`.
pub(super) unsafe fn backward(isa: Isa, x: &BackwardInputs, dq: &SharedMut, dk: &SharedMut, dv: &SharedMut) {
    let head: HeadFn = for_width(
        isa,
        x.fwd.shape.d_head,
        [
            [backward_head_avx512::<16, 1>, backward_head_avx512::<32, 2>, backward_head_avx512::<64, 4>],
            [backward_head_avx2::<16, 1>, backward_head_avx2::<32, 2>, backward_head_avx2::<64, 4>],
        ],
    );
    // SAFETY: the CPU supports `isa`; each job owns head h's columns of problem b.
    for_each_head(x.fwd.shape, |b, h| unsafe { head(x, b, h, dq, dk, dv) });
}

/// The backward pass of one head, of an instruction set, row width and blocking.
type HeadFn = unsafe fn(&BackwardInputs, usize, usize, &SharedMut, &SharedMut, &SharedMut);

#[target_feature(enable = "avx512f")]
unsafe fn backward_head_avx512<const D: usize, const M: usize>(
    x: &BackwardInputs,
    b: usize,
    h: usize,
    dq: &SharedMut,
    dk: &SharedMut,
    dv: &SharedMut,
) {
    // SAFETY: AVX-512F is enabled here.
    unsafe {
        backward_head::<Avx512, D, M, { Avx512::BSR }, { Avx512::BPASS }, { Avx512::BG }, { Avx512::QB }, { Avx512::CB }, { Avx512::KB }>(
            x, b, h, dq, dk, dv,
        )
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn backward_head_avx2<const D: usize, const M: usize>(
    x: &BackwardInputs,
    b: usize,
    h: usize,
    dq: &SharedMut,
    dk: &SharedMut,
    dv: &SharedMut,
) {
    // SAFETY: AVX2 and FMA are enabled here.
    unsafe {
        backward_head::<Avx2, D, M, { Avx2::BSR }, { Avx2::BPASS }, { Avx2::BG }, { Avx2::QB }, { Avx2::CB }, { Avx2::KB }>(
            x, b, h, dq, dk, dv,
        )
    }
}

/// The backward pass of one head at row width `D` = `M` vectors: for each key tile, every query
/// row group recomputes its probabilities, then accumulates dQ (in memory), and dK, dV for the
/// tile (in L1, transposed).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn backward_head<
    V: Row,
    const D: usize,
    const M: usize,
    const SR: usize,
    const PASS: usize,
    const G: usize,
    const QB: usize,
    const CB: usize,
    const KB: usize,
>(
    x: &BackwardInputs,
    b: usize,
    h: usize,
    dq_out: &SharedMut,
    dk_out: &SharedMut,
    dv_out: &SharedMut,
) {
    const {
        assert!(
            G.is_multiple_of(SR)
                && G.is_multiple_of(QB)
                && G <= MAX_G
                && D.is_multiple_of(CB)
                && VECS.is_multiple_of(KB)
                && D == M * L
                && D <= MAX_D
        )
    };
    let s = x.fwd.shape;
    let dh = s.d_head;
    let keys = PackedKeys::new(&s, D, x.fwd.k, x.fwd.v, x.fwd.log_areas, b, h, true);
    let n_pad = keys.n_pad;
    let nq_pad = s.n_query.next_multiple_of(G);
    let c = x.fwd.scale * LOG2E;
    let mut qs = vec![0.0f32; nq_pad * D];
    let mut dout = vec![0.0f32; nq_pad * D];
    // Row max (base 2) and 1 / sum; padding rows get probabilities exactly 0.
    let mut row_max = vec![f32::INFINITY; nq_pad];
    let mut row_inv = vec![0.0f32; nq_pad];
    let mut delta = vec![0.0f32; nq_pad];
    for i in 0..s.n_query {
        let r = s.row(s.n_query, b, i, h);
        qs[i * D..i * D + dh].iter_mut().zip(&x.fwd.q[r..r + dh]).for_each(|(d, &v)| *d = v * c);
        dout[i * D..i * D + dh].copy_from_slice(&x.d_out[r..r + dh]);
        delta[i] = x.d_out[r..r + dh].iter().zip(&x.out[r..r + dh]).map(|(a, b)| a * b).sum();
        let st = STATS_PER_ROW * ((b * s.heads + h) * s.n_query + i);
        (row_max[i], row_inv[i]) = (x.stats[st], x.stats[st + 1]);
    }
    let mut dq = vec![0.0f32; nq_pad * D];
    // The tile's dK and dV, transposed: component c of key t + j at c · 64 + j.
    let mut dk_t = [0.0f32; MAX_D * TILE];
    let mut dv_t = [0.0f32; MAX_D * TILE];
    let mut pbuf = [0.0f32; MAX_G * TILE];
    let mut dsbuf = [0.0f32; MAX_G * TILE];
    // SAFETY (whole body): r0 + G <= nq_pad and t + TILE <= n_pad: every index is inside the
    // padded buffers; the instruction set is the caller's.
    unsafe {
        let zero = V::splat(0.0);
        for t in (0..n_pad).step_by(TILE) {
            dk_t[..D * TILE].fill(0.0);
            dv_t[..D * TILE].fill(0.0);
            for r0 in (0..nq_pad).step_by(G) {
                for sb in (0..G).step_by(SR) {
                    let rs = r0 + sb;
                    let acc = score_tile::<V, D, SR, PASS>(&qs, rs, &keys.kt, keys.stride, t, load_vecs(&keys.bias, t));
                    for r in 0..SR {
                        let (mv, iv) = (V::splat(row_max[rs + r]), V::splat(row_inv[rs + r]));
                        for cc in 0..VECS {
                            acc[r][cc].sub(mv).exp2().mul(iv).store(&mut pbuf, (sb + r) * TILE + cc * L);
                        }
                    }
                    let dp = score_tile::<V, D, SR, PASS>(&dout, rs, &keys.vt, keys.stride, t, [zero; VECS]);
                    for r in 0..SR {
                        let dl = V::splat(delta[rs + r]);
                        for cc in 0..VECS {
                            let i = (sb + r) * TILE + cc * L;
                            V::load(&pbuf, i).mul(dp[r][cc].sub(dl)).store(&mut dsbuf, i);
                        }
                    }
                }
                // dQ: even and odd keys in two chains per row, summed per tile; rows in
                // sub-blocks of QB, one vector of the rows at a time.
                for q0 in (0..G).step_by(QB) {
                    for v in 0..M {
                        let mut dqv = [zero; QB];
                        let mut odd = [zero; QB];
                        for r in 0..QB {
                            dqv[r] = V::load(&dq, (r0 + q0 + r) * D + v * L);
                        }
                        for j in (0..TILE).step_by(2) {
                            let (k0, k1) = (V::load(&keys.rows, (t + j) * D + v * L), V::load(&keys.rows, (t + j + 1) * D + v * L));
                            for r in 0..QB {
                                dqv[r] = V::fmadd(V::splat(get(&dsbuf, (q0 + r) * TILE + j)), k0, dqv[r]);
                                odd[r] = V::fmadd(V::splat(get(&dsbuf, (q0 + r) * TILE + j + 1)), k1, odd[r]);
                            }
                        }
                        for r in 0..QB {
                            dqv[r].add(odd[r]).store(&mut dq, (r0 + q0 + r) * D + v * L);
                        }
                    }
                }
                // dV, dK of the tile, transposed (keys in the lanes): each key's sums run over
                // the query rows in order.
                for c0 in (0..D).step_by(CB) {
                    for v0 in (0..VECS).step_by(KB) {
                        accumulate_transposed::<V, D, G, CB, KB>(&mut dv_t, &pbuf, &dout, r0, c0, v0);
                        accumulate_transposed::<V, D, G, CB, KB>(&mut dk_t, &dsbuf, &qs, r0, c0, v0);
                    }
                }
            }
            for j in 0..TILE.min(s.n_key.saturating_sub(t)) {
                let (mut gk, mut gv) = ([0.0f32; D], [0.0f32; D]);
                for c in 0..dh {
                    (gk[c], gv[c]) = (dk_t[c * TILE + j] * LN2, dv_t[c * TILE + j]);
                }
                // SAFETY: key row t + j of head h belongs to this job alone.
                dk_out.write(s.row(s.n_key, b, t + j, h), &gk[..dh]);
                dv_out.write(s.row(s.n_key, b, t + j, h), &gv[..dh]);
            }
        }
    }
    for i in 0..s.n_query {
        let mut row = [0.0f32; D];
        row.iter_mut().zip(&dq[i * D..i * D + dh]).for_each(|(d, &g)| *d = g * x.fwd.scale);
        // SAFETY: query row i of head h belongs to this job alone.
        unsafe { dq_out.write(s.row(s.n_query, b, i, h), &row[..dh]) };
    }
}

/// Independent 16-lane FMA chains per thread in [`fma_chains`]: enough to hide the FMA latency
/// on two ports, few enough to stay in registers (12 of 32 zmm; 6 rows = 12 of 16 ymm).
const fn chains(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => 12,
        Isa::Avx2 => 6,
    }
}

/// `iters` rounds of `C` independent 16-lane FMAs: `iters · C · 32` FLOP.
#[inline(always)]
unsafe fn fma_chains<V: Row, const C: usize>(iters: usize) -> f32 {
    // SAFETY: the caller's instruction set.
    unsafe {
        // Opaque inputs: with constants the optimiser folds the chains to their fixed point.
        let (a, b) = (V::splat(std::hint::black_box(0.999_9)), V::splat(std::hint::black_box(1e-4)));
        let mut acc = [a; C];
        for (k, x) in acc.iter_mut().enumerate() {
            *x = V::splat(std::hint::black_box(k as f32));
        }
        for _ in 0..iters {
            for x in acc.iter_mut() {
                *x = V::fmadd(*x, a, b);
            }
        }
        acc.iter().map(|&x| x.reduce_add()).sum()
    }
}

/// [`fma_chains`] on `isa`.
///
/// # Safety
/// The CPU must support `isa`.
pub(super) unsafe fn fma_chains_on(isa: Isa, iters: usize) -> f32 {
    #[target_feature(enable = "avx512f")]
    unsafe fn on_avx512(iters: usize) -> f32 {
        // SAFETY: AVX-512F is enabled here.
        unsafe { fma_chains::<Avx512, { chains(Isa::Avx512) }>(iters) }
    }
    #[target_feature(enable = "avx2,fma")]
    unsafe fn on_avx2(iters: usize) -> f32 {
        // SAFETY: AVX2 and FMA are enabled here.
        unsafe { fma_chains::<Avx2, { chains(Isa::Avx2) }>(iters) }
    }
    // SAFETY: the caller's contract.
    unsafe {
        match isa {
            Isa::Avx512 => on_avx512(iters),
            Isa::Avx2 => on_avx2(iters),
        }
    }
}

/// FLOP per round of [`fma_chains_on`] `isa`.
pub(super) const fn fma_round_flop(isa: Isa) -> usize {
    chains(isa) * L * 2
}

#[cfg(test)]
mod tests {
    use super::super::{AttentionShape, BackwardInputs, ForwardInputs, SharedMut, STATS_PER_ROW};
    use super::*;

    /// AVX2 rows with AVX-512's blocking (spilling, but the same arithmetic).
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_block_avx2_wide<const D: usize, const M: usize>(a: BlockArgs) {
        // SAFETY: AVX2 and FMA are enabled here.
        unsafe {
            forward_block::<Avx2, D, M, { Avx512::SR }, { Avx512::PASS }, { Avx512::G }, false>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8)
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn backward_head_avx2_wide<const D: usize, const M: usize>(
        x: &BackwardInputs,
        b: usize,
        h: usize,
        dq: &SharedMut,
        dk: &SharedMut,
        dv: &SharedMut,
    ) {
        // SAFETY: AVX2 and FMA are enabled here.
        unsafe {
            backward_head::<Avx2, D, M, { Avx512::BSR }, { Avx512::BPASS }, { Avx512::BG }, { Avx512::QB }, { Avx512::CB }, { Avx512::KB }>(
                x, b, h, dq, dk, dv,
            )
        }
    }

    /// Output, stats and the three gradients with the given jobs.
    fn run(block: BlockFn, head: HeadFn, d: usize, s: AttentionShape, seed: usize) -> [Vec<f32>; 5] {
        let w = s.width();
        let val =
            |n: usize, m: usize, c: f32| -> Vec<f32> { (0..n).map(|i| ((i * m + seed) % 997) as f32 / c - 997.0 / (2.0 * c)).collect() };
        let (q, k, v, d_out) = (
            val(s.batch * s.n_query * w, 7919, 150.0),
            val(s.batch * s.n_key * w, 104_729, 150.0),
            val(s.batch * s.n_key * w, 31, 500.0),
            val(s.batch * s.n_query * w, 17, 500.0),
        );
        let la: Vec<f32> = (0..s.batch * s.n_key).map(|i| -7.0 + ((i + seed) % 13) as f32 / 5.0).collect();
        let mut out = vec![0.0; q.len()];
        let mut stats = vec![0.0; STATS_PER_ROW * s.batch * s.heads * s.n_query];
        // SAFETY: the caller checked AVX2 and FMA.
        let fwd = ForwardInputs { shape: s, q: &q, k: &k, v: &v, log_areas: Some(&la), scale: 0.25 };
        unsafe { forward_with(block, d, &fwd, &SharedMut::new(&mut out), Some(&SharedMut::new(&mut stats)), false) };
        let (mut gq, mut gk, mut gv) = (vec![0.0; q.len()], vec![0.0; k.len()], vec![0.0; v.len()]);
        let x = BackwardInputs { fwd, out: &out, stats: &stats, d_out: &d_out };
        let (dq, dk, dv) = (SharedMut::new(&mut gq), SharedMut::new(&mut gk), SharedMut::new(&mut gv));
        // SAFETY: as above; each job owns one head's columns.
        for_each_head(s, |b, h| unsafe { head(&x, b, h, &dq, &dk, &dv) });
        [out, stats, gq, gk, gv]
    }

    #[test]
    fn the_rows_of_a_score_tile_fall_into_distinct_l1_sets() {
        // A 32 KB, 8-way L1 has 64 sets of 64-byte lines, repeating every 4 KB: the 16 transposed
        // rows a score tile reads must not share a set, whatever the key count (at 1 000 keys,
        // padded to 1 024, rows of exactly `n_pad` floats would all share one).
        for n in [1, 63, 512, 1000, 1024, 2000, 3000, 4096, 6890, 12_272] {
            let s = AttentionShape { batch: 1, heads: 1, n_query: 1, n_key: n, d_head: 16 };
            let k = vec![0.5f32; n * 16];
            let keys = PackedKeys::new(&s, 16, &k, &k, None, 0, 0, true);
            assert_eq!((keys.kt.len(), keys.vt.len()), (16 * keys.stride, 16 * keys.stride));
            let mut sets: Vec<usize> = (0..16).map(|d| (d * keys.stride * 4) % 4096 / 64).collect();
            sets.sort_unstable();
            sets.dedup();
            assert_eq!(sets.len(), 16, "{n} keys: the rows share L1 sets");
            // The padding past the keys stays out of every product.
            assert!((0..16).all(|c| keys.kt[c * keys.stride..][..n].iter().all(|&x| x == 0.5)));
        }
    }

    #[test]
    fn every_blocking_gives_the_same_bits() {
        // AVX-512's blocking checked on the AVX2 rows (this test runs wherever AVX2 does): the
        // sums of every blocking run in one order, so both blockings must agree bit for bit.
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("no AVX2 + FMA here: nothing to run");
            return;
        }
        type Jobs = (BlockFn, HeadFn, BlockFn, HeadFn);
        let widths: [(usize, Jobs); 3] = [
            (
                16,
                (
                    forward_block_avx2::<16, 1>,
                    backward_head_avx2::<16, 1>,
                    forward_block_avx2_wide::<16, 1>,
                    backward_head_avx2_wide::<16, 1>,
                ),
            ),
            (
                32,
                (
                    forward_block_avx2::<32, 2>,
                    backward_head_avx2::<32, 2>,
                    forward_block_avx2_wide::<32, 2>,
                    backward_head_avx2_wide::<32, 2>,
                ),
            ),
            (
                64,
                (
                    forward_block_avx2::<64, 4>,
                    backward_head_avx2::<64, 4>,
                    forward_block_avx2_wide::<64, 4>,
                    backward_head_avx2_wide::<64, 4>,
                ),
            ),
        ];
        for (d, (fa, ha, fb, hb)) in widths {
            let shapes: &[(usize, usize)] =
                if d == 16 { &[(70, 131), (200, 1000), (1000, 32), (32, 32), (3, 1), (9, 200)] } else { &[(70, 131), (32, 32), (3, 1)] };
            for (i, &(n_query, n_key)) in shapes.iter().enumerate() {
                // A head narrower than its row width where there is one (zero padding).
                let d_head = if d == 16 { 16 } else { d - 5 };
                let s = AttentionShape { batch: 2, heads: 3, n_query, n_key, d_head };
                let a = run(fa, ha, d, s, i);
                let b = run(fb, hb, d, s, i);
                for (name, x, y) in ["output", "stats", "dq", "dk", "dv"].iter().zip(&a).zip(&b).map(|((n, x), y)| (n, x, y)) {
                    let differ = x.iter().zip(y).filter(|(p, q)| p.to_bits() != q.to_bits()).count();
                    assert_eq!(differ, 0, "{name} of {n_query} × {n_key}, d_head {d_head}: {differ} values differ between the blockings");
                    assert!(x.iter().all(|v| v.is_finite()), "{name}: not finite");
                }
            }
        }
    }
}
