//! Pressure acceleration, paper eq 8:
//! (dv_i/dt)^p = −Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) W′_ij e_ij,
//! with W′ = dW/dr ≤ 0 and e_ij = r_ij / r_ij, r_ij = r_i − r_j (minimum image).
//!
//! The pair term is antisymmetric in i ↔ j, so the total momentum is conserved to
//! round-off; with summation density it also conserves E_k + Σ m u(ρ).

use super::simd::Real;

/// Contribution of neighbour j to the pressure acceleration of i, for one pair or
/// a block of eight. `pr_i`, `pr_j` are p/ρ²; `dw_over_r` is W′(r)/r; `rij` = r_i − r_j.
#[inline(always)]
pub fn pair<R: Real>(m: R, pr_i: R, pr_j: R, dw_over_r: R, rij: [R; 3]) -> [R; 3] {
    let s = -factor(pr_i, pr_j, m * dw_over_r);
    [s * rij[0], s * rij[1], s * rij[2]]
}

/// The pair term's scalar factor with the mass folded into the kernel:
/// (p_i/ρ_i² + p_j/ρ_j²) · m W′/r, so that `pair` = −factor · r_ij (factor ≤ 0 for
/// positive pressures). The force pass evaluates m W′/r as one kernel
/// (`Kernel::scaled`), sums factor · r_ij over the owner's blocks by fused
/// multiply–adds and subtracts the sum once, and adds factor · r_ij to the partner
/// (antisymmetric). The sum of p/ρ² is ready before the kernel, which waits on a
/// square root.
#[inline(always)]
pub fn factor<R: Real>(pr_i: R, pr_j: R, m_dw_over_r: R) -> R {
    (pr_i + pr_j) * m_dw_over_r
}
