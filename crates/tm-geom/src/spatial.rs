//! kd-tree queries over one cloud (kiddo's immutable tree, built once per cloud).
//!
//! With `SquaredEuclidean`, radii given to and distances returned by kiddo are squared; names
//! here say so (`radius_sq`, `dist_sq`).
use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::mesh::Point;

/// Above this `k`, [`PointIndex::k_nearest_unsorted`] selects from a radius query.
const RADIUS_SEARCH_K: usize = 64;
/// Nearest points whose distance sets the first radius of a large-`k` query.
const PROBE_K: usize = 16;

/// kiddo's results as `(index, dist_sq)`.
fn pairs<P, I: IntoIterator<Item = kiddo::results::query_result_item::QueryResultItem<P, u32, f32>>>(results: I) -> Vec<(usize, f32)> {
    results.into_iter().map(|r| (r.item as usize, r.distance)).collect()
}

/// A kd-tree over one cloud; query results are indices into that cloud.
pub struct PointIndex {
    tree: ImmutableKdTree<f32, 3>,
    len: usize,
}

impl PointIndex {
    /// Builds the tree.
    ///
    /// # Panics
    /// If `points` is empty or has more than `u32::MAX` points (callers validate first).
    pub fn new(points: &[Point]) -> Self {
        assert!(!points.is_empty(), "PointIndex needs at least one point");
        let tree = ImmutableKdTree::new_from_slice(points).expect("kd-tree construction on finite points");
        PointIndex { tree, len: points.len() }
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: an index holds at least one point.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index of, and squared distance to, the nearest indexed point.
    pub fn nearest(&self, query: &Point) -> (usize, f32) {
        let r = self.tree.query(query).nearest_one::<SquaredEuclidean<f32>>().execute();
        (r.item as usize, r.distance)
    }

    /// The `k` nearest indexed points, closest first, as `(index, dist_sq)`.
    pub fn k_nearest(&self, query: &Point, k: usize) -> Vec<(usize, f32)> {
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else { return Vec::new() };
        pairs(self.tree.query(query).nearest_n::<SquaredEuclidean<f32>>(k).execute())
    }

    /// The `k` nearest indexed points as `(index, dist_sq)`, in no particular order (cheaper than
    /// [`PointIndex::k_nearest`] where only the set matters). For large `k` (a patch of a
    /// surface) a radius query collects the points within a radius grown from the 16 nearest,
    /// and the `k` nearest of them are selected, instead of keeping a heap of `k` per query.
    pub fn k_nearest_unsorted(&self, query: &Point, k: usize) -> Vec<(usize, f32)> {
        let k = k.min(self.len);
        let heap = |k: usize| match NonZeroUsize::new(k) {
            None => Vec::new(),
            Some(k) => pairs(self.tree.query(query).nearest_n::<SquaredEuclidean<f32>>(k).unsorted().execute()),
        };
        if k <= RADIUS_SEARCH_K {
            return heap(k);
        }
        // Points within r of a point on a surface grow as r²: the 16th nearest's distance scaled.
        let probe = PROBE_K.min(k);
        let r16 = heap(probe).iter().map(|r| r.1).fold(0.0f32, f32::max);
        let mut radius_sq = r16 * (k as f32 / probe as f32) * 1.3;
        if !(radius_sq.is_finite() && radius_sq > 0.0) {
            return heap(k);
        }
        // Each doubling ends at last with every point inside (k is at most all of them).
        loop {
            let mut found = pairs(self.tree.query(query).within::<SquaredEuclidean<f32>>(radius_sq).unsorted().execute());
            if found.len() >= k {
                found.select_nth_unstable_by(k - 1, |a, b| a.1.total_cmp(&b.1));
                found.truncate(k);
                return found;
            }
            radius_sq *= 2.0;
        }
    }

    /// Number of indexed points strictly closer than `sqrt(radius_sq)`.
    pub fn count_within(&self, query: &Point, radius_sq: f32) -> usize {
        let mut n = 0;
        self.tree.query(query).within::<SquaredEuclidean<f32>>(radius_sq).unsorted().exclusive_boundaries().visit(|_| n += 1);
        n
    }

    /// For every query point, the index of its nearest indexed point (parallel).
    pub fn nearest_map(&self, queries: &[Point]) -> Vec<usize> {
        queries.par_iter().map(|q| self.nearest(q).0).collect()
    }

    /// For every query point, the squared distance to its nearest indexed point (parallel).
    pub fn nearest_dist_sq(&self, queries: &[Point]) -> Vec<f32> {
        queries.par_iter().map(|q| self.nearest(q).1).collect()
    }
}

/// Nearest-neighbour map: for each point of `from`, the index of its nearest point in `to`.
///
/// # Panics
/// If `to` is empty.
pub fn nearest_map(from: &[Point], to: &[Point]) -> Vec<usize> {
    PointIndex::new(to).nearest_map(from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures;
    use crate::mesh::dist_sq;

    #[test]
    fn queries_equal_brute_force() {
        let cloud = fixtures::random_cube(500, 1);
        let queries = fixtures::random_cube(50, 2);
        let index = PointIndex::new(&cloud);
        for q in &queries {
            let mut brute: Vec<(usize, f32)> = cloud.iter().enumerate().map(|(i, p)| (i, dist_sq(p, q))).collect();
            brute.sort_by(|a, b| a.1.total_cmp(&b.1));
            assert_eq!(index.nearest(q).0, brute[0].0);
            let knn: Vec<usize> = index.k_nearest(q, 7).iter().map(|r| r.0).collect();
            assert_eq!(knn, brute[..7].iter().map(|r| r.0).collect::<Vec<_>>());
            let r_sq = 0.04;
            assert_eq!(index.count_within(q, r_sq), brute.iter().filter(|b| b.1 < r_sq).count());
        }
    }

    /// The unsorted k nearest, by heap (small k) and by a grown radius (large k, on a surface and
    /// in a volume, where the first radius is too small), are the sorted ones as a set.
    #[test]
    fn unsorted_nearest_are_the_nearest() {
        let sphere = fixtures::icosphere(4).points;
        let cube = fixtures::random_cube(3000, 3);
        for cloud in [&sphere, &cube] {
            let index = PointIndex::new(cloud);
            for q in fixtures::random_cube(20, 4).iter().chain(&cloud[..5]) {
                for k in [1, 8, 65, 300, 1024, cloud.len() + 5] {
                    // As distances: points tied at the k-th distance may be either.
                    let got = index.k_nearest_unsorted(q, k);
                    let mut ids: Vec<usize> = got.iter().map(|r| r.0).collect();
                    ids.sort_unstable();
                    ids.dedup();
                    assert_eq!(ids.len(), got.len(), "k {k}: repeated points");
                    let mut got: Vec<f32> = got.iter().map(|r| r.1).collect();
                    got.sort_by(f32::total_cmp);
                    let want: Vec<f32> = index.k_nearest(q, k).iter().map(|r| r.1).collect();
                    assert_eq!(got, want, "k {k}");
                }
            }
        }
    }
}
