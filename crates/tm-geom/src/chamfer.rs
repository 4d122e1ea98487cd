//! Symmetric Chamfer distance between two clouds (Euclidean, not squared).
use crate::mesh::Point;
use crate::spatial::PointIndex;

/// The two directed terms of the Chamfer distance:
/// `(mean_{a∈A} min_{b∈B} ‖a − b‖, mean_{b∈B} min_{a∈A} ‖a − b‖)`.
///
/// # Panics
/// If either cloud is empty.
pub fn chamfer_terms(a: &[Point], b: &[Point]) -> (f32, f32) {
    let mean_dist = |from: &[Point], to: &[Point]| {
        let d = PointIndex::new(to).nearest_dist_sq(from);
        (d.iter().map(|&x| (x as f64).sqrt()).sum::<f64>() / from.len() as f64) as f32
    };
    (mean_dist(a, b), mean_dist(b, a))
}

/// method.md, "Evaluation protocol": `(mean_a min_b + mean_b min_a) / 2`.
///
/// # Panics
/// If either cloud is empty.
pub fn chamfer_distance(a: &[Point], b: &[Point]) -> f32 {
    let (ab, ba) = chamfer_terms(a, b);
    (ab + ba) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_on_itself_and_symmetric() {
        let a = crate::fixtures::random_cube(300, 1);
        let b = crate::fixtures::random_cube(200, 2);
        assert_eq!(chamfer_distance(&a, &a), 0.0);
        assert!((chamfer_distance(&a, &b) - chamfer_distance(&b, &a)).abs() < 1e-7);
    }

    #[test]
    fn shift_of_a_single_point() {
        let a = vec![[0.0, 0.0, 0.0]];
        let b = vec![[3.0, 4.0, 0.0]];
        assert_eq!(chamfer_terms(&a, &b), (5.0, 5.0));
        assert_eq!(chamfer_distance(&a, &b), 5.0);
    }
}
