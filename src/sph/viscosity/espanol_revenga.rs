//! Español–Revenga viscous acceleration (P. Español & M. Revenga, Phys. Rev. E 67,
//! 026705, 2003), paper eq 9, with bulk viscosity ξ = 0 and constant η = ρ0 ν:
//!
//! (dv_i/dt)^v = (5/3) η Σ_j m_j / (ρ_i ρ_j) [v_ij + e_ij (e_ij · v_ij)] W′_ij / r_ij.
//!
//! Sign: eq 9 is printed with a leading minus and the same W′ ≤ 0 as eq 8, which
//! would *add* energy; the dissipative sign is used here (with W′ ≤ 0 the bracket is
//! multiplied by a negative number, so v_i relaxes towards v_j). A second-order
//! Taylor expansion gives (η/ρ)(∇²v + ∇(∇·v)/3), the compressible Navier–Stokes
//! term with ξ = 0. The pair term is antisymmetric in i ↔ j (momentum conserving),
//! and Σ_i m v_i · a_i^v ≤ 0 for every configuration (tested).

use crate::sph::simd::Real;

/// Contribution of neighbour j to the viscous acceleration of i, for one pair or a
/// block of eight. `coef` = (5/3) η m_j / (ρ_i ρ_j); `dw_over_r` = W′(r)/r ≤ 0;
/// `rij` = r_i − r_j; `r2` = |r_ij|²; `vij` = v_i − v_j.
#[inline(always)]
pub fn pair<R: Real>(coef: R, dw_over_r: R, rij: [R; 3], r2: R, vij: [R; 3]) -> [R; 3] {
    // Fused multiply–adds where the CPU has them (`Real::mul_add`).
    let dot = rij[2].mul_add(vij[2], rij[1].mul_add(vij[1], rij[0] * vij[0]));
    pair_with_projection(coef, dw_over_r, rij, vij, projection(dot, r2))
}

/// (v_ij·r_ij)/|r_ij|² from `dot` = v_ij·r_ij and `r2` = |r_ij|² (0 for a coincident
/// pair: MIN_POSITIVE keeps it finite). The force pass shares it with the artificial
/// viscosity's w_ij = min(proj, 0) r.
#[inline(always)]
pub fn projection<R: Real>(dot: R, r2: R) -> R {
    dot / (r2 + R::tiny())
}

/// [`pair`] from its [`projection`].
#[inline(always)]
pub fn pair_with_projection<R: Real>(
    coef: R,
    dw_over_r: R,
    rij: [R; 3],
    vij: [R; 3],
    proj: R,
) -> [R; 3] {
    let s = coef * dw_over_r;
    let t = s * proj;
    // s (v_ij + r_ij proj) = s v_ij + (s proj) r_ij.
    std::array::from_fn(|c| t.mul_add(rij[c], s * vij[c]))
}
