//! The paper's surface-area estimate: each point stands for `1 / |ball(x_i, r)|` of the surface.
//!
//! `a_i = 1 / |{x ∈ X : ‖x − x_i‖₂ < r}|`, the count including `x_i` itself (docs/method.md,
//! "Surface attention"). These are relative weights: only their ratios matter. Computed with a
//! radius query on a kd-tree, `O(n log n)`, never an `n × n` matrix.
use rayon::prelude::*;

use crate::mesh::Point;
use crate::spatial::PointIndex;

/// docs/method.md, "Surface attention": neighbourhood radius of the area estimate, in model units.
pub const AREA_RADIUS: f32 = 0.05;

/// Relative surface area of each point, `[n_points]`, with neighbourhood radius `radius`.
///
/// Returns an empty vector for an empty cloud.
pub fn estimate_areas(points: &[Point], radius: f32) -> Vec<f32> {
    if points.is_empty() {
        return Vec::new();
    }
    let index = PointIndex::new(points);
    let radius_sq = radius * radius;
    points.par_iter().map(|p| 1.0 / index.count_within(p, radius_sq).max(1) as f32).collect()
}

/// Area-weighted mean `Σ a_j x_j / Σ a_j`.
pub fn weighted_centroid(points: &[Point], areas: &[f32]) -> Point {
    let mut sum = [0f64; 3];
    let mut total = 0f64;
    for (p, &a) in points.iter().zip(areas) {
        for k in 0..3 {
            sum[k] += a as f64 * p[k] as f64;
        }
        total += a as f64;
    }
    if total <= 0.0 {
        return [0.0; 3];
    }
    sum.map(|s| (s / total) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures;

    #[test]
    fn uniform_grid_interior_areas_are_equal() {
        // A 40×40 grid, spacing s = 0.011, r/s ≈ 4.55 (no lattice point near the radius): every
        // point farther than r from the border sees the same disc of lattice neighbours, so
        // interior areas are equal, and equal to 1 / #{(i, j) : i² + j² < (r/s)²}.
        let s = 0.011f32;
        let grid = fixtures::grid_plane(40, s);
        let areas = estimate_areas(&grid, AREA_RADIUS);
        let interior: Vec<f32> =
            grid.iter().zip(&areas).filter(|(p, _)| p[0] > 0.06 && p[0] < 0.37 && p[2] > 0.06 && p[2] < 0.37).map(|(_, &a)| a).collect();
        assert!(interior.len() > 300);
        assert!(interior.iter().all(|&a| a == interior[0]), "interior areas differ");
        let ratio_sq = (AREA_RADIUS as f64 / s as f64).powi(2);
        let lattice =
            (-6i32..=6).flat_map(|i| (-6i32..=6).map(move |j| (i, j))).filter(|&(i, j)| ((i * i + j * j) as f64) < ratio_sq).count();
        assert_eq!(1.0 / interior[0], lattice as f32);
        assert!(areas[0] > interior[0], "a corner stands for more area");
    }

    #[test]
    fn area_total_is_invariant_to_sampling_density() {
        // Uniform random samplings of one square: with X ~ Poisson(λ) neighbours,
        // E[1 / (1 + X)] = (1 − e^−λ) / λ, so the summed areas estimate the same total
        // (≈ A / πr²) at every density.
        let sum = |n, seed| estimate_areas(&fixtures::random_square(n, seed), AREA_RADIUS).iter().map(|&a| a as f64).sum::<f64>();
        let (a, b) = (sum(3000, 1), sum(12000, 2));
        assert!((a / b - 1.0).abs() < 0.03, "coarse {a} vs fine {b}");
    }

    #[test]
    fn areas_are_rigid_motion_invariant() {
        let cloud = fixtures::random_cube(400, 3);
        let rot = crate::rigid::rotation(crate::rigid::Axis::Y, 0.7);
        let moved: Vec<Point> = cloud.iter().map(|p| crate::rigid::apply(&rot, p)).collect();
        let a = estimate_areas(&cloud, 0.2);
        let b = estimate_areas(&moved, 0.2);
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        // Rounding can flip a neighbour that sits exactly on the radius; allow a handful.
        assert!(differ <= 4, "{differ} areas changed under rotation");
    }
}
