//! Subsampling: farthest point sampling and uniform random subsets.
use rand::seq::index::sample;
use rand::Rng;
use rayon::prelude::*;

use crate::mesh::{dist_sq, Point};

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
    let k = k.min(n);
    let mut chosen = Vec::with_capacity(k);
    let mut nearest = vec![f32::INFINITY; n];
    let mut current = start.min(n - 1);
    for _ in 0..k {
        chosen.push(current);
        let c = points[current];
        let update = |(i, (d, p)): (usize, (&mut f32, &Point))| {
            let mut nd = dist_sq(p, &c);
            if let Some(w) = weights {
                nd *= w[i] * w[i];
            }
            if nd < *d {
                *d = nd;
            }
        };
        if n > 20_000 {
            nearest.par_iter_mut().zip(points.par_iter()).enumerate().for_each(update);
        } else {
            nearest.iter_mut().zip(points.iter()).enumerate().for_each(update);
        }
        current = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).expect("non-empty");
    }
    chosen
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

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
