//! Metrics of docs/method.md's evaluation protocol, pair sets in the authors' layout with cached
//! geodesics, the classical baselines (nearest neighbour, non-rigid CPD) and the evaluation
//! of a method over a set with its report files ([`report`]).
#![warn(missing_docs)]

pub mod baselines;
pub mod cpd;
pub mod pairs;
pub mod report;

use tm_geom::geodesic::Graph;
use tm_geom::{GeomError, Mesh, Point};

/// Geodesic distances on one shape, normalised by its largest geodesic distance.
pub struct GeodesicMetric {
    /// `[n, n]` row-major, divided by the diameter.
    distances: Vec<f32>,
    n: usize,
    /// The largest finite geodesic distance before normalisation.
    pub diameter: f32,
}

impl GeodesicMetric {
    /// All-pairs Dijkstra over mesh edges weighted by edge length (the paper's protocol).
    ///
    /// # Errors
    /// A mesh without faces or with faces out of range.
    pub fn from_mesh(mesh: &Mesh) -> Result<Self, GeomError> {
        let graph = Graph::from_mesh(mesh)?;
        let n = graph.len();
        let sources: Vec<usize> = (0..n).collect();
        let mut distances = graph.distances_from(&sources);
        let diameter = distances.iter().copied().filter(|d| d.is_finite()).fold(0.0, f32::max);
        if diameter <= 0.0 {
            return Err(GeomError::Degenerate);
        }
        distances.iter_mut().for_each(|d| *d /= diameter);
        Ok(GeodesicMetric { distances, n, diameter })
    }

    /// Normalised geodesic distance between vertices `i` and `j`.
    pub fn distance(&self, i: usize, j: usize) -> f32 {
        self.distances[i * self.n + j]
    }

    /// Per-point errors `geo(pred_i, gt_i)` of a map into this shape.
    ///
    /// # Errors
    /// Maps of different lengths or with indices out of range.
    pub fn errors(&self, predicted: &[usize], ground_truth: &[usize]) -> Result<Vec<f32>, GeomError> {
        if predicted.len() != ground_truth.len() {
            return Err(GeomError::InvalidArgument(format!("map has {} rows, ground truth {}", predicted.len(), ground_truth.len())));
        }
        if let Some(&bad) = predicted.iter().chain(ground_truth).find(|&&i| i >= self.n) {
            return Err(GeomError::InvalidArgument(format!("index {bad} out of range ({} vertices)", self.n)));
        }
        Ok(predicted.iter().zip(ground_truth).map(|(&p, &g)| self.distance(p, g)).collect())
    }
}

/// Mean of per-point errors.
pub fn mean(errors: &[f32]) -> f32 {
    (errors.iter().map(|&e| e as f64).sum::<f64>() / errors.len().max(1) as f64) as f32
}

/// Max and mean Euclidean distance between registered points and their ground-truth partners.
pub fn euclidean_errors(registered: &[Point], target: &[Point], ground_truth: &[usize]) -> (f32, f32) {
    let d: Vec<f32> = registered.iter().zip(ground_truth).map(|(r, &g)| tm_geom::mesh::dist_sq(r, &target[g]).sqrt()).collect();
    (d.iter().copied().fold(0.0, f32::max), mean(&d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodesic_error_is_zero_for_ground_truth_and_bounded_by_one() {
        let mesh = tm_geom::fixtures::icosphere(2);
        let metric = GeodesicMetric::from_mesh(&mesh).unwrap();
        let n = mesh.len();
        let gt: Vec<usize> = (0..n).collect();
        assert_eq!(mean(&metric.errors(&gt, &gt).unwrap()), 0.0);
        let rev: Vec<usize> = (0..n).rev().collect();
        let e = metric.errors(&rev, &gt).unwrap();
        assert!(e.iter().all(|&x| (0.0..=1.0).contains(&x)));
        // Diameter of the unit sphere's edge graph is a bit above π.
        assert!(metric.diameter > std::f32::consts::PI && metric.diameter < 3.6, "{}", metric.diameter);
        assert!(metric.errors(&[n], &[0]).is_err());
    }

    #[test]
    fn euclidean_errors_of_a_shift() {
        let t = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let r = vec![[0.0, 0.0, 0.1], [1.0, 0.0, 0.3]];
        let (max, mean) = euclidean_errors(&r, &t, &[0, 1]);
        assert!((max - 0.3).abs() < 1e-6 && (mean - 0.2).abs() < 1e-6);
    }
}
