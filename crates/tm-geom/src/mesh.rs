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
}

impl Mesh {
    /// A cloud with no faces and no attributes.
    pub fn from_points(points: Vec<Point>) -> Self {
        Mesh { points, ..Default::default() }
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
