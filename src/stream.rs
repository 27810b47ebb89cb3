//! The `stream` driver: runs a scene and feeds every `stride`-th step, as a frame,
//! to the requested online stages; writes JSON lines — a `header`, `stats` records
//! (one per stage) every `every` frames, and a `summary` with the final reports and
//! the time the simulation waited on each stage.

use crate::buildinfo::build_info;
use crate::diagnostics::Diagnostics;
use crate::pipeline::{Frame, Mode, Pipeline, Stage};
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
    pub every: u64,
    pub mode: Mode,
    pub threads: usize,
    pub batch: usize,
    /// Simulated time from which frames are fed to the stages (the stationary
    /// window); earlier steps only advance the flow.
    pub start: f64,
    /// Spectrum: transform every this many frames, on an n_g³ grid (default n), and fit
    /// the slope over [k_min, k_max] (default [2, n/3]).
    pub spectrum_every: u64,
    pub spectrum_grid: Option<usize>,
    pub spectrum_fit: Option<(f64, f64)>,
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

/// Builds the requested stages; errors name the offending option.
pub fn build_stages(cfg: &Resolved, opts: &StreamOptions) -> Result<Vec<Box<dyn Stage>>, String> {
    let tau_eta = match (cfg.nu, cfg.forcing) {
        (Some(nu), Some((fc, fr))) if nu > 0.0 => Some((nu / (fc + fr)).sqrt()),
        _ => None,
    };
    let mut out: Vec<Box<dyn Stage>> = Vec::new();
    for s in &opts.stages {
        match s.as_str() {
            "structure" => {
                if cfg.scene.time.fixed_dt.is_none() {
                    return Err("stage `structure` needs a fixed time step: set time.fixed_dt (lags are whole frames; with an adaptive Δt a lag is not a fixed τ)".into());
                }
                out.push(Box::new(StructureFunctions::new(
                    opts.lags.clone(),
                    tau_eta,
                )?));
            }
            "acceleration" => out.push(Box::new(AccelerationStats::new(opts.batch))),
            "density" => out.push(Box::new(DensityStats::default())),
            "global" => out.push(Box::new(GlobalStats::new(
                cfg.l,
                cfg.nu,
                cfg.forcing.map(|(fc, fr)| fc + fr),
                opts.batch,
                5 * opts.batch,
            ))),
            "spectrum" => out.push(Box::new(Spectrum::new(
                opts.spectrum_grid.unwrap_or(cfg.n),
                cfg.l,
                opts.spectrum_every,
                opts.spectrum_fit.unwrap_or((2.0, (cfg.n as f64 / 3.0).max(3.0))),
            )?)),
            other => {
                return Err(format!(
                    "invalid value for `--stages`: {other}; allowed: structure, acceleration, density, spectrum, global"
                ))
            }
        }
    }
    Ok(out)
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
    let max_lag = opts.lags.iter().copied().max().unwrap_or(0);
    let history = if opts.stages.iter().any(|s| s == "structure") {
        StructureFunctions::history_bytes_for(cfg.n_particles, max_lag)
    } else {
        0
    };
    emit(
        out,
        &json!({
            "record": "header",
            "scene": cfg.scene,
            "effects": cfg.effects.list(),
            "stages": opts.stages,
            "lags_frames": opts.lags,
            "stride_steps": opts.stride,
            "start_time": opts.start,
            "mode": match opts.mode { Mode::Inline => "inline".to_string(), Mode::Threaded { capacity } => format!("threaded (channel capacity {capacity})") },
            "structure_history_bytes": history,
            "n_particles": cfg.n_particles,
            "t_end": cfg.t_end,
            "seed": cfg.scene.seed,
            "threads": opts.threads,
            "build": build_info(),
        }),
    )?;
    let mut pipe = Pipeline::new(stages, opts.mode);
    let needs = pipe.needs();
    let mut sim = Simulation::new(cfg);
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    let mut failure: Option<String> = None;
    while sim.t < cfg.t_end && sim.step < max_steps {
        if let Err(u) = sim.step() {
            failure = Some(u.to_string());
            break;
        }
        if sim.t >= opts.start && sim.step % opts.stride == 0 {
            if let Err(e) = pipe.push(Frame::from_sim(&sim, needs)) {
                failure = Some(e);
                break;
            }
            if pipe.frames() % opts.every == 0 {
                match pipe.reports() {
                    Ok(r) => {
                        for rec in stats_records(sim.step, sim.t, false, r) {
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
    let waits = pipe.waits();
    let frames = pipe.frames();
    // Write what the stages have, whatever stopped the run.
    let finals = match pipe.finish() {
        Ok(r) => r,
        Err(e) => {
            failure.get_or_insert(e);
            Vec::new()
        }
    };
    for rec in stats_records(sim.step, sim.t, true, finals) {
        emit(out, &rec)?;
    }
    if let Some(e) = &failure {
        emit(
            out,
            &json!({"record": "error", "step": sim.step, "t": sim.t, "message": e}),
        )?;
    }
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
            "stage_wait_s": waits.into_iter().map(|(n, w)| json!({"stage": n, "wait_s": w})).collect::<Vec<_>>(),
            "final": Diagnostics::of(&sim),
        }),
    )?;
    Ok(match failure {
        Some(e) => StreamEnd::Failed(e),
        None => StreamEnd::Completed,
    })
}
