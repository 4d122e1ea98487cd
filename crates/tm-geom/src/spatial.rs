//! kd-tree queries over one cloud (kiddo's immutable tree, built once per cloud).
//!
//! With `SquaredEuclidean`, radii given to and distances returned by kiddo are squared; names
//! here say so (`radius_sq`, `dist_sq`).
use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::mesh::Point;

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
        self.tree.query(query).nearest_n::<SquaredEuclidean<f32>>(k).execute().into_iter().map(|r| (r.item as usize, r.distance)).collect()
    }

    /// Number of indexed points strictly closer than `sqrt(radius_sq)`.
    pub fn count_within(&self, query: &Point, radius_sq: f32) -> usize {
        let mut n = 0;
        self.tree
            .query(query)
            .within::<SquaredEuclidean<f32>>(radius_sq)
            .unsorted()
            .exclusive_boundaries()
            .execute()
            .into_iter()
            .for_each(|_| n += 1);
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
}
