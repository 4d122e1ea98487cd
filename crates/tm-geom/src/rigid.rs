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
