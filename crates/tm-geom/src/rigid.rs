//! Coordinate axes and rotations about them (the matrix vocabulary is [`crate::linalg`]).
use crate::mesh::Point;

/// A coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// First coordinate.
    X,
    /// Second coordinate (the model's up axis).
    Y,
    /// Third coordinate.
    Z,
}

impl Axis {
    /// Index of the axis in a point.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

impl std::str::FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "x" => Ok(Axis::X),
            "y" => Ok(Axis::Y),
            "z" => Ok(Axis::Z),
            _ => Err(format!("axis must be x, y or z, got {s:?}")),
        }
    }
}

pub use crate::linalg::{apply, transpose};

/// A row-major 3×3 matrix of `f32`.
pub type Mat3 = crate::linalg::Mat3<f32>;

/// Right-handed rotation by `angle_rad` about `axis`.
pub fn rotation(axis: Axis, angle_rad: f32) -> Mat3 {
    match axis {
        Axis::X => crate::linalg::rx(angle_rad),
        Axis::Y => crate::linalg::ry(angle_rad),
        Axis::Z => crate::linalg::rz(angle_rad),
    }
}

/// Rotates every point in place.
pub fn rotate_all(points: &mut [Point], m: &Mat3) {
    for p in points {
        *p = apply(m, p);
    }
}

/// A uniformly random rotation (a normalised Gaussian quaternion).
pub fn random_rotation(rng: &mut impl rand::Rng) -> Mat3 {
    use rand_distr::{Distribution, StandardNormal};
    let q: [f64; 4] = std::array::from_fn(|_| StandardNormal.sample(rng));
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt().max(1e-12);
    let [w, x, y, z] = q.map(|c| c / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
    .map(|row| row.map(|c| c as f32))
}

/// Which rotations [`best_rotation`] may return.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RotationFreedom {
    /// Any proper rotation.
    Any,
    /// Rotations about the second coordinate axis (`y`, the model's up) only.
    AboutY,
}

/// The proper rotation `R` (det +1) minimising `Σ w_i |R (p_i − p̄) − (q_i − q̄)|²` (Kabsch, with
/// weighted centroids `p̄`, `q̄`): the rotation that best takes `from` onto `to`. `from`, `to`:
/// `[n]` in correspondence; `weights`: `[n]` or `None` for equal weights. The identity when the
/// points do not determine a rotation (fewer than two, or all weights zero).
pub fn best_rotation(from: &[Point], to: &[Point], weights: Option<&[f32]>, freedom: RotationFreedom) -> Mat3 {
    let n = from.len().min(to.len());
    let w = |i: usize| weights.map_or(1.0, |w| w[i] as f64);
    let total: f64 = (0..n).map(w).sum();
    if n < 2 || !(total > 0.0) {
        return crate::linalg::identity();
    }
    let mean = |pts: &[Point]| -> [f64; 3] {
        let mut m = [0f64; 3];
        for (i, p) in pts.iter().enumerate().take(n) {
            for (mk, &pk) in m.iter_mut().zip(p) {
                *mk += w(i) * pk as f64;
            }
        }
        m.map(|c| c / total)
    };
    let (cp, cq) = (mean(from), mean(to));
    // Cross-covariance H = Σ w (q − q̄)(p − p̄)ᵀ.
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    for i in 0..n {
        let p = [0, 1, 2].map(|k| from[i][k] as f64 - cp[k]);
        let q = [0, 1, 2].map(|k| to[i][k] as f64 - cq[k]);
        for r in 0..3 {
            for c in 0..3 {
                h[(r, c)] += w(i) * q[r] * p[c];
            }
        }
    }
    let r = match freedom {
        RotationFreedom::AboutY => {
            // R = Ry(θ) maximising tr(R Hᵀ): θ = atan2(H_xz − H_zx, H_xx + H_zz) for Ry's
            // convention (x' = cos x + sin z, z' = −sin x + cos z).
            let theta = (h[(0, 2)] - h[(2, 0)]).atan2(h[(0, 0)] + h[(2, 2)]);
            let (s, c) = theta.sin_cos();
            nalgebra::Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
        }
        RotationFreedom::Any => {
            let svd = h.svd(true, true);
            let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { return crate::linalg::identity() };
            let d = (u * v_t).determinant().signum();
            u * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * v_t
        }
    };
    std::array::from_fn(|row| std::array::from_fn(|col| r[(row, col)] as f32))
}

/// [`best_rotation`] made robust to the part of `from` that does not move rigidly with the rest
/// (a limb in another pose): after each fit every pair is weighted down by its residual `r` as
/// `w / (1 + (r / r_med)²)`, `r_med` the median residual, and the rotation fitted again;
/// `rounds` reweightings (0: plain [`best_rotation`]).
pub fn robust_rotation(from: &[Point], to: &[Point], weights: Option<&[f32]>, freedom: RotationFreedom, rounds: usize) -> Mat3 {
    let n = from.len().min(to.len());
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let mut r = best_rotation(from, to, weights, freedom);
    let total: f32 = (0..n).map(w).sum();
    if n < 2 || !(total > 0.0) {
        return r;
    }
    let centre = |pts: &[Point]| {
        let mut c = [0f32; 3];
        for (i, p) in pts.iter().enumerate().take(n) {
            (0..3).for_each(|k| c[k] += w(i) * p[k] / total);
        }
        c
    };
    let (c_from, ct) = (centre(from), centre(to));
    for _ in 0..rounds {
        let cf = apply(&r, &c_from);
        let residual: Vec<f32> = (0..n)
            .map(|i| {
                let p = apply(&r, &from[i]);
                (0..3).map(|k| (p[k] - cf[k] - (to[i][k] - ct[k])).powi(2)).sum::<f32>().sqrt()
            })
            .collect();
        let mut sorted = residual.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[n / 2].max(f32::MIN_POSITIVE);
        let reweighted: Vec<f32> = (0..n).map(|i| w(i) / (1.0 + (residual[i] / median).powi(2))).collect();
        r = best_rotation(from, to, Some(&reweighted), freedom);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{mul, ry};

    fn close(a: &Mat3, b: &Mat3) -> bool {
        a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| (x - y).abs() < 1e-4)
    }

    #[test]
    fn best_rotation_recovers_a_known_rotation() {
        let cloud = crate::fixtures::sphere(200, 3);
        // An asymmetric cloud, so the rotation is determined.
        let cloud: Vec<Point> = cloud.iter().map(|p| [p[0] * 2.0 + 0.3, p[1] * 1.2, p[2] * 0.5]).collect();
        let truth = mul(&crate::linalg::axis_angle(&[0.6, 0.0, 0.8], 2.1), &ry(0.4));
        let moved: Vec<Point> = cloud.iter().map(|p| apply(&truth, p)).map(|p| [p[0] + 5.0, p[1] - 1.0, p[2]]).collect();
        assert!(close(&best_rotation(&cloud, &moved, None, RotationFreedom::Any), &truth));
        // About y only: recovers a pure turn about y exactly…
        let turn = ry(-2.7);
        let turned: Vec<Point> = cloud.iter().map(|p| apply(&turn, p)).collect();
        assert!(close(&best_rotation(&cloud, &turned, None, RotationFreedom::AboutY), &turn));
        // …and is a turn about y even when the motion is not.
        let r = best_rotation(&cloud, &moved, None, RotationFreedom::AboutY);
        assert_eq!(r[1], [0.0, 1.0, 0.0]);
        // A mirror image is never answered with a reflection.
        let mirrored: Vec<Point> = cloud.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let m = best_rotation(&cloud, &mirrored, None, RotationFreedom::Any);
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert!((det - 1.0).abs() < 1e-4, "det {det}");
        // Zero weights: no rotation is determined.
        assert_eq!(best_rotation(&cloud, &moved, Some(&vec![0.0; 200]), RotationFreedom::Any), crate::linalg::identity::<f32>());
    }

    /// A cloud turned as a whole but with a quarter of it (a "limb") swung elsewhere: the plain
    /// fit is pulled off the turn, the reweighted one finds it again.
    #[test]
    fn robust_rotation_ignores_a_part_that_moved_on_its_own() {
        let cloud: Vec<Point> = crate::fixtures::sphere(400, 5).iter().map(|p| [p[0] * 2.0, p[1] * 1.2, p[2] * 0.5]).collect();
        let truth = mul(&crate::linalg::axis_angle(&[0.6, 0.0, 0.8], 0.9), &ry(0.4));
        // Swung about a joint at x = 1, as a limb about its shoulder.
        let limb = crate::linalg::axis_angle(&[0.0, 0.0, 1.0], 1.2);
        let joint = |r: &Mat3, p: &Point| {
            let q = apply(r, &[p[0] - 1.0, p[1], p[2]]);
            [q[0] + 1.0, q[1], q[2]]
        };
        let moved: Vec<Point> = cloud.iter().map(|p| if p[0] > 1.0 { apply(&truth, &joint(&limb, p)) } else { apply(&truth, p) }).collect();
        let angle = |r: &Mat3| {
            let m = mul(r, &crate::linalg::transpose(&truth));
            ((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
        };
        let plain = angle(&best_rotation(&cloud, &moved, None, RotationFreedom::Any));
        let robust = angle(&robust_rotation(&cloud, &moved, None, RotationFreedom::Any, 6));
        assert!(plain > 3.0, "the moved part pulls the plain fit {plain}° off");
        assert!(robust < 0.25 * plain, "robust {robust}° against plain {plain}°");
        // Without a moved part both are the turn itself.
        let rigid: Vec<Point> = cloud.iter().map(|p| apply(&truth, p)).collect();
        assert!(angle(&robust_rotation(&cloud, &rigid, None, RotationFreedom::Any, 3)) < 0.05);
    }
}
