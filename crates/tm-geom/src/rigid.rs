//! Rotations about a coordinate axis and applying 3×3 matrices.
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

/// A row-major 3×3 matrix.
pub type Mat3 = [[f32; 3]; 3];

/// Right-handed rotation by `angle_rad` about `axis`.
pub fn rotation(axis: Axis, angle_rad: f32) -> Mat3 {
    let (s, c) = angle_rad.sin_cos();
    match axis {
        Axis::X => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        Axis::Y => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        Axis::Z => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// `m · p`.
#[inline]
pub fn apply(m: &Mat3, p: &Point) -> Point {
    [
        m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2],
        m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2],
        m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2],
    ]
}

/// `mᵀ`, the inverse of a rotation.
pub fn transpose(m: &Mat3) -> Mat3 {
    [[m[0][0], m[1][0], m[2][0]], [m[0][1], m[1][1], m[2][1]], [m[0][2], m[1][2], m[2][2]]]
}

/// Rotates every point in place.
pub fn rotate_all(points: &mut [Point], m: &Mat3) {
    for p in points {
        *p = apply(m, p);
    }
}
