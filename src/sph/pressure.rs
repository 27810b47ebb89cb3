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
    let s = coefficient(m, pr_i, pr_j, dw_over_r);
    [s * rij[0], s * rij[1], s * rij[2]]
}

/// The scalar factor of the pair term: `pair` = coefficient · r_ij, with
/// coefficient = −m (p_i/ρ_i² + p_j/ρ_j²) W′/r (≥ 0 for positive pressures). The
/// force pass adds it times r_ij to i and subtracts it to j by fused multiply–adds,
/// without forming the vector. W′/r enters last: the sum of p/ρ² is ready before
/// the kernel, which waits on a square root.
#[inline(always)]
pub fn coefficient<R: Real>(m: R, pr_i: R, pr_j: R, dw_over_r: R) -> R {
    (pr_i + pr_j) * -m * dw_over_r
}
