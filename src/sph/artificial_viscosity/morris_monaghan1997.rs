//! The α switch of J. P. Morris & J. J. Monaghan, J. Comput. Phys. 136, 41 (1997):
//!
//! dα_i/dt = −(α_i − α_min)/τ_i + S_i,  S_i = max(−∇·v_i, 0) (α_max − α_i),
//! τ_i = h/(C c_i),
//!
//! with h the kernel support κΔx and C the scene's `decay` (default 0.2: Morris &
//! Monaghan's τ = ℓ/(0.1 c) with ℓ the smoothing length, taken as h/2). Integrated
//! over a step implicitly (backward Euler in α, which is linear in α), so the update
//! is stable for any Δt and α stays in [α_min, α_max] whenever it starts there.
//!
//! ∇·v_i is read from the continuity equation, not summed over pairs: with the
//! summation density (eq 6) and a fixed support, dρ_i/dt = Σ_j m_j v_ij·∇_i W_ij
//! = −ρ_i (∇·v)_i exactly, (∇·v)_i being the SPH estimate −(1/ρ_i) Σ_j m_j v_ij·∇_i W_ij.
//! Over a step's drift the velocities are the half-kicked v^{n+1/2}, so
//! −ln(ρ_i^{n+1}/ρ_i^n)/Δt is that estimate averaged along the drift — the pair sum at
//! the step's end to O(Δt), since the positions move by vΔt ≪ h — and it costs no pair
//! work (summed in the density pass it cost 2.7 ms beside the paper method's 21 ms of
//! pair passes at 32³; `cargo bench --bench engine -- av_same_state`). The switch's
//! own time scales (τ, 1/|∇·v|) are many steps, so the half-drift lag is beneath
//! them. `tests/artificial_viscosity.rs` compares the two estimates.

use super::AvParams;
use crate::sph::logexp;

/// ∇·v_i over a step of `dt` from the summation densities at its start (`rho_prev`)
/// and end (`rho`): −ln(ρ/ρ_prev)/Δt, the continuity equation d ln ρ/dt = −∇·v.
#[inline]
pub fn divergence_from_density(rho: f64, rho_prev: f64, dt: f64) -> f64 {
    -(rho / rho_prev).ln() / dt
}

/// [`divergence_from_density`] of every particle of a chunk into `out`, eight at a
/// time: ln by the series of `logexp.rs`, and by the standard library for the (rare)
/// density ratios outside its range (beyond 9/7 or 7/9 over one step). Equal to
/// [`divergence_from_density`] within a few ulp of the logarithm.
pub fn divergences_from_density(rho: &[f64], rho_prev: &[f64], dt: f64, out: &mut [f64]) {
    let n = out.len();
    let (rho, rho_prev) = (&rho[..n], &rho_prev[..n]);
    let mut outside = 0usize;
    for i in 0..n {
        let u = logexp::ratio_u(rho[i], rho_prev[i]);
        out[i] = -logexp::ln_from_u(u) / dt;
        outside += usize::from(!logexp::ln_in_range(u));
    }
    if outside > 0 {
        for i in 0..n {
            if !logexp::ln_in_range(logexp::ratio_u(rho[i], rho_prev[i])) {
                out[i] = divergence_from_density(rho[i], rho_prev[i], dt);
            }
        }
    }
}

/// α after a step of `dt`, from ∇·v and the local sound speed c.
#[inline]
pub fn step(p: &AvParams, alpha: f64, div_v: f64, c: f64, dt: f64) -> f64 {
    let inv_tau = p.decay * c / p.h;
    let s = (-div_v).max(0.0);
    (alpha + dt * (p.alpha_min * inv_tau + s * p.alpha_max)) / (1.0 + dt * (inv_tau + s))
}
