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

/// Removes from the columns of `w` `[n, b]` (`b <= BLOCK`) their components along the
/// `M`-orthonormal columns of `basis` `[n, c]` (twice, as block Gram–Schmidt: `h = basisᵀ M w`,
/// then `w −= basis h`, per pass). The products are thin (`b` columns against hundreds), so they
/// run on `w`'s rows as [`BLOCK`]-wide arrays, each basis column read once per product, with no
/// packing of the basis.
fn project_out(w: &mut Mat<f64>, basis: faer::MatRef<'_, f64>, mass: &[f64]) {
    let (n, b, c) = (w.nrows(), w.ncols(), basis.ncols());
    if c == 0 {
        return;
    }
    assert!(b <= BLOCK, "a block of {b} columns");
    let cols: Vec<&[f64]> = (0..c).map(|j| basis.col(j).try_as_col_major().expect("a column-major basis").as_slice()).collect();
    let mut rows: Vec<Lanes> = (0..n).map(|i| std::array::from_fn(|k| if k < b { w[(i, k)] } else { 0.0 })).collect();
    for _ in 0..2 {
        let mw: Vec<Lanes> = rows.iter().zip(mass).map(|(r, &m)| r.map(|x| m * x)).collect();
        subtract_projection(&cols, &mw, &mut rows);
    }
    for (i, r) in rows.iter().enumerate() {
        for k in 0..b {
            w[(i, k)] = r[k];
        }
    }
}

/// One row of a Lanczos block.
type Lanes = [f64; BLOCK];

/// Basis columns per group of [`transposed_product_fma`] (4 × [`BLOCK`] accumulators, eight AVX2
/// registers of independent FMA chains) and of [`subtract_product_fma`].
#[cfg(target_arch = "x86_64")]
const STEP: usize = 4;

/// `rows −= basis (basisᵀ mw)` (the basis as `cols`), on AVX2 + FMA where the CPU has them: the
/// same bits either way, every sum being `mul_add` in one order (without FMA, `mul_add` is a
/// library call).
fn subtract_projection(cols: &[&[f64]], mw: &[Lanes], rows: &mut [Lanes]) {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has AVX2 and FMA.
        unsafe {
            let h = transposed_product_fma(cols, mw);
            subtract_product_fma(cols, &h, rows);
        }
        return;
    }
    let h = transposed_product(cols, mw);
    subtract_product(cols, &h, rows);
}

#[cfg(target_arch = "x86_64")]
fn has_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// [`transposed_product`] on AVX2 + FMA: the same sums, four lanes of a row per instruction,
/// [`STEP`] basis columns at a time (the last few one at a time).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn transposed_product_fma(cols: &[&[f64]], rows: &[Lanes]) -> Vec<Lanes> {
    let mut h = Vec::with_capacity(cols.len());
    for group in cols.chunks(STEP) {
        // SAFETY: the caller's instruction set.
        unsafe {
            if let Ok(group) = <[&[f64]; STEP]>::try_from(group) {
                h.extend(transposed_group(group, rows));
            } else {
                for &col in group {
                    h.extend(transposed_group([col], rows));
                }
            }
        }
    }
    h
}

/// `Σ_i cols[t][i] · rows[i]` for each of the `N` columns, each sum over `i` in order.
///
/// # Safety
/// AVX2 and FMA (inlined into [`transposed_product_fma`]).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn transposed_group<const N: usize>(cols: [&[f64]; N], rows: &[Lanes]) -> [Lanes; N] {
    use std::arch::x86_64::*;
    let cols = cols.map(|c| &c[..rows.len()]);
    // SAFETY: every column slice holds `rows.len()` values, every row and output 8.
    unsafe {
        let mut acc = [[_mm256_setzero_pd(); 2]; N];
        for (i, row) in rows.iter().enumerate() {
            let (r0, r1) = (_mm256_loadu_pd(row.as_ptr()), _mm256_loadu_pd(row.as_ptr().add(4)));
            for t in 0..N {
                let q = _mm256_broadcast_sd(cols[t].get_unchecked(i));
                acc[t][0] = _mm256_fmadd_pd(q, r0, acc[t][0]);
                acc[t][1] = _mm256_fmadd_pd(q, r1, acc[t][1]);
            }
        }
        acc.map(|a| {
            let mut out = [0.0; BLOCK];
            _mm256_storeu_pd(out.as_mut_ptr(), a[0]);
            _mm256_storeu_pd(out.as_mut_ptr().add(4), a[1]);
            out
        })
    }
}

/// [`subtract_product`] on AVX2 + FMA: the same sums, four lanes of a row per instruction. The
/// basis columns are read as [`STEP`] streams at a time (the last few one at a time), each row's
/// sum kept in `corr` between them (so still over `j` in order).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn subtract_product_fma(cols: &[&[f64]], h: &[Lanes], rows: &mut [Lanes]) {
    let mut corr = vec![[0.0f64; BLOCK]; rows.len()];
    for (group, hs) in cols.chunks(STEP).zip(h.chunks(STEP)) {
        // SAFETY: the caller's instruction set.
        unsafe {
            if let (Ok(group), Ok(hs)) = (<[&[f64]; STEP]>::try_from(group), <&[Lanes; STEP]>::try_from(hs)) {
                accumulate_group(group, hs.each_ref(), &mut corr);
            } else {
                for (&col, hj) in group.iter().zip(hs) {
                    accumulate_group([col], [hj], &mut corr);
                }
            }
        }
    }
    for (row, c) in rows.iter_mut().zip(&corr) {
        for k in 0..BLOCK {
            row[k] -= c[k];
        }
    }
}

/// `corr[i] += Σ_t cols[t][i] · h[t]`, over `t` in order.
///
/// # Safety
/// AVX2 and FMA (inlined into [`subtract_product_fma`]).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn accumulate_group<const N: usize>(cols: [&[f64]; N], h: [&Lanes; N], corr: &mut [Lanes]) {
    use std::arch::x86_64::*;
    let cols = cols.map(|c| &c[..corr.len()]);
    // SAFETY: every column slice holds `corr.len()` values, every row of `h` and `corr` 8.
    unsafe {
        let hv = h.map(|hj| [_mm256_loadu_pd(hj.as_ptr()), _mm256_loadu_pd(hj.as_ptr().add(4))]);
        for (i, c) in corr.iter_mut().enumerate() {
            let p = c.as_mut_ptr();
            let (mut a0, mut a1) = (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4)));
            for t in 0..N {
                let q = _mm256_broadcast_sd(cols[t].get_unchecked(i));
                a0 = _mm256_fmadd_pd(q, hv[t][0], a0);
                a1 = _mm256_fmadd_pd(q, hv[t][1], a1);
            }
            _mm256_storeu_pd(p, a0);
            _mm256_storeu_pd(p.add(4), a1);
        }
    }
}

/// `h[j] = Σ_i cols[j][i] · rows[i]` (`[c]` rows of `[BLOCK]`), each sum over `i` in order.
fn transposed_product(cols: &[&[f64]], rows: &[Lanes]) -> Vec<Lanes> {
    cols.iter()
        .map(|col| {
            let mut out = [0.0; BLOCK];
            for (row, &q) in rows.iter().zip(col.iter()) {
                for k in 0..BLOCK {
                    out[k] = q.mul_add(row[k], out[k]);
                }
            }
            out
        })
        .collect()
}

/// `rows[i] −= Σ_j cols[j][i] · h[j]`, each sum over `j` in order before the subtraction.
fn subtract_product(cols: &[&[f64]], h: &[Lanes], rows: &mut [Lanes]) {
    for (i, row) in rows.iter_mut().enumerate() {
        let mut acc = [0.0f64; BLOCK];
        for (col, hj) in cols.iter().zip(h) {
            for k in 0..BLOCK {
                acc[k] = col[i].mul_add(hj[k], acc[k]);
            }
        }
        for k in 0..BLOCK {
            row[k] -= acc[k];
        }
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
        // Its lower half only: the eigen-decomposition reads no more.
        let mut small = Mat::<f64>::zeros(size, size);
        faer::linalg::matmul::triangular::matmul(
            small.as_mut(),
            faer::linalg::matmul::triangular::BlockStructure::TriangularLower,
            faer::Accum::Replace,
            q.transpose(),
            faer::linalg::matmul::triangular::BlockStructure::Rectangular,
            &lq,
            faer::linalg::matmul::triangular::BlockStructure::Rectangular,
            1.0,
            faer::Par::Seq,
        );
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
    fn block_projection_matches_the_matrix_products_and_both_paths_agree() {
        // Columns not a multiple of the step, rows not a multiple of anything, a partial block.
        let (n, c, b) = (203, 4 * 4 + 3, 5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let basis = Mat::<f64>::from_fn(n, c, |_, _| rng.random_range(-1.0..1.0));
        let w = Mat::<f64>::from_fn(n, b, |_, _| rng.random_range(-1.0..1.0));
        let cols: Vec<&[f64]> = (0..c).map(|j| basis.col_as_slice(j)).collect();
        let rows: Vec<Lanes> = (0..n).map(|i| std::array::from_fn(|k| if k < b { w[(i, k)] } else { 0.0 })).collect();
        let h = transposed_product(&cols, &rows);
        let want = basis.transpose() * &w;
        for j in 0..c {
            for k in 0..BLOCK {
                let expected = if k < b { want[(j, k)] } else { 0.0 };
                assert!((h[j][k] - expected).abs() < 1e-12, "h[{j}][{k}] = {}, expected {expected}", h[j][k]);
            }
        }
        let mut after = rows.clone();
        subtract_product(&cols, &h, &mut after);
        let want = &w - &basis * (basis.transpose() * &w);
        for i in 0..n {
            for k in 0..b {
                assert!((after[i][k] - want[(i, k)]).abs() < 1e-11, "row {i}, column {k}");
            }
        }
        #[cfg(target_arch = "x86_64")]
        if has_fma() {
            // SAFETY: the CPU has AVX2 and FMA.
            let (h_fma, after_fma) = unsafe {
                let h_fma = transposed_product_fma(&cols, &rows);
                let mut after_fma = rows.clone();
                subtract_product_fma(&cols, &h, &mut after_fma);
                (h_fma, after_fma)
            };
            let bits = |v: &[Lanes]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&h_fma), bits(&h), "the AVX2 + FMA product differs from the portable one");
            assert_eq!(bits(&after_fma), bits(&after), "the AVX2 + FMA subtraction differs from the portable one");
        } else {
            eprintln!("no AVX2 + FMA on this CPU: the portable products alone were checked");
        }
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
