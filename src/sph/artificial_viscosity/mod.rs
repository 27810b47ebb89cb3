//! Artificial viscosity: a particle-scale dissipation for flows the physical
//! viscosity does not resolve (shocks, and the kernel-scale motion of driven SPH
//! turbulence, Bauer & Springel 2012). One file per published method:
//!
//! * `monaghan1997.rs` — the signal-velocity pair term (Monaghan 1997), evaluated
//!   inside the fused force pass (`forces.rs`), with per-particle α; Cullen–Dehnen's
//!   velocity gradients are summed by the density pass (`density.rs`);
//! * `morris_monaghan1997.rs` — the source/decay switch for α (Morris & Monaghan 1997),
//!   and the ∇·v both switches read: from the change of the summation density over
//!   the step (no pair sums; its logarithm by `sph/logexp.rs`, eight at a time);
//! * `continuum_limit.rs` — the shear viscosity the pair term amounts to,
//!   ν_AV = α v_sig ⟨r⟩_W/30 (derived there), for the effective Kolmogorov scales;
//! * `cullen_dehnen2010.rs` — the shock detector from the rate of change of ∇·v with
//!   a shear limiter (Cullen & Dehnen 2010), the switch Phantom uses; its ∇×v is
//!   the one gradient the density pass sums.
//!
//! The effect is absent unless the scene has an `[artificial_viscosity]` section:
//! the force pass is then compiled without it and no array of this module is
//! allocated. With the switch `none` α is the constant `alpha` and the pass skips the
//! velocity-gradient sums that the switches read.
//!
//! Energy: with the barotropic Tait EOS the kinetic energy that the term removes
//! leaves the flow (it is not heated into u). The force pass returns the exact pair
//! power P_AV = Σ_pairs m s_ij (v_ij·r_ij) ≤ 0 at each force evaluation; the engine
//! integrates −P_AV over each step by the trapezoidal rule into `av_dissipated`.

pub mod continuum_limit;
pub mod cullen_dehnen2010;
pub mod monaghan1997;
pub mod morris_monaghan1997;

use crate::sph::density::Gradients;
use crate::sph::state::Particles;
use serde::{Deserialize, Serialize};

/// How α_i is set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Switch {
    /// α_i = `alpha` for every particle, always.
    #[default]
    None,
    /// Morris & Monaghan (1997): dα/dt = −(α − α_min)/τ + max(−∇·v, 0)(α_max − α).
    MorrisMonaghan,
    /// Cullen & Dehnen (2010): α jumps to α_loc(d(∇·v)/dt), decays on τ otherwise.
    CullenDehnen,
}

impl Switch {
    pub fn name(self) -> &'static str {
        match self {
            Switch::None => "constant",
            Switch::MorrisMonaghan => "morris-monaghan",
            Switch::CullenDehnen => "cullen-dehnen",
        }
    }

    /// Whether the switch reads ∇·v from the change of ρ over the step (both
    /// switches: the previous ρ_i is carried across steps).
    pub fn needs_rho_prev(self) -> bool {
        self != Switch::None
    }

    /// Whether the density pass must sum ∇×v (the Cullen–Dehnen limiter).
    pub fn needs_curl(self) -> bool {
        self.gradients() == Gradients::Curl
    }

    /// The velocity gradients the density pass sums for this switch: ∇×v for
    /// Cullen–Dehnen's limiter, nothing else — both switches' ∇·v comes from the
    /// densities of consecutive steps ([`morris_monaghan1997::divergence_from_density`]).
    pub fn gradients(self) -> Gradients {
        match self {
            Switch::None | Switch::MorrisMonaghan => Gradients::None,
            Switch::CullenDehnen => Gradients::Curl,
        }
    }
}

/// The resolved parameters of the artificial viscosity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AvParams {
    pub switch: Switch,
    /// α of every particle with the switch `none`.
    pub alpha: f64,
    pub alpha_min: f64,
    pub alpha_max: f64,
    /// β of the signal velocity v_sig = c_i + c_j − β w_ij.
    pub beta: f64,
    /// The decay constant C of τ = h/(C c_i), h the kernel support κΔx.
    pub decay: f64,
    /// Steps between the Cullen–Dehnen limiter's ∇×v sums (1: every step).
    pub limiter_every: u64,
    /// Kernel support h = κΔx (the length of both switches).
    pub h: f64,
}

impl AvParams {
    /// The velocity gradients the density pass of the force evaluation at `step`
    /// (the steps done before it) sums: the switch's ([`Switch::gradients`]), its
    /// ∇×v only on the steps that are multiples of `limiter_every` — between them
    /// `curl2` keeps the last sum's value (it is carried with the particles).
    pub fn gradients_at(&self, step: u64) -> Gradients {
        match self.switch.gradients() {
            Gradients::Curl if !step.is_multiple_of(self.limiter_every) => Gradients::None,
            g => g,
        }
    }

    /// α of a particle before any step: `alpha` without a switch, α_min with one
    /// (the lattice start is smooth).
    pub fn initial_alpha(&self) -> f64 {
        match self.switch {
            Switch::None => self.alpha,
            _ => self.alpha_min,
        }
    }

    /// Advances every α_i of `p` over a step of length `dt` from the force evaluation
    /// that ended it. Both switches read ∇·v = −ln(ρ/ρ_prev)/Δt from `rho` and the
    /// `rho_prev` of the evaluation before; Cullen–Dehnen also its summed `curl2`
    /// and the step before's ∇·v (`div_v_prev`), d(∇·v)/dt being their difference
    /// over Δt — zero on the run's `first_step`, which has no step before. Each
    /// switch then stores what its next step compares with (`rho_prev` ← ρ,
    /// `div_v_prev` ← ∇·v). The logarithm and Cullen–Dehnen's decay e^{−Δt/τ} are
    /// the vectorisable series of `sph/logexp.rs` (the standard library's calls
    /// outside their ranges): within a few ulp of `ln` and `exp`; Cullen–Dehnen's
    /// update 2.4–2.9 times faster than the scalar loop with them (docs/performance.md).
    pub fn update(&self, dt: f64, p: &mut Particles, first_step: bool) {
        use rayon::prelude::*;
        const CHUNK: usize = crate::sph::neighbours::CHUNK;
        let Particles {
            sound,
            rho,
            rho_prev,
            curl2,
            div_v_prev,
            alpha,
            ..
        } = p;
        // Per chunk, ∇·v (and Cullen–Dehnen's decay factors) eight particles at a
        // time into a buffer on the stack (`logexp.rs`), then the switch.
        let divergences = morris_monaghan1997::divergences_from_density;
        match self.switch {
            Switch::None => {}
            Switch::MorrisMonaghan => {
                alpha
                    .par_chunks_mut(CHUNK)
                    .zip(rho_prev.par_chunks_mut(CHUNK))
                    .zip(rho.par_chunks(CHUNK).zip(sound.par_chunks(CHUNK)))
                    .for_each(|((a, prev), (r, c))| {
                        // A local copy (as in `forces::update_pressure`): the
                        // constants stay in registers.
                        let params = *self;
                        let n = a.len();
                        let (prev, r, c) = (&mut prev[..n], &r[..n], &c[..n]);
                        let mut d = [0.0; CHUNK];
                        let d = &mut d[..n];
                        divergences(r, prev, dt, d);
                        for i in 0..n {
                            a[i] = morris_monaghan1997::step(&params, a[i], d[i], c[i], dt);
                            prev[i] = r[i];
                        }
                    });
            }
            Switch::CullenDehnen => {
                alpha
                    .par_chunks_mut(CHUNK)
                    .zip(div_v_prev.par_chunks_mut(CHUNK))
                    .zip(rho_prev.par_chunks_mut(CHUNK).zip(rho.par_chunks(CHUNK)))
                    .zip(curl2.par_chunks(CHUNK).zip(sound.par_chunks(CHUNK)))
                    .for_each(|(((a, d_prev), (r_prev, r)), (w2, c))| {
                        let params = *self;
                        let n = a.len();
                        let (d_prev, r_prev, r) = (&mut d_prev[..n], &mut r_prev[..n], &r[..n]);
                        let (w2, c) = (&w2[..n], &c[..n]);
                        let (mut d, mut e) = ([0.0; CHUNK], [0.0; CHUNK]);
                        let (d, e) = (&mut d[..n], &mut e[..n]);
                        divergences(r, r_prev, dt, d);
                        cullen_dehnen2010::decays(&params, c, dt, e);
                        for i in 0..n {
                            let ddiv_dt = if first_step {
                                0.0
                            } else {
                                (d[i] - d_prev[i]) / dt
                            };
                            let inputs = cullen_dehnen2010::Inputs {
                                alpha: a[i],
                                div_v: d[i],
                                ddiv_dt,
                                curl2: w2[i],
                                c: c[i],
                            };
                            a[i] = cullen_dehnen2010::step_with_decay(&params, inputs, e[i]);
                            d_prev[i] = d[i];
                            r_prev[i] = r[i];
                        }
                    });
            }
        }
    }
}
