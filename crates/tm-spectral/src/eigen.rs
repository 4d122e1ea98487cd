//! The first eigenpairs of `L φ = λ M φ` (a [`Laplacian`]): shift-invert Lanczos in the
//! `M`-inner product on a sparse Cholesky factor of `L + εM` (faer's, with its fill-reducing
//! ordering): a block Krylov basis (blocks of 8, so eigenvalues of multiplicity up to 8 come out
//! together), fully reorthogonalised, then Rayleigh–Ritz of `L` on it.
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use rand::{Rng, SeedableRng};
use tm_geom::laplacian::Laplacian;

use crate::SpectralError;

/// The first eigenfunctions of a shape.
#[derive(Debug, Clone)]
pub struct Eigenbasis {
    /// Eigenvalues, ascending, `[k]` (the first is 0 up to rounding).
    pub values: Vec<f64>,
    /// Eigenfunctions as columns, `[n, k]`, orthonormal in the mass inner product
    /// (`Φᵀ M Φ = I`).
    pub vectors: Mat<f64>,
    /// The lumped mass of each point, `[n]`.
    pub mass: Vec<f64>,
}

impl Eigenbasis {
    /// Number of points.
    pub fn n(&self) -> usize {
        self.vectors.nrows()
    }

    /// Number of eigenfunctions.
    pub fn k(&self) -> usize {
        self.vectors.ncols()
    }
}

fn m_dot(mass: &[f64], a: &[f64], b: &[f64]) -> f64 {
    mass.iter().zip(a).zip(b).map(|((m, x), y)| m * x * y).sum()
}

/// The first `k` eigenpairs of `lap` (fewer when the shape has fewer points).
///
/// # Errors
/// Fewer than 3 points, or an operator that cannot be factorised.
pub fn eigenbasis(lap: &Laplacian, k: usize) -> Result<Eigenbasis, SpectralError> {
    let n = lap.n;
    if n < 3 {
        return Err(SpectralError::Invalid(format!("{n} points: too few for a Laplacian eigenbasis")));
    }
    let k = k.clamp(1, n - 1);
    // Shift: a tiny multiple of the operator's typical eigenvalue, so that L + εM is definite
    // while the lowest modes keep their order and their accuracy.
    let diag: f64 = lap.stiffness.iter().filter(|(i, j, _)| i == j).map(|t| t.2).sum();
    let eps = 1e-8 * (diag / lap.area()).max(1e-12);
    let mut triplets: Vec<Triplet<usize, usize, f64>> =
        lap.stiffness.iter().filter(|(i, j, _)| i >= j).map(|&(i, j, v)| Triplet::new(i as usize, j as usize, v)).collect();
    triplets.extend(lap.mass.iter().enumerate().map(|(i, &m)| Triplet::new(i, i, eps * m)));
    let a =
        SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).map_err(|e| SpectralError::Factorisation(format!("{e:?}")))?;
    let all: Vec<Triplet<usize, usize, f64>> = lap.stiffness.iter().map(|&(i, j, v)| Triplet::new(i as usize, j as usize, v)).collect();
    let l_full =
        SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &all).map_err(|e| SpectralError::Factorisation(format!("{e:?}")))?;
    let llt = a.sp_cholesky(Side::Lower).map_err(|e| SpectralError::Factorisation(format!("{e:?}")))?;
    let mass = &lap.mass;
    // The shift-inverted operator on a block of vectors: (L + εM)⁻¹ M X, `[n, b]`.
    let op = |x: faer::MatRef<'_, f64>| -> Mat<f64> {
        let mut rhs = Mat::<f64>::from_fn(n, x.ncols(), |i, c| mass[i] * x[(i, c)]);
        llt.solve_in_place(rhs.as_mut());
        rhs
    };

    let mut size = (3 * k + 32).min(n);
    let mut krylov = Krylov::new(n);
    loop {
        krylov.grow(&op, mass, size);
        let (values, vectors, converged) = krylov.ritz(lap, &l_full, k);
        if converged || size == n {
            return Ok(Eigenbasis { values, vectors, mass: mass.clone() });
        }
        // Not converged (mostly the last pair or two, by a hair): the basis is kept and grown by
        // a quarter, not rebuilt.
        size = (size + (size / 4).max(4 * BLOCK)).min(n);
    }
}

/// Columns per Lanczos block: eigenvalues of multiplicity up to this are found together.
const BLOCK: usize = 8;

/// `M`-orthonormalises column `c` of `q` against columns `from..c` (twice) and itself, given its
/// norm `before` any projection; `false` when nothing is left of it.
fn orthonormalise(q: &mut Mat<f64>, from: usize, c: usize, before: f64, mass: &[f64]) -> bool {
    for _ in 0..2 {
        let mw: Vec<f64> = q.col_as_slice(c).iter().zip(mass).map(|(x, m)| x * m).collect();
        let basis = q.as_ref().subcols(from, c - from);
        let h = basis.transpose() * faer::ColRef::from_slice(&mw);
        let correction = basis * &h;
        q.col_as_slice_mut(c).iter_mut().zip(correction.iter()).for_each(|(x, y)| *x -= y);
    }
    let norm = m_dot(mass, q.col_as_slice(c), q.col_as_slice(c)).sqrt();
    if !(norm > 1e-10 * before.max(1e-300)) {
        return false;
    }
    q.col_as_slice_mut(c).iter_mut().for_each(|x| *x /= norm);
    true
}

/// Removes from the columns of `w` `[n, b]` their components along the `M`-orthonormal columns
/// of `basis` `[n, c]` (twice, as block Gram–Schmidt: two matrix products per pass).
fn project_out(w: &mut Mat<f64>, basis: faer::MatRef<'_, f64>, mass: &[f64]) {
    if basis.ncols() == 0 {
        return;
    }
    for _ in 0..2 {
        let mw = Mat::<f64>::from_fn(w.nrows(), w.ncols(), |i, c| mass[i] * w[(i, c)]);
        let h = basis.transpose() * &mw;
        let correction = basis * &h;
        *w -= &correction;
    }
}

/// A block Krylov basis of a shift-invert operator (self-adjoint in the `M`-inner product),
/// `M`-orthonormal, grown a block at a time and kept between Rayleigh–Ritz steps.
struct Krylov {
    /// `[n, capacity]`; the first `filled` columns are the basis.
    q: Mat<f64>,
    filled: usize,
    /// The oldest column not yet fed to the operator.
    source: usize,
    rng: rand_chacha::ChaCha8Rng,
}

impl Krylov {
    fn new(n: usize) -> Self {
        Krylov { q: Mat::zeros(n, 0), filled: 0, source: 0, rng: rand_chacha::ChaCha8Rng::seed_from_u64(0x1a2c) }
    }

    /// Grows the basis to `size` vectors (`size <= n`). The first block is random; each later
    /// one is `op` applied to the oldest columns not yet used (random again if the space stops
    /// growing).
    fn grow(&mut self, op: &dyn Fn(faer::MatRef<'_, f64>) -> Mat<f64>, mass: &[f64], size: usize) {
        let n = self.q.nrows();
        if self.q.ncols() < size {
            let old = std::mem::replace(&mut self.q, Mat::zeros(n, size));
            self.q.as_mut().subcols_mut(0, self.filled).copy_from(old.as_ref().subcols(0, self.filled));
        }
        let q = &mut self.q;
        while self.filled < size {
            let want = BLOCK.min(size - self.filled);
            let mut fresh = if self.filled < BLOCK || self.source >= self.filled {
                Mat::<f64>::from_fn(n, want, |_, _| self.rng.random_range(-1.0..1.0))
            } else {
                let cols = want.min(self.filled - self.source);
                let block = op(q.as_ref().subcols(self.source, cols));
                self.source += cols;
                block
            };
            let before: Vec<f64> = (0..fresh.ncols()).map(|c| m_dot(mass, fresh.col_as_slice(c), fresh.col_as_slice(c)).sqrt()).collect();
            project_out(&mut fresh, q.as_ref().subcols(0, self.filled), mass);
            let start = self.filled;
            for (c, &norm) in before.iter().enumerate() {
                q.col_as_slice_mut(self.filled).copy_from_slice(fresh.col_as_slice(c));
                if orthonormalise(q, start, self.filled, norm, mass) {
                    self.filled += 1;
                }
            }
        }
    }

    /// Rayleigh–Ritz of `L` on the basis: the `k` lowest Ritz pairs and whether each residual
    /// `‖Lφ − λMφ‖` is small.
    fn ritz(&self, lap: &Laplacian, l_full: &SparseColMat<usize, f64>, k: usize) -> (Vec<f64>, Mat<f64>, bool) {
        let (n, mass) = (lap.n, &lap.mass);
        let size = self.filled;
        let q = self.q.as_ref().subcols(0, size);
        // (Qᵀ L Q) y = λ y, since Qᵀ M Q = I.
        let lq = l_full * q;
        let small = q.transpose() * &lq;
        let small = Mat::<f64>::from_fn(size, size, |r, c| 0.5 * (small[(r, c)] + small[(c, r)]));
        let evd = small.self_adjoint_eigen(Side::Lower).expect("a symmetric matrix has an eigen-decomposition");
        let (lambda, y) = (evd.S().column_vector(), evd.U());
        let kk = k.min(size);
        let vectors = q * y.subcols(0, kk);
        let lv = &lq * y.subcols(0, kk);
        let mut converged = true;
        let values: Vec<f64> = (0..kk).map(|i| lambda[i]).collect();
        let scale = values.last().copied().unwrap_or(1.0).abs().max(1e-12);
        for (i, &l) in values.iter().enumerate() {
            // ‖Lφ − λMφ‖ in the M⁻¹ norm (φ has unit M-norm), relative to the largest λ kept.
            let r: f64 = (0..n).map(|p| (lv[(p, i)] - l * mass[p] * vectors[(p, i)]).powi(2) / mass[p]).sum::<f64>().sqrt();
            if r > 1e-5 * scale {
                converged = false;
            }
        }
        (values, vectors, converged)
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use tm_geom::laplacian::{cotan_laplacian, point_cloud_laplacian};

    fn check_orthonormal(b: &Eigenbasis) {
        for i in 0..b.k() {
            for j in 0..b.k() {
                let d = m_dot(&b.mass, b.vectors.col_as_slice(i), b.vectors.col_as_slice(j));
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-6, "<φ{i}, φ{j}>_M = {d}");
            }
        }
    }

    #[test]
    fn sphere_spectrum_is_l_times_l_plus_one() {
        // Unit sphere: λ = l(l + 1) with multiplicity 2l + 1: 0, 2 ×3, 6 ×5, 12 ×7.
        let sphere = tm_geom::fixtures::icosphere(4);
        let expected: Vec<f64> = (0..4).flat_map(|l| std::iter::repeat_n((l * (l + 1)) as f64, 2 * l + 1)).collect();
        let mesh = eigenbasis(&cotan_laplacian(&sphere.points, &sphere.faces).unwrap(), 16).unwrap();
        for (i, (&got, &want)) in mesh.values.iter().zip(&expected).enumerate() {
            assert!((got - want).abs() <= 0.03 * want.max(0.1), "mesh λ{i} = {got}, expected {want}");
        }
        check_orthonormal(&mesh);
        let cloud = eigenbasis(&point_cloud_laplacian(&sphere.points).unwrap(), 16).unwrap();
        for (i, (&got, &want)) in cloud.values.iter().zip(&expected).enumerate() {
            assert!((got - want).abs() <= 0.08 * want.max(0.1), "cloud λ{i} = {got}, expected {want}");
        }
        check_orthonormal(&cloud);
    }

    #[test]
    fn a_grown_basis_is_the_basis_a_fresh_build_of_that_size_gives() {
        // Grown in whole blocks, the kept basis continues exactly where a fresh build would be,
        // and its Ritz pairs are the fresh build's, bit for bit.
        let sphere = tm_geom::fixtures::icosphere(3);
        let pts: Vec<[f32; 3]> = sphere.points.iter().map(|p| [p[0] * 1.3, p[1] * 0.8, p[2]]).collect();
        let lap = cotan_laplacian(&pts, &sphere.faces).unwrap();
        let n = lap.n;
        let mut triplets: Vec<Triplet<usize, usize, f64>> =
            lap.stiffness.iter().filter(|(i, j, _)| i >= j).map(|&(i, j, v)| Triplet::new(i as usize, j as usize, v)).collect();
        triplets.extend(lap.mass.iter().enumerate().map(|(i, &m)| Triplet::new(i, i, 1e-6 * m)));
        let llt = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).unwrap().sp_cholesky(Side::Lower).unwrap();
        let all: Vec<Triplet<usize, usize, f64>> = lap.stiffness.iter().map(|&(i, j, v)| Triplet::new(i as usize, j as usize, v)).collect();
        let l_full = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &all).unwrap();
        let op = |x: faer::MatRef<'_, f64>| -> Mat<f64> {
            let mut rhs = Mat::<f64>::from_fn(n, x.ncols(), |i, c| lap.mass[i] * x[(i, c)]);
            llt.solve_in_place(rhs.as_mut());
            rhs
        };
        let mut grown = Krylov::new(n);
        grown.grow(&op, &lap.mass, 4 * BLOCK);
        let early = grown.q.as_ref().subcols(0, grown.filled).to_owned();
        grown.grow(&op, &lap.mass, 10 * BLOCK);
        let mut fresh = Krylov::new(n);
        fresh.grow(&op, &lap.mass, 10 * BLOCK);
        assert_eq!((grown.filled, fresh.filled), (10 * BLOCK, 10 * BLOCK));
        assert!(grown.q.as_ref().subcols(0, 4 * BLOCK) == early.as_ref(), "growing changed the kept columns");
        assert!(grown.q.as_ref().subcols(0, grown.filled) == fresh.q.as_ref().subcols(0, fresh.filled), "grown and fresh bases differ");
        let (gv, _, _) = grown.ritz(&lap, &l_full, 12);
        let (fv, _, _) = fresh.ritz(&lap, &l_full, 12);
        assert_eq!(gv, fv);
        // Growing further converges to the solver's answer.
        grown.grow(&op, &lap.mass, 40 * BLOCK);
        let (values, _, converged) = grown.ritz(&lap, &l_full, 12);
        let want = eigenbasis(&lap, 12).unwrap().values;
        assert!(converged);
        assert!(values.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6 * b.abs().max(1.0)), "{values:?} vs {want:?}");
    }

    #[test]
    fn agrees_with_a_dense_solver_and_is_invariant_to_rigid_motion() {
        let sphere = tm_geom::fixtures::icosphere(2);
        // Squash it so that the spectrum has no multiplicities.
        let pts: Vec<[f32; 3]> = sphere.points.iter().map(|p| [p[0] * 1.3, p[1] * 0.8, p[2]]).collect();
        let lap = cotan_laplacian(&pts, &sphere.faces).unwrap();
        let basis = eigenbasis(&lap, 10).unwrap();
        // Dense: M^{-1/2} L M^{-1/2} is symmetric with the same eigenvalues.
        let n = lap.n;
        let mut dense = Mat::<f64>::zeros(n, n);
        for &(i, j, v) in &lap.stiffness {
            dense[(i as usize, j as usize)] += v / (lap.mass[i as usize] * lap.mass[j as usize]).sqrt();
        }
        let want = dense.self_adjoint_eigenvalues(Side::Lower).unwrap();
        for i in 0..10 {
            assert!((basis.values[i] - want[i]).abs() < 1e-6 * want[i].abs().max(1.0), "λ{i}: {} vs {}", basis.values[i], want[i]);
        }
        let rot = tm_geom::rigid::rotation(tm_geom::rigid::Axis::Z, 0.7);
        let moved: Vec<[f32; 3]> = pts.iter().map(|p| tm_geom::rigid::apply(&rot, p).map(|c| c + 5.0)).collect();
        let again = eigenbasis(&cotan_laplacian(&moved, &sphere.faces).unwrap(), 10).unwrap();
        for i in 0..10 {
            assert!((basis.values[i] - again.values[i]).abs() < 1e-4 * basis.values[i].max(1.0));
        }
    }
}
