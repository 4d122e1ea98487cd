//! The per-shape operators DiffusionNet runs on, computed once per shape (they are the
//! expensive part): the first eigenpairs of the Laplace–Beltrami operator (the cotangent
//! Laplacian of a mesh, the local-triangulation one of a point cloud, `tm_geom::laplacian`) with
//! the lumped mass, the spatial gradient as a sparse operator in per-point tangent frames, and
//! the heat kernel signature.
//!
//! The gradient at point i is the least-squares fit, in the tangent plane of i's normal, of the
//! differences `f_j − f_i` over i's neighbours j (a mesh's 1-ring, a cloud's nearest
//! neighbours): `g_i = (EᵀE + εI)⁻¹ Eᵀ (f_N − f_i)`, `E` the neighbours' offsets in tangent
//! coordinates. Each point's row is stored as `slots` (index, x-weight, y-weight) triples, the
//! point itself among them with minus the sum of the other weights, padded with zero weights.
use tm_geom::laplacian::laplacian;
use tm_geom::spatial::PointIndex;
use tm_geom::Point;

/// Neighbours of a cloud point in its gradient fit (the published value).
pub const CLOUD_GRADIENT_NEIGHBOURS: usize = 12;
/// Scales of the heat kernel signature.
pub const HKS_SCALES: usize = 16;
/// Ridge of each point's 2 × 2 gradient system, relative to its mean squared offset.
const GRADIENT_RIDGE: f64 = 1e-5;

/// A shape's operators, `n` points, `k` eigenpairs, `slots` gradient entries per point.
#[derive(Debug, Clone)]
pub struct Operators {
    /// Points.
    pub n: usize,
    /// Eigenpairs.
    pub k: usize,
    /// Eigenvalues, ascending, `[k]`.
    pub values: Vec<f32>,
    /// Eigenfunctions, row-major `[n, k]`, orthonormal in the mass inner product.
    pub vectors: Vec<f32>,
    /// Lumped mass, `[n]`.
    pub mass: Vec<f32>,
    /// Gradient entries per point.
    pub slots: usize,
    /// Column of each gradient entry, `[n, slots]`.
    pub columns: Vec<u32>,
    /// Weight of each entry in the gradient's first tangent component, `[n, slots]`.
    pub grad_x: Vec<f32>,
    /// The same for the second component, `[n, slots]`.
    pub grad_y: Vec<f32>,
    /// Heat kernel signature at [`HKS_SCALES`] log-spaced times in 0.01–1, `[n, HKS_SCALES]`.
    pub hks: Vec<f32>,
}

fn sub(a: &Point, b: &Point) -> [f64; 3] {
    [(a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64]
}

fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = tm_geom::linalg::norm(&v);
    (n > 1e-20).then(|| v.map(|c| c / n))
}

/// Per-point neighbour lists: the 1-ring of a mesh, the nearest neighbours of a cloud.
fn neighbours(points: &[Point], faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
    if faces.is_empty() {
        let index = PointIndex::new(points);
        return points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                index
                    .k_nearest(p, CLOUD_GRADIENT_NEIGHBOURS + 1)
                    .into_iter()
                    .map(|(j, _)| j as u32)
                    .filter(|&j| j as usize != i)
                    .take(CLOUD_GRADIENT_NEIGHBOURS)
                    .collect()
            })
            .collect();
    }
    let mut ring = vec![Vec::new(); points.len()];
    for f in faces {
        for c in 0..3 {
            let (a, b) = (f[c], f[(c + 1) % 3]);
            ring[a as usize].push(b);
            ring[b as usize].push(a);
        }
    }
    for r in &mut ring {
        r.sort_unstable();
        r.dedup();
    }
    ring
}

/// Unit normals: area-weighted face normals of a mesh, PCA normals of a cloud's neighbourhoods.
fn normals(points: &[Point], faces: &[[u32; 3]], near: &[Vec<u32>]) -> Vec<[f64; 3]> {
    let from_mesh = (!faces.is_empty()).then(|| tm_geom::mesh::vertex_normals(points, faces));
    (0..points.len())
        .map(|i| {
            if let Some(nm) = &from_mesh {
                if let Some(u) = unit(nm[i].map(f64::from)) {
                    return u;
                }
            }
            let p = points[i];
            let mut cov = [[0.0f64; 3]; 3];
            let mean = near[i].iter().fold([0.0f64; 3], |m, &j| {
                let d = sub(&points[j as usize], &p);
                [m[0] + d[0], m[1] + d[1], m[2] + d[2]]
            });
            let count = near[i].len().max(1) as f64;
            let mean = mean.map(|c| c / count);
            for &j in &near[i] {
                let d = sub(&points[j as usize], &p);
                let d = [d[0] - mean[0], d[1] - mean[1], d[2] - mean[2]];
                for r in 0..3 {
                    for c in 0..3 {
                        cov[r][c] += d[r] * d[c];
                    }
                }
            }
            // The eigenvector of the smallest eigenvalue (the first row).
            unit(tm_geom::linalg::symmetric_eigen(&cov).1[0]).unwrap_or([0.0, 1.0, 0.0])
        })
        .collect()
}

/// Weight of the nearest-neighbour graph added to a cloud's Laplacian, relative to its median
/// diagonal entry.
const GRAPH_WEIGHT: f64 = 0.02;
/// Neighbours of that graph.
const GRAPH_NEIGHBOURS: usize = 8;
/// Floor of a cloud point's mass, relative to the mean.
const MASS_FLOOR: f64 = 0.05;

/// A cloud's local triangulations can leave a point or a small cluster out of every fan (its
/// row of `L` empty, its mass near zero): each such piece adds a zero eigenvalue whose
/// eigenfunction lives on that piece alone, with huge values, and takes a slot of the basis.
/// A weak nearest-neighbour graph Laplacian keeps the cloud one piece, and a floor on the mass
/// keeps eigenfunctions bounded.
fn stabilise(lap: &mut tm_geom::laplacian::Laplacian, points: &[Point]) {
    let n = lap.n;
    let mut diag = vec![0.0f64; n];
    for &(i, j, v) in &lap.stiffness {
        if i == j {
            diag[i as usize] += v;
        }
    }
    let mut sorted = diag.clone();
    sorted.sort_by(f64::total_cmp);
    let w = GRAPH_WEIGHT * sorted[n / 2].max(1e-12) / GRAPH_NEIGHBOURS as f64;
    let index = PointIndex::new(points);
    for (i, p) in points.iter().enumerate() {
        for (j, _) in index.k_nearest(p, GRAPH_NEIGHBOURS + 1) {
            if j != i {
                let (a, b) = (i as u32, j as u32);
                lap.stiffness.extend([(a, a, w), (b, b, w), (a, b, -w), (b, a, -w)]);
            }
        }
    }
    let floor = MASS_FLOOR * lap.area() / n as f64;
    for m in &mut lap.mass {
        *m = m.max(floor);
    }
}

/// The operators of a shape (`points` in the model frame; `faces` empty for a cloud), with
/// `k` eigenpairs (fewer when the shape has fewer points).
///
/// # Errors
/// A shape that gives no Laplacian or whose Laplacian cannot be factorised, as a sentence.
pub fn operators(points: &[Point], faces: &[[u32; 3]], k: usize) -> Result<Operators, String> {
    let n = points.len();
    let mut lap = laplacian(points, faces).map_err(|e| e.to_string())?;
    if faces.is_empty() {
        stabilise(&mut lap, points);
    }
    let basis = tm_spectral::eigen::eigenbasis(&lap, k).map_err(|e| e.to_string())?;
    let k = basis.k();
    let values: Vec<f32> = basis.values.iter().map(|&v| v.max(0.0) as f32).collect();
    let vectors: Vec<f32> = (0..n * k).map(|ij| basis.vectors[(ij / k, ij % k)] as f32).collect();
    let mass: Vec<f32> = basis.mass.iter().map(|&m| m as f32).collect();

    let near = neighbours(points, faces);
    let normal = normals(points, faces, &near);
    let slots = near.iter().map(Vec::len).max().unwrap_or(0) + 1;
    let mut columns = vec![0u32; n * slots];
    let mut grad_x = vec![0.0f32; n * slots];
    let mut grad_y = vec![0.0f32; n * slots];
    for i in 0..n {
        let nm = normal[i];
        let helper = if nm[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let u = unit(tm_geom::linalg::cross(&nm, &helper)).unwrap_or([1.0, 0.0, 0.0]);
        let v = tm_geom::linalg::cross(&nm, &u);
        let offsets: Vec<[f64; 2]> = near[i]
            .iter()
            .map(|&j| {
                let d = sub(&points[j as usize], &points[i]);
                [tm_geom::linalg::dot(&d, &u), tm_geom::linalg::dot(&d, &v)]
            })
            .collect();
        // (EᵀE + εI)⁻¹ Eᵀ, a 2 × m matrix.
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for e in &offsets {
            a += e[0] * e[0];
            b += e[0] * e[1];
            c += e[1] * e[1];
        }
        let ridge = GRADIENT_RIDGE * (a + c).max(1e-30);
        let (a, c) = (a + ridge, c + ridge);
        let det = a * c - b * b;
        let row = i * slots;
        columns[row..row + slots].fill(i as u32);
        if det.abs() < 1e-300 {
            continue;
        }
        let (mut self_x, mut self_y) = (0.0, 0.0);
        for (t, (&j, e)) in near[i].iter().zip(&offsets).enumerate() {
            let wx = (c * e[0] - b * e[1]) / det;
            let wy = (-b * e[0] + a * e[1]) / det;
            columns[row + 1 + t] = j;
            grad_x[row + 1 + t] = wx as f32;
            grad_y[row + 1 + t] = wy as f32;
            self_x -= wx;
            self_y -= wy;
        }
        grad_x[row] = self_x as f32;
        grad_y[row] = self_y as f32;
    }

    let hks = (0..n)
        .flat_map(|i| {
            let (vectors, values) = (&vectors, &values);
            (0..HKS_SCALES).map(move |s| {
                let t = 10f64.powf(-2.0 + 2.0 * s as f64 / (HKS_SCALES - 1) as f64);
                (0..k).map(|e| (-(values[e] as f64) * t).exp() * (vectors[i * k + e] as f64).powi(2)).sum::<f64>() as f32
            })
        })
        .collect();
    Ok(Operators { n, k, values, vectors, mass, slots, columns, grad_x, grad_y, hks })
}

impl Operators {
    /// The gradient of a function `f` `[n]` at every point, `[n]` pairs (tangent x, y).
    pub fn gradient(&self, f: &[f32]) -> Vec<[f32; 2]> {
        (0..self.n)
            .map(|i| {
                let row = i * self.slots;
                (0..self.slots).fold([0.0, 0.0], |g, s| {
                    let v = f[self.columns[row + s] as usize];
                    [g[0] + self.grad_x[row + s] * v, g[1] + self.grad_y[row + s] * v]
                })
            })
            .collect()
    }
}
