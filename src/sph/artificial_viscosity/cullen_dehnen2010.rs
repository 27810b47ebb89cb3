//! The α switch of L. Cullen & W. Dehnen, MNRAS 408, 669 (2010), sec. 2 — the one
//! Phantom uses:
//!
//! A_i = ξ_i max(−d(∇·v_i)/dt, 0),
//! α_loc,i = max(α_min, α_max h² A_i / (c_i² + h² A_i)),
//! α_i ← α_loc,i if α_i < α_loc,i, else α_loc,i + (α_i − α_loc,i) e^{−Δt/τ_i},
//! τ_i = h/(C c_i).
//!
//! h is the kernel support κΔx, C the scene's `decay` (default 0.2; Phantom's
//! σ_decay = 0.1 with its smoothing length, half the support). ∇·v_i is the SPH
//! estimate read from the change of the summation density over the step,
//! −ln(ρ_i^{n+1}/ρ_i^n)/Δt (`morris_monaghan1997::divergence_from_density`: the pair
//! sum averaged along the drift, with no pair work), and d(∇·v)/dt the difference of
//! that estimate between consecutive steps over Δt (zero on a run's first step,
//! which has none before it); Cullen & Dehnen difference their ∇·v the same way,
//! between consecutive steps. The shear
//! limiter ξ_i = (∇·v_i)² / ((∇·v_i)² + |∇×v_i|²) is Balsara's (1995) form, which
//! reads the vorticity the density pass sums (the switch's one pair sum); Cullen & Dehnen's own limiter
//! weights ∇·v by 2(1 − R_i)⁴ and compares with the traceless shear tensor, which
//! would need a full velocity-gradient tensor and a second kernel sum per pair.
//! The signal speed of α_loc and τ is the particle's sound speed c_i.
//!
//! With the scene's `limiter_every = K` > 1 the density pass sums ∇×v on every K-th
//! step only (`AvParams::gradients_at`) and ξ reads the last sum's |∇×v|² between
//! them, as a particle's vorticity is held between its activations in codes with
//! individual time steps; the source d(∇·v)/dt stays fresh every step.
//!
//! [`step`] is the scalar definition; the engine forms the decay factors e^{−Δt/τ_i}
//! of a chunk of particles at once ([`decays`], the series of `sph/logexp.rs`) and
//! applies [`step_with_decay`], which compiles to selects: the loop runs eight
//! particles at a time.

use super::AvParams;
use crate::sph::logexp;

/// The shear limiter ξ ∈ [0, 1] from ∇·v and |∇×v|² (0 where both vanish).
#[inline]
pub fn limiter(div_v: f64, curl2: f64) -> f64 {
    let d2 = div_v * div_v;
    if d2 + curl2 > 0.0 {
        d2 / (d2 + curl2)
    } else {
        0.0
    }
}

/// Δt/τ_i = Δt C c_i/h, the exponent of the decay over a step.
#[inline]
pub fn decay_exponent(p: &AvParams, c: f64, dt: f64) -> f64 {
    let tau = p.h / (p.decay * c);
    dt / tau
}

/// What the switch reads of one particle for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inputs {
    /// α_i before the step.
    pub alpha: f64,
    /// ∇·v_i over the step.
    pub div_v: f64,
    /// d(∇·v_i)/dt (0 on a run's first step).
    pub ddiv_dt: f64,
    /// |∇×v_i|² (the limiter's last sum).
    pub curl2: f64,
    /// The sound speed c_i.
    pub c: f64,
}

/// α after a step of `dt`.
#[inline]
pub fn step(p: &AvParams, s: Inputs, dt: f64) -> f64 {
    let decay = (-decay_exponent(p, s.c, dt)).exp();
    step_with_decay(p, s, decay)
}

/// [`step`] with its decay factor e^{−Δt/τ} given (the engine's batch forms it
/// eight particles at a time, `logexp.rs`). No branch the compiler cannot turn into
/// a select.
#[inline(always)]
pub fn step_with_decay(p: &AvParams, s: Inputs, decay: f64) -> f64 {
    let a = limiter(s.div_v, s.curl2) * (-s.ddiv_dt).max(0.0);
    let h2a = p.h * p.h * a;
    let loc = (p.alpha_max * h2a / (s.c * s.c + h2a)).max(p.alpha_min);
    if s.alpha < loc {
        loc
    } else {
        loc + (s.alpha - loc) * decay
    }
}

/// e^{−Δt/τ_i} of every particle of a chunk into `out` from the sound speeds `c`:
/// by the series of `logexp.rs`, and by the standard library for exponents beyond
/// its range (Δt/τ > 1/16, far above a stable step's).
pub fn decays(p: &AvParams, c: &[f64], dt: f64, out: &mut [f64]) {
    let n = out.len();
    let c = &c[..n];
    let mut outside = 0usize;
    for i in 0..n {
        let y = decay_exponent(p, c[i], dt);
        out[i] = logexp::exp_neg(y);
        outside += usize::from(!logexp::exp_neg_in_range(y));
    }
    if outside > 0 {
        for i in 0..n {
            let y = decay_exponent(p, c[i], dt);
            if !logexp::exp_neg_in_range(y) {
                out[i] = (-y).exp();
            }
        }
    }
}
