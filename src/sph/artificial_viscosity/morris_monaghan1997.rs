//! The α switch of J. P. Morris & J. J. Monaghan, J. Comput. Phys. 136, 41 (1997):
//!
//! dα_i/dt = −(α_i − α_min)/τ_i + S_i,  S_i = max(−∇·v_i, 0) (α_max − α_i),
//! τ_i = h/(C c_i),
//!
//! with h the kernel support κΔx and C the scene's `decay` (default 0.2: Morris &
//! Monaghan's τ = ℓ/(0.1 c) with ℓ the smoothing length, taken as h/2). Integrated
//! over a step implicitly (backward Euler in α, which is linear in α), so the update
//! is stable for any Δt and α stays in [α_min, α_max] whenever it starts there.

use super::AvParams;

/// α after a step of `dt`, from ∇·v and the local sound speed c.
#[inline]
pub fn step(p: &AvParams, alpha: f64, div_v: f64, c: f64, dt: f64) -> f64 {
    let inv_tau = p.decay * c / p.h;
    let s = (-div_v).max(0.0);
    (alpha + dt * (p.alpha_min * inv_tau + s * p.alpha_max)) / (1.0 + dt * (inv_tau + s))
}
