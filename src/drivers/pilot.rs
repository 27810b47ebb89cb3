//! Pilot run for a target Mach number: c_s = v′/Ma needs v′ of the forced state,
//! which is not known in advance. Without a pilot, v′ is the dimensional estimate
//! (ε0 L)^(1/3). With `eos.pilot_dynamical_times = k`, the scene is first run at
//! `pilot_n`³ particles (default n/2) for k estimated dynamical times, v′ is averaged
//! over the second half of the pilot, and the real run uses c_s = v′_pilot / Ma (and
//! T_D = L/(2v′_pilot) for `time.dynamical_times`). The pilot and its result are
//! recorded in the run header (`pilot`).
//!
//! **Mach pilot** (`eos.mach_pilot = true`, with `target_mach`, `mach_control_until`
//! and a fixed Δt): the Mach control freezes c_s from v′ of the spin-up, and the mean
//! Ma over the window after it then misses the target by the window's own E_k swing —
//! 12% between seeds at 32³ Ma 10 (docs/artificial-viscosity.md). That swing is set by
//! the forcing history: Kida–Orszag draws its coefficients per step from the seed, so
//! the same seed and Δt give the same forcing at any resolution, and the window-mean Ma
//! at 16³ follows the 32³ one (Ma 12.02 / 10.93 / 9.80 against 12.34 / 10.97 / 9.62 for
//! seeds 1–3, Δt 0.00906). So the scene is first run at `pilot_n`³ (default n/2 but no
//! coarser than 16³, `Resolved::mach_pilot_n`: an eighth of the particles at the same
//! steps from 32³ on) to the run's end with the same control;
//! its window mean Ma_p (time-weighted, from the freeze to the end) gives the run's
//! control target T²/Ma_p, and c_s scaled alike, so that T_D and the control's times
//! are unchanged. Needs a fixed Δt (an adaptive Δt differs between resolutions, and
//! with it the forcing); `stream` fixes one by its probe first. Recorded in the
//! header (`mach_pilot`) and the run directory. An ensemble (`stream --ensemble K`)
//! runs K pilots, its members' seeds in lock step with one shared control, and aims
//! by their mean ([`mach_pilot_ensemble`]; `members` in the report).

use crate::drivers::progress::Progress;
use crate::drivers::stream::member_scenes;
use crate::error::Unstable;
pub use crate::scene::calibration::{MachPilot, PilotReport};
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
    let n = cfg.pilot_n();
    let pilot_cfg = pilot_scene(cfg, n, td * BOX / (2.0 * v_est)).map_err(|e| Unstable {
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

/// The scene of a pilot run: `cfg`'s at `n`³, ending at `t_end` (no step limit),
/// asking for no pilot itself.
fn pilot_scene(cfg: &Resolved, n: usize, t_end: f64) -> Result<Resolved, crate::error::SceneError> {
    let mut scene = cfg.scene.clone();
    scene.particles.n = n;
    scene.eos.pilot_dynamical_times = None;
    scene.eos.mach_pilot = false;
    scene.time.dynamical_times = None;
    scene.time.end = Some(t_end);
    scene.time.max_steps = None;
    scene.resolve()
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

/// One step of every member, the members side by side on the thread pool (a small
/// pilot's own step keeps two threads half idle): each member's step is the same
/// whatever the thread count, so this is the members stepped one after another, bit
/// for bit. The first unstable member in member order is the error.
fn step_members(sims: &mut [Simulation]) -> Result<(), Unstable> {
    use rayon::prelude::*;
    let results: Vec<Result<(), Unstable>> = sims.par_iter_mut().map(|s| s.step()).collect();
    results.into_iter().collect()
}

/// Why a Mach pilot could not run.
#[derive(Debug, thiserror::Error)]
pub enum MachPilotError {
    #[error("eos.mach_pilot needs a fixed Δt (the pilot shares the run's forcing history only at the same steps): set time.fixed_dt, or use `stream`, which fixes one by a probe")]
    NeedsFixedDt,
    #[error("the Mach pilot's scene at {n}³: {what}")]
    Scene { n: usize, what: String },
    #[error("the Mach pilot at {n}³: {source}")]
    Unstable { n: usize, source: Unstable },
    #[error("the Mach pilot at {n}³ reached no window after the Mach control's freeze and the statistics' start (t_end {t_end})")]
    NoWindow { n: usize, t_end: f64 },
}

/// Runs the Mach pilot when the scene asks for one (`eos.mach_pilot`); returns the
/// scene to run, its control aimed (see the module header). Its window is the
/// statistics window: from the Mach control's freeze, or from `from` when later (a
/// stream's `--start T`; with `--start auto` the window's start is not known before
/// the run, and the pilot averages from the freeze).
pub fn mach_pilot(cfg: &Resolved, from: f64) -> Result<Resolved, MachPilotError> {
    mach_pilot_ensemble(cfg, from, 1)
}

/// The Mach pilot of a K-member ensemble (`stream --ensemble K`): K pilots with the
/// members' seeds ([`member_scenes`]) step in lock step with one Mach control fed
/// their mean v′², as the members will (`stream/ensemble.rs`), and Ma_p is the
/// members' mean Ma over the window. The members' own swings average out over √K
/// already; what the shared control still misses — the members' mean swing between
/// the freeze and the window (+6% at 32³ Ma 10 with 8 members at Δt/2) — is what the
/// pilot aims at. K = 1 is the single run's pilot, step for step.
pub fn mach_pilot_ensemble(
    cfg: &Resolved,
    from: f64,
    k: usize,
) -> Result<Resolved, MachPilotError> {
    mach_pilot_with_progress(cfg, from, k, &Progress::silent())
}

/// [`mach_pilot_ensemble`] drawing its steps on `progress` (the CLI's bar: the pilot
/// runs to the run's end at an eighth of its particles, minutes at 32³ and above).
pub fn mach_pilot_with_progress(
    cfg: &Resolved,
    from: f64,
    k: usize,
    progress: &Progress,
) -> Result<Resolved, MachPilotError> {
    let eos = &cfg.scene.eos;
    let (true, Some(target)) = (eos.mach_pilot, eos.target_mach) else {
        return Ok(cfg.clone());
    };
    let Some(fixed_dt) = cfg.scene.time.fixed_dt else {
        return Err(MachPilotError::NeedsFixedDt);
    };
    let n = cfg.mach_pilot_n();
    let pilot_cfg = pilot_scene(cfg, n, cfg.t_end).map_err(|e| MachPilotError::Scene {
        n,
        what: e.to_string(),
    })?;
    let k = k.max(1);
    let mut sims: Vec<Simulation> = member_scenes(&pilot_cfg, k)
        .iter()
        .map(Simulation::new)
        .collect();
    if k > 1 {
        sims.iter_mut().for_each(|s| s.shared_mach = true);
    }
    let (mut sum, mut span, mut start) = (0.0, 0.0, None);
    while sims[0].t < pilot_cfg.t_end {
        step_members(&mut sims).map_err(|u| {
            progress.finish();
            MachPilotError::Unstable { n, source: u }
        })?;
        if k > 1 {
            share_mach(&mut sims);
        }
        let sim = &sims[0];
        progress.update(sim.step, sim.t, sim.last_dt, None);
        if !sim.mach_control_active() && sim.t > from {
            start.get_or_insert((sim.t - sim.last_dt).max(from));
            let mach = sims.iter().map(|s| Diagnostics::bulk(s).mach).sum::<f64>() / k as f64;
            sum += mach * sim.last_dt;
            span += sim.last_dt;
        }
    }
    progress.finish();
    let sim = &sims[0];
    let (Some(t0), true) = (start, span > 0.0) else {
        return Err(MachPilotError::NoWindow {
            n,
            t_end: pilot_cfg.t_end,
        });
    };
    let mach_window = sum / span;
    let report = MachPilot {
        n,
        steps: sim.step,
        fixed_dt,
        window: [t0, sim.t],
        mach_window,
        target,
        control_target: target * target / mach_window,
        members: k,
    };
    Ok(apply_mach(cfg, &report))
}

/// Feeds every pilot's Mach control the members' mean v′², summed in member order
/// (as the ensemble's `share_mach`), while it is active.
fn share_mach(sims: &mut [Simulation]) {
    let v2: Option<Vec<f64>> = sims.iter_mut().map(|s| s.mach_v2()).collect();
    if let Some(v2) = v2 {
        let mean = v2.iter().fold(0.0, |a, &b| a + b) / sims.len() as f64;
        sims.iter_mut().for_each(|s| s.apply_shared_mach(mean));
    }
}

/// The scene with its Mach control aimed by a Mach pilot's result: the control's
/// target and c_s scaled by control_target/target (so v′_est = c_s × target, T_D and
/// the control's times stay), the report recorded. Also how a resumed run gets it
/// back without running the pilot again.
pub fn apply_mach(cfg: &Resolved, report: &MachPilot) -> Resolved {
    let mut out = cfg.clone();
    out.cs = cfg.cs * report.target / report.control_target;
    out.mach_pilot = Some(report.clone());
    out
}
