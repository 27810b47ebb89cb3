//! Pressure acceleration, paper eq 8:
//! (dv_i/dt)^p = −Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) W′_ij e_ij,
//! with W′ = dW/dr ≤ 0 and e_ij = r_ij / r_ij, r_ij = r_i − r_j (minimum image).
//!
//! The pair term is antisymmetric in i ↔ j, so the total momentum is conserved to
//! round-off; with summation density it also conserves E_k + Σ m u(ρ).

/// Contribution of neighbour j to the pressure acceleration of i.
/// `pr_i`, `pr_j` are p/ρ²; `dw_over_r` is W′(r)/r; `rij` = r_i − r_j.
#[inline(always)]
pub fn pair(m: f64, pr_i: f64, pr_j: f64, dw_over_r: f64, rij: [f64; 3]) -> [f64; 3] {
    let s = -m * (pr_i + pr_j) * dw_over_r;
    [s * rij[0], s * rij[1], s * rij[2]]
}
