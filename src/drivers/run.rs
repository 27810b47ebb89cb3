//! The `run` driver: steps a simulation to its end time and writes JSON lines —
//! a `header`, `diag` records at the scene's output interval, and a `summary` —
//! to any writer. A closed pipe ends the run quietly; an instability writes the
//! diagnostics it has, an `error` record and the summary before it is returned.

use crate::buildinfo::build_info;
use crate::error::Unstable;
use crate::scene::Resolved;
use crate::sph::decomposed::Decomposed;
use crate::sph::diagnostics::Diagnostics;
use crate::sph::engine::Simulation;
use crate::sph::transport::Transport;
use serde_json::json;
use std::borrow::Cow;
use std::io::{self, Write};
use std::time::Instant;

#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Threads of the rayon pool the run used (recorded in the header).
    pub threads: usize,
    /// Add a wall-time split by phase to the summary.
    pub timing: bool,
    /// Domains the run is split into (`sph/decomposed.rs`; 0 or 1: none), recorded
    /// in the header when more than one.
    pub domains: usize,
}

/// What the driver steps: one engine, or the domains of a decomposed run (one
/// process's share of them under MPI; then every method is collective and only
/// process 0 sees the whole state).
pub trait Stepper {
    fn step(&mut self) -> Result<(), Unstable>;
    /// (t, steps so far).
    fn clock(&self) -> (f64, u64);
    /// The whole run's state, on the process that writes (`None` elsewhere).
    fn whole(&mut self) -> Option<Cow<'_, Simulation>>;
    /// Whether any process says `stop` (its output closed).
    fn any(&mut self, stop: bool) -> bool;
    /// Extra summary fields (the decomposition's communication).
    fn summary(&self) -> Option<serde_json::Value> {
        None
    }
}

impl Stepper for Simulation {
    fn step(&mut self) -> Result<(), Unstable> {
        Simulation::step(self)
    }
    fn clock(&self) -> (f64, u64) {
        (self.t, self.step)
    }
    fn whole(&mut self) -> Option<Cow<'_, Simulation>> {
        Some(Cow::Borrowed(self))
    }
    fn any(&mut self, stop: bool) -> bool {
        stop
    }
}

impl<T: Transport> Stepper for Decomposed<T> {
    fn step(&mut self) -> Result<(), Unstable> {
        Decomposed::step(self)
    }
    fn clock(&self) -> (f64, u64) {
        (self.t, self.step)
    }
    fn whole(&mut self) -> Option<Cow<'_, Simulation>> {
        Decomposed::whole(self).map(Cow::Owned)
    }
    fn any(&mut self, stop: bool) -> bool {
        Decomposed::any(self, stop)
    }
    fn summary(&self) -> Option<serde_json::Value> {
        Some(decomposition_record(self))
    }
}

/// The summary's `decomposition` record of a split run (`run` and `stream`).
pub fn decomposition_record<T: Transport>(d: &Decomposed<T>) -> serde_json::Value {
    json!({
        "domains": d.ranks(),
        "resplits": d.resplits,
        "cuts": d.cuts(),
        "rebalances": d.rebalances,
        "rebalances_refused": d.rebalances_refused,
        "owned": d.owned_ids().iter().map(Vec::len).collect::<Vec<_>>(),
        "ghosts": d.ghost_counts(),
        "balance": d.balance(),
        "pair_candidates": d.pair_candidates(),
        "pair_passes_s": d.pair_time().iter().map(|t| t.as_secs_f64()).collect::<Vec<_>>(),
        "exchanged_values": d.exchanged_values,
        "migrated_values": d.migrated_values,
        "communication_s": d.comm_time.as_secs_f64(),
        "what": "per process: owned particles and ghosts of its domains now, the candidate pairs of their neighbour lists now and the wall time of their density and force passes; f64 values its domains sent to other domains (ghost fields, migrating particles) and wall time in the transport's collectives, since this process started (a resumed run: this leg)",
    })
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
        "forcing": cfg.forcing.map(|(fc, fr)| match cfg.forcing_control.constant_power_from() {
            None => json!({"fc": fc, "fr": fr}),
            Some(t) => json!({"fc": fc, "fr": fr, "constant_power_from": t}),
        }),
        "v_rms_estimate": cfg.v_rms_estimate,
        "pilot": cfg.pilot,
        "mach_pilot": cfg.mach_pilot,
        "dt_probe": cfg.dt_probe.map(|p| json!({
            "fixed_dt": p.fixed_dt, "min_adaptive_dt": p.min_adaptive_dt, "factor": p.factor,
            "probe_until": p.t_until, "probe_steps": p.steps,
            "mean_adaptive_dt": p.mean_adaptive_dt, "steps_ratio": p.steps_ratio(),
            "steps_ratio_definition": "the run's steps at fixed_dt over those at its adaptive Δt, estimated as mean_adaptive_dt (the probe's second half) / fixed_dt",
            "why": "the scene's Δt is adaptive and the stream needs a fixed one (the structure stages' lags, an ensemble's lock step, or the Mach pilot's shared steps)",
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
    run_with(cfg, opts, Simulation::new(cfg), out)
}

/// Runs `stepper` (started from `cfg`'s initial state) to `cfg`'s end, writing
/// JSON lines to `out` on the process that sees the whole state.
pub fn run_with<S: Stepper>(
    cfg: &Resolved,
    opts: &RunOptions,
    mut stepper: S,
    out: &mut dyn Write,
) -> io::Result<RunEnd> {
    let mut out = Guarded { out, failed: None };
    let end = run_inner(cfg, opts, &mut stepper, &mut out);
    match (out.failed, end) {
        (Some(e), _) if closed(&e) => Ok(RunEnd::OutputClosed),
        (Some(e), _) => Err(e),
        (None, end) => Ok(end),
    }
}

/// The output, remembering its first failure (the run then stops at the next
/// record, together with every process).
struct Guarded<'a> {
    out: &'a mut dyn Write,
    failed: Option<io::Error>,
}

impl Guarded<'_> {
    fn emit(&mut self, v: &serde_json::Value) {
        if self.failed.is_none() {
            if let Err(e) = emit(self.out, v) {
                self.failed = Some(e);
            }
        }
    }
}

fn run_inner<S: Stepper>(
    cfg: &Resolved,
    opts: &RunOptions,
    stepper: &mut S,
    out: &mut Guarded,
) -> RunEnd {
    let wall = Instant::now();
    let mut head = header(cfg, opts);
    if opts.domains > 1 {
        head["domains"] = json!(opts.domains);
    }
    // Time in the diagnostics records (with a decomposed run's gathers), the first
    // and the last included.
    let mut diag_time = std::time::Duration::ZERO;
    let t0 = Instant::now();
    if let Some(w) = stepper.whole() {
        out.emit(&head);
        out.emit(&serde_json::to_value(Diagnostics::of(&w)).expect("serialise"));
    }
    diag_time += t0.elapsed();
    let every_steps = cfg.scene.output.every_steps;
    let every_time = cfg.scene.output.every_time.or(if every_steps.is_none() {
        Some(cfg.t_end / 50.0)
    } else {
        None
    });
    let mut next_t = every_time.unwrap_or(f64::INFINITY);
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    let mut end = RunEnd::Completed;
    let mut last_diag_step = 0;
    loop {
        let (t, step) = stepper.clock();
        if !(t < cfg.t_end && step < max_steps) {
            break;
        }
        if let Err(u) = stepper.step() {
            end = RunEnd::Unstable(u);
            break;
        }
        let (t, step) = stepper.clock();
        let due_steps = every_steps.is_some_and(|k| step.is_multiple_of(k));
        let due_time = t >= next_t;
        if due_steps || due_time {
            if due_time {
                let dt_out = every_time.expect("due_time implies every_time");
                while next_t <= t {
                    next_t += dt_out;
                }
            }
            let t0 = Instant::now();
            if let Some(w) = stepper.whole() {
                let d = Diagnostics::of(&w);
                diag_time += t0.elapsed();
                out.emit(&serde_json::to_value(d).expect("serialise"));
            }
            last_diag_step = step;
            if stepper.any(out.failed.is_some()) {
                return RunEnd::OutputClosed;
            }
        }
    }
    let (_, steps) = stepper.clock();
    let extra = stepper.summary();
    let t0 = Instant::now();
    let Some(sim) = stepper.whole() else {
        return end;
    };
    let final_diag = Diagnostics::of(&sim);
    diag_time += t0.elapsed();
    if last_diag_step != sim.step {
        out.emit(&serde_json::to_value(&final_diag).expect("serialise"));
    }
    if let RunEnd::Unstable(u) = &end {
        out.emit(
            &json!({"record": "error", "step": u.step, "t": u.time, "message": u.to_string()}),
        );
    }
    let secs = wall.elapsed().as_secs_f64();
    let mut summary = json!({
        "record": "summary",
        "status": match end { RunEnd::Completed => "completed", _ => "unstable" },
        "steps": steps,
        "t": sim.t,
        "t_end": cfg.t_end,
        "wall_s": secs,
        "particle_steps_per_s": (steps as f64 * cfg.n_particles as f64) / secs,
        "final": final_diag,
        "cs_final": sim.eos.cs,
        "mach_control": sim.mach,
        // The share of Σ|v|² beyond a least-squares fit of the |k| ≤ 3 and |k| ≤ 6 modes
        // at the final state (`sph/large_scale_fit.rs`; outside wall_s).
        "residual_beyond_k3": crate::sph::large_scale_fit::residual_share(&sim.p.x, &sim.p.v, cfg.l, 3),
        "residual_beyond_k6": crate::sph::large_scale_fit::residual_share(&sim.p.x, &sim.p.v, cfg.l, 6),
    });
    if let Some(x) = extra {
        summary["decomposition"] = x;
    }
    if opts.timing {
        // A decomposed run's phases are process 0's, over the domains it holds.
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
    out.emit(&summary);
    end
}
