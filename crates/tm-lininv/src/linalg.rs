//! The differentiable linear algebra of LinInv, from matrix products only (so Burn's autodiff
//! differentiates it on every backend): a ridge-regularised inverse of small symmetric positive
//! definite matrices by Newton–Schulz iteration, least squares through it, the map between two
//! bases and the two training losses.
use burn::prelude::*;
use burn::tensor::activation::softmax;

/// Ridge added before inverting, relative to the mean eigenvalue (`tr(G) / k`): a Tikhonov
/// pseudo-inverse. A learned basis is far from orthogonal (unregularised, its Gram matrix
/// reaches condition numbers of 1e7), and directions it barely spans would otherwise dominate
/// the least squares with noise; the ridge shrinks them, and training then keeps the
/// information in directions the basis spans well. It bounds the condition number by
/// `k / RIDGE`.
pub const RIDGE: f32 = 1e-3;
/// Newton–Schulz steps: from `X₀ = I / tr(G)` the residual `I − G X` is squared each step, so
/// `2^ITERATIONS` must exceed the condition number times a few digits (`k / RIDGE · 20` for k
/// up to 256 is below 2^23).
pub const ITERATIONS: usize = 26;

fn identity(batch: usize, k: usize, device: &Device) -> Tensor<3> {
    Tensor::<2>::eye(k, device).unsqueeze_dim::<3>(0).expand([batch, k, k])
}

/// `(G + RIDGE · tr(G)/k · I)⁻¹` of symmetric positive semi-definite `g` `[b, k, k]`.
pub fn spd_inverse(g: Tensor<3>) -> Tensor<3> {
    let [b, k, _] = g.dims();
    let eye = identity(b, k, &g.device());
    let trace = (g.clone() * eye.clone()).sum_dim(2).sum_dim(1); // [b, 1, 1]
    let g = g + eye.clone() * trace.clone().mul_scalar(RIDGE / k as f32);
    let mut x = eye.clone() / trace.mul_scalar(1.0 + RIDGE);
    for _ in 0..ITERATIONS {
        x = x.clone().matmul(eye.clone().mul_scalar(2.0) - g.clone().matmul(x));
    }
    x
}

/// Least-squares coefficients of `rhs` `[b, n, m]` in the basis `phi` `[b, n, k]`:
/// `(ΦᵀΦ)⁻¹ Φᵀ rhs` (`Φ⁺ rhs`), `[b, k, m]`.
pub fn coefficients(phi: Tensor<3>, rhs: Tensor<3>) -> Tensor<3> {
    let phi_t = phi.clone().swap_dims(1, 2);
    spd_inverse(phi_t.clone().matmul(phi)).matmul(phi_t.matmul(rhs))
}

/// The k × k map C with `Φ_A C ≈ Φ_B` (rows of A's embedding carried into B's), estimated
/// from the descriptors' coefficients `a = Φ_A⁺ G_A`, `b = Φ_B⁺ G_B` (`[batch, k, q]`) as the
/// least-squares solution of `C b = a`: `C = a bᵀ (b bᵀ)⁻¹`, `[batch, k, k]`.
pub fn map_from_descriptors(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let b_t = b.clone().swap_dims(1, 2);
    a.matmul(b_t.clone()).matmul(spd_inverse(b.matmul(b_t)))
}

/// Euclidean distances between the rows of `x` `[b, n, k]` and `y` `[b, m, k]`, `[b, n, m]`
/// (with a floor of 1e-12 under the square root, so coincident rows have a gradient).
pub fn distances(x: Tensor<3>, y: Tensor<3>) -> Tensor<3> {
    let xx = x.clone().powi_scalar(2).sum_dim(2); // [b, n, 1]
    let yy = y.clone().powi_scalar(2).sum_dim(2).swap_dims(1, 2); // [b, 1, m]
    (xx + yy - x.matmul(y.swap_dims(1, 2)).mul_scalar(2.0)).clamp_min(0.0).add_scalar(1e-12).sqrt()
}

/// The basis network's loss for shapes whose rows correspond (`phi_a`, `phi_b` `[b, n, k]`,
/// B's points `x_b` `[b, n, 3]`): the optimal map `C = Φ_A⁺ Φ_B`, a soft map from A's
/// embedding `Φ_A C` to B's by a softmax over negative embedding distances, and the mean
/// squared distance between where the soft map puts each point on B and where it belongs.
/// `[1]`.
pub fn basis_loss(phi_a: Tensor<3>, phi_b: Tensor<3>, x_b: Tensor<3>) -> Tensor<1> {
    let c = coefficients(phi_a.clone(), phi_b.clone());
    let soft = softmax(distances(phi_a.matmul(c), phi_b).neg(), 2);
    (soft.matmul(x_b.clone()) - x_b).powi_scalar(2).sum_dim(2).mean()
}

/// The descriptor network's loss (bases fixed): the map estimated from the descriptors against
/// the optimal one `C_opt = Φ_A⁺ Φ_B`, seen through A's embedding,
/// `mean over points ‖Φ_A (C(G) − C_opt)‖²`, `[1]`. (The authors compare the two matrices entry
/// by entry; a learned basis is far from orthogonal — its Gram matrix can have a condition
/// number of 1e7 — and that comparison is then dominated by directions the basis barely spans,
/// which matching never sees. Through `Φ_A` it is the error of the embedding the match uses.)
pub fn descriptor_loss(phi_a: Tensor<3>, phi_b: Tensor<3>, g_a: Tensor<3>, g_b: Tensor<3>) -> Tensor<1> {
    let optimal = coefficients(phi_a.clone(), phi_b.clone());
    let estimated = map_from_descriptors(coefficients(phi_a.clone(), g_a), coefficients(phi_b, g_b));
    phi_a.matmul(estimated - optimal).powi_scalar(2).sum_dim(2).mean()
}

/// For each row of `x` `[n, k]` the index of its nearest row of `y` `[m, k]`, by blocks of rows
/// (memory `block × m`).
pub fn nearest_rows(x: Tensor<2>, y: Tensor<2>) -> Vec<usize> {
    const BLOCK: usize = 1024;
    let [n, _] = x.dims();
    let yy = y.clone().powi_scalar(2).sum_dim(1).swap_dims(0, 1); // [1, m]
    let y_t = y.swap_dims(0, 1);
    let mut out = Vec::with_capacity(n);
    for start in (0..n).step_by(BLOCK) {
        let rows = x.clone().slice(start..(start + BLOCK).min(n));
        // |x|² is the same along a row: argmin of |y|² − 2 x·y.
        let score = yy.clone() - rows.matmul(y_t.clone()).mul_scalar(2.0);
        let idx = score.argmin(1).into_data();
        out.extend(idx.iter::<i64>().map(|i| i as usize));
    }
    out
}
