//! Tait equation of state, paper eq 5:
//! p(ρ) = c_s² ρ0 / γ · [(ρ/ρ0)^γ − d].
//!
//! Also the local sound speed c(ρ) = √(dp/dρ) = c_s (ρ/ρ0)^((γ−1)/2), which bounds the
//! time step, and the specific internal energy u(ρ) = ∫_{ρ0}^{ρ} p(ρ′)/ρ′² dρ′, which with
//! the kinetic energy forms the conserved energy of inviscid, unforced SPH with summation
//! density (u(ρ0) = 0 by construction).

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tait {
    /// Reference sound speed c_s.
    pub cs: f64,
    /// Polytropic exponent γ (> 0).
    pub gamma: f64,
    /// Background parameter d (paper: −1).
    pub d: f64,
    /// Reference density ρ0.
    pub rho0: f64,
}

impl Tait {
    #[inline(always)]
    fn b(&self) -> f64 {
        self.cs * self.cs * self.rho0 / self.gamma
    }

    /// Pressure p(ρ), eq 5.
    #[inline(always)]
    pub fn pressure(&self, rho: f64) -> f64 {
        let x = rho / self.rho0;
        self.b() * (powf_fast(x, self.gamma) - self.d)
    }

    /// Local sound speed c(ρ) = c_s (ρ/ρ0)^((γ−1)/2).
    #[inline(always)]
    pub fn sound_speed(&self, rho: f64) -> f64 {
        let x = rho / self.rho0;
        if self.gamma == 7.0 {
            self.cs * x * x * x
        } else if self.gamma == 1.0 {
            self.cs
        } else {
            self.cs * x.powf(0.5 * (self.gamma - 1.0))
        }
    }

    /// Specific internal energy u(ρ) = ∫_{ρ0}^{ρ} p/ρ′² dρ′ (so u(ρ0) = 0).
    pub fn internal_energy(&self, rho: f64) -> f64 {
        let b = self.b();
        let x = rho / self.rho0;
        // ∫ (ρ′/ρ0)^γ / ρ′² dρ′ from ρ0 to ρ = (x^(γ−1) − 1)/((γ−1) ρ0), or ln x / ρ0 at γ = 1.
        let g1 = self.gamma - 1.0;
        let power_part = if g1.abs() < 1e-12 {
            x.ln() / self.rho0
        } else if g1.fract() == 0.0 && g1.abs() < 64.0 {
            // Integer exponents (the paper's γ = 7): powi is several times faster.
            (x.powi(g1 as i32) - 1.0) / (g1 * self.rho0)
        } else {
            (x.powf(g1) - 1.0) / (g1 * self.rho0)
        };
        // −d ∫ dρ′/ρ′² = d (1/ρ − 1/ρ0)
        let d_part = self.d * (1.0 / rho - 1.0 / self.rho0);
        b * (power_part + d_part)
    }
}

/// x^γ with fast paths for the integer exponents the paper uses (γ = 7, γ = 1).
#[inline(always)]
fn powf_fast(x: f64, gamma: f64) -> f64 {
    if gamma == 7.0 {
        let x2 = x * x;
        x2 * x2 * x2 * x
    } else if gamma == 1.0 {
        x
    } else {
        x.powf(gamma)
    }
}
