//! Subsampling: farthest point sampling and uniform random subsets.
use rand::seq::index::sample;
use rand::Rng;
use rayon::prelude::*;

use crate::mesh::Point;

/// Farthest point sampling: `k` indices, starting at `start`, each next point the one farthest
/// from those already chosen. `O(n·k)`, parallel over points for large clouds.
///
/// Returns all indices (in FPS order) when `k ≥ n`.
pub fn farthest_point_sampling(points: &[Point], k: usize, start: usize) -> Vec<usize> {
    weighted_farthest_point_sampling(points, None, k, start)
}

/// Farthest point sampling where point `i`'s distance to the chosen set counts `weights[i]`
/// times: on a surface, a region of weight `w` ends up about `w²` times as densely sampled (the
/// pool of a training set over-samples hands and feet this way). `None` is plain FPS.
///
/// # Panics
/// When `weights` is given with a length other than `points.len()`.
pub fn weighted_farthest_point_sampling(points: &[Point], weights: Option<&[f32]>, k: usize, start: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 || k == 0 {
        return Vec::new();
    }
    if let Some(w) = weights {
        assert_eq!(w.len(), n, "one weight per point");
    }
    let lanes = Lanes::new(points, weights);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return unsafe { fps_avx512(&lanes, k, start) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { fps_avx2(&lanes, k, start) };
        }
    }
    fps(&lanes, k, start)
}

/// Points per vector of the sampling loop (one AVX-512 register of `f32`, two AVX2 ones).
const FPS_LANES: usize = 16;
/// Points per parallel job when the cloud is large enough to split.
const FPS_BLOCK: usize = 1 << 14;

/// The cloud by coordinate (`[n_pad]` each, `n_pad` a multiple of [`FPS_LANES`]) and the squared
/// weights, if any (1 on the padding, whose distances start at `-inf`: it is never chosen).
struct Lanes {
    n: usize,
    xyz: [Vec<f32>; 3],
    w2: Option<Vec<f32>>,
}

impl Lanes {
    fn new(points: &[Point], weights: Option<&[f32]>) -> Lanes {
        let n = points.len();
        let n_pad = n.next_multiple_of(FPS_LANES);
        let coord = |c: usize| -> Vec<f32> { points.iter().map(|p| p[c]).chain(std::iter::repeat_n(0.0, n_pad - n)).collect() };
        let w2 = weights.map(|w| w.iter().map(|w| w * w).chain(std::iter::repeat_n(1.0, n_pad - n)).collect());
        Lanes { n, xyz: [coord(0), coord(1), coord(2)], w2 }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fps_avx512(lanes: &Lanes, k: usize, start: usize) -> Vec<usize> {
    fps_with(lanes, k, start, |near, x, y, z, w2, c, offset| {
        // SAFETY: AVX-512F is enabled here.
        unsafe { simd::update_avx512(near, x, y, z, w2, c, offset) }
    })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fps_avx2(lanes: &Lanes, k: usize, start: usize) -> Vec<usize> {
    fps_with(lanes, k, start, |near, x, y, z, w2, c, offset| {
        // SAFETY: AVX2 is enabled here.
        unsafe { simd::update_avx2(near, x, y, z, w2, c, offset) }
    })
}

/// The portable sampling loop.
fn fps(lanes: &Lanes, k: usize, start: usize) -> Vec<usize> {
    fps_with(lanes, k, start, |near, x, y, z, w2, c, offset| match w2 {
        Some(w2) => farthest_update::<true>(near, x, y, z, w2, c, offset),
        None => farthest_update::<false>(near, x, y, z, &[], c, offset),
    })
}

/// The sampling loop (`update`: one block of a step, as [`farthest_update`]): each step lowers
/// every point's distance to the chosen set by its distance to the newest point (`dist_sq`'s
/// sum, times the squared weight) and takes the last farthest point, in one pass (parallel over
/// blocks of [`FPS_BLOCK`] points for clouds of more than 20 000). The same choices as a scalar
/// loop whatever the lanes or blocks.
#[inline(always)]
fn fps_with(
    lanes: &Lanes,
    k: usize,
    start: usize,
    update: impl Fn(&mut [f32], &[f32], &[f32], &[f32], Option<&[f32]>, Point, usize) -> (f32, usize) + Sync,
) -> Vec<usize> {
    let n = lanes.n;
    let n_pad = lanes.xyz[0].len();
    let k = k.min(n);
    let mut nearest: Vec<f32> = (0..n_pad).map(|i| if i < n { f32::INFINITY } else { f32::NEG_INFINITY }).collect();
    let mut chosen = Vec::with_capacity(k);
    let mut current = start.min(n - 1);
    let [xs, ys, zs] = &lanes.xyz;
    for _ in 0..k {
        chosen.push(current);
        let c = [xs[current], ys[current], zs[current]];
        let block = |offset: usize, near: &mut [f32]| -> (f32, usize) {
            let end = offset + near.len();
            let (x, y, z) = (&xs[offset..end], &ys[offset..end], &zs[offset..end]);
            update(near, x, y, z, lanes.w2.as_ref().map(|w| &w[offset..end]), c, offset)
        };
        let (_, best) = if n > 20_000 {
            nearest
                .par_chunks_mut(FPS_BLOCK)
                .enumerate()
                .map(|(b, near)| block(b * FPS_BLOCK, near))
                .reduce(|| (f32::NEG_INFINITY, 0), later_of_farthest)
        } else {
            block(0, &mut nearest)
        };
        current = best;
    }
    chosen
}

/// The farther of two (distance, index) candidates, the later index on a tie.
#[inline(always)]
fn later_of_farthest(a: (f32, usize), b: (f32, usize)) -> (f32, usize) {
    if b.0 > a.0 || (b.0 == a.0 && b.1 > a.1) {
        b
    } else {
        a
    }
}

/// One block of a sampling step (`near` and the coordinates `[m]`, `m` a multiple of
/// [`FPS_LANES`], starting at point `offset`): the lowered distances and the farthest point of
/// the block, the last one on a tie.
#[inline(always)]
fn farthest_update<const WEIGHTED: bool>(
    near: &mut [f32],
    x: &[f32],
    y: &[f32],
    z: &[f32],
    w2: &[f32],
    c: Point,
    offset: usize,
) -> (f32, usize) {
    let mut best = [f32::NEG_INFINITY; FPS_LANES];
    let mut at = [0u32; FPS_LANES];
    for (v, near) in near.chunks_exact_mut(FPS_LANES).enumerate() {
        let i0 = v * FPS_LANES;
        for l in 0..FPS_LANES {
            let i = i0 + l;
            let d = [x[i] - c[0], y[i] - c[1], z[i] - c[2]];
            let mut nd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if WEIGHTED {
                nd *= w2[i];
            }
            let m = if nd < near[l] { nd } else { near[l] };
            near[l] = m;
            if m >= best[l] {
                best[l] = m;
                at[l] = i as u32;
            }
        }
    }
    farthest_of_lanes(&best, &at, offset)
}

/// The farthest of the lanes' farthest points (`best[l]` at index `offset + at[l]`), the later
/// index on a tie.
#[inline(always)]
fn farthest_of_lanes(best: &[f32], at: &[u32], offset: usize) -> (f32, usize) {
    best.iter().zip(at).fold((f32::NEG_INFINITY, 0), |out, (&b, &a)| later_of_farthest(out, (b, offset + a as usize)))
}

/// Coverage radius of a subset: the largest distance from any point to its nearest chosen one.
pub fn coverage_radius(points: &[Point], chosen: &[usize]) -> f32 {
    let subset: Vec<Point> = chosen.iter().map(|&i| points[i]).collect();
    let index = crate::spatial::PointIndex::new(&subset);
    index.nearest_dist_sq(points).into_iter().fold(0.0f32, f32::max).sqrt()
}

/// A per-item seed from a run seed and a counter (SplitMix64), so item `i` of a run can be
/// drawn on its own, in any order, on any thread.
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed.wrapping_add(index.wrapping_add(1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// `k` distinct indices of `0..n`, uniformly at random (all of them, shuffled, if `k ≥ n`).
pub fn random_subset(n: usize, k: usize, rng: &mut impl Rng) -> Vec<usize> {
    sample(rng, n, k.min(n)).into_vec()
}

/// The update of [`farthest_update`] in vector registers, with its bits: the same products and
/// sums per point, the lanes' farthest points merged by [`farthest_of_lanes`].
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use super::{farthest_of_lanes, Point, FPS_LANES};

    /// # Safety
    /// The CPU must have AVX-512F; the slices hold `near.len()` (a multiple of 16) values.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn update_avx512(
        near: &mut [f32],
        x: &[f32],
        y: &[f32],
        z: &[f32],
        w2: Option<&[f32]>,
        c: Point,
        offset: usize,
    ) -> (f32, usize) {
        let m = near.len();
        debug_assert!(m.is_multiple_of(FPS_LANES) && x.len() == m && y.len() == m && z.len() == m);
        // SAFETY: every load and store is of 16 values at i < m (the contract).
        unsafe {
            let (cx, cy, cz) = (_mm512_set1_ps(c[0]), _mm512_set1_ps(c[1]), _mm512_set1_ps(c[2]));
            let mut best = _mm512_set1_ps(f32::NEG_INFINITY);
            let mut at = _mm512_setzero_si512();
            let mut idx = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
            let step = _mm512_set1_epi32(16);
            for i in (0..m).step_by(16) {
                let dx = _mm512_sub_ps(_mm512_loadu_ps(x.as_ptr().add(i)), cx);
                let dy = _mm512_sub_ps(_mm512_loadu_ps(y.as_ptr().add(i)), cy);
                let dz = _mm512_sub_ps(_mm512_loadu_ps(z.as_ptr().add(i)), cz);
                let mut nd = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)), _mm512_mul_ps(dz, dz));
                if let Some(w2) = w2 {
                    nd = _mm512_mul_ps(nd, _mm512_loadu_ps(w2.as_ptr().add(i)));
                }
                let old = _mm512_loadu_ps(near.as_ptr().add(i));
                let lower = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(nd, old);
                let d = _mm512_mask_blend_ps(lower, old, nd);
                _mm512_storeu_ps(near.as_mut_ptr().add(i), d);
                let farther = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(d, best);
                best = _mm512_mask_blend_ps(farther, best, d);
                at = _mm512_mask_blend_epi32(farther, at, idx);
                idx = _mm512_add_epi32(idx, step);
            }
            let (mut b, mut a) = ([0.0f32; 16], [0u32; 16]);
            _mm512_storeu_ps(b.as_mut_ptr(), best);
            _mm512_storeu_si512(a.as_mut_ptr().cast(), at);
            farthest_of_lanes(&b, &a, offset)
        }
    }

    /// # Safety
    /// The CPU must have AVX2; the slices hold `near.len()` (a multiple of 16) values.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn update_avx2(
        near: &mut [f32],
        x: &[f32],
        y: &[f32],
        z: &[f32],
        w2: Option<&[f32]>,
        c: Point,
        offset: usize,
    ) -> (f32, usize) {
        let m = near.len();
        debug_assert!(m.is_multiple_of(FPS_LANES) && x.len() == m && y.len() == m && z.len() == m);
        // SAFETY: every load and store is of 8 values at i < m (the contract).
        unsafe {
            let (cx, cy, cz) = (_mm256_set1_ps(c[0]), _mm256_set1_ps(c[1]), _mm256_set1_ps(c[2]));
            let mut best = _mm256_set1_ps(f32::NEG_INFINITY);
            let mut at = _mm256_setzero_si256();
            let mut idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            let step = _mm256_set1_epi32(8);
            for i in (0..m).step_by(8) {
                let dx = _mm256_sub_ps(_mm256_loadu_ps(x.as_ptr().add(i)), cx);
                let dy = _mm256_sub_ps(_mm256_loadu_ps(y.as_ptr().add(i)), cy);
                let dz = _mm256_sub_ps(_mm256_loadu_ps(z.as_ptr().add(i)), cz);
                let mut nd = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz));
                if let Some(w2) = w2 {
                    nd = _mm256_mul_ps(nd, _mm256_loadu_ps(w2.as_ptr().add(i)));
                }
                let old = _mm256_loadu_ps(near.as_ptr().add(i));
                let d = _mm256_blendv_ps(old, nd, _mm256_cmp_ps::<_CMP_LT_OQ>(nd, old));
                _mm256_storeu_ps(near.as_mut_ptr().add(i), d);
                let farther = _mm256_cmp_ps::<_CMP_GE_OQ>(d, best);
                best = _mm256_blendv_ps(best, d, farther);
                at = _mm256_blendv_epi8(at, idx, _mm256_castps_si256(farther));
                idx = _mm256_add_epi32(idx, step);
            }
            let (mut b, mut a) = ([0.0f32; 8], [0u32; 8]);
            _mm256_storeu_ps(b.as_mut_ptr(), best);
            _mm256_storeu_si256(a.as_mut_ptr().cast(), at);
            farthest_of_lanes(&b, &a, offset)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::dist_sq;
    use rand::SeedableRng;

    /// The sampling as a plain scalar loop: lower every distance, then the last farthest point.
    fn scalar_fps(points: &[Point], weights: Option<&[f32]>, k: usize, start: usize) -> Vec<usize> {
        let mut nearest = vec![f32::INFINITY; points.len()];
        let (mut chosen, mut current) = (Vec::new(), start.min(points.len() - 1));
        for _ in 0..k.min(points.len()) {
            chosen.push(current);
            let c = points[current];
            for (i, (d, p)) in nearest.iter_mut().zip(points).enumerate() {
                let nd = dist_sq(p, &c) * weights.map_or(1.0, |w| w[i] * w[i]);
                if nd < *d {
                    *d = nd;
                }
            }
            current = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).unwrap();
        }
        chosen
    }

    #[test]
    fn every_sampling_path_makes_the_scalar_loops_choices() {
        // Sizes around the lanes and the parallel split; a grid has exact ties (the last wins),
        // repeated points give zero distances, NaN coordinates are never chosen.
        let mut grid: Vec<Point> = (0..40 * 30).map(|i| [(i % 40) as f32 * 0.25, (i / 40) as f32 * 0.5, 0.0]).collect();
        grid.extend_from_within(..100);
        let mut odd = crate::fixtures::random_cube(1001, 3);
        odd[17] = [f32::NAN, 0.0, 0.0];
        let clouds =
            [crate::fixtures::random_cube(1, 1), crate::fixtures::random_cube(15, 2), odd, grid, crate::fixtures::random_cube(40_003, 4)];
        for cloud in &clouds {
            let w: Vec<f32> = (0..cloud.len()).map(|i| 0.5 + (i % 7) as f32 * 0.25).collect();
            for weights in [None, Some(w.as_slice())] {
                let k = cloud.len().min(300) + 2;
                let start = cloud.len() / 3;
                let want = scalar_fps(cloud, weights, k, start);
                let lanes = Lanes::new(cloud, weights);
                assert_eq!(fps(&lanes, k, start), want, "portable, {} points", cloud.len());
                assert_eq!(weighted_farthest_point_sampling(cloud, weights, k, start), want, "{} points", cloud.len());
                #[cfg(target_arch = "x86_64")]
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2.
                    assert_eq!(unsafe { fps_avx2(&lanes, k, start) }, want, "AVX2, {} points", cloud.len());
                }
            }
        }
    }

    #[test]
    fn fps_coverage_shrinks_with_k() {
        let cloud = crate::fixtures::sphere(3000, 4);
        let radii: Vec<f32> = [10, 50, 200, 800].iter().map(|&k| coverage_radius(&cloud, &farthest_point_sampling(&cloud, k, 0))).collect();
        assert!(radii.windows(2).all(|w| w[1] < w[0]), "{radii:?}");
        // k well-spread points on the unit sphere cover it at about sqrt(4/k)·c.
        assert!(radii[3] < 0.15, "{radii:?}");
    }

    #[test]
    fn fps_indices_are_distinct_and_random_subset_too() {
        let cloud = crate::fixtures::random_cube(500, 1);
        let mut f = farthest_point_sampling(&cloud, 100, 3);
        f.sort();
        f.dedup();
        assert_eq!(f.len(), 100);
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut s = random_subset(500, 100, &mut rng);
        s.sort();
        s.dedup();
        assert_eq!(s.len(), 100);
        assert_eq!(random_subset(5, 10, &mut rng).len(), 5);
    }

    #[test]
    fn weighted_fps_samples_heavy_regions_densely() {
        // Two equal halves of a square; the right half weighs 2: on a surface that is 4× the
        // density, so about 4/5 of the points.
        let cloud = crate::fixtures::random_square(4000, 5);
        let w: Vec<f32> = cloud.iter().map(|p| if p[0] > 0.5 { 2.0 } else { 1.0 }).collect();
        let chosen = weighted_farthest_point_sampling(&cloud, Some(&w), 400, 0);
        let right = chosen.iter().filter(|&&i| cloud[i][0] > 0.5).count() as f32 / 400.0;
        assert!(right > 0.7 && right < 0.9, "right share {right}");
        let plain = farthest_point_sampling(&cloud, 400, 0);
        let right_plain = plain.iter().filter(|&&i| cloud[i][0] > 0.5).count() as f32 / 400.0;
        assert!((right_plain - 0.5).abs() < 0.1, "plain share {right_plain}");
        let unit = weighted_farthest_point_sampling(&cloud, Some(&vec![1.0; cloud.len()]), 400, 0);
        assert_eq!(unit, plain);
    }
}
