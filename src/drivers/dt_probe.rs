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
//! stream's header (`dt_probe`) with how to override it (`--set time.fixed_dt=…`).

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
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    while sim.t < t_until && sim.step < max_steps {
        sim.step()?;
        if sim.t > 0.5 * t_until {
            min_dt = min_dt.min(sim.last_dt);
        }
    }
    if !min_dt.is_finite() {
        // A probe cut short by `max_steps` before its second half.
        min_dt = sim.last_dt;
    }
    Ok(DtProbe {
        fixed_dt: FACTOR * min_dt,
        min_adaptive_dt: min_dt,
        factor: FACTOR,
        t_until,
        steps: sim.step,
    })
}

/// Whether a stream with these stages needs a fixed Δt.
pub fn stages_need_fixed_dt(stages: &[String]) -> bool {
    stages
        .iter()
        .any(|s| s == "structure" || s == "structure-unforced")
}
