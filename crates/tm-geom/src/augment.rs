//! Perturbations for training data and robustness sets: rotation about an axis, Gaussian noise,
//! outliers, and a planar cut for partial shapes. Every random function takes the caller's RNG.
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::mesh::Point;
use crate::rigid::{rotate_all, rotation, Axis};

/// Rotates all points about `axis` through the origin by an angle uniform in
/// `[−max_angle_rad, max_angle_rad]`; returns the angle used.
pub fn random_rotation(points: &mut [Point], axis: Axis, max_angle_rad: f32, rng: &mut impl Rng) -> f32 {
    let angle = if max_angle_rad > 0.0 { rng.random_range(-max_angle_rad..=max_angle_rad) } else { 0.0 };
    rotate_all(points, &rotation(axis, angle));
    angle
}

/// Adds isotropic Gaussian noise of standard deviation `sigma` to every coordinate.
pub fn gaussian_noise(points: &mut [Point], sigma: f32, rng: &mut impl Rng) {
    if sigma <= 0.0 {
        return;
    }
    let normal = Normal::new(0.0f32, sigma).expect("positive sigma");
    for p in points {
        for c in p.iter_mut() {
            *c += normal.sample(rng);
        }
    }
}

/// Replaces `fraction` of the points (chosen at random) by points uniform in the bounding box
/// enlarged by 10 %; returns the replaced indices.
pub fn outliers(points: &mut [Point], fraction: f32, rng: &mut impl Rng) -> Vec<usize> {
    if points.is_empty() {
        return Vec::new();
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points.iter() {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let count = ((points.len() as f32 * fraction.clamp(0.0, 1.0)).round() as usize).min(points.len());
    let chosen = crate::sampling::random_subset(points.len(), count, rng);
    for &i in &chosen {
        for k in 0..3 {
            let pad = 0.05 * (hi[k] - lo[k]);
            points[i][k] = if hi[k] - lo[k] > 0.0 { rng.random_range(lo[k] - pad..=hi[k] + pad) } else { lo[k] };
        }
    }
    chosen
}

/// Indices of the points on the kept side of a plane: `n · p ≤ offset` (`n` need not be unit).
pub fn planar_cut(points: &[Point], normal: [f32; 3], offset: f32) -> Vec<usize> {
    points.iter().enumerate().filter(|(_, p)| normal[0] * p[0] + normal[1] * p[1] + normal[2] * p[2] <= offset).map(|(i, _)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn rotation_about_y_keeps_heights_and_norms() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let orig = crate::fixtures::random_cube(100, 1);
        let mut moved = orig.clone();
        let angle = random_rotation(&mut moved, Axis::Y, std::f32::consts::PI, &mut rng);
        assert!(angle.abs() <= std::f32::consts::PI);
        for (a, b) in orig.iter().zip(&moved) {
            assert!((a[1] - b[1]).abs() < 1e-6);
            assert!(((a[0] * a[0] + a[2] * a[2]) - (b[0] * b[0] + b[2] * b[2])).abs() < 1e-5);
        }
    }

    #[test]
    fn noise_has_the_requested_spread() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let mut pts = vec![[0.0f32; 3]; 20000];
        gaussian_noise(&mut pts, 0.01, &mut rng);
        let var = pts.iter().flatten().map(|&c| (c as f64).powi(2)).sum::<f64>() / 60000.0;
        assert!((var.sqrt() - 0.01).abs() < 3e-4, "{}", var.sqrt());
    }

    #[test]
    fn outliers_and_cut_counts() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut pts = crate::fixtures::random_cube(1000, 3);
        assert_eq!(outliers(&mut pts, 0.1, &mut rng).len(), 100);
        let kept = planar_cut(&crate::fixtures::grid_plane(10, 1.0), [1.0, 0.0, 0.0], 4.5);
        assert_eq!(kept.len(), 50);
    }
}
