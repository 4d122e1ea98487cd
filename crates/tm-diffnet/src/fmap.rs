//! The geometric functional-map head (Donati, Sharma, Ovsjanikov: "Deep geometric functional
//! maps", CVPR 2020), from tensor operations only so Burn's autodiff differentiates it on every
//! backend.
//!
//! Convention: `C` `[k, k]` carries a function's coefficients on B to its coefficients on A, so
//! that `Φ_A C ≈ Φ_B[T]` for the point map T: A → B, and each point of A is matched to the
//! nearest row of `Φ_B` to its row of `Φ_A C`. With the descriptors' coefficients
//! `Â = Φ_Aᵀ M_A F_A`, `B̂ = Φ_Bᵀ M_B F_B` (`[k, d]`), `C` minimises
//! `‖C B̂ − Â‖² + λ Σᵢⱼ Cᵢⱼ² (μ_Bⱼ − μ_Aᵢ)²` (the commutativity with the Laplacians), one row at
//! a time: `(B̂ B̂ᵀ + λ diag(Dᵢ)) cᵢ = B̂ Âᵢᵀ`.
use burn::prelude::*;

/// Solutions of the symmetric positive definite systems `a x = rhs` (`a` `[s, k, k]`, `rhs`
/// `[s, k]`) by Gauss–Jordan elimination without pivoting (stable on such systems), `[s, k]`.
/// Each step is `M ← M − (M[:, p] − e_p) ⊗ M[p, :] / M[p, p]` on the augmented `[a | rhs]`.
pub fn solve_spd(a: Tensor<3>, rhs: Tensor<2>) -> Tensor<2> {
    let [s, k, _] = a.dims();
    let device = a.device();
    let mut m = Tensor::cat(vec![a, rhs.unsqueeze_dim::<3>(2)], 2); // [s, k, k + 1]
    for p in 0..k {
        let row = m.clone().narrow(1, p, 1); // [s, 1, k + 1]
        let pivot = row.clone().narrow(2, p, 1); // [s, 1, 1]
        let row = row / pivot;
        let unit = Tensor::<1>::from_data(TensorData::new((0..k).map(|i| if i == p { 1.0f32 } else { 0.0 }).collect(), [k]), &device);
        let column = m.clone().narrow(2, p, 1) - unit.reshape([1, k, 1]); // [s, k, 1]
        m = m - column.matmul(row);
    }
    m.narrow(2, k, 1).reshape([s, k])
}

/// Coefficients of per-point functions `f` `[b, n, d]` in the basis `phi` `[b, n, k]` under the
/// mass `mass` `[b, n, 1]`: `Φᵀ M f`, `[b, k, d]`.
pub fn spectral(phi: Tensor<3>, mass: Tensor<3>, f: Tensor<3>) -> Tensor<3> {
    phi.swap_dims(1, 2).matmul(f * mass)
}

/// The regularised map `C` `[b, k, k]` from the descriptors' coefficients `a` (A's), `b` (B's)
/// `[b, k, d]` and the eigenvalues `mu_a`, `mu_b` `[b, k, 1]`, with weight `lambda`.
pub fn functional_map(a: Tensor<3>, b: Tensor<3>, mu_a: Tensor<3>, mu_b: Tensor<3>, lambda: f32) -> Tensor<3> {
    let [batch, k, _] = a.dims();
    let bbt = b.clone().matmul(b.clone().swap_dims(1, 2)); // [batch, k, k]
    let rhs = a.matmul(b.swap_dims(1, 2)); // [batch, k(i), k(j)]: row i is B̂ Âᵢᵀ
                                           // D[i][j] = (μ_Bⱼ − μ_Aᵢ)², [batch, k(i), k(j)].
    let d = (mu_b.swap_dims(1, 2) - mu_a).powi_scalar(2);
    let eye = Tensor::<2>::eye(k, &bbt.device()).reshape([1, 1, k, k]);
    let systems = bbt.unsqueeze_dim::<4>(1) + eye * d.mul_scalar(lambda).unsqueeze_dim::<4>(3); // [batch, k, k, k]
    solve_spd(systems.reshape([batch * k, k, k]), rhs.reshape([batch * k, k])).reshape([batch, k, k])
}

/// The map of a known point map T: A → B, `Φ_Aᵀ M_A Φ_B[T]`, `[b, k, k]` (`phi_b_at_t` is
/// `Φ_B` read at each A point's match, `[b, n_A, k]`).
pub fn map_of_correspondence(phi_a: Tensor<3>, mass_a: Tensor<3>, phi_b_at_t: Tensor<3>) -> Tensor<3> {
    spectral(phi_a, mass_a, phi_b_at_t)
}

/// The training loss: the mean squared entry of `C − C_gt`, `[1]`.
pub fn map_loss(c: Tensor<3>, truth: Tensor<3>) -> Tensor<1> {
    (c - truth).powi_scalar(2).mean()
}
