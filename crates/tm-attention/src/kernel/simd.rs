//! One head row (16 `f32`) as a SIMD value, per instruction set: the fused kernel
//! ([`super::fused`]) is written once over [`Row`] and compiled for each.
//!
//! Every operation gives the same bits on every implementation: lane-wise IEEE arithmetic, the
//! same `exp2` polynomial and exact power-of-two scaling, and one fixed tree for the horizontal
//! sum (halves, then quarters, …), so the AVX2 path reproduces the AVX-512 one exactly.
// Lane-by-lane stages read clearest with explicit indices.
#![allow(clippy::needless_range_loop)]
use core::arch::x86_64::*;

/// Below this exponent [`Row::exp2`] returns exactly 0 (keeps subnormals out of the products).
pub(super) const EXP2_FLOOR: f32 = -126.0;

/// `2^f` on `[-0.5, 0.5]` by a degree-5 polynomial, highest degree first: the constant term
/// fixed at 1, the others fitted to the least maximum relative error (1.7e-7 after f32
/// rounding, below the degree-6 Taylor polynomial's 2.2e-7 with one multiply-add fewer).
#[allow(clippy::approx_constant)] // 0.693_147 is fitted: not ln 2 (0.693_147_2 in f32)
const EXP2_POLY: [f32; 6] = [1.326_471_5e-3, 9.671_514e-3, 5.550_734e-2, 2.402_224_2e-1, 0.693_147, 1.0];

/// 16 lanes of `f32`. Every method needs the instruction set of its implementation: call them
/// only from functions compiled with it (`#[target_feature]`), into which they inline.
pub(super) trait Row: Copy {
    /// Every lane `x`.
    unsafe fn splat(x: f32) -> Self;
    /// `s[i .. i + 16]`.
    unsafe fn load(s: &[f32], i: usize) -> Self;
    /// Writes the lanes to `s[i .. i + 16]`.
    unsafe fn store(self, s: &mut [f32], i: usize);
    /// `a · b + c`, one rounding.
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self;
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    unsafe fn max(self, b: Self) -> Self;
    /// The largest lane.
    unsafe fn reduce_max(self) -> f32;
    /// Whether some lane is greater than the same lane of `b` (false where either is NaN).
    unsafe fn any_gt(self, b: Self) -> bool;
    /// The sum of the lanes: lanes 0–7 plus 8–15, then 0–3 plus 4–7, then 0–1 plus 2–3, then 0 plus 1.
    unsafe fn reduce_add(self) -> f32;
    /// `2^x` per lane for `x <= 127`; exactly 0 below [`EXP2_FLOOR`], for `-inf` and NaN;
    /// relative error < 2e-7.
    #[inline(always)]
    unsafe fn exp2(self) -> Self {
        // SAFETY: the implementation's instruction set (this trait's contract).
        unsafe { Self::exp2_each([self])[0] }
    }
    /// [`Row::exp2`] of each of `x`, computed stage by stage across them so that their dependency
    /// chains overlap in the scheduler's window.
    unsafe fn exp2_each<const N: usize>(x: [Self; N]) -> [Self; N];
    /// 32 values (`lo` then `hi`) rounded to bf16 (to nearest, even), two to a lane: lane `i`
    /// holds values `2i` (low half) and `2i + 1`, as the bits of an `f32`. AVX-512 BF16 only.
    unsafe fn bf16_pairs(lo: Self, hi: Self) -> Self;
    /// `self + a₀ b₀ + a₁ b₁` per lane, `a`, `b` lanes of bf16 pairs ([`Row::bf16_pairs`]).
    /// AVX-512 BF16 only.
    unsafe fn dot_bf16(self, a: Self, b: Self) -> Self;
}

/// AVX-512F: one `__m512`.
#[derive(Clone, Copy)]
pub(super) struct Avx512(__m512);

/// AVX2 + FMA: lanes 0–7 and 8–15 in two `__m256`.
#[derive(Clone, Copy)]
pub(super) struct Avx2([__m256; 2]);

/// Sum of 8 lanes: 0–3 plus 4–7, then pairs, then the last two.
#[inline(always)]
unsafe fn hsum8(x: __m256) -> f32 {
    // SAFETY: AVX is implied by both callers' instruction sets.
    unsafe {
        let s = _mm_add_ps(_mm256_castps256_ps128(x), _mm256_extractf128_ps::<1>(x));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps::<1>(s, s)))
    }
}

/// Largest of 8 lanes.
#[inline(always)]
unsafe fn hmax8(x: __m256) -> f32 {
    // SAFETY: as for `hsum8`.
    unsafe {
        let s = _mm_max_ps(_mm256_castps256_ps128(x), _mm256_extractf128_ps::<1>(x));
        let s = _mm_max_ps(s, _mm_movehl_ps(s, s));
        _mm_cvtss_f32(_mm_max_ss(s, _mm_shuffle_ps::<1>(s, s)))
    }
}

impl Row for Avx512 {
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        // SAFETY: AVX-512F (this type's contract).
        unsafe { Avx512(_mm512_set1_ps(x)) }
    }
    #[inline(always)]
    unsafe fn load(s: &[f32], i: usize) -> Self {
        debug_assert!(i + 16 <= s.len());
        // SAFETY: in bounds (checked in debug builds; callers index padded buffers).
        unsafe { Avx512(_mm512_loadu_ps(s.as_ptr().add(i))) }
    }
    #[inline(always)]
    unsafe fn store(self, s: &mut [f32], i: usize) {
        debug_assert!(i + 16 <= s.len());
        // SAFETY: as for `load`.
        unsafe { _mm512_storeu_ps(s.as_mut_ptr().add(i), self.0) }
    }
    #[inline(always)]
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self {
        // SAFETY: AVX-512F.
        unsafe { Avx512(_mm512_fmadd_ps(a.0, b.0, c.0)) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        // SAFETY: AVX-512F.
        unsafe { Avx512(_mm512_add_ps(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        // SAFETY: AVX-512F.
        unsafe { Avx512(_mm512_sub_ps(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        // SAFETY: AVX-512F.
        unsafe { Avx512(_mm512_mul_ps(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        // SAFETY: AVX-512F.
        unsafe { Avx512(_mm512_max_ps(self.0, b.0)) }
    }
    #[inline(always)]
    unsafe fn reduce_max(self) -> f32 {
        // SAFETY: AVX-512F.
        unsafe { hmax8(_mm256_max_ps(self.low(), self.high())) }
    }
    #[inline(always)]
    unsafe fn any_gt(self, b: Self) -> bool {
        // SAFETY: AVX-512F.
        unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, b.0) != 0 }
    }
    #[inline(always)]
    unsafe fn reduce_add(self) -> f32 {
        // SAFETY: AVX-512F.
        unsafe { hsum8(_mm256_add_ps(self.low(), self.high())) }
    }
    #[inline(always)]
    unsafe fn exp2_each<const N: usize>(x: [Self; N]) -> [Self; N] {
        // SAFETY: AVX-512F.
        unsafe {
            let (mut n, mut f, mut p) = ([_mm512_setzero_ps(); N], [_mm512_setzero_ps(); N], [_mm512_set1_ps(EXP2_POLY[0]); N]);
            for i in 0..N {
                n[i] = _mm512_roundscale_ps::<0x08>(x[i].0); // nearest integer, no exceptions
            }
            for i in 0..N {
                f[i] = _mm512_sub_ps(x[i].0, n[i]); // [-0.5, 0.5]
            }
            for &c in &EXP2_POLY[1..] {
                for i in 0..N {
                    p[i] = _mm512_fmadd_ps(p[i], f[i], _mm512_set1_ps(c));
                }
            }
            let mut out = x;
            // Lanes below the floor (and -inf or NaN, whose polynomial is NaN) are zeroed by the mask.
            for i in 0..N {
                let live = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(x[i].0, _mm512_set1_ps(EXP2_FLOOR));
                out[i] = Avx512(_mm512_maskz_scalef_ps(live, p[i], n[i]));
            }
            out
        }
    }
    #[inline(always)]
    unsafe fn bf16_pairs(lo: Self, hi: Self) -> Self {
        // SAFETY: AVX-512 BF16 (the caller's instruction set); the casts only relabel bits.
        unsafe { Avx512(_mm512_castsi512_ps(core::mem::transmute::<__m512bh, __m512i>(_mm512_cvtne2ps_pbh(hi.0, lo.0)))) }
    }
    #[inline(always)]
    unsafe fn dot_bf16(self, a: Self, b: Self) -> Self {
        // SAFETY: AVX-512 BF16 (the caller's instruction set); the casts only relabel bits.
        unsafe {
            let (a, b) = (core::mem::transmute::<__m512, __m512bh>(a.0), core::mem::transmute::<__m512, __m512bh>(b.0));
            Avx512(_mm512_dpbf16_ps(self.0, a, b))
        }
    }
}

impl Avx512 {
    #[inline(always)]
    unsafe fn low(self) -> __m256 {
        // SAFETY: AVX-512F.
        unsafe { _mm512_castps512_ps256(self.0) }
    }
    #[inline(always)]
    unsafe fn high(self) -> __m256 {
        // SAFETY: AVX-512F (the 64-bit extract: the 32-bit one needs AVX-512DQ).
        unsafe { _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(self.0))) }
    }
}

/// Lane-wise on both halves.
macro_rules! halves {
    ($a:expr, $b:expr, $op:ident) => {
        Avx2([$op($a.0[0], $b.0[0]), $op($a.0[1], $b.0[1])])
    };
}

impl Row for Avx2 {
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        // SAFETY: AVX2 (this type's contract).
        unsafe {
            let v = _mm256_set1_ps(x);
            Avx2([v, v])
        }
    }
    #[inline(always)]
    unsafe fn load(s: &[f32], i: usize) -> Self {
        debug_assert!(i + 16 <= s.len());
        // SAFETY: in bounds (checked in debug builds; callers index padded buffers).
        unsafe { Avx2([_mm256_loadu_ps(s.as_ptr().add(i)), _mm256_loadu_ps(s.as_ptr().add(i + 8))]) }
    }
    #[inline(always)]
    unsafe fn store(self, s: &mut [f32], i: usize) {
        debug_assert!(i + 16 <= s.len());
        // SAFETY: as for `load`.
        unsafe {
            _mm256_storeu_ps(s.as_mut_ptr().add(i), self.0[0]);
            _mm256_storeu_ps(s.as_mut_ptr().add(i + 8), self.0[1]);
        }
    }
    #[inline(always)]
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self {
        // SAFETY: FMA.
        unsafe { Avx2([_mm256_fmadd_ps(a.0[0], b.0[0], c.0[0]), _mm256_fmadd_ps(a.0[1], b.0[1], c.0[1])]) }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        // SAFETY: AVX.
        unsafe { halves!(self, b, _mm256_add_ps) }
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        // SAFETY: AVX.
        unsafe { halves!(self, b, _mm256_sub_ps) }
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        // SAFETY: AVX.
        unsafe { halves!(self, b, _mm256_mul_ps) }
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        // SAFETY: AVX.
        unsafe { halves!(self, b, _mm256_max_ps) }
    }
    #[inline(always)]
    unsafe fn reduce_max(self) -> f32 {
        // SAFETY: AVX.
        unsafe { hmax8(_mm256_max_ps(self.0[0], self.0[1])) }
    }
    #[inline(always)]
    unsafe fn any_gt(self, b: Self) -> bool {
        // SAFETY: AVX.
        unsafe {
            let gt = _mm256_or_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(self.0[0], b.0[0]), _mm256_cmp_ps::<_CMP_GT_OQ>(self.0[1], b.0[1]));
            _mm256_movemask_ps(gt) != 0
        }
    }
    #[inline(always)]
    unsafe fn reduce_add(self) -> f32 {
        // SAFETY: AVX.
        unsafe { hsum8(_mm256_add_ps(self.0[0], self.0[1])) }
    }
    #[inline(always)]
    unsafe fn exp2_each<const N: usize>(x: [Self; N]) -> [Self; N] {
        // SAFETY: AVX2 + FMA.
        unsafe {
            let zero = _mm256_setzero_ps();
            let (mut n, mut f, mut p) = ([[zero; 2]; N], [[zero; 2]; N], [[_mm256_set1_ps(EXP2_POLY[0]); 2]; N]);
            for i in 0..N {
                for h in 0..2 {
                    n[i][h] = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(x[i].0[h]);
                }
            }
            for i in 0..N {
                for h in 0..2 {
                    f[i][h] = _mm256_sub_ps(x[i].0[h], n[i][h]);
                }
            }
            for &c in &EXP2_POLY[1..] {
                for i in 0..N {
                    for h in 0..2 {
                        p[i][h] = _mm256_fmadd_ps(p[i][h], f[i][h], _mm256_set1_ps(c));
                    }
                }
            }
            let mut out = x;
            for i in 0..N {
                for h in 0..2 {
                    out[i].0[h] = scale_exp2_8(x[i].0[h], p[i][h], n[i][h]);
                }
            }
            out
        }
    }
    unsafe fn bf16_pairs(_: Self, _: Self) -> Self {
        unreachable!("the bf16 value products run on AVX-512 BF16 only")
    }
    unsafe fn dot_bf16(self, _: Self, _: Self) -> Self {
        unreachable!("the bf16 value products run on AVX-512 BF16 only")
    }
}

/// The last step of the AVX2 [`Row::exp2_each`]: `p · 2^n` where `x` is live (`x >= EXP2_FLOOR`),
/// else 0, with `2^n` built in the exponent bits (`n >= -126` on live lanes, so it is a normal
/// number) instead of AVX-512's `vscalefps`.
#[inline(always)]
unsafe fn scale_exp2_8(x: __m256, p: __m256, n: __m256) -> __m256 {
    // SAFETY: AVX2 (the caller's contract).
    unsafe {
        let live = _mm256_cmp_ps::<_CMP_GE_OQ>(x, _mm256_set1_ps(EXP2_FLOOR));
        let scale = _mm256_slli_epi32::<23>(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)));
        _mm256_and_ps(live, _mm256_mul_ps(p, _mm256_castsi256_ps(scale)))
    }
}
