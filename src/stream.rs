//! The `stream` driver: runs a scene and feeds every `stride`-th step, as a frame,
//! to the requested online stages; writes JSON lines — a `header`, `stats` records
//! (one per stage) every `every` frames, and a `summary` with the final reports and
//! the time the simulation waited on each stage.

use crate::buildinfo::build_info;
use crate::checkpoint::{self, DriverState, Header, Payload};
use crate::diagnostics::Diagnostics;
use crate::pipeline::restore_stages;
use crate::pipeline::{Frame, Mode, Needs, Pipeline, Stage};
use crate::progress::Progress;
use crate::recorded::Recorded;
use crate::rundir::{CheckpointPlan, RunDir, RunSpec};
use crate::scene::Resolved;
use crate::sph::engine::Simulation;
use crate::stats::acceleration::AccelerationStats;
use crate::stats::density::DensityStats;
use crate::stats::global::GlobalStats;
use crate::stats::spectrum::Spectrum;
use crate::stats::structure::StructureFunctions;
use serde_json::{json, Value};
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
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

/// The `--start auto` rule: E_k averaged over consecutive windows of `window` frames;
/// the flow is stationary at the end of the first window whose mean E_k differs from
/// the previous window's by less than 5% (the global stage's `stationary_since` rule;
/// v′ = (2E_k − |⟨v⟩|²)^½ follows E_k, the mean velocity being zero under the forcing)
/// **and** whose energy budget balances: the dissipation over the window (explicit
/// viscous + artificial viscosity) is within 20% of the mean injection ε0 M Δt_window
/// (`BALANCE_TOLERANCE`; ε0 = F_C + F_R, eq 12, the white-noise forcing's mean power
/// whatever the flow — its measured work over a window of a few T_D/10 fluctuates by
/// more than its mean, even in sign; unforced runs skip this test). A flow that
/// accumulates its energy as particle noise (dissipation ≪ injection) never opens
/// the window.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectorState {
    pub sum: f64,
    pub n: usize,
    /// The previous window's mean E_k.
    pub prev: Option<f64>,
    /// (t, dissipated) at the start of the current window.
    pub budget_start: Option<(f64, f64)>,
    /// dissipated/injected over the last finished window.
    pub last_balance: Option<f64>,
}

/// Allowed |dissipated/injected − 1| over a window for `--start auto`.
pub const BALANCE_TOLERANCE: f64 = 0.2;

pub struct StationarityDetector {
    window: usize,
    st: DetectorState,
}

impl StationarityDetector {
    pub fn new(window: usize) -> Self {
        StationarityDetector {
            window: window.max(1),
            st: DetectorState::default(),
        }
    }

    /// The detector's state, for a checkpoint.
    pub fn state(&self) -> DetectorState {
        self.st
    }

    pub fn set_state(&mut self, s: DetectorState) {
        self.st = s;
    }

    /// dissipated/injected over the last finished window (None before one, or unforced).
    pub fn last_balance(&self) -> Option<f64> {
        self.st.last_balance
    }

    /// Takes E_k at time t, the mean injection rate ε0 M of a forced run (`None`:
    /// unforced, the balance is skipped) and the cumulative dissipated energy (the
    /// same units); returns t once the flow is stationary.
    pub fn push(
        &mut self,
        t: f64,
        e_kin: f64,
        injection_rate: Option<f64>,
        dissipated: f64,
    ) -> Option<f64> {
        let st = &mut self.st;
        let (t0, d0) = *st.budget_start.get_or_insert((t, dissipated));
        st.sum += e_kin;
        st.n += 1;
        if st.n < self.window {
            return None;
        }
        let m = st.sum / st.n as f64;
        st.sum = 0.0;
        st.n = 0;
        st.budget_start = Some((t, dissipated));
        st.last_balance = injection_rate.map(|r| (dissipated - d0) / (r * (t - t0)));
        let balanced = st
            .last_balance
            .is_none_or(|b| b.is_finite() && (b - 1.0).abs() < BALANCE_TOLERANCE);
        let steady = st.prev.is_some_and(|p| (m - p).abs() < 0.05 * p.abs());
        st.prev = Some(m);
        (steady && balanced).then_some(t)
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
#[derive(Debug, PartialEq)]
pub enum StreamEnd {
    Completed,
    OutputClosed,
    Failed(String),
    /// Refused input (a bad recorded frame): the message names the file, frame,
    /// particle and what is allowed. Exit code 2, as for a bad scene.
    BadInput(String),
    /// Stopped on request (SIGINT/SIGTERM) at this step; with a run directory, after
    /// writing a checkpoint to resume from.
    Interrupted {
        step: u64,
        t: f64,
    },
}

/// Streams a scene to `out` (no run directory, no signal handling).
pub fn stream(cfg: &Resolved, opts: &StreamOptions, out: &mut dyn Write) -> io::Result<StreamEnd> {
    let mut sink = Sink::new(out);
    stream_with(cfg, opts, &mut Control::default(), &mut sink)
}

/// Streams a scene with the extras of `ctl`: a stop flag, a run directory
/// (checkpoints, snapshots, resume), progress on the terminal.
pub fn stream_with(
    cfg: &Resolved,
    opts: &StreamOptions,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    match stream_inner(cfg, opts, ctl, out) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(StreamEnd::OutputClosed),
        r => r,
    }
}

/// The stats output: counts the bytes written (the offset a checkpoint records) and,
/// for a run directory's file, can make them durable before a checkpoint.
pub struct Sink<'a> {
    w: &'a mut dyn Write,
    written: u64,
    file: Option<std::fs::File>,
}

impl<'a> Sink<'a> {
    pub fn new(w: &'a mut dyn Write) -> Self {
        Sink {
            w,
            written: 0,
            file: None,
        }
    }

    /// A sink over a file already `written` bytes long; `file` is a handle to it
    /// for fsync.
    pub fn for_file(w: &'a mut dyn Write, written: u64, file: std::fs::File) -> Self {
        Sink {
            w,
            written,
            file: Some(file),
        }
    }

    pub fn written(&self) -> u64 {
        self.written
    }

    /// Flushes and (for a file) fsyncs what was written.
    pub fn sync(&mut self) -> io::Result<()> {
        self.w.flush()?;
        match &self.file {
            Some(f) => f.sync_data(),
            None => Ok(()),
        }
    }
}

impl Write for Sink<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let k = self.w.write(buf)?;
        self.written += k as u64;
        Ok(k)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

/// A run directory's part of a stream.
pub struct DirControl {
    pub dir: RunDir,
    pub spec: RunSpec,
    pub fingerprint: String,
    /// The checkpoint to continue from (`sphturb resume`).
    pub resume: Option<Payload>,
    /// A line for the stats file saying what the resume dropped or changed.
    pub resume_notice: Option<String>,
}

/// What a stream does besides computing statistics.
#[derive(Default)]
pub struct Control {
    /// Set by SIGINT/SIGTERM: stop after the current step (checkpoint first).
    pub stop: Option<Arc<AtomicBool>>,
    pub dir: Option<DirControl>,
    /// Draw a progress bar on stderr (when it is a terminal).
    pub progress: bool,
}

/// When the next checkpoint is due.
struct CheckpointClock {
    plan: CheckpointPlan,
    next_t: Option<f64>,
    next_wall: Option<Instant>,
}

impl CheckpointClock {
    fn new(plan: &CheckpointPlan, next_t: Option<f64>) -> Self {
        CheckpointClock {
            plan: plan.clone(),
            next_t: next_t.or(plan.every_time),
            next_wall: plan
                .every_wall_s
                .map(|s| Instant::now() + std::time::Duration::from_secs_f64(s)),
        }
    }

    fn due(&mut self, step: u64, t: f64) -> bool {
        let mut due = self
            .plan
            .every_steps
            .is_some_and(|k| step.is_multiple_of(k));
        if let (Some(dt), Some(next)) = (self.plan.every_time, self.next_t) {
            if t >= next {
                let mut n = next;
                while n <= t {
                    n += dt;
                }
                self.next_t = Some(n);
                due = true;
            }
        }
        if let (Some(s), Some(next)) = (self.plan.every_wall_s, self.next_wall) {
            if due || Instant::now() >= next {
                self.next_wall = Some(Instant::now() + std::time::Duration::from_secs_f64(s));
                due = true;
            }
        }
        due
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
        frames.is_multiple_of(opts.every)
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

/// What the stream's summary says of the stages: the frames, each stage's wait and
/// its own time.
struct Closed {
    frames: u64,
    waits: Vec<(&'static str, f64)>,
    busy: Vec<(&'static str, f64)>,
}

/// Final reports (whatever stopped the stream), then the error record if any.
fn close(
    pipe: Pipeline,
    step: u64,
    t: f64,
    failure: &mut Option<String>,
    out: &mut dyn Write,
) -> io::Result<Closed> {
    close_as(pipe, step, t, true, failure, out)
}

/// Each stage's cost: seconds in `consume` and µs per particle per frame.
fn stage_cost_json(busy: &[(&'static str, f64)], frames: u64, n: usize) -> Vec<Value> {
    busy.iter()
        .map(|&(name, s)| {
            json!({
                "stage": name,
                "busy_s": s,
                "us_per_particle_frame": (frames > 0).then(|| s * 1e6 / (frames as f64 * n as f64)),
            })
        })
        .collect()
}

/// As [`close`]; `is_final` false marks the reports of an interrupted run (which a
/// resume replaces).
fn close_as(
    pipe: Pipeline,
    step: u64,
    t: f64,
    is_final: bool,
    failure: &mut Option<String>,
    out: &mut dyn Write,
) -> io::Result<Closed> {
    let waits = pipe.waits();
    let busy = pipe.busy();
    let frames = pipe.frames();
    let finals = match pipe.finish() {
        Ok(r) => r,
        Err(e) => {
            failure.get_or_insert(e);
            Vec::new()
        }
    };
    for rec in stats_records(step, t, is_final, finals) {
        emit(out, &rec)?;
    }
    if let Some(e) = failure.as_ref() {
        emit(
            out,
            &json!({"record": "error", "step": step, "t": t, "message": e}),
        )?;
    }
    Ok(Closed {
        frames,
        waits,
        busy,
    })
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
    if !ctx.fixed_dt && opts.stages.iter().any(|s| s.starts_with("structure")) {
        let (k, dev) = rec.spacing_deviation().unwrap_or((0, 0.0));
        return Ok(StreamEnd::BadInput(format!(
            "t.npy: the times are not evenly spaced (frame {k}: its step differs from the first step by {:.3e} relative); stage `structure` needs evenly spaced frames (lags are whole frames), within 1e-9 relative; drop it with --stages or resample the recording",
            dev
        )));
    }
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
    let mut bad_input = None;
    let mut rep = Reporter::new(opts);
    let (mut step, mut t) = (0, 0.0);
    for k in 0..rec.t.len() {
        if rec.t[k] < opts.start || !(k as u64).is_multiple_of(opts.stride) {
            continue;
        }
        let frame = match rec.frame(k, needs, cs.unwrap_or(0.0)) {
            Ok(f) => f,
            Err(e) => {
                bad_input = Some(e.to_string());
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
    let c = close(pipe, step, t, &mut failure, out)?;
    emit(
        out,
        &json!({
            "record": "summary",
            "status": if failure.is_some() { "failed" } else { "completed" },
            "frames": c.frames,
            "wall_s": wall.elapsed().as_secs_f64(),
            "stage_wait_s": waits_json(c.waits),
            "stage_cost": stage_cost_json(&c.busy, c.frames, rec.n),
        }),
    )?;
    Ok(match (bad_input, failure) {
        (Some(e), _) => StreamEnd::BadInput(e),
        (None, Some(e)) => StreamEnd::Failed(e),
        (None, None) => StreamEnd::Completed,
    })
}

/// Saves the engine, the (drained) stages and the driver's state; the stats written
/// so far are made durable first, so the offset the checkpoint records is on disk.
fn write_checkpoint(
    sim: &Simulation,
    pipe: &mut Pipeline,
    driver: DriverState,
    d: &DirControl,
    out: &mut Sink,
    finished: bool,
) -> Result<(), String> {
    let stages = pipe.save()?;
    write_checkpoint_with(sim, stages, driver, d, out, finished)
}

/// As [`write_checkpoint`], with the stages' states already saved.
fn write_checkpoint_with(
    sim: &Simulation,
    stages: Vec<(&'static str, Vec<u8>)>,
    driver: DriverState,
    d: &DirControl,
    out: &mut Sink,
    finished: bool,
) -> Result<(), String> {
    out.sync()
        .map_err(|e| format!("cannot sync {}: {e}", d.dir.stats().display()))?;
    let mut header = Header::new(d.fingerprint.clone(), sim.step, sim.t, out.written());
    header.finished = finished;
    let payload = Payload {
        engine: sim.save(),
        stages: stages
            .into_iter()
            .map(|(n, b)| (n.to_string(), b))
            .collect(),
        driver,
    };
    let path = d.dir.checkpoint();
    checkpoint::write_atomic(&path, &checkpoint::encode(&header, &payload))
        .map_err(|e| format!("cannot write checkpoint {}: {e}", path.display()))
}

fn stream_inner(
    cfg: &Resolved,
    opts: &StreamOptions,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let mut stages = match build_stages(cfg, opts) {
        Ok(s) => s,
        Err(e) => return Ok(StreamEnd::Failed(e)),
    };
    let resume = ctl.dir.as_mut().and_then(|d| d.resume.take());
    let (mut sim, driver) = match resume {
        Some(p) => {
            let sim = match Simulation::restore(cfg, &p.engine) {
                Ok(s) => s,
                Err(e) => return Ok(StreamEnd::Failed(format!("cannot resume: {e}"))),
            };
            if let Err(e) = restore_stages(&mut stages, &p.stages) {
                return Ok(StreamEnd::Failed(format!("cannot resume: {e}")));
            }
            let mut msg = format!(
                "resumed from the checkpoint at step {}, t = {}",
                sim.step, sim.t
            );
            if let Some(n) = ctl.dir.as_ref().and_then(|d| d.resume_notice.as_ref()) {
                msg.push_str(&format!("; {n}"));
            }
            emit(
                out,
                &json!({"record": "notice", "message": msg, "step": sim.step, "t": sim.t}),
            )?;
            (sim, p.driver)
        }
        None => {
            emit(out, &stream_header(cfg, opts))?;
            (Simulation::new(cfg), DriverState::default())
        }
    };
    let mut pipe = Pipeline::new(stages, opts.mode);
    pipe.set_frames(driver.frames);
    let needs = pipe.needs();
    let mut rep = Reporter::new(opts);
    rep.next_t = driver.next_report_t;
    let mut detector = StationarityDetector::new(5 * opts.batch);
    detector.set_state(driver.detector);
    let mut started: Option<f64> = driver.started;
    let resumed_at = (driver.frames > 0 || sim.step > 0).then_some(sim.step);
    let mut ckpt = ctl
        .dir
        .as_ref()
        .map(|d| CheckpointClock::new(&d.spec.checkpoint, driver.next_checkpoint_t));
    let snapshot_every = ctl.dir.as_ref().and_then(|d| d.spec.snapshot_every);
    let mut snapshots = driver.snapshots;
    let progress = Progress::new(ctl.progress, cfg.t_end, sim.t, cfg.scene.time.max_steps);
    let state_now = |pipe: &Pipeline,
                     rep: &Reporter,
                     det: &StationarityDetector,
                     started: Option<f64>,
                     ckpt: &Option<CheckpointClock>,
                     snapshots: u64| DriverState {
        frames: pipe.frames(),
        next_report_t: rep.next_t,
        detector: det.state(),
        started,
        next_checkpoint_t: ckpt.as_ref().and_then(|c| c.next_t),
        wall_s: driver.wall_s + wall.elapsed().as_secs_f64(),
        snapshots,
    };
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    let mut failure: Option<String> = None;
    let mut interrupted = false;
    let mut checkpointed_at: Option<u64> = None;
    // Time spent building frames (gathers into id order, the global diagnostics).
    let mut frame_build = std::time::Duration::ZERO;
    while sim.t < cfg.t_end && sim.step < max_steps {
        if ctl.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
            interrupted = true;
            break;
        }
        if let Err(u) = sim.step() {
            failure = Some(u.to_string());
            break;
        }
        progress.update(
            sim.step,
            sim.t,
            sim.last_dt,
            pipe.waited_total()
                .map(|w| w / wall.elapsed().as_secs_f64().max(1e-9)),
        );
        if sim.step % opts.stride == 0 {
            let mut feed_now = true;
            if opts.start_auto && started.is_none() {
                feed_now = false;
                // The window opens only once c_s is frozen (Mach control, `mach_control.rs`).
                let e_kin = sim.e_kin_per_mass();
                if !sim.mach_control_active() {
                    let b = &sim.budget;
                    let dissipated = -b.viscous_work + b.av_dissipated;
                    let rate = cfg
                        .forcing
                        .map(|(fc, fr)| (fc + fr) * sim.p.mass * sim.p.n as f64);
                    if let Some(t) = detector.push(sim.t, e_kin, rate, dissipated) {
                        started = Some(t);
                        feed_now = true;
                        let bal = detector.last_balance();
                        emit(
                            out,
                            &json!({"record": "notice", "message": format!("flow stationary at t = {t} (E_k steady within 5%, dissipated/injected = {}): statistics start", bal.map_or("– (unforced)".into(), |b| format!("{b:.3}"))), "t": t, "dissipated_over_injected": bal.filter(|b| b.is_finite())}),
                        )?;
                    }
                }
            }
            if feed_now && sim.t >= opts.start {
                let due = rep.due(pipe.frames() + 1, sim.t, opts);
                let (step, t) = (sim.step, sim.t);
                let tb = Instant::now();
                let frame = Frame::from_sim(&sim, needs);
                frame_build += tb.elapsed();
                if let Err(e) = pipe.push(frame) {
                    failure = Some(e);
                    break;
                }
                if due {
                    match pipe.reports() {
                        Ok(r) => {
                            emit(
                                out,
                                &serde_json::to_value(Diagnostics::of(&sim)).expect("serialise"),
                            )?;
                            for rec in stats_records(step, t, false, r) {
                                emit(out, &rec)?;
                            }
                        }
                        Err(e) => {
                            failure = Some(e);
                            break;
                        }
                    }
                }
            }
        }
        if let Some(d) = &ctl.dir {
            if snapshot_every.is_some_and(|k| sim.step % k == 0) {
                match crate::snapshot::write(&sim, &d.dir.snapshots()) {
                    Ok(_) => snapshots += 1,
                    Err(e) => {
                        failure = Some(format!(
                            "cannot write the snapshot of step {}: {e}",
                            sim.step
                        ));
                        break;
                    }
                }
            }
            if ckpt.as_mut().is_some_and(|c| c.due(sim.step, sim.t)) {
                let st = state_now(&pipe, &rep, &detector, started, &ckpt, snapshots);
                match write_checkpoint(&sim, &mut pipe, st, d, out, false) {
                    Ok(()) => checkpointed_at = Some(sim.step),
                    Err(e) => {
                        // The previous checkpoint is intact; the run goes on.
                        let msg =
                            format!("{e}; the previous checkpoint is kept and the run goes on");
                        progress.println(&format!("sphturb: {msg}"));
                        emit(
                            out,
                            &json!({"record": "notice", "message": msg, "step": sim.step}),
                        )?;
                    }
                }
            }
        }
    }
    progress.finish();
    // An interrupted run with a directory: a checkpoint of where it stopped first.
    if interrupted && failure.is_none() {
        if let Some(d) = &ctl.dir {
            if checkpointed_at != Some(sim.step) {
                let st = state_now(&pipe, &rep, &detector, started, &ckpt, snapshots);
                if let Err(e) = write_checkpoint(&sim, &mut pipe, st, d, out, false) {
                    failure = Some(e);
                }
            }
        }
    }
    let st_end = state_now(&pipe, &rep, &detector, started, &ckpt, snapshots);
    let stop_step = sim.step;
    // The stages' states for the finished checkpoint (before `close` consumes them).
    let finished_stages = if ctl.dir.is_some() && !interrupted {
        pipe.save().ok()
    } else {
        None
    };
    let Closed {
        frames,
        waits,
        busy,
    } = close_as(pipe, sim.step, sim.t, !interrupted, &mut failure, out)?;
    let secs = wall.elapsed().as_secs_f64();
    let status = if failure.is_some() {
        "failed"
    } else if interrupted {
        "interrupted"
    } else {
        "completed"
    };
    let mut summary = json!({
        "record": "summary",
        "status": status,
        "steps": sim.step,
        "frames": frames,
        "t": sim.t,
        "wall_s": secs,
        "wall_s_total": driver.wall_s + secs,
        "particle_steps_per_s": (sim.step - resumed_at.unwrap_or(0)) as f64 * cfg.n_particles as f64 / secs,
        "stage_wait_s": waits_json(waits),
        "stage_cost": stage_cost_json(&busy, frames, cfg.n_particles),
        "frame_build_s": frame_build.as_secs_f64(),
        "frame_build_us_per_particle_frame": (frames > 0).then(|| frame_build.as_secs_f64() * 1e6 / (frames as f64 * cfg.n_particles as f64)),
        "statistics_started_at": started.or(if opts.start_auto { None } else { Some(opts.start) }),
        "final": Diagnostics::of(&sim),
    });
    if let Some(s) = resumed_at {
        summary["resumed_from_step"] = json!(s);
    }
    if interrupted {
        if let Some(d) = &ctl.dir {
            summary["resume"] = json!(format!("sphturb resume {}", d.dir.root.display()));
        }
    }
    emit(out, &summary)?;
    // A finished run's last checkpoint says so (a resume then refuses).
    if let (Some(d), Some(stages)) = (&ctl.dir, finished_stages) {
        if let Err(e) = write_checkpoint_with(&sim, stages, st_end, d, out, true) {
            eprintln!("sphturb: the final checkpoint: {e}");
        }
    }
    Ok(match failure {
        Some(e) => StreamEnd::Failed(e),
        None if interrupted => StreamEnd::Interrupted {
            step: stop_step,
            t: sim.t,
        },
        None => StreamEnd::Completed,
    })
}

/// The scene stream's header: the run header extended with the stream's options.
fn stream_header(cfg: &Resolved, opts: &StreamOptions) -> Value {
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
    head
}
