//! The fixed time step a `stream` picks by itself when its scene's Δt is adaptive and
//! a stage needs fixed lags (the structure functions: a lag of k frames is a fixed τ
//! only with a fixed Δt).
//!
//! Rule (the one `reproduce` has used since it was written): run the scene with its
//! adaptive Δt over the first quarter of the run, take the smallest Δt of that
//! probe's second half (the flow has left the lattice start and its velocities and
//! densities are those of the developing state), and use half of it. The probe is a
//! separate simulation (the run itself starts from t = 0 with the fixed Δt); its cost
//! is about a quarter of the run's at the adaptive Δt. The choice is recorded in the
//! stream's header (`dt_probe`) with how to override it (`--set time.fixed_dt=…`) and
//! what it costs: the run's steps at the fixed Δt over those at the adaptive one,
//! estimated as the probe's mean adaptive Δt over its second half ÷ the fixed Δt
//! (`steps_ratio`, ≥ 2; [`cost_note`] says it at start). A stream that names no lags
//! bins them in simulated time instead and needs no probe (`stream/options.rs`,
//! `default_lag_times`).

use crate::error::Unstable;
pub use crate::scene::calibration::DtProbe;
use crate::scene::Resolved;
use crate::sph::engine::Simulation;

/// Fraction of the probe's smallest Δt that is used.
pub const FACTOR: f64 = 0.5;

/// Runs the probe on `cfg` (its own simulation, not the run's).
pub fn probe(cfg: &Resolved) -> Result<DtProbe, Unstable> {
    let mut sim = Simulation::new(cfg);
    let t_until = 0.25 * cfg.t_end;
    let mut min_dt = f64::INFINITY;
    let (mut span, mut late_steps) = (0.0, 0u64);
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    while sim.t < t_until && sim.step < max_steps {
        sim.step()?;
        if sim.t > 0.5 * t_until {
            min_dt = min_dt.min(sim.last_dt);
            span += sim.last_dt;
            late_steps += 1;
        }
    }
    if !min_dt.is_finite() {
        // A probe cut short by `max_steps` before its second half.
        min_dt = sim.last_dt;
        (span, late_steps) = (sim.last_dt, 1);
    }
    Ok(DtProbe {
        fixed_dt: FACTOR * min_dt,
        min_adaptive_dt: min_dt,
        factor: FACTOR,
        t_until,
        steps: sim.step,
        mean_adaptive_dt: span / late_steps as f64,
    })
}

/// Whether a stream with these stages needs a fixed Δt.
pub fn stages_need_fixed_dt(stages: &[String]) -> bool {
    stages
        .iter()
        .any(|s| s == "structure" || s == "structure-unforced")
}

/// What a fixed Δt costs, said at the start of a stream: the fixed Δt, why it is
/// fixed, the run's steps against the adaptive run's (an estimate from the probe's
/// second half, t ∈ [t_end/8, t_end/4]: +11% on an 8-T_D scene, more on shorter runs,
/// whose probe ends before the flow has developed), the probe's own steps, and `hint`.
pub fn cost_note(p: &DtProbe, why: &str, hint: &str, t_end: f64) -> String {
    let fixed_steps = (t_end / p.fixed_dt).ceil();
    let adaptive_steps = (t_end / p.mean_adaptive_dt).ceil();
    format!(
        "Δt fixed at {:.4} ({} × the probe's smallest adaptive Δt) for {why}: ≈ {:.1}× the steps of the adaptive run (≈ {fixed_steps:.0} against ≈ {adaptive_steps:.0}, from the adaptive Δt over the probe's second half, {:.4}), plus the probe's {} steps{hint}",
        p.fixed_dt,
        p.factor,
        p.steps_ratio(),
        p.mean_adaptive_dt,
        p.steps
    )
}
