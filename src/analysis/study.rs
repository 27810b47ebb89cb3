//! `sphturb study STUDY.toml`: what accuracy costs in time, measured.
//!
//! A study names a base scene, the knobs to vary (axes: any scene field as a `--set`
//! path, or a stream option `stream.stride`, `stream.history_depth`, `stream.batch`,
//! `stream.spectrum_every`; an axis value may be a table setting several knobs
//! together, e.g. kernel and κ) and the accuracy measures. It runs every setting of
//! the Cartesian product of the axes **sequentially**, each with the whole thread pool
//! (two runs side by side on 2 cores would each time the other's interference), and
//! records per setting: wall time (median of `repeat` runs; the results themselves are
//! deterministic), CPU time (user + system of the process, from /proc/self/stat),
//! particle-steps per second, the estimated memory (engine arrays + structure history,
//! as `sphturb check` computes it), and every measure with its error bar.
//!
//! Measures (error definitions):
//! * `taylor-green-total`: the decay rate r_ν of the Taylor–Green mode's energy (the
//!   mode's amplitude A, the projection of v on u_TG; least-squares slope of ln A²
//!   against t at every step from 5% of the end time on) against the exact 4ν: error
//!   |r_ν/(4ν) − 1|, the method's numerical dissipation included; error bar from the
//!   fit's standard error. Needs a Taylor–Green scene; needs no reference.
//! * `taylor-green`: the viscous part, r_ν − r_0, with r_0 the rate of the same scene
//!   without viscosity (a second run, timed with the first): error |(r_ν − r_0)/(4ν) − 1|,
//!   the accuracy of the viscous operator itself.
//! * `flatness` (acceleration flatness, relative change), `lnrho-skewness` (skewness of
//!   ln ρ per volume, absolute change), `spectrum-slope` (the slope of ln E_shell over
//!   2 ≤ k ≤ n/3, absolute change), `spectrum-slope-resolved` (the same over the range
//!   the particles resolve, 2 ≤ k ≤ n/6; absolute change), `spectrum-slope-interpolated`
//!   (that range's slope of the normalised interpolation's spectrum, sph_interpolation.rs;
//!   absolute change), `structure-online` (S_2 at
//!   the longest lag, relative change): against the
//!   reference setting (the last one unless `reference` names another, e.g. the finest
//!   resolution, or an exact online estimator: history depth ≥ longest lag), with the
//!   error bar √(se² + se_ref²) from the batch-means standard errors. Use the same seed
//!   and a fixed Δt in the base scene so that settings share their random numbers.
//! * `noise` (the window-mean `noise_fraction`, its own error), `close-pair` (the
//!   window-mean `close_pair_ratio`, its own error), `mach-error`
//!   (|⟨Ma⟩/Ma_target − 1|) and `e-kin-drift` (|d|, d the least-squares change of E_k
//!   over the window relative to its mean, with the error of a correlated series):
//!   absolute, no reference (`study-dissipation.toml`).
//!
//! The study's `[stream]` table gives the stream options of every setting (`start`,
//! `lags`, `batch`, `stride`, `history_depth`, `spectrum_every`); its lags are in steps
//! of the fixed Δt (converted to frames of each setting's stride, so that a lag is the
//! same τ in every setting).
//!
//! Output in `--out DIR`: `study.json` (every setting, timing and error), `study.md`
//! (the same as a table) and `pareto.svg` (error against wall time per measure, log–log,
//! the Pareto front — settings no other setting beats in both — joined by a line).

use crate::analysis::plots::{write_svg, Curve, Panel};
use crate::drivers::stream::{stream, StreamOptions};
use crate::scene::{Resolved, Scene};
use crate::sph::engine::Simulation;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum StudyError {
    #[error("cannot read study file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("malformed study {path}: {message}")]
    Parse { path: String, message: String },
    #[error("invalid value for `{field}`: {value}; {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    #[error("setting {label}: {message}")]
    Setting { label: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{0}")]
    Plot(String),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Measure {
    TaylorGreen,
    TaylorGreenTotal,
    Flatness,
    LnrhoSkewness,
    SpectrumSlope,
    /// The slope over the resolved range 2 ≤ k ≤ n/6 (spectrum stage `slope_resolved`).
    SpectrumSlopeResolved,
    /// The same from the normalised interpolation (spectrum stage
    /// `interpolated.slope_resolved`; sph_interpolation.rs).
    SpectrumSlopeInterpolated,
    StructureOnline,
    /// The window-mean `noise_fraction` (global stage): its own error, no reference.
    Noise,
    /// The window-mean `close_pair_ratio` (global stage): its own error, no reference.
    ClosePair,
    /// |⟨Ma⟩/Ma_target − 1| over the window (global stage), no reference.
    MachError,
    /// |E_k drift| over the window (global stage `e_kin_drift`), no reference.
    EKinDrift,
}

impl Measure {
    pub fn name(self) -> &'static str {
        match self {
            Measure::TaylorGreen => "taylor-green",
            Measure::TaylorGreenTotal => "taylor-green-total",
            Measure::Flatness => "flatness",
            Measure::LnrhoSkewness => "lnrho-skewness",
            Measure::SpectrumSlope => "spectrum-slope",
            Measure::SpectrumSlopeResolved => "spectrum-slope-resolved",
            Measure::SpectrumSlopeInterpolated => "spectrum-slope-interpolated",
            Measure::StructureOnline => "structure-online",
            Measure::Noise => "noise",
            Measure::ClosePair => "close-pair",
            Measure::MachError => "mach-error",
            Measure::EKinDrift => "e-kin-drift",
        }
    }

    fn definition(self) -> &'static str {
        match self {
            Measure::TaylorGreen => {
                "|(r_ν − r_0)/(4ν) − 1|, r the mode energy's decay rate with ν and inviscid"
            }
            Measure::TaylorGreenTotal => "|r_ν/(4ν) − 1|, numerical dissipation included",
            Measure::Flatness => "|F/F_ref − 1|, F the acceleration flatness",
            Measure::LnrhoSkewness => "|S − S_ref|, S the skewness of ln ρ (per volume)",
            Measure::SpectrumSlope => "|α − α_ref|, α the spectrum slope over 2 ≤ k ≤ n/3",
            Measure::SpectrumSlopeResolved => {
                "|α − α_ref|, α the spectrum slope over the resolved range 2 ≤ k ≤ n/6"
            }
            Measure::SpectrumSlopeInterpolated => {
                "|α − α_ref|, α the slope over 2 ≤ k ≤ n/6 of the normalised interpolation's spectrum ÷ its lattice transfer"
            }
            Measure::StructureOnline => "|S_2/S_2,ref − 1| at the longest lag",
            Measure::Noise => "⟨noise_fraction⟩, the share of E_k at scales ≲ h (no reference)",
            Measure::ClosePair => "⟨close_pair_ratio⟩, ⟨|Δv|²⟩/2⟨|v|²⟩ over pairs closer than 0.25Δx (no reference; Phantom's driven 32³ Ma 6.8: 0.004)",
            Measure::MachError => "|⟨Ma⟩/Ma_target − 1| over the window (no reference)",
            Measure::EKinDrift => {
                "|least-squares change of E_k over the window| / ⟨E_k⟩ (no reference)"
            }
        }
    }

    fn relative(self) -> bool {
        matches!(self, Measure::Flatness | Measure::StructureOnline)
    }
}

fn one() -> usize {
    1
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StudyStream {
    #[serde(default)]
    pub start: f64,
    #[serde(default = "default_lags")]
    pub lags: String,
    #[serde(default = "default_batch")]
    pub batch: usize,
    #[serde(default = "default_stride")]
    pub stride: u64,
    #[serde(default)]
    pub history_depth: Option<usize>,
    #[serde(default = "default_spectrum_every")]
    pub spectrum_every: u64,
}

fn default_lags() -> String {
    "1,2,4,8,16".into()
}
fn default_batch() -> usize {
    20
}
fn default_stride() -> u64 {
    1
}
fn default_spectrum_every() -> u64 {
    10
}

impl Default for StudyStream {
    fn default() -> Self {
        StudyStream {
            start: 0.0,
            lags: default_lags(),
            batch: default_batch(),
            stride: default_stride(),
            history_depth: None,
            spectrum_every: default_spectrum_every(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// The knob (a scene path or `stream.<option>`); omitted when every value is a
    /// table of knobs set together.
    #[serde(default)]
    pub key: Option<String>,
    pub values: Vec<toml::Value>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// The base scene, relative to the study file's directory.
    pub scene: String,
    /// Overrides of the base scene shared by every setting.
    #[serde(default)]
    pub set: Vec<String>,
    pub measures: Vec<Measure>,
    /// Index of the reference setting (default: the last).
    #[serde(default)]
    pub reference: Option<usize>,
    /// Timed runs per setting (the median wall time is reported).
    #[serde(default = "one")]
    pub repeat: usize,
    #[serde(default)]
    pub stream: StudyStream,
    pub axis: Vec<Axis>,
}

/// One point of the matrix: its knob values.
#[derive(Clone, Debug, Serialize)]
pub struct Setting {
    pub label: String,
    pub knobs: Vec<(String, String)>,
}

/// A measured estimate with its standard error.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub se: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SettingResult {
    pub setting: Setting,
    pub n_particles: usize,
    pub steps: u64,
    pub wall_s: f64,
    pub wall_s_runs: Vec<f64>,
    pub cpu_s: Option<f64>,
    pub particle_steps_per_s: f64,
    pub memory_bytes_estimate: f64,
    /// Raw estimates per measure.
    pub estimates: Vec<(Measure, Estimate)>,
    /// Errors per measure (None for the reference of a reference-based measure).
    pub errors: Vec<(Measure, Option<Estimate>)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct StudyResult {
    pub name: String,
    pub description: String,
    pub reference: usize,
    pub threads: usize,
    pub measures: Vec<Measure>,
    pub settings: Vec<SettingResult>,
    pub build: crate::buildinfo::BuildInfo,
}

/// Reads a study file.
pub fn load(path: &Path) -> Result<(StudySpec, PathBuf), StudyError> {
    let text = std::fs::read_to_string(path).map_err(|e| StudyError::Read {
        path: path.display().to_string(),
        source: e,
    })?;
    let spec: StudySpec = toml::from_str(&text).map_err(|e| StudyError::Parse {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let base = path.parent().unwrap_or(Path::new(".")).join(&spec.scene);
    Ok((spec, base))
}

fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> StudyError {
    StudyError::Invalid {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// The Cartesian product of the axes, in order (the last axis varies fastest).
pub fn settings(spec: &StudySpec) -> Result<Vec<Setting>, StudyError> {
    if spec.axis.is_empty() {
        return Err(invalid("axis", "[]", "give at least one [[axis]]"));
    }
    let mut out: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for (i, ax) in spec.axis.iter().enumerate() {
        if ax.values.is_empty() {
            return Err(invalid(
                &format!("axis[{i}].values"),
                "[]",
                "give at least one value",
            ));
        }
        let mut opts: Vec<Vec<(String, String)>> = Vec::new();
        for v in &ax.values {
            match (v, &ax.key) {
                (toml::Value::Table(t), None) => {
                    opts.push(t.iter().map(|(k, v)| (k.clone(), toml_text(v))).collect())
                }
                (v, Some(k)) if !v.is_table() => opts.push(vec![(k.clone(), toml_text(v))]),
                (v, _) => {
                    return Err(invalid(
                        &format!("axis[{i}]"),
                        v,
                        "give `key` with plain values, or no `key` and tables of knobs",
                    ))
                }
            }
        }
        out = out
            .into_iter()
            .flat_map(|base| {
                opts.iter().map(move |o| {
                    let mut b = base.clone();
                    b.extend(o.iter().cloned());
                    b
                })
            })
            .collect();
    }
    Ok(out
        .into_iter()
        .map(|knobs| Setting {
            label: knobs
                .iter()
                .map(|(k, v)| {
                    format!(
                        "{}={}",
                        k.rsplit('.').next().unwrap_or(k),
                        v.trim_matches('"')
                    )
                })
                .collect::<Vec<_>>()
                .join(" "),
            knobs,
        })
        .collect())
}

/// A knob's value as `--set` text; the empty string removes the key (or section),
/// as `--set key=` does.
fn toml_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) if s.is_empty() => String::new(),
        v => v.to_string(),
    }
}

/// Process CPU time (user + system, all threads) in seconds, where /proc tells.
pub fn cpu_time() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14, 15.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(ticks / 100.0)
}

/// The scene and stream options of one setting.
fn configure(
    spec: &StudySpec,
    base: &Path,
    s: &Setting,
    threads: usize,
) -> Result<(Resolved, StreamOptions), StudyError> {
    let mut sets = spec.set.clone();
    let mut st = spec.stream.clone();
    let bad = |m: String| StudyError::Setting {
        label: s.label.clone(),
        message: m,
    };
    for (k, v) in &s.knobs {
        if let Some(opt) = k.strip_prefix("stream.") {
            let num = || {
                v.parse::<u64>()
                    .map_err(|_| bad(format!("`{k}` = {v}: expected a whole number")))
            };
            match opt {
                "stride" => st.stride = num()?,
                "history_depth" => st.history_depth = Some(num()? as usize),
                "batch" => st.batch = num()? as usize,
                "spectrum_every" => st.spectrum_every = num()?,
                _ => {
                    return Err(invalid(
                        k,
                        v,
                        "stream knobs: stream.stride, stream.history_depth, stream.batch, stream.spectrum_every",
                    ))
                }
            }
        } else {
            sets.push(format!("{k}={v}"));
        }
    }
    let scene =
        Scene::load(Some(&base.display().to_string()), &sets).map_err(|e| bad(e.to_string()))?;
    let cfg = scene.resolve().map_err(|e| bad(e.to_string()))?;
    if cfg.scene.eos.mach_pilot {
        return Err(bad(
            "eos.mach_pilot = true: a study runs its settings without the Mach pilot; aim each setting's eos.target_mach yourself, or stream the scene".into(),
        ));
    }
    let mut stages = Vec::new();
    for m in &spec.measures {
        let stage = match m {
            Measure::TaylorGreen | Measure::TaylorGreenTotal => continue,
            Measure::Flatness => "acceleration",
            Measure::LnrhoSkewness => "density",
            Measure::SpectrumSlope
            | Measure::SpectrumSlopeResolved
            | Measure::SpectrumSlopeInterpolated => "spectrum",
            Measure::StructureOnline => "structure",
            Measure::Noise | Measure::ClosePair | Measure::MachError | Measure::EKinDrift => {
                "global"
            }
        };
        if !stages.iter().any(|s| s == stage) {
            stages.push(stage.to_string());
        }
    }
    // Lags are given in steps, so that a lag is the same τ whatever the stride.
    let steps = crate::drivers::stream::parse_lags(&st.lags).map_err(bad)?;
    let stride = st.stride.max(1) as usize;
    let mut lags = Vec::new();
    for l in steps {
        if l % stride != 0 {
            return Err(invalid(
                "stream.lags",
                l,
                &format!("lags are in steps and must be multiples of the stride {stride}"),
            ));
        }
        lags.push(l / stride);
    }
    let opts = StreamOptions {
        stages,
        lags,
        stride: st.stride.max(1),
        every: u64::MAX,
        every_time: None,
        every_wall: None,
        mode: crate::pipeline::Mode::Threaded { capacity: 4 },
        threads,
        batch: st.batch.max(1),
        start: st.start,
        start_auto: false,
        spectrum_every: st.spectrum_every.max(1),
        spectrum_grid: None,
        spectrum_fit: None,
        history_depth: st.history_depth,
        lags_time: None,
        ensemble: None,
    };
    Ok((cfg, opts))
}

/// The fit of the Taylor–Green decay starts at this fraction of the end time (after
/// the initial acoustic adjustment).
pub const TG_FIT_START: f64 = 0.05;

/// Amplitude of the Taylor–Green mode in the velocity field: A = Σ v·u_TG / Σ |u_TG|²,
/// u_TG = (sin x cos y, −cos x sin y, 0). Its energy A²·(const) decays as e^{−4νt}
/// exactly for the Navier–Stokes equations; the projection leaves out the acoustic and
/// disordered parts that E_k would include.
pub fn taylor_green_amplitude(s: &Simulation) -> f64 {
    let (mut a, mut b) = (0.0, 0.0);
    for i in 0..s.p.n {
        let (x, y) = (s.p.x[0][i], s.p.x[1][i]);
        let u = [x.sin() * y.cos(), -x.cos() * y.sin()];
        a += s.p.v[0][i] * u[0] + s.p.v[1][i] * u[1];
        b += u[0] * u[0] + u[1] * u[1];
    }
    a / b
}

/// Decay rate r of E(t) = E0 e^{−rt} and its standard error, by least squares on
/// ln E against t.
pub fn decay_rate(samples: &[(f64, f64)]) -> Option<Estimate> {
    let n = samples.len() as f64;
    if samples.len() < 3 {
        return None;
    }
    let mt = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let my = samples.iter().map(|s| s.1.ln()).sum::<f64>() / n;
    let sxx: f64 = samples.iter().map(|s| (s.0 - mt).powi(2)).sum();
    let sxy: f64 = samples.iter().map(|s| (s.0 - mt) * (s.1.ln() - my)).sum();
    let slope = sxy / sxx;
    let res: f64 = samples
        .iter()
        .map(|s| (s.1.ln() - my - slope * (s.0 - mt)).powi(2))
        .sum();
    let se = (res / (n - 2.0) / sxx).sqrt();
    Some(Estimate {
        value: -slope,
        se: Some(se),
    })
}

struct Outcome {
    steps: u64,
    estimates: Vec<(Measure, Estimate)>,
}

fn run_once(
    cfg: &Resolved,
    opts: &StreamOptions,
    spec: &StudySpec,
    label: &str,
) -> Result<Outcome, StudyError> {
    let bad = |m: String| StudyError::Setting {
        label: label.into(),
        message: m,
    };
    if is_taylor_green(&spec.measures) {
        if cfg.nu.is_none() {
            return Err(bad("the taylor-green measures need viscosity".into()));
        }
        let tg_rate = |cfg: &Resolved| -> Result<(Estimate, u64), StudyError> {
            let mut sim = Simulation::new(cfg);
            let mut samples = Vec::new();
            let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
            let t_fit = TG_FIT_START * cfg.t_end;
            while sim.t < cfg.t_end && sim.step < max_steps {
                sim.step().map_err(|u| bad(u.to_string()))?;
                if sim.t >= t_fit {
                    // E of the mode ∝ A², so its rate is twice A's.
                    samples.push((sim.t, taylor_green_amplitude(&sim).powi(2)));
                }
            }
            let r = decay_rate(&samples).ok_or_else(|| bad("fewer than 3 steps to fit".into()))?;
            Ok((r, sim.step))
        };
        let (total, mut steps) = tg_rate(cfg)?;
        let mut estimates = Vec::new();
        for m in &spec.measures {
            match m {
                Measure::TaylorGreenTotal => estimates.push((*m, total)),
                Measure::TaylorGreen => {
                    let mut scene = cfg.scene.clone();
                    scene.viscosity = crate::scene::ViscosityCfg::None;
                    let twin = scene.resolve().map_err(|e| bad(e.to_string()))?;
                    let (r0, s0) = tg_rate(&twin)?;
                    steps += s0;
                    let se = match (total.se, r0.se) {
                        (Some(a), Some(b)) => Some((a * a + b * b).sqrt()),
                        _ => None,
                    };
                    estimates.push((
                        *m,
                        Estimate {
                            value: total.value - r0.value,
                            se,
                        },
                    ));
                }
                _ => unreachable!("checked by `run`"),
            }
        }
        return Ok(Outcome { steps, estimates });
    }
    let mut buf: Vec<u8> = Vec::new();
    let end = stream(cfg, opts, &mut buf).map_err(|e| bad(e.to_string()))?;
    if let crate::drivers::stream::StreamEnd::Failed(e) = end {
        return Err(bad(e));
    }
    let text = String::from_utf8_lossy(&buf);
    let mut finals = std::collections::HashMap::new();
    let mut steps = 0;
    for l in text.lines() {
        let v: Value = serde_json::from_str(l).map_err(|e| bad(e.to_string()))?;
        if v["record"] == "stats" && v["final"] == true {
            finals.insert(
                v["stage"].as_str().unwrap_or("").to_string(),
                v["report"].clone(),
            );
        }
        if v["record"] == "summary" {
            steps = v["steps"].as_u64().unwrap_or(0);
        }
    }
    let get = |stage: &str, key: &str, se: &str| -> Result<Estimate, StudyError> {
        let r = finals
            .get(stage)
            .ok_or_else(|| bad(format!("no final report of stage {stage}")))?;
        let at = |p: &str| p.split('.').fold(r, |v, k| &v[k]).as_f64();
        Ok(Estimate {
            value: at(key).ok_or_else(|| bad(format!("{stage} report lacks {key}")))?,
            se: at(se),
        })
    };
    let mut estimates = Vec::new();
    for m in &spec.measures {
        let e = match m {
            Measure::TaylorGreen | Measure::TaylorGreenTotal => unreachable!("handled above"),
            Measure::Flatness => get("acceleration", "flatness", "flatness_se")?,
            Measure::LnrhoSkewness => get(
                "density",
                "ln_rho_per_volume.skewness",
                "ln_rho_se.per_volume.skewness",
            )?,
            Measure::SpectrumSlope => get("spectrum", "slope", "slope_se")?,
            Measure::SpectrumSlopeResolved => {
                get("spectrum", "slope_resolved", "slope_resolved_se")?
            }
            Measure::SpectrumSlopeInterpolated => get(
                "spectrum",
                "interpolated.slope_resolved",
                "interpolated.slope_resolved_se",
            )?,
            Measure::Noise => get("global", "noise_fraction.mean", "noise_fraction.se")?,
            Measure::ClosePair => get("global", "close_pair_ratio.mean", "close_pair_ratio.se")?,
            Measure::MachError => get("global", "mach.mean", "mach.se")?,
            Measure::EKinDrift => get("global", "e_kin_drift", "e_kin_drift_se")?,
            Measure::StructureOnline => {
                let r = finals
                    .get("structure")
                    .ok_or_else(|| bad("no final structure report".into()))?;
                let last = r["lags"]
                    .as_array()
                    .and_then(|a| a.last())
                    .ok_or_else(|| bad("structure report has no lags".into()))?;
                Estimate {
                    value: last["S"][1].as_f64().unwrap_or(f64::NAN),
                    se: last["S_se"][1].as_f64(),
                }
            }
        };
        estimates.push((*m, e));
    }
    Ok(Outcome { steps, estimates })
}

fn is_taylor_green(m: &[Measure]) -> bool {
    m.iter()
        .any(|m| matches!(m, Measure::TaylorGreen | Measure::TaylorGreenTotal))
}

/// Checks a study without running it: every setting's scene and options resolve.
/// Returns the number of settings.
pub fn validate(spec: &StudySpec, base: &Path) -> Result<usize, StudyError> {
    let list = settings(spec)?;
    for s in &list {
        configure(spec, base, s, 1)?;
    }
    Ok(list.len())
}

/// Runs the whole matrix (sequentially; see the module header). `progress` is called
/// with each finished setting.
pub fn run(
    spec: &StudySpec,
    base: &Path,
    threads: usize,
    mut progress: impl FnMut(&SettingResult),
) -> Result<StudyResult, StudyError> {
    if spec.measures.is_empty() {
        return Err(invalid("measures", "[]", "name at least one measure"));
    }
    let tg = spec
        .measures
        .iter()
        .filter(|m| is_taylor_green(&[**m]))
        .count();
    if tg > 0 && tg < spec.measures.len() {
        return Err(invalid(
            "measures",
            format!("{:?}", spec.measures.iter().map(|m| m.name()).collect::<Vec<_>>()),
            "taylor-green is measured on its own (a Taylor–Green scene has no turbulence statistics)",
        ));
    }
    if spec.repeat == 0 {
        return Err(invalid("repeat", 0, "must be ≥ 1"));
    }
    let list = settings(spec)?;
    let reference = spec.reference.unwrap_or(list.len() - 1);
    if reference >= list.len() {
        return Err(invalid(
            "reference",
            reference,
            &format!("an index below the number of settings, {}", list.len()),
        ));
    }
    // Validate every setting before the first run.
    let configs: Vec<(Resolved, StreamOptions)> = list
        .iter()
        .map(|s| configure(spec, base, s, threads))
        .collect::<Result<_, _>>()?;
    let mut results: Vec<SettingResult> = Vec::new();
    for (s, (cfg, opts)) in list.iter().zip(&configs) {
        let mut walls = Vec::new();
        let mut cpus = Vec::new();
        let mut outcome = None;
        for _ in 0..spec.repeat {
            let c0 = cpu_time();
            let t0 = Instant::now();
            let o = run_once(cfg, opts, spec, &s.label)?;
            walls.push(t0.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (c0, cpu_time()) {
                cpus.push(b - a);
            }
            outcome = Some(o);
        }
        let o = outcome.expect("repeat ≥ 1");
        let med = |v: &mut Vec<f64>| -> f64 {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let wall = med(&mut walls.clone());
        let history = if opts.stages.iter().any(|s| s == "structure") {
            let d = crate::drivers::stream::history_depth(
                &opts.lags,
                cfg.n_particles,
                opts.history_depth,
            );
            crate::stats::structure::StructureFunctions::with_depth(opts.lags.clone(), None, d)
                .map(|sf| sf.history_bytes(cfg.n_particles) as f64)
                .unwrap_or(0.0)
        } else {
            0.0
        };
        let r = SettingResult {
            setting: s.clone(),
            n_particles: cfg.n_particles,
            steps: o.steps,
            wall_s: wall,
            wall_s_runs: walls,
            cpu_s: (!cpus.is_empty()).then(|| med(&mut cpus)),
            particle_steps_per_s: o.steps as f64 * cfg.n_particles as f64 / wall,
            memory_bytes_estimate: crate::scene::check::memory_estimate(cfg) + history,
            estimates: o.estimates,
            errors: Vec::new(),
        };
        progress(&r);
        results.push(r);
    }
    // Errors.
    let refs: Vec<(Measure, Estimate)> = results[reference].estimates.clone();
    for (i, r) in results.iter_mut().enumerate() {
        r.errors = r
            .estimates
            .iter()
            .map(|&(m, e)| {
                if matches!(m, Measure::Noise | Measure::ClosePair) {
                    return (m, Some(e));
                }
                if m == Measure::EKinDrift {
                    let abs = Estimate {
                        value: e.value.abs(),
                        se: e.se,
                    };
                    return (m, Some(abs));
                }
                if m == Measure::MachError {
                    let target = configs[i].0.scene.eos.target_mach.unwrap_or(f64::NAN);
                    return (
                        m,
                        Some(Estimate {
                            value: (e.value / target - 1.0).abs(),
                            se: e.se.map(|s| s / target),
                        }),
                    );
                }
                if is_taylor_green(&[m]) {
                    let nu = configs[i].0.nu.unwrap_or(f64::NAN);
                    let exact = 4.0 * nu;
                    return (
                        m,
                        Some(Estimate {
                            value: (e.value / exact - 1.0).abs(),
                            se: e.se.map(|s| s / exact),
                        }),
                    );
                }
                if i == reference {
                    return (m, None);
                }
                let (_, rf) = refs.iter().find(|(mm, _)| *mm == m).expect("same measures");
                let se2 = e.se.unwrap_or(0.0).powi(2) + rf.se.unwrap_or(0.0).powi(2);
                let est = if m.relative() {
                    let err = (e.value / rf.value - 1.0).abs();
                    // √((se/F_ref)² + (F·se_ref/F_ref²)²)
                    let se = ((e.se.unwrap_or(0.0) / rf.value).powi(2)
                        + (e.value * rf.se.unwrap_or(0.0) / (rf.value * rf.value)).powi(2))
                    .sqrt();
                    Estimate {
                        value: err,
                        se: Some(se),
                    }
                } else {
                    Estimate {
                        value: (e.value - rf.value).abs(),
                        se: Some(se2.sqrt()),
                    }
                };
                (m, Some(est))
            })
            .collect();
    }
    Ok(StudyResult {
        name: spec.name.clone(),
        description: spec.description.clone(),
        reference,
        threads,
        measures: spec.measures.clone(),
        settings: results,
        build: crate::buildinfo::build_info(),
    })
}

/// Indices of the Pareto front of (cost, error) points: no other point is at least as
/// good in both and better in one. Sorted by cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && points[i].1.is_finite())
        .collect();
    idx.sort_by(|&a, &b| {
        points[a]
            .0
            .total_cmp(&points[b].0)
            .then(points[a].1.total_cmp(&points[b].1))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

fn fmt(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&v.abs()) {
        let d = (3 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.d$}")
    } else {
        format!("{v:.3e}")
    }
}

/// The markdown table of a study.
pub fn markdown(r: &StudyResult) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Study: {}\n", r.name);
    if !r.description.is_empty() {
        let _ = writeln!(s, "{}\n", r.description);
    }
    let _ = writeln!(
        s,
        "Settings run one after another with {} threads each; wall time is the median of the timed runs; CPU time is user + system of the process; memory is the estimate of `sphturb check` plus the structure history. Reference setting: **{}**.\n",
        r.threads, r.settings[r.reference].setting.label
    );
    let mut head = "| setting | wall s | CPU s | particle-steps/s | memory MiB |".to_string();
    let mut rule = "| --- | --- | --- | --- | --- |".to_string();
    for m in &r.measures {
        let _ = write!(head, " {} | error |", m.name());
        rule.push_str(" --- | --- |");
    }
    let _ = writeln!(s, "{head}\n{rule}");
    for x in &r.settings {
        let mut line = format!(
            "| {} | {} | {} | {} | {:.1} |",
            x.setting.label,
            fmt(x.wall_s),
            x.cpu_s.map(fmt).unwrap_or_else(|| "—".into()),
            fmt(x.particle_steps_per_s),
            x.memory_bytes_estimate / (1024.0 * 1024.0)
        );
        for (m, e) in &x.estimates {
            let pm = |e: &Estimate| match e.se {
                Some(se) => format!("{} ± {}", fmt(e.value), fmt(se)),
                None => fmt(e.value),
            };
            let err = x
                .errors
                .iter()
                .find(|(mm, _)| mm == m)
                .and_then(|(_, e)| e.as_ref())
                .map(pm)
                .unwrap_or_else(|| "reference".into());
            let _ = write!(line, " {} | {} |", pm(e), err);
        }
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(s, "\nErrors:");
    for m in &r.measures {
        let _ = writeln!(s, "- `{}`: {}", m.name(), m.definition());
    }
    let _ = writeln!(s, "\n![error against wall time](pareto.svg)");
    s
}

/// Writes `study.json`, `study.md` and `pareto.svg` into `dir`.
pub fn write(r: &StudyResult, dir: &Path) -> Result<(), StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| StudyError::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let io = |p: PathBuf, text: String| {
        std::fs::write(&p, text).map_err(|e| StudyError::Io {
            path: p.display().to_string(),
            source: e,
        })
    };
    io(
        dir.join("study.json"),
        serde_json::to_string_pretty(&json!(r)).expect("study serialises") + "\n",
    )?;
    io(dir.join("study.md"), markdown(r))?;
    let panels: Vec<Panel> = r
        .measures
        .iter()
        .map(|&m| {
            let pts: Vec<(f64, f64)> = r
                .settings
                .iter()
                .map(|x| {
                    let e = x
                        .errors
                        .iter()
                        .find(|(mm, _)| *mm == m)
                        .and_then(|(_, e)| *e)
                        .map(|e| e.value)
                        .unwrap_or(f64::NAN);
                    (x.wall_s, e)
                })
                .collect();
            let front = pareto_front(&pts);
            let mut all = Curve::markers("settings", pts.clone());
            all.labels = Some(r.settings.iter().map(|x| x.setting.label.clone()).collect());
            all.errors = Some(
                r.settings
                    .iter()
                    .map(|x| {
                        x.errors
                            .iter()
                            .find(|(mm, _)| *mm == m)
                            .and_then(|(_, e)| e.and_then(|e| e.se))
                            .unwrap_or(f64::NAN)
                    })
                    .collect(),
            );
            Panel {
                title: format!("{}: error against wall time", m.name()),
                x_label: "wall time  [s]".into(),
                y_label: "error  [dimensionless; see study.md]".into(),
                log_x: true,
                log_y: true,
                curves: vec![
                    all,
                    Curve::line("Pareto front", front.iter().map(|&i| pts[i]).collect()),
                ],
            }
        })
        .collect();
    write_svg(&dir.join("pareto.svg"), &panels).map_err(StudyError::Plot)
}
