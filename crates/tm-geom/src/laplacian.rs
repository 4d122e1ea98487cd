//! Laplace–Beltrami operators of meshes and point clouds: the stiffness matrix `L` (symmetric,
//! positive semi-definite, rows summing to zero) and the lumped mass `M` (diagonal), so that
//! `L φ = λ M φ` gives the shape's vibration modes (docs/method.md, "Spectral refinement").
//!
//! - Meshes: the cotangent Laplacian, `L_ij = −(cot α_ij + cot β_ij) / 2`, and one third of the
//!   incident triangles' areas as mass.
//! - Point clouds (and meshes with defects): the same construction on local triangulations,
//!   one per point: its nearest neighbours projected on the tangent plane (the PCA normal),
//!   pruned to the Gabriel ones, sorted by angle, joined into a fan. Each triangle counts a third (every triangle can appear
//!   in the fans of its three corners), so the result is again symmetric and semi-definite.
use crate::error::GeomError;
use crate::mesh::Point;
use crate::spatial::PointIndex;

/// Neighbours of each point in the local triangulations of [`point_cloud_laplacian`].
pub const CLOUD_NEIGHBOURS: usize = 10;

/// A Laplace–Beltrami operator of an `n`-point shape.
#[derive(Debug, Clone)]
pub struct Laplacian {
    /// Number of points.
    pub n: usize,
    /// Stiffness entries `(row, col, value)`, both triangles of the symmetric matrix, repeated
    /// entries to be summed.
    pub stiffness: Vec<(u32, u32, f64)>,
    /// Lumped mass of each point, `[n]`, all positive.
    pub mass: Vec<f64>,
}

impl Laplacian {
    /// Total mass (the surface area).
    pub fn area(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// `L x` for a dense vector `x` of length `n`.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; self.n];
        for &(i, j, v) in &self.stiffness {
            y[i as usize] += v * x[j as usize];
        }
        y
    }
}

fn sub(a: &Point, b: &Point) -> [f64; 3] {
    [(a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64]
}

/// Adds the cotangent stiffness and lumped mass of triangle `(a, b, c)`, scaled by `weight`.
fn add_triangle(points: &[Point], [a, b, c]: [u32; 3], weight: f64, stiffness: &mut Vec<(u32, u32, f64)>, mass: &mut [f64]) {
    let (pa, pb, pc) = (&points[a as usize], &points[b as usize], &points[c as usize]);
    let (ab, ac, bc) = (sub(pb, pa), sub(pc, pa), sub(pc, pb));
    let twice_area = crate::linalg::norm(&crate::linalg::cross(&ab, &ac));
    if !(twice_area > 1e-20) {
        return;
    }
    // cot of the angle at a vertex = (u · v) / |u × v|, with |u × v| = twice the area.
    let cot = |u: [f64; 3], v: [f64; 3]| crate::linalg::dot(&u, &v) / twice_area;
    let at_a = cot(ab, ac);
    let at_b = cot([-ab[0], -ab[1], -ab[2]], bc);
    let at_c = cot([-ac[0], -ac[1], -ac[2]], [-bc[0], -bc[1], -bc[2]]);
    for (i, j, w) in [(b, c, at_a), (a, c, at_b), (a, b, at_c)] {
        let w = 0.5 * w * weight;
        stiffness.extend([(i, j, -w), (j, i, -w), (i, i, w), (j, j, w)]);
    }
    for v in [a, b, c] {
        mass[v as usize] += weight * twice_area / 6.0;
    }
}

/// Mass for points no triangle reached: a small fraction of the mean, so `M` stays invertible.
fn floor_mass(mass: &mut [f64]) {
    let positive: Vec<f64> = mass.iter().copied().filter(|&m| m > 0.0).collect();
    let floor = if positive.is_empty() { 1.0 } else { 1e-6 * positive.iter().sum::<f64>() / positive.len() as f64 };
    mass.iter_mut().filter(|m| !(**m > floor)).for_each(|m| *m = floor);
}

/// The cotangent Laplacian of a triangle mesh.
///
/// # Errors
/// Fewer than 3 points, a face index out of range, or no triangle with an area.
pub fn cotan_laplacian(points: &[Point], faces: &[[u32; 3]]) -> Result<Laplacian, GeomError> {
    let n = points.len();
    if n < 3 {
        return Err(GeomError::TooFewPoints { needed: 3, got: n });
    }
    if let Some((face, &f)) = faces.iter().enumerate().find(|(_, f)| f.iter().any(|&v| v as usize >= n)) {
        let vertex = *f.iter().find(|&&v| v as usize >= n).expect("found") as usize;
        return Err(GeomError::FaceOutOfRange { face, vertex, n_vertices: n });
    }
    let mut stiffness = Vec::with_capacity(faces.len() * 12);
    let mut mass = vec![0.0; n];
    for &f in faces {
        add_triangle(points, f, 1.0, &mut stiffness, &mut mass);
    }
    if mass.iter().all(|&m| m == 0.0) {
        return Err(GeomError::Degenerate);
    }
    floor_mass(&mut mass);
    Ok(Laplacian { n, stiffness, mass })
}

/// The unit normal of the plane best fitting `points` about `center` (smallest principal axis).
fn pca_normal(center: &Point, points: &[Point]) -> [f64; 3] {
    let mut cov = [[0f64; 3]; 3];
    for p in points {
        let d = sub(p, center);
        for r in 0..3 {
            for c in 0..3 {
                cov[r][c] += d[r] * d[c];
            }
        }
    }
    crate::linalg::symmetric_eigen(&cov).1[0]
}

/// A Laplacian of a point cloud from local triangulations (see the module notes).
///
/// # Errors
/// Fewer than [`CLOUD_NEIGHBOURS`] + 1 points, or points that span no surface.
pub fn point_cloud_laplacian(points: &[Point]) -> Result<Laplacian, GeomError> {
    use rayon::prelude::*;
    let n = points.len();
    if n <= CLOUD_NEIGHBOURS {
        return Err(GeomError::TooFewPoints { needed: CLOUD_NEIGHBOURS + 1, got: n });
    }
    let index = PointIndex::new(points);
    // Each point's fan: triangles (i, a, b) between angularly consecutive neighbours.
    let fans: Vec<Vec<[u32; 3]>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let p = &points[i];
            let near: Vec<usize> =
                index.k_nearest(p, CLOUD_NEIGHBOURS + 1).into_iter().map(|(j, _)| j).filter(|&j| j != i).take(CLOUD_NEIGHBOURS).collect();
            let nbrs: Vec<Point> = near.iter().map(|&j| points[j]).collect();
            let normal = pca_normal(p, &nbrs);
            // A tangent basis (u, v) of the plane with that normal.
            let helper = if normal[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
            let u = crate::linalg::cross(&normal, &helper);
            let u = u.map(|c| c / crate::linalg::norm(&u));
            let v = crate::linalg::cross(&normal, &u);
            let flat: Vec<[f64; 2]> = near
                .iter()
                .map(|&j| {
                    let d = sub(&points[j], p);
                    [crate::linalg::dot(&d, &u), crate::linalg::dot(&d, &v)]
                })
                .collect();
            // Gabriel neighbours in the tangent plane (no other neighbour inside the circle on
            // the segment i–j as diameter): a subset of the Delaunay 1-ring, so fans of
            // neighbouring points cover the surface about once.
            let gabriel = |a: usize| {
                let q = flat[a];
                flat.iter().enumerate().all(|(b, r)| b == a || r[0] * (r[0] - q[0]) + r[1] * (r[1] - q[1]) >= 0.0)
            };
            let mut around: Vec<(f64, usize)> =
                (0..near.len()).filter(|&a| gabriel(a)).map(|a| (flat[a][1].atan2(flat[a][0]), near[a])).collect();
            around.sort_by(|a, b| a.0.total_cmp(&b.0));
            let m = around.len();
            (0..m)
                .filter_map(|t| {
                    let (a0, ja) = around[t];
                    let (mut a1, jb) = around[(t + 1) % m];
                    if t + 1 == m {
                        a1 += std::f64::consts::TAU;
                    }
                    // A gap wider than a half-turn is the edge of the surface, not a triangle.
                    (a1 - a0 < std::f64::consts::PI && ja != jb).then_some([i as u32, ja as u32, jb as u32])
                })
                .collect()
        })
        .collect();
    let mut stiffness = Vec::new();
    let mut mass = vec![0.0; n];
    for fan in &fans {
        for &t in fan {
            add_triangle(points, t, 1.0 / 3.0, &mut stiffness, &mut mass);
        }
    }
    if mass.iter().all(|&m| m == 0.0) {
        return Err(GeomError::Degenerate);
    }
    floor_mass(&mut mass);
    Ok(Laplacian { n, stiffness, mass })
}

/// The mesh's cotangent Laplacian when it has faces, the point-cloud one otherwise.
///
/// # Errors
/// As [`cotan_laplacian`] or [`point_cloud_laplacian`].
pub fn laplacian(points: &[Point], faces: &[[u32; 3]]) -> Result<Laplacian, GeomError> {
    if faces.is_empty() {
        point_cloud_laplacian(points)
    } else {
        cotan_laplacian(points, faces)
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn dense(l: &Laplacian) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; l.n]; l.n];
        for &(i, j, v) in &l.stiffness {
            d[i as usize][j as usize] += v;
        }
        d
    }

    #[test]
    fn stiffness_is_symmetric_with_zero_row_sums_and_mass_is_the_area() {
        let sphere = crate::fixtures::icosphere(2);
        for l in [cotan_laplacian(&sphere.points, &sphere.faces).unwrap(), point_cloud_laplacian(&sphere.points).unwrap()] {
            let d = dense(&l);
            for i in 0..l.n {
                assert!(d[i].iter().sum::<f64>().abs() < 1e-9, "row {i} sums to {}", d[i].iter().sum::<f64>());
                for j in 0..l.n {
                    assert!((d[i][j] - d[j][i]).abs() < 1e-12);
                }
            }
            // A unit sphere's area is 4π; the icosphere's is a little less.
            assert!((l.area() - 4.0 * std::f64::consts::PI).abs() < 0.15 * 4.0 * std::f64::consts::PI, "{}", l.area());
            // Semi-definite: xᵀ L x ≥ 0 for a few vectors.
            for s in 0..5 {
                let x: Vec<f64> = (0..l.n).map(|i| ((i * 7 + s * 13) as f64).sin()).collect();
                let lx = l.apply(&x);
                assert!(x.iter().zip(&lx).map(|(a, b)| a * b).sum::<f64>() >= -1e-9);
            }
        }
    }

    #[test]
    fn cotan_energy_of_a_linear_function_is_its_gradient_times_the_area() {
        // On a flat grid, f(x, y, z) = x has |∇f|² = 1: fᵀ L f = area.
        let k = 12;
        let pts = crate::fixtures::grid_plane(k, 0.1);
        let mut faces = Vec::new();
        for i in 0..k - 1 {
            for j in 0..k - 1 {
                let v = |a: usize, b: usize| (a * k + b) as u32;
                faces.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                faces.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
        let l = cotan_laplacian(&pts, &faces).unwrap();
        let f: Vec<f64> = pts.iter().map(|p| p[0] as f64).collect();
        let energy: f64 = f.iter().zip(l.apply(&f)).map(|(a, b)| a * b).sum();
        let area = (0.1 * (k - 1) as f64).powi(2);
        assert!((energy - area).abs() < 1e-6 * area, "{energy} vs {area}");
        assert!((l.area() - area).abs() < 1e-6, "{}", l.area());
    }
}
