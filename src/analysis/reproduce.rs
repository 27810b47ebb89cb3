//! `sphturb reproduce --tier quick|paper`: the scene set behind the paper's Figs. 2–8,
//! run as run directories, and a report with the paper's numbers beside ours.
//!
//! Runs (`n_lo`, `n_hi` = 32, 64 in the paper tier, 16, 32 in the quick tier, 8, 10 in
//! the tiny tier the tests use; every run 8 dynamical times, 0.5 in the tiny tier, after
//! a pilot of 2 (0.5) dynamical times at n/2 that sets c_s for the target Mach number;
//! statistics from a quarter of the run on, past the transient):
//! * Mach sweep at n_lo, Ma = 0.1, 0.5, 1, 3, 10 (ν = 1e-4): flatness against Ma (Fig.
//!   5b), acceleration PDFs (Fig. 7), ζ_4(τ/τ_η) (Fig. 8). These runs use a fixed Δt (the
//!   structure functions need one): half the smallest adaptive Δt of a probe run over the
//!   first quarter of the run.
//! * Reynolds sweep at Ma = 10, n_lo, ν = 2e-3, 1e-3, 5e-4, 2e-4 (and 1e-4 from the Mach
//!   sweep): flatness against Re_λ (Figs. 4, 5a).
//! * Resolution pairs at n_hi, Ma = 10 and Ma = 3 (partners at n_lo from the Mach sweep):
//!   the spectrum slope (Fig. 2), ln ρ PDF, its skewness and b (Fig. 3), the flatness at
//!   two resolutions (Fig. 6).
//! * Sensitivity at Ma = 3, n_lo: γ = 7, d = 0 and γ = 1, d = 0 against γ = 7, d = −1
//!   at the same effective sound speed (Sec. IV B).
//! * The method pairs: Ma = 1, 3, 10 at n_lo and Ma = 10 at n_hi again with the
//!   switch-controlled artificial viscosity (the `-av` scenes), whose Mach control sets
//!   c_s during the spin-up instead of a pilot. Beyond the tiny tier each runs at a
//!   probed fixed Δt with the Mach pilot (`drivers/pilot.rs`), which aims that control
//!   at the statistics window's mean Ma, so that each run's window reaches its target
//!   within 5% rather than within its realisation's E_k swing (13% over seeds at 32³).
//!
//! Each run is a run directory under `DIR/runs/<id>/` (with its own report). Running
//! `reproduce` again on the same DIR reuses completed runs and resumes interrupted ones
//! from their checkpoints, so the paper tier can be stopped and continued.

use crate::analysis::plots::{write_svg, Curve, Panel};
use crate::analysis::report::{read, RunRecords};
use crate::drivers::longrun;
use crate::drivers::rundir::{CheckpointPlan, DirPlan};
use crate::drivers::stream::{stream_with, Control, Sink, StreamEnd, StreamOptions};
use crate::scene::{Resolved, Scene};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReproduceError {
    #[error("run {id}: {message}")]
    Run { id: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Other(String),
    #[error("stopped on request during run {0}; run the same command again to continue")]
    Interrupted(String),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tier {
    Tiny,
    Quick,
    Paper,
}

impl Tier {
    pub fn parse(s: &str) -> Result<Tier, String> {
        match s {
            "tiny" => Ok(Tier::Tiny),
            "quick" => Ok(Tier::Quick),
            "paper" => Ok(Tier::Paper),
            _ => Err(format!(
                "invalid value for `--tier`: {s}; allowed: quick (16³–32³, minutes), paper (32³ and 64³, hours), tiny (8³–10³, for tests)"
            )),
        }
    }
    fn sizes(self) -> (usize, usize) {
        match self {
            Tier::Tiny => (8, 10),
            Tier::Quick => (16, 32),
            Tier::Paper => (32, 64),
        }
    }
}

const SCENES: &[(&str, &str)] = &[
    (
        "paper-32-ma0.1",
        include_str!("../../configs/paper-32-ma0.1.toml"),
    ),
    (
        "paper-32-ma0.5",
        include_str!("../../configs/paper-32-ma0.5.toml"),
    ),
    (
        "paper-32-ma1",
        include_str!("../../configs/paper-32-ma1.toml"),
    ),
    (
        "paper-32-ma3",
        include_str!("../../configs/paper-32-ma3.toml"),
    ),
    (
        "paper-32-ma10",
        include_str!("../../configs/paper-32-ma10.toml"),
    ),
    (
        "paper-32-ma10-nu2e-3",
        include_str!("../../configs/paper-32-ma10-nu2e-3.toml"),
    ),
    (
        "paper-32-ma10-nu1e-3",
        include_str!("../../configs/paper-32-ma10-nu1e-3.toml"),
    ),
    (
        "paper-32-ma10-nu5e-4",
        include_str!("../../configs/paper-32-ma10-nu5e-4.toml"),
    ),
    (
        "paper-32-ma10-nu2e-4",
        include_str!("../../configs/paper-32-ma10-nu2e-4.toml"),
    ),
    (
        "paper-32-ma3-gamma7-d0",
        include_str!("../../configs/paper-32-ma3-gamma7-d0.toml"),
    ),
    (
        "paper-32-ma3-gamma1-d0",
        include_str!("../../configs/paper-32-ma3-gamma1-d0.toml"),
    ),
    (
        "paper-32-ma1-av",
        include_str!("../../configs/paper-32-ma1-av.toml"),
    ),
    (
        "paper-32-ma3-av",
        include_str!("../../configs/paper-32-ma3-av.toml"),
    ),
    (
        "paper-32-ma10-av",
        include_str!("../../configs/paper-32-ma10-av.toml"),
    ),
];

/// The runs made with both methods: (paper's method, with the artificial viscosity).
const METHOD_PAIRS: &[(&str, &str)] = &[
    ("ma1", "ma1-av"),
    ("ma3", "ma3-av"),
    ("ma10", "ma10-av"),
    ("ma10-hi", "ma10-av-hi"),
];

#[derive(Clone, Debug)]
struct Entry {
    id: String,
    scene: &'static str,
    n: usize,
    /// Fixed Δt from a probe and the structure stage (Mach sweep).
    structure: bool,
    spectrum: bool,
    /// `--set` overrides on the scene (the AV method's versions of the paper's
    /// viscosity, Mach and EOS sweeps).
    sets: Vec<String>,
}

fn entries(tier: Tier) -> Vec<Entry> {
    let (lo, hi) = tier.sizes();
    let e = |id: &str, scene: &'static str, n, structure, spectrum| Entry {
        id: id.to_string(),
        scene,
        n,
        structure,
        spectrum,
        sets: Vec::new(),
    };
    // The AV method's version of a sweep's run: an `-av` scene with overrides.
    let av = |id: &str, scene: &'static str, structure, sets: &[&str]| Entry {
        sets: sets.iter().map(|s| s.to_string()).collect(),
        ..e(id, scene, lo, structure, false)
    };
    vec![
        e("ma0.1", "paper-32-ma0.1", lo, true, false),
        e("ma0.5", "paper-32-ma0.5", lo, true, false),
        e("ma1", "paper-32-ma1", lo, true, false),
        e("ma3", "paper-32-ma3", lo, true, false),
        e("ma10", "paper-32-ma10", lo, true, true),
        e("ma10-nu2e-3", "paper-32-ma10-nu2e-3", lo, false, false),
        e("ma10-nu1e-3", "paper-32-ma10-nu1e-3", lo, false, false),
        e("ma10-nu5e-4", "paper-32-ma10-nu5e-4", lo, false, false),
        e("ma10-nu2e-4", "paper-32-ma10-nu2e-4", lo, false, false),
        e("ma10-hi", "paper-32-ma10", hi, false, true),
        e("ma3-hi", "paper-32-ma3", hi, false, false),
        e("ma3-gamma7-d0", "paper-32-ma3-gamma7-d0", lo, false, false),
        e("ma3-gamma1-d0", "paper-32-ma3-gamma1-d0", lo, false, false),
        // The same runs with the switch-controlled artificial viscosity and the Mach
        // control (the `-av` scenes): the method column of the report.
        e("ma1-av", "paper-32-ma1-av", lo, true, false),
        e("ma3-av", "paper-32-ma3-av", lo, true, false),
        e("ma10-av", "paper-32-ma10-av", lo, true, true),
        e("ma10-av-hi", "paper-32-ma10-av", hi, false, true),
        // The AV method beside the paper's in the viscosity (Fig. 4/5a), Mach (Fig.
        // 5b/7) and EOS (Sec. IV B) sweeps.
        av(
            "ma10-nu2e-3-av",
            "paper-32-ma10-av",
            false,
            &["viscosity.nu=2e-3"],
        ),
        av(
            "ma10-nu1e-3-av",
            "paper-32-ma10-av",
            false,
            &["viscosity.nu=1e-3"],
        ),
        av(
            "ma10-nu5e-4-av",
            "paper-32-ma10-av",
            false,
            &["viscosity.nu=5e-4"],
        ),
        av(
            "ma10-nu2e-4-av",
            "paper-32-ma10-av",
            false,
            &["viscosity.nu=2e-4"],
        ),
        av(
            "ma0.1-av",
            "paper-32-ma1-av",
            true,
            &["eos.target_mach=0.1"],
        ),
        av(
            "ma0.5-av",
            "paper-32-ma1-av",
            true,
            &["eos.target_mach=0.5"],
        ),
        av("ma3-gamma7-d0-av", "paper-32-ma3-av", false, &["eos.d=0"]),
        av(
            "ma3-gamma1-d0-av",
            "paper-32-ma3-av",
            false,
            &["eos.gamma=1", "eos.d=0"],
        ),
    ]
}

fn scene_of(e: &Entry, tier: Tier) -> Result<Resolved, ReproduceError> {
    let text = SCENES
        .iter()
        .find(|(n, _)| *n == e.scene)
        .map(|(_, t)| *t)
        .expect("every entry names an embedded scene");
    let mut sets = vec![
        format!("particles.n={}", e.n),
        format!("name=\"reproduce-{}\"", e.id),
    ];
    sets.extend(e.sets.iter().cloned());
    // A pilot run calibrates c_s to the target Mach number (the dimensional v′
    // estimate alone misses it by ~2×; see docs/scenes.md, "Target Mach number"); the `-av`
    // scenes control c_s during their spin-up instead (`sph/mach_control.rs`).
    let controlled = text.contains("mach_control_until");
    if tier == Tier::Tiny {
        sets.push("time.dynamical_times=0.5".into());
        if controlled {
            sets.push("eos.mach_control_until=0.1".into());
        } else {
            sets.push("eos.pilot_dynamical_times=0.5".into());
        }
    } else if !controlled {
        sets.push("eos.pilot_dynamical_times=2".into());
    } else {
        // The Mach pilot aims the control at the window mean (its run at n/2, no coarser
        // than 16³, shares the seed's forcing at the same fixed Δt): one run's window Ma then lands within
        // 5% of the target instead of within its E_k swing (`drivers/pilot.rs`).
        sets.push("eos.mach_pilot=true".into());
    }
    Scene::from_toml(text, e.scene, &sets)
        .and_then(|s| s.resolve())
        .map_err(|m| ReproduceError::Run {
            id: e.id.clone(),
            message: m.to_string(),
        })
}

/// The fixed Δt of `dt_probe.rs` (half the smallest adaptive Δt of a probe over the
/// first quarter of the run).
fn probe_dt(cfg: &Resolved, id: &str) -> Result<f64, ReproduceError> {
    crate::drivers::dt_probe::probe(cfg)
        .map(|p| p.fixed_dt)
        .map_err(|u| ReproduceError::Run {
            id: id.into(),
            message: format!("probe run: {u}"),
        })
}

fn options(e: &Entry, cfg: &Resolved, threads: usize) -> StreamOptions {
    let mut stages = vec!["global", "acceleration", "density"];
    if e.structure {
        stages.push("structure");
    }
    if e.spectrum {
        stages.push("spectrum");
    }
    // Lags log-spaced over 0.1–20 τ_η (nominal), in whole frames of the fixed Δt.
    let mut lags = Vec::new();
    if let (Some(dt), Some(nu), Some((fc, fr))) = (cfg.scene.time.fixed_dt, cfg.nu, cfg.forcing) {
        let tau = (nu / (fc + fr)).sqrt();
        for k in 0..14 {
            let x = 0.1 * (200f64).powf(k as f64 / 13.0);
            let l = ((x * tau / dt).round() as usize).max(1);
            if lags.last() != Some(&l) {
                lags.push(l);
            }
        }
    }
    if lags.len() < 2 {
        lags = vec![1, 2, 4, 8];
    }
    StreamOptions {
        stages: stages.into_iter().map(String::from).collect(),
        lags,
        stride: 1,
        every: 200,
        every_time: None,
        every_wall: None,
        mode: crate::pipeline::Mode::Threaded { capacity: 4 },
        threads,
        batch: 20,
        // After the Mach control froze c_s, where the scene has one.
        start: cfg
            .mach_control()
            .map_or(0.25 * cfg.t_end, |m| m.until.max(0.25 * cfg.t_end)),
        start_auto: false,
        spectrum_every: 10,
        spectrum_grid: None,
        spectrum_fit: Some((2.0, (cfg.n as f64 / 3.0).max(3.0))),
        history_depth: None,
        lags_time: None,
        ensemble: None,
    }
}

fn completed(dir: &Path) -> bool {
    read(&dir.join("stats.jsonl"))
        .ok()
        .and_then(|r| r.summary)
        .is_some_and(|s| s["status"] == "completed")
}

/// Runs (or reuses, or resumes) one entry's run directory.
fn run_entry(
    e: &Entry,
    tier: Tier,
    root: &Path,
    threads: usize,
    allow_build_change: bool,
    stop: &Arc<AtomicBool>,
) -> Result<(), ReproduceError> {
    let dir = root.join("runs").join(&e.id);
    if completed(&dir) {
        return Ok(());
    }
    let err = |m: String| ReproduceError::Run {
        id: e.id.clone(),
        message: m,
    };
    let prepared = if dir.join("checkpoint.bin").exists() {
        longrun::resume(&dir, false, allow_build_change, threads).map_err(|x| err(x.to_string()))?
    } else {
        let mut cfg = crate::drivers::pilot::calibrate(&scene_of(e, tier)?)
            .map_err(|u| err(u.to_string()))?;
        // The structure stage needs fixed lags, the Mach pilot the run's own steps.
        if e.structure || cfg.scene.eos.mach_pilot {
            let dt = probe_dt(&cfg, &e.id)?;
            let mut scene = cfg.scene.clone();
            scene.time.fixed_dt = Some(dt);
            let pilot = cfg.pilot.clone();
            cfg = scene.resolve().map_err(|x| err(x.to_string()))?;
            if let Some(p) = &pilot {
                cfg = crate::drivers::pilot::apply(&cfg, p);
            }
        }
        let opts = options(e, &cfg, threads);
        // Aimed at the statistics window (the pilot changes neither Δt nor the start).
        let cfg =
            crate::drivers::pilot::mach_pilot(&cfg, opts.start).map_err(|x| err(x.to_string()))?;
        let plan = CheckpointPlan {
            every_wall_s: Some(600.0),
            ..CheckpointPlan::default()
        };
        longrun::start(
            &dir,
            true,
            &cfg,
            &opts,
            DirPlan {
                checkpoint: plan,
                ..Default::default()
            },
            &[format!("sphturb reproduce ({})", e.id)],
        )
        .map_err(|x| err(x.to_string()))?
    };
    let longrun::Prepared {
        cfg,
        opts,
        dir: dctl,
        stats,
        offset,
    } = prepared;
    let mut ctl = Control {
        stop: Some(Arc::clone(stop)),
        dir: Some(dctl),
        progress: false,
    };
    let mut file = stats.try_clone().map_err(|x| err(x.to_string()))?;
    let mut sink = Sink::for_file(&mut file, offset, stats);
    let end = stream_with(&cfg, &opts, &mut ctl, &mut sink).map_err(|x| err(x.to_string()))?;
    let _ = crate::analysis::report::write(&dir);
    match end {
        StreamEnd::Completed | StreamEnd::OutputClosed => Ok(()),
        StreamEnd::Failed(m) | StreamEnd::BadInput(m) => Err(err(m)),
        StreamEnd::Interrupted { .. } => Err(ReproduceError::Interrupted(e.id.clone())),
    }
}

/// Runs the tier into `root`, then writes the comparison report. `progress` is told
/// each run's id before it starts. A run that fails is reported, not fatal.
pub fn run(
    tier: Tier,
    root: &Path,
    threads: usize,
    allow_build_change: bool,
    stop: &Arc<AtomicBool>,
    mut progress: impl FnMut(&str),
) -> Result<PathBuf, ReproduceError> {
    let mut failures = Vec::new();
    for e in entries(tier) {
        progress(&e.id);
        match run_entry(&e, tier, root, threads, allow_build_change, stop) {
            Ok(()) => {}
            Err(ReproduceError::Interrupted(id)) => return Err(ReproduceError::Interrupted(id)),
            Err(x) => failures.push((e.id.clone(), x.to_string())),
        }
    }
    write_report(tier, root, &failures)
}

/// Under the EOS table: what the rows ending in `-av` are, and per method the ratio
/// b(γ = 1)/b(γ = 7) at d = 0, saying whether the equation of state changes b.
fn eos_ratio_lines(runs: &[(String, RunRecords)]) -> String {
    let b = |id: &str| num(stage(runs, id, "density"), "b");
    let mut md = "\nRows ending in `-av`: the artificial viscosity with the Mach control, the same scene otherwise.\n".to_string();
    for (method, a, c) in [
        ("paper's method", "ma3-gamma1-d0", "ma3-gamma7-d0"),
        ("AV", "ma3-gamma1-d0-av", "ma3-gamma7-d0-av"),
    ] {
        if let (Some(b1), Some(b7)) = (b(a), b(c)) {
            let _ = writeln!(
                md,
                "{method}: b(γ = 1) / b(γ = 7) = {:.2} at d = 0 — {}.",
                b1 / b7,
                if (b1 / b7 - 1.0).abs() > 0.1 {
                    "the equation of state changes b, where the paper found no significant effect"
                } else {
                    "within 10%, as the paper found"
                }
            );
        }
    }
    md
}

/// The La Porta-fit flatness ± error, with the share of its ⟨a⁴⟩ that lies beyond the
/// data (where the fit only extrapolates).
/// A fit its data do not constrain is shown as such, with the stage's reason, never
/// as a number.
fn fit_shown(runs: &[(String, RunRecords)], id: &str) -> String {
    let a = stage(runs, id, "acceleration");
    if let Some(why) = a.and_then(|a| a["flatness_fit_note"].as_str()) {
        return format!("not constrained: {why}");
    }
    let se = num(a, "flatness_fit_se");
    let mut s = match (num(a, "flatness_fit"), se) {
        (Some(f), None) if a.is_some() => {
            format!("{} (no error: fewer than 2 constrained batch fits)", f3(f))
        }
        (f, se) => show(f, se),
    };
    if let Some(k) = num(a, "flatness_fit_batches_unconstrained").filter(|&k| k > 0.0) {
        s.push_str(&format!(
            " [{k} batch fits not constrained, left out of the error]"
        ));
    }
    if let Some(b) = num(a, "flatness_fit_beyond_data") {
        s.push_str(&format!(" ({:.0}% of ⟨a⁴⟩ beyond the data)", 100.0 * b));
    }
    s
}

/// The latest (final) report of a stage in a run.
fn stage<'a>(runs: &'a [(String, RunRecords)], id: &str, stage: &str) -> Option<&'a Value> {
    runs.iter()
        .find(|(i, _)| i == id)
        .and_then(|(_, r)| r.stats.get(stage))
        .map(|v| &v["report"])
}

/// The Mach control's target as the run's Mach pilot aimed it (its header), if any.
fn aimed_at(runs: &[(String, RunRecords)], id: &str) -> Option<f64> {
    runs.iter()
        .find(|(i, _)| i == id)
        .and_then(|(_, r)| r.header.as_ref())
        .and_then(|h| h["mach_pilot"]["control_target"].as_f64())
}

fn num(v: Option<&Value>, path: &str) -> Option<f64> {
    path.split('.').fold(v, |v, k| v.map(|v| &v[k]))?.as_f64()
}

/// Three decimals from 0.1 up, four below it (a close-pair ratio of 0.0011 keeps two
/// digits), exponent notation beyond.
fn f3(v: f64) -> String {
    match decimals(v) {
        Some(d) => format!("{v:.d$}"),
        None => format!("{v:.2e}"),
    }
}

/// The decimals [`f3`] prints `v` with (None: exponent notation).
fn decimals(v: f64) -> Option<usize> {
    let a = v.abs();
    if v == 0.0 || (0.1..1e4).contains(&a) {
        Some(3)
    } else if (1e-3..0.1).contains(&a) {
        Some(4)
    } else {
        None
    }
}

/// `v ± se`, the error to the value's decimals (exponent notation where it is below them).
fn show(v: Option<f64>, se: Option<f64>) -> String {
    match (v, se) {
        (Some(v), Some(s)) => match decimals(v) {
            Some(d) if s.abs() >= 0.5 * 10f64.powi(-(d as i32)) => {
                format!("{} ± {s:.d$}", f3(v))
            }
            _ => format!("{} ± {s:.2e}", f3(v)),
        },
        (Some(v), None) => f3(v),
        _ => "— (run missing or failed)".into(),
    }
}

/// "K (n/4 = …)": where the shell sums stop falling, beside a quarter of the
/// particles per side.
fn falls_to(k: Option<f64>, n_side: Option<usize>) -> String {
    match (k, n_side) {
        (Some(k), Some(n)) => format!("{k} ({})", n as f64 / 4.0),
        (Some(k), None) => format!("{k}"),
        _ => "–".into(),
    }
}

fn diff(ours: Option<f64>, paper: f64) -> String {
    match ours {
        Some(o) => {
            let rel = 100.0 * (o - paper) / paper.abs();
            let sign = if o >= paper { "+" } else { "" };
            format!("{sign}{} ({sign}{}%)", f3(o - paper), f3(rel))
        }
        None => "—".into(),
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn write_report(
    tier: Tier,
    root: &Path,
    failures: &[(String, String)],
) -> Result<PathBuf, ReproduceError> {
    let (lo, hi) = tier.sizes();
    let runs: Vec<(String, RunRecords)> = entries(tier)
        .into_iter()
        .filter_map(|e| {
            read(&root.join("runs").join(&e.id).join("stats.jsonl"))
                .ok()
                .map(|r| (e.id, r))
        })
        .collect();
    let g = |id: &str, s: &str, p: &str| num(stage(&runs, id, s), p);
    let mut md = String::new();
    let mut rows: Vec<Value> = Vec::new();
    let _ = writeln!(
        md,
        "# Reproduction of Shi, Ellero & Adams (2012), tier `{tier:?}`\n"
    );
    let _ = writeln!(
        md,
        "Runs at {lo}³ (sweeps) and {hi}³ (resolution partners); the paper used 32³ and 64³. Every number of ours is the final report of a run under `runs/<id>/` (± batch-means standard error). Definitions: docs/streaming.md, *Stages and their definitions*.\n"
    );
    let mut row = |md: &mut String,
                   fig: &str,
                   what: &str,
                   paper: &str,
                   ours: String,
                   d: String,
                   id: &str| {
        let _ = writeln!(md, "| {fig} | {what} | {paper} | {ours} | {d} | `{id}` |");
        rows.push(json!({"figure": fig, "quantity": what, "paper": paper, "ours": ours, "difference": d, "run": id}));
    };
    let _ = writeln!(md, "## The paper's numbers beside ours\n");
    let _ = writeln!(
        md,
        "| figure | quantity | paper | ours | ours − paper | run |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    // Fig. 2: the slope over the paper's range at both resolutions, and over the
    // resolved range (2 ≤ k ≤ n/6) where the run has one (not below 18³).
    for (what, key, id, optional) in [
        (
            format!("spectrum slope, Ma = 10, {hi}³"),
            "slope",
            "ma10-hi",
            false,
        ),
        (
            format!("spectrum slope over 2 ≤ k ≤ n/6 (resolved), Ma = 10, {hi}³"),
            "slope_resolved",
            "ma10-hi",
            true,
        ),
        (
            format!(
                "spectrum slope, normalised interpolation (÷ its lattice transfer), Ma = 10, {hi}³"
            ),
            "interpolated.slope",
            "ma10-hi",
            true,
        ),
        (
            format!("the same over 2 ≤ k ≤ n/6 with the AV (`ma10-av-hi`), {hi}³"),
            "interpolated.slope_resolved",
            "ma10-av-hi",
            true,
        ),
        (
            format!("spectrum slope, Ma = 10, {lo}³"),
            "slope",
            "ma10",
            false,
        ),
    ] {
        let v = g(id, "spectrum", key);
        if optional && v.is_none() {
            continue;
        }
        let se = g(id, "spectrum", &format!("{key}_se"));
        row(
            &mut md,
            "Fig. 2",
            &what,
            "−1.9",
            show(v, se),
            diff(v, -1.9),
            id,
        );
    }
    for (id, n) in [("ma3", lo), ("ma3-hi", hi)] {
        let b = g(id, "density", "b");
        row(
            &mut md,
            "Fig. 3",
            &format!("b of the lognormal fit, Ma = 3, {n}³"),
            "≈ 0.14",
            show(b, g(id, "density", "b_se")),
            diff(b, 0.14),
            id,
        );
    }
    for (id, n, paper) in [("ma3", lo, 0.833), ("ma3-hi", hi, 0.838)] {
        let s = g(id, "density", "ln_rho_per_volume.skewness");
        row(
            &mut md,
            "Fig. 3",
            &format!("skewness of ln ρ (volume), Ma = 3, {n}³"),
            &format!("{paper}"),
            show(s, g(id, "density", "ln_rho_se.per_volume.skewness")),
            diff(s, paper),
            id,
        );
        let s = g(id, "density", "rho_per_volume.skewness");
        row(
            &mut md,
            "Fig. 3",
            &format!("skewness of ρ (volume), Ma = 3, {n}³"),
            &format!("{paper}"),
            show(s, None),
            diff(s, paper),
            id,
        );
    }
    let (s1, s2) = (
        g("ma3", "density", "ln_rho_per_volume.skewness"),
        g("ma3-hi", "density", "ln_rho_per_volume.skewness"),
    );
    row(
        &mut md,
        "Fig. 3",
        &format!("relative change of the ln ρ skewness, {lo}³ → {hi}³"),
        "< 1% (0.6%)",
        match (s1, s2) {
            (Some(a), Some(b)) => format!("{:.1}%", 100.0 * (b - a).abs() / a.abs()),
            _ => "—".into(),
        },
        "".into(),
        "ma3, ma3-hi",
    );
    for (id, n, paper) in [("ma10", lo, 47.3), ("ma10-hi", hi, 49.3)] {
        let f = g(id, "acceleration", "flatness");
        row(
            &mut md,
            "Fig. 6",
            &format!("acceleration flatness, Ma = 10, {n}³"),
            &format!("{paper}"),
            show(f, g(id, "acceleration", "flatness_se")),
            diff(f, paper),
            id,
        );
        let f = g(id, "acceleration", "flatness_fit");
        row(
            &mut md,
            "Fig. 6",
            &format!("La Porta-fit flatness, Ma = 10, {n}³"),
            &format!("{paper}"),
            fit_shown(&runs, id),
            diff(f, paper),
            id,
        );
    }
    let (f1, f2) = (
        g("ma10", "acceleration", "flatness"),
        g("ma10-hi", "acceleration", "flatness"),
    );
    row(
        &mut md,
        "Fig. 6",
        &format!("relative change of the flatness, {lo}³ → {hi}³"),
        "< 5% (4.1%)",
        match (f1, f2) {
            (Some(a), Some(b)) => format!("{:.1}%", 100.0 * (b - a).abs() / a.abs()),
            _ => "—".into(),
        },
        "".into(),
        "ma10, ma10-hi",
    );

    // Flatness against Re_λ (Fig. 5a) and against Ma (Fig. 5b).
    let _ = writeln!(
        md,
        "\n## Fig. 4 and Fig. 5a: flatness against Re_λ at Ma = 10 ({lo}³)\n"
    );
    let _ = writeln!(md, "The paper: the flatness rises steeply for 45 ≤ Re_λ ≤ 300 and levels off towards Re_λ ≈ 1000 (no table; read off its Fig. 5a).\n");
    let _ = writeln!(
        md,
        "| run | ν | Re_λ effective | Re_λ measured | Re_λ nominal | Ma reached | noise | E_k drift | flatness | La Porta flatness |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut re_pts = Vec::new();
    let mut re_fit = Vec::new();
    let mut re_pts_av = Vec::new();
    for (id, nu) in [
        ("ma10-nu2e-3", 2e-3),
        ("ma10-nu1e-3", 1e-3),
        ("ma10-nu5e-4", 5e-4),
        ("ma10-nu2e-4", 2e-4),
        ("ma10", 1e-4),
        ("ma10-nu2e-3-av", 2e-3),
        ("ma10-nu1e-3-av", 1e-3),
        ("ma10-nu5e-4-av", 5e-4),
        ("ma10-nu2e-4-av", 2e-4),
        ("ma10-av", 1e-4),
    ] {
        // The effective Re_λ (ν + ν_AV against the measured ε_visc + ε_AV): the
        // measured one where the run has no AV; the curve's abscissa.
        let re_eff = g(id, "global", "re_lambda_effective");
        let re = g(id, "global", "re_lambda");
        let f = g(id, "acceleration", "flatness");
        let ff = g(id, "acceleration", "flatness_fit");
        let _ = writeln!(
            md,
            "| `{id}` | {nu:e} | {} | {} | {} | {} | {} | {} | {} | {} |",
            show(re_eff, None),
            show(re, None),
            show(g(id, "global", "re_lambda_nominal"), None),
            show(g(id, "global", "mach.mean"), None),
            show(g(id, "global", "noise_fraction.mean"), None),
            show(g(id, "global", "e_kin_drift"), None),
            show(f, g(id, "acceleration", "flatness_se")),
            fit_shown(&runs, id)
        );
        let with_av = id.ends_with("-av");
        if let (Some(r), Some(f)) = (re_eff.or(re), f) {
            if with_av {
                re_pts_av.push((r, f));
            } else {
                re_pts.push((r, f));
            }
        }
        if let (Some(r), Some(f), false) = (re_eff.or(re), ff, with_av) {
            re_fit.push((r, f));
        }
    }
    let _ = writeln!(
        md,
        "\n## Fig. 5b and Fig. 7: flatness against Ma ({lo}³, ν = 1e-4)\n"
    );
    let _ = writeln!(md, "The paper: near-Gaussian at Ma = 0.1, more intermittent with Ma, levelling off at large Ma.\n");
    let _ = writeln!(md, "| run | Ma target | Ma reached | noise | E_k drift | Re_λ measured | flatness | La Porta flatness | min ζ_4 at τ/τ_η |");
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut ma_pts = Vec::new();
    let mut pdfs = Vec::new();
    let mut zeta4 = Vec::new();
    let mut ma_pts_av = Vec::new();
    for (id, ma) in [
        ("ma0.1", 0.1),
        ("ma0.5", 0.5),
        ("ma1", 1.0),
        ("ma3", 3.0),
        ("ma10", 10.0),
        ("ma0.1-av", 0.1),
        ("ma0.5-av", 0.5),
        ("ma1-av", 1.0),
        ("ma3-av", 3.0),
        ("ma10-av", 10.0),
    ] {
        let f = g(id, "acceleration", "flatness");
        let reached = g(id, "global", "mach.mean");
        if let (Some(m), Some(f)) = (reached, f) {
            if id.ends_with("-av") {
                ma_pts_av.push((m, f));
            } else {
                ma_pts.push((m, f));
            }
        }
        if let Some(a) = stage(&runs, id, "acceleration") {
            let x = floats(&a["pdf"]["a_over_rms"]);
            let y = floats(&a["pdf"]["density"]);
            let method = if id.ends_with("-av") { " (AV)" } else { "" };
            pdfs.push(Curve::line(
                &format!("Ma = {ma}{method}"),
                x.into_iter().zip(y).collect(),
            ));
        }
        let mut dip = "—".to_string();
        if let Some(s) = stage(&runs, id, "structure") {
            let lags = s["lags"].as_array().cloned().unwrap_or_default();
            let z4 = s["zeta"]
                .as_array()
                .and_then(|z| z.iter().find(|z| z["p"] == 4))
                .cloned();
            if let Some(z4) = z4 {
                let vals = floats(&z4["zeta"]);
                let pts: Vec<(f64, f64)> = lags
                    .iter()
                    .zip(&vals)
                    .map(|(l, &v)| (l["tau_over_tau_eta"].as_f64().unwrap_or(f64::NAN), v))
                    .collect();
                if let Some(&(t, v)) = pts
                    .iter()
                    .filter(|p| p.1.is_finite())
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                {
                    dip = format!("{v:.3} at {t:.2}");
                }
                let method = if id.ends_with("-av") { " (AV)" } else { "" };
                zeta4.push(Curve::line(&format!("Ma = {ma}{method}"), pts));
            }
        }
        let _ = writeln!(
            md,
            "| `{id}` | {ma} | {} | {} | {} | {} | {} | {} | {dip} |",
            show(reached, g(id, "global", "mach.se")),
            show(g(id, "global", "noise_fraction.mean"), None),
            show(g(id, "global", "e_kin_drift"), None),
            show(g(id, "global", "re_lambda"), None),
            show(f, g(id, "acceleration", "flatness_se")),
            fit_shown(&runs, id)
        );
    }
    let _ = writeln!(
        md,
        "\n## The method: the paper's as printed against the switch-controlled artificial viscosity\n"
    );
    let _ = writeln!(md, "Each pair is the same scene, forcing and seed; `-av` adds Monaghan's (1997) artificial viscosity with the Cullen–Dehnen switch and controls c_s to the target Mach number during the spin-up (docs/artificial-viscosity.md), aimed by the Mach pilot beyond the tiny tier (`eos.mach_pilot`: a run at n/2, no coarser than 16³, with the same seed and fixed Δt to the end; its window mean Ma_p sets the control's target T²/Ma_p, shown as `control`). `noise` is the window-mean share of E_k at scales ≲ h (≈ 0.97 for particle noise), `close pairs` the window-mean ⟨|Δv|²⟩/2⟨|v|²⟩ of pairs closer than 0.25Δx (→ 1 for independent neighbours; Phantom's driven 32³ Ma 6.8: 0.004), `E_k drift` the least-squares change of E_k over the window relative to its mean (then over the window's last 4 T_D, ± its error for a stationary flow; none where the window is shorter), `dissipated/injected` the energy balance over the window, `beyond k ≤ 3` the window-mean share of Σ|v|² a least-squares fit of the |k| ≤ 3 Fourier modes leaves (frames every 256 steps; Phantom's driven 32³ Ma 6.8: 0.17), `k ≤ 6` the same for |k| ≤ 6 (frames every 1024 steps; Phantom's: 0.04), `spectrum slope` the least-squares slope of ln E_shell over 2 ≤ k ≤ n/3 (the paper's range) and over 2 ≤ k ≤ n/6 (the resolved range; none below 18³), `E falls to k` the largest K with E_shell(1) > … > E_shell(K), beside n/4; `interpolated` the same slope over 2 ≤ k ≤ n/6 and fall from the spectrum of the normalised SPH interpolation of the velocities divided by its lattice transfer (src/stats/sph_interpolation.rs: the M4′ deposit's shell sums carry a white floor from the clustered positions that the interpolation does not; docs/artificial-viscosity.md, *The spectrum's floor*).\n");
    let _ = writeln!(md, "| run | method | Ma target | Ma reached | noise | close pairs | beyond k ≤ 3 | k ≤ 6 | E_k drift | last 4 T_D | dissipated/injected | flatness | spectrum slope, k ≤ n/3 | k ≤ n/6 | E falls to k (n/4) | interpolated: slope k ≤ n/6 | falls to k (n/4) |");
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for (plain, av) in METHOD_PAIRS {
        for (id, method) in [(*plain, "paper"), (*av, "AV (Cullen–Dehnen)")] {
            let scene = entries(tier)
                .iter()
                .find(|e| e.id == id)
                .and_then(|e| scene_of(e, tier).ok());
            let target = scene.as_ref().and_then(|c| c.scene.eos.target_mach);
            let n_side = scene.as_ref().map(|c| c.scene.particles.n);
            let aimed = aimed_at(&runs, id);
            let _ = writeln!(
                md,
                "| `{id}` | {method} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                match (target, aimed) {
                    (Some(t), Some(c)) => format!("{t} (control {c:.2})"),
                    (Some(t), None) => format!("{t}"),
                    (None, _) => "–".into(),
                },
                show(g(id, "global", "mach.mean"), g(id, "global", "mach.se")),
                show(
                    g(id, "global", "noise_fraction.mean"),
                    g(id, "global", "noise_fraction.se")
                ),
                show(
                    g(id, "global", "close_pair_ratio.mean"),
                    g(id, "global", "close_pair_ratio.se")
                ),
                show(
                    g(id, "global", "residual_beyond_k3.mean"),
                    g(id, "global", "residual_beyond_k3.se")
                ),
                match g(id, "global", "residual_beyond_k6.mean") {
                    Some(v) => show(Some(v), g(id, "global", "residual_beyond_k6.se")),
                    None => "–".into(),
                },
                show(g(id, "global", "e_kin_drift"), None),
                match g(id, "global", "e_kin_drift_last_4_t_dyn.drift") {
                    Some(v) => show(Some(v), g(id, "global", "e_kin_drift_last_4_t_dyn.se")),
                    None => "–".into(),
                },
                show(
                    g(id, "global", "energy_balance.dissipated_over_injected"),
                    None
                ),
                show(
                    g(id, "acceleration", "flatness"),
                    g(id, "acceleration", "flatness_se")
                ),
                match g(id, "spectrum", "slope") {
                    Some(v) => show(Some(v), g(id, "spectrum", "slope_se")),
                    None => "–".into(),
                },
                match g(id, "spectrum", "slope_resolved") {
                    Some(v) => show(Some(v), g(id, "spectrum", "slope_resolved_se")),
                    None => "–".into(),
                },
                falls_to(g(id, "spectrum", "E_shell_decreasing_to"), n_side),
                match g(id, "spectrum", "interpolated.slope_resolved") {
                    Some(v) => show(Some(v), g(id, "spectrum", "interpolated.slope_resolved_se")),
                    None => "–".into(),
                },
                falls_to(
                    g(id, "spectrum", "interpolated.E_shell_decreasing_to"),
                    n_side
                ),
            );
            rows.push(json!({
                "figure": "method", "run": id, "method": method,
                "mach": g(id, "global", "mach.mean"),
                "mach_control_target": aimed,
                "noise_fraction": g(id, "global", "noise_fraction.mean"),
                "close_pair_ratio": g(id, "global", "close_pair_ratio.mean"),
                "residual_beyond_k3": g(id, "global", "residual_beyond_k3.mean"),
                "residual_beyond_k6": g(id, "global", "residual_beyond_k6.mean"),
                "e_kin_drift": g(id, "global", "e_kin_drift"),
                "e_kin_drift_last_4_t_dyn": g(id, "global", "e_kin_drift_last_4_t_dyn.drift"),
                "dissipated_over_injected": g(id, "global", "energy_balance.dissipated_over_injected"),
                "flatness": g(id, "acceleration", "flatness"),
                "spectrum_slope": g(id, "spectrum", "slope"),
                "spectrum_slope_resolved": g(id, "spectrum", "slope_resolved"),
                "e_shell_decreasing_to": g(id, "spectrum", "E_shell_decreasing_to"),
                "interpolated_slope_resolved": g(id, "spectrum", "interpolated.slope_resolved"),
                "interpolated_e_shell_decreasing_to": g(id, "spectrum", "interpolated.E_shell_decreasing_to"),
            }));
        }
    }
    let _ = writeln!(md, "\n## Fig. 8: ζ_4(τ/τ_η)\n");
    let _ = writeln!(md, "The paper: ζ_4 → 2 (non-intermittent) only for τ ≪ τ_η, with the strongest deviation (a dip below 2) in τ_η ≲ τ ≲ 5τ_η, for every Ma. Ours: the minimum of ζ_4 and where it lies are in the table above (τ_η nominal, (ν/ε0)^½); the curves are in `zeta4.svg`.\n");
    let _ = writeln!(md, "## Sensitivity to the EOS (Sec. IV B, Ma = 3, {lo}³)\n");
    let _ = writeln!(md, "The paper: insignificant changes for γ = 1, 7 and d = 0, −1 at the same effective sound speed (here: the same c_s, as dp/dρ at ρ0 = c_s² for every γ and d).\n");
    let _ = writeln!(
        md,
        "| run | γ | d | Ma reached | flatness | skewness of ln ρ | b |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- |");
    for (id, gam, d) in [
        ("ma3", 7, -1),
        ("ma3-gamma7-d0", 7, 0),
        ("ma3-gamma1-d0", 1, 0),
        ("ma3-av", 7, -1),
        ("ma3-gamma7-d0-av", 7, 0),
        ("ma3-gamma1-d0-av", 1, 0),
    ] {
        let _ = writeln!(
            md,
            "| `{id}` | {gam} | {d} | {} | {} | {} | {} |",
            show(g(id, "global", "mach.mean"), None),
            show(
                g(id, "acceleration", "flatness"),
                g(id, "acceleration", "flatness_se")
            ),
            show(
                g(id, "density", "ln_rho_per_volume.skewness"),
                g(id, "density", "ln_rho_se.per_volume.skewness")
            ),
            show(g(id, "density", "b"), g(id, "density", "b_se"))
        );
    }
    md.push_str(&eos_ratio_lines(&runs));
    if !failures.is_empty() {
        let _ = writeln!(md, "\n## Runs that failed\n");
        for (id, m) in failures {
            let _ = writeln!(md, "- `{id}`: {m}");
        }
    }
    let mut figures = Vec::new();
    let mut fig = |name: &str, panels: Vec<Panel>| -> Result<(), ReproduceError> {
        write_svg(&root.join(name), &panels).map_err(ReproduceError::Other)?;
        figures.push(name.to_string());
        Ok(())
    };
    if let Some(s) = stage(&runs, "ma10-hi", "spectrum").or(stage(&runs, "ma10", "spectrum")) {
        let k = floats(&s["k"]);
        let e = floats(&s["E_paper"]);
        let pts: Vec<(f64, f64)> = k.into_iter().zip(e).filter(|p| p.0 >= 1.0).collect();
        let guide: Vec<(f64, f64)> = pts
            .first()
            .map(|&(k0, e0)| {
                [1.0, 10.0f64]
                    .map(|k| (k, e0 * (k / k0).powf(-1.9)))
                    .to_vec()
            })
            .unwrap_or_default();
        fig(
            "fig2_spectrum.svg",
            vec![Panel {
                title: "Fig. 2: energy spectrum at Ma = 10".into(),
                x_label: "k  [2π/L]".into(),
                y_label: "4πk²⟨E(k)⟩  [(L/T)² per unit mass]".into(),
                log_x: true,
                log_y: true,
                curves: vec![
                    Curve::markers("ours", pts),
                    Curve::line("slope −1.9 (paper)", guide),
                ],
            }],
        )?;
    }
    let dens: Vec<Curve> = [("ma3", lo), ("ma3-hi", hi)]
        .iter()
        .filter_map(|(id, n)| {
            let d = stage(&runs, id, "density")?;
            let s = floats(&d["pdf_per_volume"]["s"]);
            let p = floats(&d["pdf_per_volume"]["density"]);
            Some(Curve::line(
                &format!("{n}³"),
                s.into_iter().zip(p).collect(),
            ))
        })
        .collect();
    fig(
        "fig3_density_pdf.svg",
        vec![Panel {
            title: "Fig. 3: PDF of ln ρ at Ma = 3".into(),
            x_label: "s = ln(ρ/ρ0)".into(),
            y_label: "PDF".into(),
            log_x: false,
            log_y: true,
            curves: dens,
        }],
    )?;
    fig(
        "fig5a_flatness_re.svg",
        vec![Panel {
            title: "Fig. 5a: flatness against Re_λ at Ma = 10".into(),
            x_label:
                "Re_λ (effective: ν + ν_AV against ε_visc + ε_AV; the measured one without the AV)"
                    .into(),
            y_label: "flatness ⟨a′⁴⟩/⟨a′²⟩²".into(),
            log_x: true,
            log_y: false,
            curves: vec![
                Curve::markers("direct (paper's method)", re_pts),
                Curve::markers("La Porta fit (paper's method)", re_fit),
                Curve::markers("direct (AV)", re_pts_av),
            ],
        }],
    )?;
    fig(
        "fig5b_flatness_ma.svg",
        vec![Panel {
            title: "Fig. 5b: flatness against Ma".into(),
            x_label: "Ma (reached)".into(),
            y_label: "flatness ⟨a′⁴⟩/⟨a′²⟩²".into(),
            log_x: true,
            log_y: false,
            curves: vec![
                Curve::markers("direct (paper's method)", ma_pts),
                Curve::markers("direct (AV)", ma_pts_av),
            ],
        }],
    )?;
    fig(
        "fig7_acceleration_pdfs.svg",
        vec![Panel {
            title: "Fig. 7: acceleration PDFs for different Ma".into(),
            x_label: "a′/a′_rms".into(),
            y_label: "PDF".into(),
            log_x: false,
            log_y: true,
            curves: pdfs,
        }],
    )?;
    fig(
        "fig8_zeta4.svg",
        vec![Panel {
            title: "Fig. 8: local scaling exponent ζ_4".into(),
            x_label: "τ/τ_η".into(),
            y_label: "ζ_4".into(),
            log_x: true,
            log_y: false,
            curves: zeta4,
        }],
    )?;
    let _ = writeln!(md, "\n## Figures\n");
    for f in &figures {
        let _ = writeln!(md, "![{f}]({f})\n");
    }
    let io = |p: PathBuf, t: String| {
        std::fs::write(&p, t).map_err(|e| ReproduceError::Io {
            path: p.display().to_string(),
            source: e,
        })
    };
    io(root.join("reproduce.md"), md)?;
    io(
        root.join("reproduce.json"),
        serde_json::to_string_pretty(&json!({"tier": format!("{tier:?}"), "rows": rows, "failures": failures, "figures": figures}))
            .expect("serialises")
            + "\n",
    )?;
    Ok(root.join("reproduce.md"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Mach pilot needs the fixed Δt the probe gives and a control to aim: every
    /// `-av` row beyond the tiny tier asks for it, no paper-method row does (they set
    /// c_s by the 2 T_D pilot), and the tiny tier's 8³ rows, half a T_D long, do without.
    #[test]
    fn av_rows_aim_their_mach_control_with_the_pilot_beyond_the_tiny_tier() {
        for tier in [Tier::Tiny, Tier::Quick, Tier::Paper] {
            for e in entries(tier) {
                let cfg = scene_of(&e, tier).unwrap();
                let av = cfg.scene.eos.mach_control_until.is_some();
                assert_eq!(av, e.scene.ends_with("-av"), "{}", e.id);
                let expected = av && tier != Tier::Tiny;
                assert_eq!(cfg.scene.eos.mach_pilot, expected, "{} {tier:?}", e.id);
                assert_eq!(
                    cfg.scene.eos.pilot_dynamical_times.is_some(),
                    !av,
                    "{}",
                    e.id
                );
            }
        }
    }
}
