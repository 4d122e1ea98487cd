//! The small linear algebra of the project: 3-vectors `[T; 3]` and row-major 3×3 matrices
//! `[[T; 3]; 3]`, for `f32` (points, frames) and `f64` (the body rig). Plain arrays keep points
//! as the readers give them; each formula is written once, in one summation order, so the
//! `f64` rig maths (and the bodies it generates) are bit-for-bit reproducible.
use num_traits::Float;

/// A 3-vector.
pub type Vec3<T> = [T; 3];
/// A row-major 3×3 matrix.
pub type Mat3<T> = [[T; 3]; 3];

/// The identity.
pub fn identity<T: Float>() -> Mat3<T> {
    let (o, l) = (T::zero(), T::one());
    [[l, o, o], [o, l, o], [o, o, l]]
}

/// `a · b`.
pub fn mul<T: Float>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    let mut c = [[T::zero(); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// `aᵀ`.
pub fn transpose<T: Copy>(a: &Mat3<T>) -> Mat3<T> {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

/// `a · v`.
pub fn apply<T: Float>(a: &Mat3<T>, v: &Vec3<T>) -> Vec3<T> {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// `a − b`.
pub fn sub<T: Float>(a: &Vec3<T>, b: &Vec3<T>) -> Vec3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a + b`.
pub fn add<T: Float>(a: &Vec3<T>, b: &Vec3<T>) -> Vec3<T> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Cross product.
pub fn cross<T: Float>(a: &Vec3<T>, b: &Vec3<T>) -> Vec3<T> {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Dot product.
pub fn dot<T: Float>(a: &Vec3<T>, b: &Vec3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Euclidean norm.
pub fn norm<T: Float>(a: &Vec3<T>) -> T {
    dot(a, a).sqrt()
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
pub fn axis_angle<T: Float>(axis: &Vec3<T>, angle: T) -> Mat3<T> {
    let (s, c) = angle.sin_cos();
    let t = T::one() - c;
    let [x, y, z] = *axis;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

/// Rotation about X.
pub fn rx<T: Float>(a: T) -> Mat3<T> {
    let (s, c) = a.sin_cos();
    let (o, l) = (T::zero(), T::one());
    [[l, o, o], [o, c, -s], [o, s, c]]
}

/// Rotation about Y.
pub fn ry<T: Float>(a: T) -> Mat3<T> {
    let (s, c) = a.sin_cos();
    let (o, l) = (T::zero(), T::one());
    [[c, o, s], [o, l, o], [-s, o, c]]
}

/// Rotation about Z.
pub fn rz<T: Float>(a: T) -> Mat3<T> {
    let (s, c) = a.sin_cos();
    let (o, l) = (T::zero(), T::one());
    [[c, -s, o], [s, c, o], [o, o, l]]
}

/// Blender's "XYZ" Euler: `Rz(z) · Ry(y) · Rx(x)` (X applied first).
pub fn euler_xyz<T: Float>(e: &Vec3<T>) -> Mat3<T> {
    mul(&rz(e[2]), &mul(&ry(e[1]), &rx(e[0])))
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations: eigenvalues in
/// ascending order and the matching unit eigenvectors (as rows).
pub fn symmetric_eigen<T: Float>(a: &Mat3<T>) -> (Vec3<T>, Mat3<T>) {
    symmetric_eigen_from(a, &identity::<T>())
}

/// [`symmetric_eigen`] started from the orthonormal rows of `start` (e.g. the eigenvectors of a
/// nearby matrix, in any order): Jacobi on `startᵀ a start`, which is nearly diagonal when
/// `start` is close, so fewer sweeps are needed. From the identity it is [`symmetric_eigen`].
pub fn symmetric_eigen_from<T: Float>(a: &Mat3<T>, start: &Mat3<T>) -> (Vec3<T>, Mat3<T>) {
    let [out] = symmetric_eigen_from_lanes([a], [start]);
    out
}

/// [`symmetric_eigen_from`] of `W` matrices side by side, each with the bits that function
/// gives it alone: the Jacobi rotations of every matrix are computed together (lane `l` of each
/// `[T; W]` is matrix `l`; a matrix already diagonal keeps its values), so the divisions and
/// square roots run as vector instructions (AVX2 where the CPU has it).
pub fn symmetric_eigen_from_lanes<T: Float, const W: usize>(a: [&Mat3<T>; W], start: [&Mat3<T>; W]) -> [(Vec3<T>, Mat3<T>); W] {
    #[cfg(target_arch = "x86_64")]
    if W > 1 && std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { jacobi_avx2(a, start) };
    }
    jacobi(a, start)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn jacobi_avx2<T: Float, const W: usize>(a: [&Mat3<T>; W], start: [&Mat3<T>; W]) -> [(Vec3<T>, Mat3<T>); W] {
    jacobi(a, start)
}

/// `[T; W]` per entry: lane `l` is matrix `l`'s.
type Lanes<T, const W: usize> = [[[T; W]; 3]; 3];

/// See [`symmetric_eigen_from_lanes`].
#[inline(always)]
fn jacobi<T: Float, const W: usize>(a: [&Mat3<T>; W], start: [&Mat3<T>; W]) -> [(Vec3<T>, Mat3<T>); W] {
    let two = T::one() + T::one();
    let mut m: Lanes<T, W> = [[[T::zero(); W]; 3]; 3];
    let mut v: Lanes<T, W> = [[[T::zero(); W]; 3]; 3];
    for l in 0..W {
        // v: the start vectors as columns; m = vᵀ a v.
        let vl = transpose(start[l]);
        let av = mul(a[l], &vl);
        let mut ml = mul(start[l], &av);
        for (p, q) in [(1, 0), (2, 0), (2, 1)] {
            let mean = (ml[p][q] + ml[q][p]) / two;
            ml[p][q] = mean;
            ml[q][p] = mean;
        }
        for r in 0..3 {
            for c in 0..3 {
                (m[r][c][l], v[r][c][l]) = (ml[r][c], vl[r][c]);
            }
        }
    }
    let mut active = [true; W];
    for _ in 0..50 {
        for (l, active) in active.iter_mut().enumerate() {
            let off = m[0][1][l] * m[0][1][l] + m[0][2][l] * m[0][2][l] + m[1][2][l] * m[1][2][l];
            let diag = m[0][0][l] * m[0][0][l] + m[1][1][l] * m[1][1][l] + m[2][2][l] * m[2][2][l];
            if off <= T::epsilon() * T::epsilon() * diag {
                *active = false;
            }
        }
        if !active.contains(&true) {
            break;
        }
        rotate::<T, W, 0, 1>(&mut m, &mut v, &active);
        rotate::<T, W, 0, 2>(&mut m, &mut v, &active);
        rotate::<T, W, 1, 2>(&mut m, &mut v, &active);
    }
    std::array::from_fn(|l| {
        let mut order = [0usize, 1, 2];
        order.sort_by(|&i, &j| m[i][i][l].partial_cmp(&m[j][j][l]).unwrap_or(std::cmp::Ordering::Equal));
        (order.map(|i| m[i][i][l]), order.map(|i| [v[0][i][l], v[1][i][l], v[2][i][l]]))
    })
}

/// One Jacobi rotation in the (p, q) plane of each `active` lane whose `m[p][q]` is not 0:
/// `m ← Jᵀ m J`, `v ← v J`.
#[inline(always)]
fn rotate<T: Float, const W: usize, const P: usize, const Q: usize>(m: &mut Lanes<T, W>, v: &mut Lanes<T, W>, active: &[bool; W]) {
    let two = T::one() + T::one();
    let (mut c, mut s, mut on) = ([T::one(); W], [T::zero(); W], [false; W]);
    for l in 0..W {
        on[l] = active[l] && m[P][Q][l] != T::zero();
        let theta = (m[Q][Q][l] - m[P][P][l]) / (two * m[P][Q][l]);
        let t = theta.signum() / (theta.abs() + (theta * theta + T::one()).sqrt());
        c[l] = T::one() / (t * t + T::one()).sqrt();
        s[l] = t * c[l];
    }
    let pick = |on: bool, new: T, old: T| if on { new } else { old };
    for row in m.iter_mut() {
        for l in 0..W {
            let (mkp, mkq) = (row[P][l], row[Q][l]);
            row[P][l] = pick(on[l], c[l] * mkp - s[l] * mkq, mkp);
            row[Q][l] = pick(on[l], s[l] * mkp + c[l] * mkq, mkq);
        }
    }
    let (row_p, row_q) = (m[P], m[Q]);
    for k in 0..3 {
        for l in 0..W {
            m[P][k][l] = pick(on[l], c[l] * row_p[k][l] - s[l] * row_q[k][l], row_p[k][l]);
            m[Q][k][l] = pick(on[l], s[l] * row_p[k][l] + c[l] * row_q[k][l], row_q[k][l]);
        }
    }
    for row in v.iter_mut() {
        for l in 0..W {
            let (vp, vq) = (row[P][l], row[Q][l]);
            row[P][l] = pick(on[l], c[l] * vp - s[l] * vq, vp);
            row[Q][l] = pick(on[l], s[l] * vp + c[l] * vq, vq);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_decompositions_side_by_side_are_each_one_alone() {
        // Four matrices (one already diagonal in its start, one with a repeated eigenvalue) at
        // once: each lane's values and vectors are the bits of its own call.
        let start = euler_xyz(&[0.3, -0.2, 0.9f64]);
        let sym = |a: [[f64; 3]; 3]| mul(&transpose(&a), &a);
        let diagonal = mul(&transpose(&start), &mul(&[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 5.0]], &start));
        let repeated = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 7.0f64]];
        let cases = [
            sym([[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0]]),
            diagonal,
            repeated,
            sym([[0.1, 5.0, 0.0], [1e-9, 2.0, 3.0], [7.0, 0.0, 1.0]]),
        ];
        let starts = [identity(), start, euler_xyz(&[1.0, 0.5, -0.4]), start];
        let together =
            symmetric_eigen_from_lanes([&cases[0], &cases[1], &cases[2], &cases[3]], [&starts[0], &starts[1], &starts[2], &starts[3]]);
        for l in 0..4 {
            assert_eq!(together[l], symmetric_eigen_from(&cases[l], &starts[l]), "lane {l}");
        }
    }

    #[test]
    fn symmetric_eigen_reconstructs_the_matrix() {
        let a = [[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0f64]];
        let (values, vectors) = symmetric_eigen(&a);
        assert!(values[0] <= values[1] && values[1] <= values[2]);
        for (lambda, v) in values.iter().zip(&vectors) {
            let av = apply(&a, v);
            assert!((0..3).all(|k| (av[k] - lambda * v[k]).abs() < 1e-10), "{av:?} vs {lambda} {v:?}");
            assert!((norm(v) - 1.0).abs() < 1e-12);
        }
        let (d, _) = symmetric_eigen(&identity::<f64>());
        assert_eq!(d, [1.0; 3]);
    }

    #[test]
    fn symmetric_eigen_from_a_nearby_frame_finds_the_same_pairs() {
        let a = [[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0f64]];
        let (values, vectors) = symmetric_eigen(&a);
        // From the identity: exactly the cold start.
        assert_eq!(symmetric_eigen_from(&a, &identity()), (values, vectors));
        // From the eigenvectors of a perturbed matrix: the same eigenpairs (up to sign).
        let b = [[4.1, 0.9, -2.0], [0.9, 3.0, 0.6], [-2.0, 0.6, 1.05f64]];
        let (_, start) = symmetric_eigen(&b);
        let (warm_values, warm_vectors) = symmetric_eigen_from(&a, &start);
        for k in 0..3 {
            assert!((warm_values[k] - values[k]).abs() < 1e-12, "{warm_values:?} vs {values:?}");
            let d = (0..3).map(|c| warm_vectors[k][c] * vectors[k][c]).sum::<f64>();
            assert!((d.abs() - 1.0).abs() < 1e-12, "eigenvector {k}: |cos| = {}", d.abs());
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn axis_angle_agrees_with_elementary_rotations() {
        for a in [-2.0, -0.3, 0.0, 0.7, 3.0] {
            let pairs = [
                (axis_angle(&[1.0, 0.0, 0.0], a), rx(a)),
                (axis_angle(&[0.0, 1.0, 0.0], a), ry(a)),
                (axis_angle(&[0.0, 0.0, 1.0], a), rz(a)),
            ];
            for (m, r) in pairs {
                for i in 0..3 {
                    for j in 0..3 {
                        assert!((m[i][j] - r[i][j]).abs() < 1e-12);
                    }
                }
            }
        }
        // f32 and f64 agree to f32 precision.
        let (r32, r64) = (euler_xyz(&[0.3f32, -0.2, 0.9]), euler_xyz(&[0.3f64, -0.2, 0.9]));
        for i in 0..3 {
            for j in 0..3 {
                assert!((r32[i][j] as f64 - r64[i][j]).abs() < 1e-6);
            }
        }
        let r = euler_xyz(&[0.3, -0.2, 0.9]);
        let p = mul(&r, &transpose(&r));
        for i in 0..3 {
            for j in 0..3 {
                assert!((p[i][j] - identity::<f64>()[i][j]).abs() < 1e-12);
            }
        }
    }
}
