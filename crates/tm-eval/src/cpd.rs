//! Non-rigid Coherent Point Drift (Myronenko & Song, 2010): a Gaussian-kernel displacement
//! field `T = Y + G W` fitted by EM to a Gaussian mixture centred on the moving points Y, with
//! a uniform outlier component of weight `w`. The M-step uses a rank-K approximation of G
//! (randomised eigen-decomposition) and the Woodbury identity, so a 1000-point pair costs a
//! `K × K` solve per iteration instead of an `M × M` one.
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use tm_geom::Point;

/// Parameters of CPD, with the paper's usual defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CpdOptions {
    /// Kernel width β (in units of the normalised data).
    pub beta: f64,
    /// Regularisation weight λ.
    pub lambda: f64,
    /// Outlier weight w ∈ [0, 1).
    pub w: f64,
    /// Largest number of EM iterations.
    pub max_iterations: usize,
    /// Stop when the relative change of σ² falls below this.
    pub tolerance: f64,
    /// Rank of the kernel approximation (`None` or ≥ M: exact G).
    pub rank: Option<usize>,
    /// Seed of the randomised eigen-decomposition.
    pub seed: u64,
}

impl Default for CpdOptions {
    fn default() -> Self {
        CpdOptions { beta: 2.0, lambda: 2.0, w: 0.0, max_iterations: 150, tolerance: 1e-5, rank: Some(100), seed: 0 }
    }
}

/// Result of a CPD registration.
#[derive(Debug, Clone)]
pub struct CpdResult {
    /// Y moved onto X, in the input frame, `[M, 3]`.
    pub moved: Vec<Point>,
    /// Final σ².
    pub sigma2: f64,
    /// EM iterations run.
    pub iterations: usize,
}

fn to_matrix(p: &[Point]) -> DMatrix<f64> {
    DMatrix::from_fn(p.len(), 3, |i, k| p[i][k] as f64)
}

/// Gaussian kernel `G[i, j] = exp(−‖y_i − y_j‖² / (2β²))`.
fn kernel(y: &DMatrix<f64>, beta: f64) -> DMatrix<f64> {
    let m = y.nrows();
    let s = 1.0 / (2.0 * beta * beta);
    DMatrix::from_fn(m, m, |i, j| {
        let d: f64 = (0..3).map(|k| (y[(i, k)] - y[(j, k)]).powi(2)).sum();
        (-d * s).exp()
    })
}

/// Top-`k` eigenpairs of a symmetric PSD matrix by randomised subspace iteration.
fn low_rank(g: &DMatrix<f64>, k: usize, seed: u64) -> (DMatrix<f64>, DVector<f64>) {
    let m = g.nrows();
    let p = (k + 10).min(m);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let omega = DMatrix::from_fn(m, p, |_, _| StandardNormal.sample(&mut rng));
    let mut q = (g * omega).qr().q();
    for _ in 0..2 {
        q = (g * q).qr().q();
    }
    let small = q.transpose() * g * &q;
    let eig = SymmetricEigen::new(small);
    let mut order: Vec<usize> = (0..p).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let keep = &order[..k.min(p)];
    let vectors = DMatrix::from_fn(p, keep.len(), |i, j| eig.eigenvectors[(i, keep[j])]);
    let values = DVector::from_iterator(keep.len(), keep.iter().map(|&i| eig.eigenvalues[i].max(1e-12)));
    (q * vectors, values)
}

/// Registers `moving` (Y) onto `fixed` (X) with non-rigid CPD. Both clouds are normalised
/// together (zero mean, unit variance of X) before fitting, and the result is mapped back.
pub fn cpd_nonrigid(fixed: &[Point], moving: &[Point], opts: &CpdOptions) -> CpdResult {
    let (n, m) = (fixed.len(), moving.len());
    let mut x = to_matrix(fixed);
    let mut y = to_matrix(moving);
    // Normalisation.
    let mean = DVector::from_fn(3, |k, _| x.column(k).mean());
    for mut row in x.row_iter_mut().chain(y.row_iter_mut()) {
        for k in 0..3 {
            row[k] -= mean[k];
        }
    }
    let scale = (x.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt().max(1e-12);
    x /= scale;
    y /= scale;
    let d = 3.0;
    let g = kernel(&y, opts.beta);
    let basis = match opts.rank {
        Some(k) if k < m => Some(low_rank(&g, k, opts.seed)),
        _ => None,
    };
    let mut t = y.clone();
    let mut sigma2 = {
        let mut s = 0.0;
        for i in 0..n {
            for j in 0..m {
                s += (0..3).map(|k| (x[(i, k)] - y[(j, k)]).powi(2)).sum::<f64>();
            }
        }
        s / (d * m as f64 * n as f64)
    };
    let mut iterations = 0;
    for it in 0..opts.max_iterations {
        iterations = it + 1;
        // E-step: posterior P[m, n] of component m for point n, computed per column n.
        let c = (2.0 * std::f64::consts::PI * sigma2).powf(d / 2.0) * opts.w / (1.0 - opts.w) * m as f64 / n as f64;
        let cols: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut col: Vec<f64> =
                    (0..m).map(|j| (-(0..3).map(|k| (x[(i, k)] - t[(j, k)]).powi(2)).sum::<f64>() / (2.0 * sigma2)).exp()).collect();
                let den: f64 = col.iter().sum::<f64>() + c;
                let den = if den > 0.0 { den } else { f64::MIN_POSITIVE };
                col.iter_mut().for_each(|v| *v /= den);
                col
            })
            .collect();
        let mut p1 = DVector::<f64>::zeros(m);
        let mut pt1 = DVector::<f64>::zeros(n);
        let mut px = DMatrix::<f64>::zeros(m, 3);
        for (i, col) in cols.iter().enumerate() {
            for (j, &p) in col.iter().enumerate() {
                p1[j] += p;
                pt1[i] += p;
                for k in 0..3 {
                    px[(j, k)] += p * x[(i, k)];
                }
            }
        }
        let np: f64 = p1.sum();
        // M-step: (G + λσ² dP⁻¹) W = dP⁻¹ PX − Y, i.e. (dP G + λσ² I) W = PX − dP Y = F.
        let f = &px - DMatrix::from_fn(m, 3, |j, k| p1[j] * y[(j, k)]);
        let ls = opts.lambda * sigma2;
        let w_mat = match &basis {
            None => {
                let a = DMatrix::from_fn(m, m, |i, j| p1[i] * g[(i, j)] + if i == j { ls } else { 0.0 });
                a.lu().solve(&f).unwrap_or_else(|| DMatrix::zeros(m, 3))
            }
            Some((q, lam)) => {
                // G ≈ Q Λ Qᵀ; Woodbury: (dP QΛQᵀ + ls I)⁻¹ F = (1/ls)[F − dP Q (ls Λ⁻¹ + Qᵀ dP Q)⁻¹ Qᵀ F].
                let dpq = DMatrix::from_fn(m, q.ncols(), |i, j| p1[i] * q[(i, j)]);
                let mut inner = q.transpose() * &dpq;
                for j in 0..q.ncols() {
                    inner[(j, j)] += ls / lam[j];
                }
                let rhs = q.transpose() * &f;
                let sol = inner.lu().solve(&rhs).unwrap_or_else(|| DMatrix::zeros(q.ncols(), 3));
                (&f - dpq * sol) / ls
            }
        };
        let gw = match &basis {
            None => &g * &w_mat,
            Some((q, lam)) => q * DMatrix::from_fn(q.ncols(), 3, |i, k| lam[i] * (q.column(i).dot(&w_mat.column(k)))),
        };
        t = &y + gw;
        // σ² update.
        let xx: f64 = (0..n).map(|i| pt1[i] * (0..3).map(|k| x[(i, k)].powi(2)).sum::<f64>()).sum();
        let tr: f64 = (0..m).map(|j| (0..3).map(|k| px[(j, k)] * t[(j, k)]).sum::<f64>()).sum();
        let tt: f64 = (0..m).map(|j| p1[j] * (0..3).map(|k| t[(j, k)].powi(2)).sum::<f64>()).sum();
        let prev = sigma2;
        sigma2 = ((xx - 2.0 * tr + tt) / (np * d)).abs().max(1e-10);
        if ((prev - sigma2) / prev).abs() < opts.tolerance {
            break;
        }
    }
    let moved = (0..m).map(|j| [0, 1, 2].map(|k| (t[(j, k)] * scale + mean[k]) as f32)).collect();
    CpdResult { moved, sigma2: sigma2 * scale * scale, iterations }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<Point> {
        let mut p = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let (u, v) = (i as f32 / (n - 1) as f32, j as f32 / (n - 1) as f32);
                p.push([u, v, 0.3 * (3.0 * u).sin() * (2.0 * v).cos()]);
            }
        }
        p
    }

    fn rms(a: &[Point], b: &[Point]) -> f32 {
        (a.iter().zip(b).map(|(p, q)| tm_geom::mesh::dist_sq(p, q)).sum::<f32>() / a.len() as f32).sqrt()
    }

    #[test]
    fn recovers_a_rigid_shift() {
        let x = grid(12);
        let y: Vec<Point> = x.iter().map(|p| [p[0] + 0.1, p[1] - 0.05, p[2] + 0.02]).collect();
        let r = cpd_nonrigid(&x, &y, &CpdOptions::default());
        assert!(rms(&r.moved, &x) < 2e-3, "rms {}", rms(&r.moved, &x));
    }

    #[test]
    fn recovers_a_smooth_deformation() {
        let x = grid(14);
        let y: Vec<Point> = x.iter().map(|p| [p[0] + 0.08 * (2.0 * p[1]).sin(), p[1] + 0.05 * p[0] * p[0], p[2] - 0.05 * p[0]]).collect();
        let before = rms(&y, &x);
        let r = cpd_nonrigid(&x, &y, &CpdOptions { beta: 1.0, lambda: 1.0, ..Default::default() });
        let after = rms(&r.moved, &x);
        assert!(after < 0.15 * before, "rms {before} → {after}");
    }

    #[test]
    fn low_rank_update_agrees_with_the_exact_equations() {
        // Full rank through Woodbury (rank = M − 1 ≈ exact for a smooth kernel) vs the direct solve.
        let x = grid(7);
        let y: Vec<Point> = x.iter().map(|p| [p[0] * 1.05 + 0.02, p[1], p[2] + 0.03 * p[1]]).collect();
        let exact = cpd_nonrigid(&x, &y, &CpdOptions { rank: None, max_iterations: 20, ..Default::default() });
        let approx = cpd_nonrigid(&x, &y, &CpdOptions { rank: Some(40), max_iterations: 20, ..Default::default() });
        assert!(rms(&exact.moved, &approx.moved) < 1e-3, "{}", rms(&exact.moved, &approx.moved));
        assert_eq!(exact.iterations, approx.iterations);
    }
}
