//! The `run` driver: steps a simulation to its end time and writes JSON lines —
//! a `header`, `diag` records at the scene's output interval, and a `summary` —
//! to any writer. A closed pipe ends the run quietly; an instability writes the
//! diagnostics it has, an `error` record and the summary before it is returned.

use crate::buildinfo::build_info;
use crate::error::Unstable;
use crate::scene::Resolved;
use crate::sph::diagnostics::Diagnostics;
use crate::sph::engine::Simulation;
use serde_json::json;
use std::io::{self, Write};
use std::time::Instant;

#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Threads of the rayon pool the run used (recorded in the header).
    pub threads: usize,
    /// Add a wall-time split by phase to the summary.
    pub timing: bool,
}

/// How a run ended.
#[derive(Debug)]
pub enum RunEnd {
    Completed,
    /// The reader of the output went away (e.g. `| head`).
    OutputClosed,
    Unstable(Unstable),
}

/// Writes one JSON record and a newline, flushed.
fn emit(out: &mut dyn Write, v: &serde_json::Value) -> io::Result<()> {
    let mut line = serde_json::to_vec(v).expect("JSON values serialise");
    line.push(b'\n');
    out.write_all(&line)?;
    out.flush()
}

fn closed(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::BrokenPipe
}

/// The header record: the resolved scene, its effects and the build.
pub fn header(cfg: &Resolved, opts: &RunOptions) -> serde_json::Value {
    json!({
        "record": "header",
        "scene": cfg.scene,
        "effects": cfg.effects.list(),
        "n_particles": cfg.n_particles,
        "dx": cfg.dx,
        "h": cfg.h,
        "mass": cfg.mass,
        "cs": cfg.cs,
        "nu": cfg.nu,
        "forcing": cfg.forcing.map(|(fc, fr)| json!({"fc": fc, "fr": fr})),
        "v_rms_estimate": cfg.v_rms_estimate,
        "pilot": cfg.pilot,
        "dt_probe": cfg.dt_probe.map(|p| json!({
            "fixed_dt": p.fixed_dt, "min_adaptive_dt": p.min_adaptive_dt, "factor": p.factor,
            "probe_until": p.t_until, "probe_steps": p.steps,
            "why": "the scene's Δt is adaptive and the structure stages need fixed lags",
            "override": format!("--set time.fixed_dt={:.6e}", p.fixed_dt),
        })),
        "mach_control": cfg.mach_control().map(|m| json!({
            "target": m.target, "interval": m.interval, "until": m.until, "memory": m.memory,
            "cs_initial": m.cs,
            "rule": "at each interval end c_s = sqrt(<v'^2> over the last `memory`)/Ma_target; frozen at `until`",
        })),
        "t_end": cfg.t_end,
        "seed": cfg.scene.seed,
        "threads": opts.threads,
        "build": build_info(),
    })
}

/// Runs `cfg` to its end, writing JSON lines to `out`.
pub fn run(cfg: &Resolved, opts: &RunOptions, out: &mut dyn Write) -> io::Result<RunEnd> {
    match run_inner(cfg, opts, out) {
        Err(e) if closed(&e) => Ok(RunEnd::OutputClosed),
        r => r,
    }
}

fn run_inner(cfg: &Resolved, opts: &RunOptions, out: &mut dyn Write) -> io::Result<RunEnd> {
    let wall = Instant::now();
    emit(out, &header(cfg, opts))?;
    let mut sim = Simulation::new(cfg);
    let every_steps = cfg.scene.output.every_steps;
    let every_time = cfg.scene.output.every_time.or(if every_steps.is_none() {
        Some(cfg.t_end / 50.0)
    } else {
        None
    });
    let mut next_t = every_time.unwrap_or(f64::INFINITY);
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    emit(
        out,
        &serde_json::to_value(Diagnostics::of(&sim)).expect("serialise"),
    )?;
    let mut diag_time = std::time::Duration::ZERO;
    let mut end = RunEnd::Completed;
    let mut last_diag_step = 0;
    while sim.t < cfg.t_end && sim.step < max_steps {
        if let Err(u) = sim.step() {
            end = RunEnd::Unstable(u);
            break;
        }
        let due_steps = every_steps.is_some_and(|k| sim.step.is_multiple_of(k));
        let due_time = sim.t >= next_t;
        if due_steps || due_time {
            if due_time {
                let dt_out = every_time.expect("due_time implies every_time");
                while next_t <= sim.t {
                    next_t += dt_out;
                }
            }
            let t = Instant::now();
            let d = Diagnostics::of(&sim);
            diag_time += t.elapsed();
            emit(out, &serde_json::to_value(d).expect("serialise"))?;
            last_diag_step = sim.step;
        }
    }
    let final_diag = Diagnostics::of(&sim);
    if last_diag_step != sim.step {
        emit(out, &serde_json::to_value(&final_diag).expect("serialise"))?;
    }
    if let RunEnd::Unstable(u) = &end {
        emit(
            out,
            &json!({"record": "error", "step": u.step, "t": u.time, "message": u.to_string()}),
        )?;
    }
    let secs = wall.elapsed().as_secs_f64();
    let mut summary = json!({
        "record": "summary",
        "status": match end { RunEnd::Completed => "completed", _ => "unstable" },
        "steps": sim.step,
        "t": sim.t,
        "t_end": cfg.t_end,
        "wall_s": secs,
        "particle_steps_per_s": (sim.step as f64 * cfg.n_particles as f64) / secs,
        "final": final_diag,
        "cs_final": sim.eos.cs,
        "mach_control": sim.mach,
        // The share of Σ|v|² beyond a least-squares fit of the |k| ≤ 3 modes at the final
        // state (`sph/large_scale_fit.rs`; outside wall_s).
        "residual_beyond_k3": crate::sph::large_scale_fit::residual_share(&sim.p.x, &sim.p.v, cfg.l, 3),
    });
    if opts.timing {
        let tm = &sim.timers;
        summary["timing_s"] = json!({
            "neighbours": tm.neighbours.as_secs_f64(),
            "density": tm.density.as_secs_f64(),
            "forces": tm.forces.as_secs_f64(),
            "forcing": tm.forcing.as_secs_f64(),
            "integrate": tm.integrate.as_secs_f64(),
            "diagnostics": diag_time.as_secs_f64(),
            "total": secs,
        });
    }
    emit(out, &summary)?;
    Ok(end)
}
