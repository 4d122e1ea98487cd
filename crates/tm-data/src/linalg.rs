//! 3×3 rotation helpers in `f64` for the rig maths (row-major `[[f64; 3]; 3]`).

/// A 3-vector.
pub type V3 = [f64; 3];
/// A row-major 3×3 matrix.
pub type M3 = [[f64; 3]; 3];

/// The identity.
pub const I3: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// `a · b`.
pub fn mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

/// `aᵀ`.
pub fn transpose(a: &M3) -> M3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

/// `a · v`.
pub fn apply(a: &M3, v: &V3) -> V3 {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// `a − b`.
pub fn sub(a: &V3, b: &V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a + b`.
pub fn add(a: &V3, b: &V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Cross product.
pub fn cross(a: &V3, b: &V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Dot product.
pub fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Euclidean norm.
pub fn norm(a: &V3) -> f64 {
    dot(a, a).sqrt()
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
pub fn axis_angle(axis: &V3, angle: f64) -> M3 {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let [x, y, z] = *axis;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

/// Rotation about X.
pub fn rx(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about Y.
pub fn ry(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Rotation about Z.
pub fn rz(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Blender's "XYZ" Euler: `Rz(z) · Ry(y) · Rx(x)` (X applied first).
pub fn euler_xyz(e: &V3) -> M3 {
    mul(&rz(e[2]), &mul(&ry(e[1]), &rx(e[0])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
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
        let r = euler_xyz(&[0.3, -0.2, 0.9]);
        let p = mul(&r, &transpose(&r));
        for i in 0..3 {
            for j in 0..3 {
                assert!((p[i][j] - I3[i][j]).abs() < 1e-12);
            }
        }
    }
}
