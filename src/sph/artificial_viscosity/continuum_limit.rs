//! The shear viscosity Monaghan's (1997) signal-velocity AV amounts to in the
//! continuum limit, for the effective Kolmogorov scales of a run whose dissipation
//! the AV carries (Artymowicz & Lubow 1994, Murray 1996, Lodato & Price 2010 derive
//! the same limit for the cubic spline with support 2h: ν ≈ α v_sig h_s/10 for
//! their Π; here it is derived for this code's Π and any kernel).
//!
//! Derivation. With Π_ij = −½ α v_sig w_ij/ρ for every pair (equal α, ρ; v_sig taken
//! constant, its small-amplitude value 2c), w_ij = v_ij·r̂, a_i = −Σ_j m_j Π_ij ∇_i W_ij
//! and ∇_i W_ij = W′(r) r̂. Replace the sum by ∫ ρ d³r (r = x_i − x_j) and expand
//! v_ij = (r·∇)v − ½(r·∇)²v + …: the first order is odd in r̂ and vanishes; with the
//! isotropic average ⟨r̂_a r̂_b r̂_c r̂_d⟩ = (δ_ab δ_cd + δ_ac δ_bd + δ_ad δ_bc)/15 and
//! ∫₀^h r⁴ W′ dr = −4∫₀^h r³ W dr = −⟨r⟩_W/π (⟨r⟩_W = ∫ |r| W d³r, the kernel's
//! mean radius), the second order gives
//!
//!   a = (α v_sig ⟨r⟩_W / 15) [∇²v + 2∇(∇·v)].
//!
//! The code applies Π only to approaching pairs (w < 0). For a shear flow the sign of
//! w at first order, r (r̂·S r̂), splits the directions into two halves on which the
//! second-order integrand r̂_a r̂_b r̂_c r̂_d takes equal values, so the clipped term is
//! half the full one: the shear viscosity is
//!
//!   ν_AV = α v_sig ⟨r⟩_W / 30,   ⟨r⟩_W = 15h/32 for Lucy (∫₀¹ q³(1 + 3q)(1 − q)³ dq = 1/56),
//!
//! i.e. ν_AV = α c h/32 for Lucy at v_sig = 2c. Tested against the AV's decay of a
//! small-amplitude shear wave, e^{−ν_AV k² t} (`tests/artificial_viscosity.rs`). In a
//! Mach-10 flow v_sig = c_i + c_j − β w exceeds 2c in the shocks, where α is large, so
//! the estimate from ⟨α⟩ and 2c̄ is a lower bound of the AV's viscosity there: the
//! effective scales that use it (`effective_scales`) also use the measured
//! dissipation ε_visc + ε_AV, which holds the shocks' share exactly.

use crate::sph::kernel::{Kernel, KernelKind};

/// ⟨r⟩_W = ∫ |r| W d³r of a kernel, by the midpoint rule over its support (20 000
/// intervals: 1e-9 relative for these polynomials).
pub fn mean_radius<K: Kernel>(k: &K) -> f64 {
    let h = k.h();
    let m = 20_000;
    let dr = h / m as f64;
    (0..m)
        .map(|i| {
            let r = (i as f64 + 0.5) * dr;
            4.0 * std::f64::consts::PI * r * r * r * k.w(r) * dr
        })
        .sum()
}

/// ⟨r⟩_W / h of a scene's kernel.
pub fn mean_radius_over_h(kind: KernelKind) -> f64 {
    crate::with_kernel!(kind, 1.0, |k| mean_radius(&k))
}

/// The AV's shear viscosity ν_AV = α v_sig ⟨r⟩_W / 30 (module header).
pub fn shear_viscosity(alpha: f64, v_sig: f64, mean_radius: f64) -> f64 {
    alpha * v_sig * mean_radius / 30.0
}

/// The Kolmogorov time and Re_λ of a flow dissipating `eps` (all channels) with the
/// effective viscosity `nu_eff` = ν + ν_AV: τ_η = (ν_eff/ε)^½,
/// λ = (15 ν_eff u′²/ε)^½, Re_λ = u′λ/ν_eff, u′ the rms of one component. None unless
/// ν_eff and ε are > 0.
pub fn effective_scales(nu_eff: f64, eps: f64, u_rms: f64) -> Option<(f64, f64)> {
    (nu_eff > 0.0 && eps > 0.0).then(|| {
        let tau_eta = (nu_eff / eps).sqrt();
        let lambda = (15.0 * nu_eff * u_rms * u_rms / eps).sqrt();
        (tau_eta, u_rms * lambda / nu_eff)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sph::kernel::Lucy;

    #[test]
    fn lucy_mean_radius_is_15h_over_32() {
        let h = 0.7;
        let r = mean_radius(&Lucy::new(h));
        assert!((r / (15.0 * h / 32.0) - 1.0).abs() < 1e-8, "{r}");
        assert!((mean_radius_over_h(KernelKind::Lucy) - 15.0 / 32.0).abs() < 1e-8);
    }

    #[test]
    fn effective_scales_follow_their_definitions() {
        let (tau, re) = effective_scales(0.01, 0.04, 2.0).unwrap();
        assert!((tau - 0.5).abs() < 1e-15);
        // λ = (15 · 0.01 · 4 / 0.04)^½ = √15; Re_λ = 2 √15 / 0.01.
        assert!((re - 2.0 * 15f64.sqrt() / 0.01).abs() < 1e-9);
        assert!(effective_scales(0.0, 0.04, 2.0).is_none());
        assert!(effective_scales(0.01, 0.0, 2.0).is_none());
    }
}
