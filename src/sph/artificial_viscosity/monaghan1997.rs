//! Signal-velocity artificial viscosity, J. J. Monaghan, J. Comput. Phys. 136, 298
//! (1997), with the particle-wise average Phantom uses (Price et al. 2018, PASA 35,
//! e031, the viscous pressure q_i = −½ ρ_i α_i v_sig w_ij added to p_i in eq 8):
//!
//! (dv_i/dt)^AV = −Σ_j m_j Π_ij ∇_i W_ij,
//! Π_ij = −¼ v_sig,ij w_ij (α_i/ρ_i + α_j/ρ_j)   for approaching pairs (w_ij < 0), else 0,
//! w_ij = v_ij·r̂_ij,  v_sig,ij = c_i + c_j − β w_ij,
//!
//! with c the local Tait sound speed (eq 5) and ∇_i W_ij = W′(r)/r · r_ij. For equal
//! α and ρ this is Monaghan's Π = −½ ᾱ v_sig w / ρ̄; the particle-wise q = α/(4ρ) (one
//! array, `Particles::av_q`) saves the pair loop a load, a division and the ¼. Invariants
//! (tested): zero for receding pairs and uniform motion; antisymmetric in i ↔ j (Π
//! symmetric, ∇W antisymmetric), so momentum is conserved pair by pair; the pair
//! power m_i v_i·a_i + m_j v_j·a_j = m s_ij (v_ij·r_ij) ≤ 0, i.e. it only dissipates.

use crate::sph::simd::Real;

/// The pair's scalar factor s_ij ≥ 0 with a_i^AV = +s_ij r_ij, a_j^AV = −s_ij r_ij.
///
/// `m_dw_over_r` = m W′/r ≤ 0 (mass folded into the kernel, as the force pass
/// evaluates it); `dot` = v_ij·r_ij; `r` = |r_ij|; `c` and `q` = α/(4ρ) of i and j
/// ([`quarter_alpha_over_rho`]). s = (q_i + q_j) v_sig w (m W′/r) with
/// w = min(dot, 0)/r, i.e. −Π_ij m W′/r.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn factor<R: Real>(m_dw_over_r: R, dot: R, r: R, beta: R, ci: R, cj: R, q_i: R, q_j: R) -> R {
    factor_from_w(m_dw_over_r, approach(dot, r), beta, ci, cj, q_i, q_j)
}

/// The particle-wise factor of Π_ij, q_i = α_i/(4ρ_i): Π_ij = −(q_i + q_j) v_sig w, the
/// ¼ of the header's ¼ (α_i/ρ_i + α_j/ρ_j) taken once per particle instead of once per
/// pair.
#[inline(always)]
pub fn quarter_alpha_over_rho(alpha: f64, rho: f64) -> f64 {
    0.25 * alpha / rho
}

/// w = min(v_ij·r̂_ij, 0), the approach speed (0 for receding pairs), from `dot` =
/// v_ij·r_ij and r. A coincident pair (r = 0) has dot = 0 too: w = 0, finite. With
/// the physical viscosity on, the force pass forms it as min(proj, 0) r from the
/// viscous term's proj = dot/r² instead, sharing that division.
#[inline(always)]
pub fn approach<R: Real>(dot: R, r: R) -> R {
    dot.min(R::splat(0.0)) / (r + R::tiny())
}

/// [`factor`] from the approach speed `w` ≤ 0 ([`approach`]).
#[inline(always)]
pub fn factor_from_w<R: Real>(m_dw_over_r: R, w: R, beta: R, ci: R, cj: R, q_i: R, q_j: R) -> R {
    let v_sig = beta.mul_add(-w, ci + cj);
    (q_i + q_j) * v_sig * w * m_dw_over_r
}

/// The acceleration of i due to j for one pair (scalar reference of the pass):
/// returns a_i^AV; a_j^AV is its negative.
#[allow(clippy::too_many_arguments)]
pub fn pair(
    m: f64,
    dw_dr_over_r: f64,
    rij: [f64; 3],
    vij: [f64; 3],
    beta: f64,
    c: [f64; 2],
    alpha: [f64; 2],
    rho: [f64; 2],
) -> [f64; 3] {
    let r = (rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2]).sqrt();
    let dot = rij[0] * vij[0] + rij[1] * vij[1] + rij[2] * vij[2];
    let s = factor(
        m * dw_dr_over_r,
        dot,
        r,
        beta,
        c[0],
        c[1],
        quarter_alpha_over_rho(alpha[0], rho[0]),
        quarter_alpha_over_rho(alpha[1], rho[1]),
    );
    rij.map(|x| s * x)
}
