//! Pilot run for a target Mach number: c_s = v′/Ma needs v′ of the forced state,
//! which is not known in advance. Without a pilot, v′ is the dimensional estimate
//! (ε0 L)^(1/3). With `eos.pilot_dynamical_times = k`, the scene is first run at
//! `pilot_n`³ particles (default n/2) for k estimated dynamical times, v′ is averaged
//! over the second half of the pilot, and the real run uses c_s = v′_pilot / Ma (and
//! T_D = L/(2v′_pilot) for `time.dynamical_times`). The pilot and its result are
//! recorded in the run header (`pilot`).

use crate::error::Unstable;
pub use crate::scene::calibration::PilotReport;
use crate::scene::{Resolved, BOX};
use crate::sph::diagnostics::Diagnostics;
use crate::sph::engine::Simulation;

/// Runs the pilot when the scene asks for one; returns the scene to run.
pub fn calibrate(cfg: &Resolved) -> Result<Resolved, Unstable> {
    let eos = &cfg.scene.eos;
    let (Some(td), Some(ma), Some(v_est)) = (
        eos.pilot_dynamical_times,
        eos.target_mach,
        cfg.v_rms_estimate,
    ) else {
        return Ok(cfg.clone());
    };
    let kappa = cfg.scene.particles.kappa;
    let n = eos
        .pilot_n
        .unwrap_or_else(|| (cfg.n / 2).max((2.0 * kappa).floor() as usize + 1));
    let mut scene = cfg.scene.clone();
    scene.particles.n = n;
    scene.eos.pilot_dynamical_times = None;
    scene.time.dynamical_times = None;
    scene.time.end = Some(td * BOX / (2.0 * v_est));
    scene.time.max_steps = None;
    let pilot_cfg = scene.resolve().map_err(|e| Unstable {
        step: 0,
        time: 0.0,
        what: format!("pilot scene: {e}"),
    })?;
    let mut sim = Simulation::new(&pilot_cfg);
    let half = 0.5 * pilot_cfg.t_end;
    let (mut sum, mut k) = (0.0, 0.0);
    while sim.t < pilot_cfg.t_end {
        sim.step().map_err(|u| Unstable {
            what: format!("pilot run: {}", u.what),
            ..u
        })?;
        if sim.t >= half {
            sum += Diagnostics::bulk(&sim).v_rms;
            k += 1.0;
        }
    }
    let v = sum / k;
    let report = PilotReport {
        n,
        t_end: pilot_cfg.t_end,
        steps: sim.step,
        v_rms_estimate: v_est,
        v_rms_pilot: v,
        cs: v / ma,
    };
    Ok(apply(cfg, &report))
}

/// The scene as calibrated by a pilot's result (also how a resumed run gets the
/// calibration back without running the pilot again).
pub fn apply(cfg: &Resolved, report: &PilotReport) -> Resolved {
    let v = report.v_rms_pilot;
    let mut out = cfg.clone();
    out.cs = report.cs;
    out.v_rms_estimate = Some(v);
    if let Some(td_run) = cfg.scene.time.dynamical_times {
        out.t_end = td_run * BOX / (2.0 * v);
    }
    out.pilot = Some(report.clone());
    out
}
