//! The `stream` driver: runs a scene and feeds every `stride`-th step, as a frame,
//! to the requested online stages; writes JSON lines — a `header`, `stats` records
//! (one per stage) every `every` frames, and a `summary` with the final reports and
//! the time the simulation waited on each stage.

use crate::buildinfo::build_info;
use crate::diagnostics::Diagnostics;
use crate::pipeline::{Frame, Mode, Needs, Pipeline, Stage};
use crate::recorded::Recorded;
use crate::scene::Resolved;
use crate::sph::engine::Simulation;
use crate::stats::acceleration::AccelerationStats;
use crate::stats::density::DensityStats;
use crate::stats::global::GlobalStats;
use crate::stats::spectrum::Spectrum;
use crate::stats::structure::StructureFunctions;
use serde_json::{json, Value};
use std::io::{self, Write};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct StreamOptions {
    pub stages: Vec<String>,
    /// Lags in frames.
    pub lags: Vec<usize>,
    pub stride: u64,
    /// Report interval: every this many frames, or (if set) this much simulated time,
    /// or this many wall-clock seconds.
    pub every: u64,
    pub every_time: Option<f64>,
    pub every_wall: Option<f64>,
    pub mode: Mode,
    pub threads: usize,
    pub batch: usize,
    /// Simulated time from which frames are fed to the stages (the stationary
    /// window); earlier steps only advance the flow.
    pub start: f64,
    /// Start feeding frames when the E_k detector finds the flow stationary.
    pub start_auto: bool,
    /// Spectrum: transform every this many frames, on an n_g³ grid (default n), and fit
    /// the slope over [k_min, k_max] (default [2, n/3]).
    pub spectrum_every: u64,
    pub spectrum_grid: Option<usize>,
    pub spectrum_fit: Option<(f64, f64)>,
    /// Structure functions: history depth D per layer (see `stats/structure.rs`);
    /// None: the largest D ≤ 64 (halving) whose history fits `HISTORY_BUDGET`.
    pub history_depth: Option<usize>,
}

/// Parses `--lags`: a comma list (`1,2,4`) or `log:MIN:MAX:COUNT` (log-spaced,
/// rounded to whole frames, deduplicated).
pub fn parse_lags(s: &str) -> Result<Vec<usize>, String> {
    let bad = |m: &str| format!("invalid value for `--lags`: {s}; {m}");
    if let Some(rest) = s.strip_prefix("log:") {
        let parts: Vec<&str> = rest.split(':').collect();
        if parts.len() != 3 {
            return Err(bad("expected log:MIN:MAX:COUNT"));
        }
        let lo: usize = parts[0]
            .parse()
            .map_err(|_| bad("MIN must be a whole number ≥ 1"))?;
        let hi: usize = parts[1]
            .parse()
            .map_err(|_| bad("MAX must be a whole number"))?;
        let k: usize = parts[2]
            .parse()
            .map_err(|_| bad("COUNT must be a whole number ≥ 2"))?;
        if lo == 0 || hi < lo || k < 2 {
            return Err(bad("need 1 ≤ MIN ≤ MAX and COUNT ≥ 2"));
        }
        let mut v: Vec<usize> = (0..k)
            .map(|i| {
                let f = (lo as f64).ln() + (hi as f64 / lo as f64).ln() * i as f64 / (k - 1) as f64;
                f.exp().round() as usize
            })
            .collect();
        v.dedup();
        return Ok(v);
    }
    let v: Result<Vec<usize>, _> = s.split(',').map(|p| p.trim().parse::<usize>()).collect();
    let v = v.map_err(|_| bad("expected whole numbers of frames like 1,2,4 or log:1:100:12"))?;
    if v.is_empty() || v.contains(&0) {
        return Err(bad("every lag must be ≥ 1 frame"));
    }
    Ok(v)
}

/// E_k averaged over consecutive windows of `window` frames: stationary at the end
/// of the first window whose mean differs from the previous one's by less than 5%
/// (the same rule as the global stage's `stationary_since`).
pub struct StationarityDetector {
    window: usize,
    sum: f64,
    n: usize,
    prev: Option<f64>,
}

impl StationarityDetector {
    pub fn new(window: usize) -> Self {
        StationarityDetector {
            window: window.max(1),
            sum: 0.0,
            n: 0,
            prev: None,
        }
    }

    /// Takes E_k at time t; returns t once the flow is stationary.
    pub fn push(&mut self, t: f64, e_kin: f64) -> Option<f64> {
        self.sum += e_kin;
        self.n += 1;
        if self.n < self.window {
            return None;
        }
        let m = self.sum / self.n as f64;
        self.sum = 0.0;
        self.n = 0;
        let stationary = self.prev.is_some_and(|p| (m - p).abs() < 0.05 * p.abs());
        self.prev = Some(m);
        stationary.then_some(t)
    }
}

/// Memory the structure-function history may take when its depth is automatic.
pub const HISTORY_BUDGET: usize = 1 << 30;

/// The history depth: as given, or the largest D ≤ 64 (halving, at least 2) whose
/// layered history for `n` particles fits [`HISTORY_BUDGET`].
pub fn history_depth(lags: &[usize], n: usize, given: Option<usize>) -> usize {
    if let Some(d) = given {
        return d;
    }
    let mut d = crate::stats::structure::DEFAULT_DEPTH;
    while d > 2 {
        match StructureFunctions::with_depth(lags.to_vec(), None, d) {
            Ok(sf) if sf.history_bytes(n) > HISTORY_BUDGET => d /= 2,
            _ => break,
        }
    }
    d
}

/// What the stages need to know about the source of the frames.
#[derive(Clone, Debug)]
pub struct StageContext {
    /// Particles per side (default spectrum grid).
    pub n_side: usize,
    pub n_particles: usize,
    pub l: f64,
    pub nu: Option<f64>,
    pub eps0: Option<f64>,
    /// The frames are evenly spaced in time with a fixed Δt.
    pub fixed_dt: bool,
}

impl StageContext {
    pub fn of(cfg: &Resolved) -> StageContext {
        StageContext {
            n_side: cfg.n,
            n_particles: cfg.n_particles,
            l: cfg.l,
            nu: cfg.nu,
            eps0: cfg.forcing.map(|(fc, fr)| fc + fr),
            fixed_dt: cfg.scene.time.fixed_dt.is_some(),
        }
    }
}

/// Builds one requested stage; errors name the offending option.
pub fn build_stage(
    name: &str,
    ctx: &StageContext,
    opts: &StreamOptions,
) -> Result<Box<dyn Stage>, String> {
    let tau_eta = match (ctx.nu, ctx.eps0) {
        (Some(nu), Some(e)) if nu > 0.0 => Some((nu / e).sqrt()),
        _ => None,
    };
    Ok(match name {
        "structure" => {
            if !ctx.fixed_dt {
                return Err("stage `structure` needs a fixed time step: set time.fixed_dt (lags are whole frames; with an adaptive Δt a lag is not a fixed τ)".into());
            }
            let d = history_depth(&opts.lags, ctx.n_particles, opts.history_depth);
            let mut sf = StructureFunctions::with_depth(opts.lags.clone(), tau_eta, d)?;
            sf.set_batch(opts.batch);
            Box::new(sf)
        }
        "structure-unforced" => {
            if !ctx.fixed_dt {
                return Err("stage `structure-unforced` needs a fixed time step: set time.fixed_dt".into());
            }
            let d = history_depth(&opts.lags, ctx.n_particles, opts.history_depth);
            let mut sf = StructureFunctions::with_depth(opts.lags.clone(), tau_eta, d)?;
            sf.set_unforced();
            sf.set_batch(opts.batch);
            Box::new(sf)
        }
        "acceleration" => Box::new(AccelerationStats::new(opts.batch)),
        "density" => Box::new(DensityStats::with_batch(opts.batch)),
        "global" => Box::new(GlobalStats::new(ctx.l, ctx.nu, ctx.eps0, opts.batch, 5 * opts.batch)),
        "spectrum" => Box::new(Spectrum::new(
            opts.spectrum_grid.unwrap_or(ctx.n_side),
            ctx.l,
            opts.spectrum_every,
            opts.spectrum_fit.unwrap_or((2.0, (ctx.n_side as f64 / 3.0).max(3.0))),
        )?),
        other => {
            return Err(format!(
                "invalid value for `--stages`: {other}; allowed: global, structure, structure-unforced, acceleration, density, spectrum"
            ))
        }
    })
}

/// Builds the requested stages for a scene.
pub fn build_stages(cfg: &Resolved, opts: &StreamOptions) -> Result<Vec<Box<dyn Stage>>, String> {
    let ctx = StageContext::of(cfg);
    opts.stages
        .iter()
        .map(|s| build_stage(s, &ctx, opts))
        .collect()
}

fn emit(out: &mut dyn Write, v: &Value) -> io::Result<()> {
    let mut line = serde_json::to_vec(v).expect("JSON values serialise");
    line.push(b'\n');
    out.write_all(&line)?;
    out.flush()
}

/// How a stream ended.
#[derive(Debug)]
pub enum StreamEnd {
    Completed,
    OutputClosed,
    Failed(String),
}

pub fn stream(cfg: &Resolved, opts: &StreamOptions, out: &mut dyn Write) -> io::Result<StreamEnd> {
    match stream_inner(cfg, opts, out) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(StreamEnd::OutputClosed),
        r => r,
    }
}

fn stats_records(
    step: u64,
    t: f64,
    is_final: bool,
    reports: Vec<(&'static str, Value)>,
) -> Vec<Value> {
    reports
        .into_iter()
        .map(|(name, r)| json!({"record": "stats", "stage": name, "step": step, "t": t, "final": is_final, "report": r}))
        .collect()
}

/// When the next report is due.
struct Reporter {
    next_t: Option<f64>,
    next_wall: Option<Instant>,
}

impl Reporter {
    fn new(opts: &StreamOptions) -> Self {
        Reporter {
            next_t: None,
            next_wall: opts
                .every_wall
                .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s)),
        }
    }

    fn due(&mut self, frames: u64, t: f64, opts: &StreamOptions) -> bool {
        if let Some(dt) = opts.every_time {
            let next = *self.next_t.get_or_insert(t + dt);
            if t >= next {
                let mut n = next;
                while n <= t {
                    n += dt;
                }
                self.next_t = Some(n);
                return true;
            }
            return false;
        }
        if let (Some(s), Some(next)) = (opts.every_wall, self.next_wall) {
            if Instant::now() >= next {
                self.next_wall = Some(Instant::now() + std::time::Duration::from_secs_f64(s));
                return true;
            }
            return false;
        }
        frames % opts.every == 0
    }
}

/// Pushes one frame; writes the stages' reports when due (every `every` frames, or
/// `every_time` of simulated time, or `every_wall` seconds). Returns the failure, if
/// a stage failed.
fn feed(
    pipe: &mut Pipeline,
    frame: Frame,
    opts: &StreamOptions,
    rep: &mut Reporter,
    out: &mut dyn Write,
) -> io::Result<Option<String>> {
    let (step, t) = (frame.step, frame.t);
    if let Err(e) = pipe.push(frame) {
        return Ok(Some(e));
    }
    if rep.due(pipe.frames(), t, opts) {
        match pipe.reports() {
            Ok(r) => {
                for rec in stats_records(step, t, false, r) {
                    emit(out, &rec)?;
                }
            }
            Err(e) => return Ok(Some(e)),
        }
    }
    Ok(None)
}

/// Final reports (whatever stopped the stream), then the error record if any.
/// Returns the frame count and the per-stage waits.
fn close(
    pipe: Pipeline,
    step: u64,
    t: f64,
    failure: &mut Option<String>,
    out: &mut dyn Write,
) -> io::Result<(u64, Vec<(&'static str, f64)>)> {
    let waits = pipe.waits();
    let frames = pipe.frames();
    let finals = match pipe.finish() {
        Ok(r) => r,
        Err(e) => {
            failure.get_or_insert(e);
            Vec::new()
        }
    };
    for rec in stats_records(step, t, true, finals) {
        emit(out, &rec)?;
    }
    if let Some(e) = failure.as_ref() {
        emit(
            out,
            &json!({"record": "error", "step": step, "t": t, "message": e}),
        )?;
    }
    Ok((frames, waits))
}

fn waits_json(waits: Vec<(&'static str, f64)>) -> Vec<Value> {
    waits
        .into_iter()
        .map(|(n, w)| json!({"stage": n, "wait_s": w}))
        .collect()
}

/// Which frame fields a stage cannot do without.
fn required(stage: &str) -> Needs {
    let mut n = Needs::default();
    match stage {
        "structure" => n.velocity = true,
        "structure-unforced" => {
            n.velocity = true;
            n.forcing = true;
        }
        "acceleration" => n.acceleration = true,
        "density" => n.density = true,
        "spectrum" => {
            n.velocity = true;
            n.density = true;
            n.position = true;
        }
        "global" => n.globals = true,
        _ => {}
    }
    n
}

/// Streams recorded frames (`--from DIR`) through the stages. Stages whose inputs
/// the recording lacks are skipped with a `notice` record (and a line on stderr).
pub fn stream_recorded(
    rec: &mut Recorded,
    opts: &StreamOptions,
    cs: Option<f64>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    match stream_recorded_inner(rec, opts, cs, out) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(StreamEnd::OutputClosed),
        r => r,
    }
}

fn stream_recorded_inner(
    rec: &mut Recorded,
    opts: &StreamOptions,
    cs: Option<f64>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let have = rec.provides();
    let ctx = StageContext {
        n_side: (rec.n as f64).cbrt().round() as usize,
        n_particles: rec.n,
        l: crate::scene::BOX,
        nu: None,
        eps0: None,
        fixed_dt: rec.evenly_spaced(),
    };
    let mut stages = Vec::new();
    let mut used = Vec::new();
    let mut notices = Vec::new();
    for name in &opts.stages {
        let r = required(name);
        let missing = (r.acceleration && !have.acceleration)
            || (r.forcing && !have.forcing)
            || (r.density && !have.density)
            || (r.position && !have.position)
            || (r.globals && !have.globals);
        if missing {
            let what = match name.as_str() {
                "structure-unforced" => "forcing (not in recordings)",
                "acceleration" => "a.npy",
                "density" => "rho.npy",
                "spectrum" => "x.npy and rho.npy",
                "global" => "the engine's global diagnostics (not in recordings)",
                _ => "its inputs",
            };
            notices.push(format!("stage {name} skipped: the recording has no {what}"));
            continue;
        }
        match build_stage(name, &ctx, opts) {
            Ok(s) => {
                stages.push(s);
                used.push(name.clone());
            }
            Err(e) => return Ok(StreamEnd::Failed(e)),
        }
    }
    emit(
        out,
        &json!({
            "record": "header",
            "source": "recorded",
            "n_particles": rec.n,
            "frames_recorded": rec.t.len(),
            "stages": used,
            "lags_frames": opts.lags,
            "stride_frames": opts.stride,
            "start_time": opts.start,
            "build": build_info(),
        }),
    )?;
    for n in &notices {
        eprintln!("sphturb: {n}");
        emit(out, &json!({"record": "notice", "message": n}))?;
    }
    let mut pipe = Pipeline::new(stages, opts.mode);
    let needs = pipe.needs();
    let mut failure = None;
    let mut rep = Reporter::new(opts);
    let (mut step, mut t) = (0, 0.0);
    for k in 0..rec.t.len() {
        if rec.t[k] < opts.start || k as u64 % opts.stride != 0 {
            continue;
        }
        let frame = match rec.frame(k, needs, cs.unwrap_or(0.0)) {
            Ok(f) => f,
            Err(e) => {
                failure = Some(e.to_string());
                break;
            }
        };
        (step, t) = (frame.step, frame.t);
        if let Some(e) = feed(&mut pipe, frame, opts, &mut rep, out)? {
            failure = Some(e);
            break;
        }
    }
    let (frames, waits) = close(pipe, step, t, &mut failure, out)?;
    emit(
        out,
        &json!({
            "record": "summary",
            "status": if failure.is_some() { "failed" } else { "completed" },
            "frames": frames,
            "wall_s": wall.elapsed().as_secs_f64(),
            "stage_wait_s": waits_json(waits),
        }),
    )?;
    Ok(match failure {
        Some(e) => StreamEnd::Failed(e),
        None => StreamEnd::Completed,
    })
}

fn stream_inner(
    cfg: &Resolved,
    opts: &StreamOptions,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let stages = match build_stages(cfg, opts) {
        Ok(s) => s,
        Err(e) => return Ok(StreamEnd::Failed(e)),
    };
    let history: usize = opts
        .stages
        .iter()
        .filter(|s| s.starts_with("structure"))
        .filter_map(|_| {
            let d = history_depth(&opts.lags, cfg.n_particles, opts.history_depth);
            StructureFunctions::with_depth(opts.lags.clone(), None, d).ok()
        })
        .map(|sf| sf.history_bytes(cfg.n_particles))
        .sum();
    // The run header (scene, effects, sizes, seed, build), extended with the stream's.
    let mut head = crate::run::header(
        cfg,
        &crate::run::RunOptions {
            threads: opts.threads,
            timing: false,
        },
    );
    let extra = json!({
        "stages": opts.stages,
        "lags_frames": opts.lags,
        "stride_steps": opts.stride,
        "start_time": opts.start,
        "start_auto": opts.start_auto,
        "mode": match opts.mode { Mode::Inline => "inline".to_string(), Mode::Threaded { capacity } => format!("threaded (channel capacity {capacity})") },
        "structure_history_bytes": history,
        "structure_history_depth": history_depth(&opts.lags, cfg.n_particles, opts.history_depth),
    });
    if let (Some(h), Value::Object(e)) = (head.as_object_mut(), extra) {
        h.extend(e);
    }
    emit(out, &head)?;
    let mut pipe = Pipeline::new(stages, opts.mode);
    let needs = pipe.needs();
    let mut rep = Reporter::new(opts);
    let mut detector = StationarityDetector::new(5 * opts.batch);
    let mut started: Option<f64> = None;
    let mut sim = Simulation::new(cfg);
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    let mut failure: Option<String> = None;
    while sim.t < cfg.t_end && sim.step < max_steps {
        if let Err(u) = sim.step() {
            failure = Some(u.to_string());
            break;
        }
        if sim.step % opts.stride != 0 {
            continue;
        }
        if opts.start_auto && started.is_none() {
            if let Some(t) = detector.push(sim.t, crate::diagnostics::Diagnostics::of(&sim).e_kin) {
                started = Some(t);
                emit(
                    out,
                    &json!({"record": "notice", "message": format!("flow stationary at t = {t}: statistics start"), "t": t}),
                )?;
            } else {
                continue;
            }
        }
        if sim.t >= opts.start {
            if let Some(e) = feed(&mut pipe, Frame::from_sim(&sim, needs), opts, &mut rep, out)? {
                failure = Some(e);
                break;
            }
        }
    }
    let (frames, waits) = close(pipe, sim.step, sim.t, &mut failure, out)?;
    let secs = wall.elapsed().as_secs_f64();
    emit(
        out,
        &json!({
            "record": "summary",
            "status": if failure.is_some() { "failed" } else { "completed" },
            "steps": sim.step,
            "frames": frames,
            "t": sim.t,
            "wall_s": secs,
            "particle_steps_per_s": sim.step as f64 * cfg.n_particles as f64 / secs,
            "stage_wait_s": waits_json(waits),
            "statistics_started_at": started.or(if opts.start_auto { None } else { Some(opts.start) }),
            "final": Diagnostics::of(&sim),
        }),
    )?;
    Ok(match failure {
        Some(e) => StreamEnd::Failed(e),
        None => StreamEnd::Completed,
    })
}
