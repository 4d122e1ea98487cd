//! The shape type every reader returns and every writer takes.
use crate::error::GeomError;

/// One 3D point, `[x, y, z]`.
pub type Point = [f32; 3];

/// A point cloud with optional triangles and per-vertex attributes.
///
/// `faces` may be empty (a plain cloud). Attribute vectors, when present, have one entry per
/// point. Polygons are triangulated on reading (fan triangulation).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, `[n_points, 3]`.
    pub points: Vec<Point>,
    /// Triangles as vertex indices, `[n_faces, 3]`.
    pub faces: Vec<[u32; 3]>,
    /// Per-vertex normals.
    pub normals: Option<Vec<Point>>,
    /// Per-vertex RGB colours.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Per-vertex texture coordinates.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Added (in f64) to every point to give its position in the file's coordinates: a shape
    /// far from the origin for its size (a scan in map coordinates, offsets of 1e6) is read as
    /// its offset here and its points relative to it, so that f32 keeps their precision
    /// ([`Mesh::from_positions`]); zero otherwise.
    pub origin: [f64; 3],
}

/// A shape whose coordinates exceed this many times its extent is stored relative to its
/// centre ([`Mesh::from_positions`]); nearer ones keep f32 precision of 1e-5 of their size as
/// they are.
pub const FAR_FROM_ORIGIN: f64 = 100.0;

impl Mesh {
    /// A cloud with no faces and no attributes.
    pub fn from_points(points: Vec<Point>) -> Self {
        Mesh { points, ..Default::default() }
    }

    /// Points from f64 positions: relative to the box centre when the shape lies farther from
    /// the origin than [`FAR_FROM_ORIGIN`] times its extent (the centre goes to
    /// [`Mesh::origin`]), as given otherwise. Non-finite positions stay non-finite.
    pub fn from_positions(positions: &[[f64; 3]]) -> Mesh {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in positions {
            for c in 0..3 {
                if p[c].is_finite() {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
        }
        let extent = (0..3).map(|c| hi[c] - lo[c]).fold(0.0, f64::max);
        let far = (0..3).map(|c| lo[c].abs().max(hi[c].abs())).fold(0.0, f64::max);
        let origin = if lo[0].is_finite() && far > FAR_FROM_ORIGIN * extent.max(f64::MIN_POSITIVE) && far > 1.0 {
            [0, 1, 2].map(|c| 0.5 * (lo[c] + hi[c]))
        } else {
            [0.0; 3]
        };
        let points = positions.iter().map(|p| [0, 1, 2].map(|c| (p[c] - origin[c]) as f32)).collect();
        Mesh { points, origin, ..Default::default() }
    }

    /// Vertex `i`'s position in the file's coordinates.
    pub fn position(&self, i: usize) -> [f64; 3] {
        [0, 1, 2].map(|c| self.origin[c] + self.points[i][c] as f64)
    }

    /// The same positions stored relative to `origin` (so that two shapes' points compare).
    pub fn rebased(mut self, origin: [f64; 3]) -> Mesh {
        if origin != self.origin {
            let shift = [0, 1, 2].map(|c| self.origin[c] - origin[c]);
            for p in &mut self.points {
                *p = [0, 1, 2].map(|c| (p[c] as f64 + shift[c]) as f32);
            }
            self.origin = origin;
        }
        self
    }

    /// Whether the points are stored relative to a nonzero [`Mesh::origin`].
    pub fn has_origin(&self) -> bool {
        self.origin != [0.0; 3]
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no vertices.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks the invariants readers guarantee: at least one point, all coordinates finite,
    /// face indices in range, attribute lengths equal to the point count.
    ///
    /// # Errors
    /// The first violated invariant.
    pub fn validate(&self) -> Result<(), GeomError> {
        if self.points.is_empty() {
            return Err(GeomError::TooFewPoints { needed: 1, got: 0 });
        }
        check_finite(&self.points)?;
        let n = self.points.len();
        check_faces(&self.faces, n)?;
        let lens = [self.normals.as_ref().map(Vec::len), self.colors.as_ref().map(Vec::len), self.uvs.as_ref().map(Vec::len)];
        if lens.iter().flatten().any(|&l| l != n) {
            return Err(GeomError::InvalidArgument(format!("attribute count differs from the {n} vertices")));
        }
        Ok(())
    }

    /// Keeps the points at `indices`, in that order, with their attributes; faces are dropped
    /// (a subset of vertices has no consistent triangulation).
    pub fn select(&self, indices: &[usize]) -> Mesh {
        Mesh {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            faces: Vec::new(),
            normals: self.normals.as_ref().map(|v| indices.iter().map(|&i| v[i]).collect()),
            colors: self.colors.as_ref().map(|v| indices.iter().map(|&i| v[i]).collect()),
            uvs: self.uvs.as_ref().map(|v| indices.iter().map(|&i| v[i]).collect()),
            origin: self.origin,
        }
    }
}

/// Fails on the first point with a NaN or infinite coordinate.
///
/// # Errors
/// [`GeomError::NonFinite`] with the point's index.
pub fn check_finite(points: &[Point]) -> Result<(), GeomError> {
    match points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        Some(index) => Err(GeomError::NonFinite { index }),
        None => Ok(()),
    }
}

/// Fails on the first triangle naming a vertex outside `0..n_vertices`.
///
/// # Errors
/// [`GeomError::FaceOutOfRange`] with the face's index and the vertex.
pub fn check_faces(faces: &[[u32; 3]], n_vertices: usize) -> Result<(), GeomError> {
    for (face, t) in faces.iter().enumerate() {
        if let Some(&v) = t.iter().find(|&&v| v as usize >= n_vertices) {
            return Err(GeomError::FaceOutOfRange { face, vertex: v as usize, n_vertices });
        }
    }
    Ok(())
}

/// Area of the triangle `abc`.
pub fn triangle_area(a: &Point, b: &Point, c: &Point) -> f32 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let x = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
}

/// Squared Euclidean distance.
#[inline]
pub fn dist_sq(a: &Point, b: &Point) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Area-weighted unit vertex normals of a triangle mesh, `[n_points, 3]`: each vertex sums the
/// (unnormalised) normals of its triangles, so larger triangles weigh more. Triangles wind
/// counter-clockwise seen from outside; a vertex in no triangle (or only degenerate ones) gets
/// the zero vector.
pub fn vertex_normals<T: num_traits::Float>(points: &[[T; 3]], faces: &[[u32; 3]]) -> Vec<[T; 3]> {
    use crate::linalg::{add, cross, norm, sub};
    let mut n = vec![[T::zero(); 3]; points.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| points[i as usize]);
        let x = cross(&sub(&b, &a), &sub(&c, &a));
        for &i in f {
            n[i as usize] = add(&n[i as usize], &x);
        }
    }
    n.iter()
        .map(|p| {
            let l = norm(p);
            if l > T::zero() {
                p.map(|x| x / l)
            } else {
                [T::zero(); 3]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::icosphere;

    #[test]
    fn vertex_normals_of_a_sphere_point_outwards() {
        let m = icosphere(3);
        let n = vertex_normals(&m.points, &m.faces);
        for (p, q) in m.points.iter().zip(&n) {
            let r = crate::linalg::norm(p);
            let cos = crate::linalg::dot(p, q) / r;
            assert!(cos > 0.999, "normal {q:?} at {p:?}: cos {cos}");
        }
        // Reversed winding flips every normal; f64 gives the same directions.
        let flipped: Vec<[u32; 3]> = m.faces.iter().map(|&[a, b, c]| [a, c, b]).collect();
        let nf = vertex_normals(&m.points, &flipped);
        let p64: Vec<[f64; 3]> = m.points.iter().map(|p| p.map(f64::from)).collect();
        let n64 = vertex_normals(&p64, &m.faces);
        for ((a, b), c) in n.iter().zip(&nf).zip(&n64) {
            assert!((0..3).all(|k| (a[k] + b[k]).abs() < 1e-6 && (f64::from(a[k]) - c[k]).abs() < 1e-5));
        }
        // An unused vertex gets the zero vector.
        let mut points = m.points.clone();
        points.push([5.0, 0.0, 0.0]);
        assert_eq!(vertex_normals(&points, &m.faces).last(), Some(&[0.0; 3]));
    }
}
