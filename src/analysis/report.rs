//! `sphturb report DIR` (also run at the end of every `stream --out DIR`): reads the
//! run's `stats.jsonl` and writes `DIR/report/`:
//!
//! * `report.md` — the run (scene, status, steps, time, wall time) and a table of the
//!   key estimates, each with its batch-means standard error and definition, taken
//!   verbatim from the latest report of every stage (the final one when the run
//!   ended); ζ_p(τ) per lag; links to the figures;
//! * `report.json` — the same table, machine-readable;
//! * `spectrum.svg` (E(k), solenoidal and dilatational parts, the fitted power law),
//!   `density_pdf.svg` (PDF of s = ln ρ/ρ0 per volume, log ordinate, the lognormal
//!   fit), `acceleration_pdf.svg` (PDF of a′/a′_rms, log ordinate, La Porta fit and a
//!   unit Gaussian), `structure.svg` (S_p(τ) log–log and ζ_p(τ) against τ/τ_η),
//!   `timeseries.svg` (E_k, Ma, Δt against t from the `diag` records).
//!
//! A torn last line (a run killed mid-write) is skipped, not an error.

use crate::analysis::plots::{tick, write_svg, Curve, Panel};
use crate::stats::laporta::LaPorta;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} line {line}: not a JSON record ({message})")]
    Malformed {
        path: String,
        line: usize,
        message: String,
    },
    #[error("{0}")]
    Plot(String),
}

/// The records of one run.
#[derive(Debug, Default)]
pub struct RunRecords {
    pub header: Option<Value>,
    pub diags: Vec<Value>,
    /// The latest `stats` record of each stage (whole record: step, t, final, report).
    pub stats: BTreeMap<String, Value>,
    pub summary: Option<Value>,
}

/// Reads a stats file (JSON lines), skipping a torn last line.
pub fn read(path: &Path) -> Result<RunRecords, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let lines: Vec<&str> = text.lines().collect();
    let torn_last = !text.ends_with('\n');
    let mut r = RunRecords::default();
    for (i, l) in lines.iter().enumerate() {
        let v: Value = match serde_json::from_str(l) {
            Ok(v) => v,
            Err(_) if torn_last && i + 1 == lines.len() => break,
            Err(e) => {
                return Err(ReportError::Malformed {
                    path: path.display().to_string(),
                    line: i + 1,
                    message: e.to_string(),
                })
            }
        };
        match v["record"].as_str() {
            Some("header") => r.header = Some(v),
            Some("diag") => r.diags.push(v),
            Some("stats") => {
                let stage = v["stage"].as_str().unwrap_or("?").to_string();
                r.stats.insert(stage, v);
            }
            Some("summary") => r.summary = Some(v),
            _ => {}
        }
    }
    Ok(r)
}

/// One line of the key-numbers table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Row {
    pub stage: String,
    /// JSON path of the value inside the stage's report.
    pub key: String,
    pub name: String,
    pub value: f64,
    pub se: Option<f64>,
    pub definition: String,
}

fn at<'a>(v: &'a Value, path: &str) -> &'a Value {
    path.split('.').fold(v, |v, k| &v[k])
}

/// The key estimates' (stage, value path, se path, name, definition).
const SPEC: &[(&str, &str, &str, &str, &str)] = &[
        (
            "global",
            "e_kin.mean",
            "e_kin.se",
            "⟨E_k⟩",
            "kinetic energy per unit mass, ½⟨v·v⟩ (mass-weighted), time mean",
        ),
        (
            "global",
            "v_rms.mean",
            "v_rms.se",
            "v′",
            "3D rms velocity, mean removed, time mean",
        ),
        ("global", "mach.mean", "mach.se", "Ma", "v′/c_s, time mean"),
        (
            "global",
            "noise_fraction.mean",
            "noise_fraction.se",
            "noise",
            "share of E_k at scales ≲ h, 1 − E_k(SPH-smoothed v)/E_k (sampled frames); near 0.97: the flow is particle noise",
        ),
        (
            "global",
            "close_pair_ratio.mean",
            "close_pair_ratio.se",
            "close-pair ratio",
            "⟨|v_i − v_j|²⟩ over pairs closer than 0.25Δx / 2⟨|v − v̄|²⟩ (sampled frames); 0 for a smooth field, 1 for independent neighbours; Phantom's driven 32³ Ma 6.8: 0.004",
        ),
        (
            "global",
            "residual_beyond_k3.mean",
            "residual_beyond_k3.se",
            "beyond |k| ≤ 3",
            "share of Σ|v|² a least-squares fit of the |k| ≤ 3 Fourier modes leaves (frames every 256 steps); Phantom's driven 32³ Ma 6.8: 0.17",
        ),
        (
            "global",
            "residual_beyond_k6.mean",
            "residual_beyond_k6.se",
            "beyond |k| ≤ 6",
            "the same for the |k| ≤ 6 modes (frames every 1024 steps); Phantom's: 0.04",
        ),
        (
            "global",
            "e_kin_drift",
            "",
            "E_k drift",
            "least-squares slope of E_k(t) × window duration / ⟨E_k⟩ (0 when stationary)",
        ),
        (
            "global",
            "e_kin_drift_last_4_t_dyn.drift",
            "e_kin_drift_last_4_t_dyn.se",
            "E_k drift, last 4 T_D",
            "the same over the window's last 4 T_D = 4 L/(2v′), from the E_k batch means (issue target: < 10%)",
        ),
        (
            "global",
            "energy_balance.dissipated_over_injected",
            "",
            "dissipated/injected",
            "(viscous + AV dissipation) / injected work over the window (1 when balanced)",
        ),
        (
            "global",
            "eps_av.mean",
            "eps_av.se",
            "ε_AV",
            "artificial-viscosity dissipation rate per unit mass",
        ),
        (
            "global",
            "eps_visc.mean",
            "eps_visc.se",
            "ε_visc",
            "explicit viscous dissipation rate per unit mass",
        ),
        (
            "global",
            "eps_injected.mean",
            "eps_injected.se",
            "ε_inj",
            "forcing work rate per unit mass (nominal ε0 = F_C + F_R)",
        ),
        (
            "global",
            "re_lambda",
            "",
            "Re_λ",
            "u′λ/ν, λ = √(15νu′²/ε_visc)",
        ),
        (
            "global",
            "re_lambda_nominal",
            "",
            "Re_λ (nominal)",
            "as Re_λ with ε0",
        ),
        (
            "global",
            "re_lambda_effective",
            "",
            "Re_λ (effective)",
            "u′λ/ν_eff, λ = √(15 ν_eff u′²/ε), ν_eff = ν + ν_AV (the AV's continuum shear viscosity ⟨α·2c⟩⟨r⟩_W/30), ε = ε_visc + ε_AV: the Reynolds number of a flow the AV dissipates",
        ),
        (
            "global",
            "tau_eta_effective",
            "",
            "τ_η (effective)",
            "√(ν_eff/ε) with ν_eff and ε as for Re_λ (effective); the report's τ/τ_η,eff axis",
        ),
        (
            "global",
            "nu_av.mean",
            "nu_av.se",
            "ν_AV",
            "the AV's continuum shear viscosity ⟨α·2c⟩⟨r⟩_W/30 (src/sph/artificial_viscosity/continuum_limit.rs), time mean",
        ),
        (
            "acceleration",
            "flatness",
            "flatness_se",
            "F_a",
            "⟨a′⁴⟩/⟨a′²⟩² per component, averaged (a′ = a − F, Sec. IV C)",
        ),
        (
            "acceleration",
            "flatness_fit",
            "flatness_fit_se",
            "F_a (La Porta)",
            "flatness of the fitted La Porta PDF (eq 22)",
        ),
        (
            "acceleration",
            "flatness_fit_beyond_data",
            "",
            "fit ⟨a⁴⟩ beyond data",
            "share of the fitted form's ⟨a⁴⟩ from beyond the largest observed ã (near 1: the fitted flatness extrapolates)",
        ),
        (
            "acceleration",
            "laporta.beta",
            "",
            "β",
            "La Porta fit (eq 22)",
        ),
        (
            "acceleration",
            "laporta.sigma",
            "",
            "σ",
            "La Porta fit (eq 22)",
        ),
        (
            "acceleration",
            "laporta.gamma",
            "",
            "γ",
            "La Porta fit (eq 22)",
        ),
        (
            "density",
            "ln_rho_per_volume.skewness",
            "ln_rho_se.per_volume.skewness",
            "skew ln ρ (volume)",
            "skewness of s = ln ρ/ρ0, volume-weighted",
        ),
        (
            "density",
            "ln_rho_per_mass.skewness",
            "ln_rho_se.per_mass.skewness",
            "skew ln ρ (mass)",
            "skewness of s, mass-weighted",
        ),
        (
            "density",
            "ln_rho_per_volume.variance",
            "ln_rho_se.per_volume.variance",
            "σ_s²",
            "variance of s, volume-weighted",
        ),
        (
            "density",
            "lognormal.sigma",
            "",
            "σ (lognormal)",
            "width of the lognormal fit (eq 17)",
        ),
        ("density", "b", "b_se", "b", "σ_s² = ln(1 + b²Ma²) (eq 18)"),
        (
            "spectrum",
            "interpolated.slope_resolved",
            "interpolated.slope_resolved_se",
            "spectrum slope",
            "least-squares d ln E/d ln k (eq 15) over the resolved range 2 ≤ k ≤ n/6, from the normalised SPH interpolation ÷ its lattice transfer (no deposit floor); the headline slope",
        ),
        (
            "spectrum",
            "interpolated.E_shell_decreasing_to",
            "",
            "E_shell falls to k",
            "largest K with E_shell(1) > … > E_shell(K), interpolated spectrum (target n/6, the resolved range)",
        ),
        (
            "spectrum",
            "interpolated.first_rise.rise",
            "interpolated.first_rise.rise_se",
            "first rise past it",
            "E(K+1)/E(K) − 1 at K = the shell above, interpolated spectrum; ± from the frames' own E(K+1) − E(K)",
        ),
        (
            "spectrum",
            "slope_resolved",
            "slope_resolved_se",
            "diagnostic: deposit slope, 2 ≤ k ≤ n/6",
            "the same fit on the M4′ deposit's shell sums; on clustered positions the deposit carries a white shot-noise floor that flattens it (not the flow's slope)",
        ),
        (
            "spectrum",
            "slope",
            "slope_se",
            "diagnostic: deposit slope, paper's range",
            "M4′ deposit over the paper's fit range (eq 15, 2 ≤ k ≤ n/3): inside the deposit's shot-noise bump at Ma 10 (E(k) rises from k ≈ 6 on); kept to compare with the paper's method, not a headline",
        ),
        (
            "spectrum",
            "E_shell_decreasing_to",
            "",
            "diagnostic: deposit E_shell falls to k",
            "largest K with E_shell(1) > … > E_shell(K), M4′ deposit (its floor ends the fall early)",
        ),
];

/// The key estimates, from the latest report of each stage.
pub fn rows(rec: &RunRecords) -> Vec<Row> {
    let mut out = Vec::new();
    for &(stage, key, se, name, def) in SPEC {
        let Some(rec) = rec.stats.get(stage) else {
            continue;
        };
        let r = &rec["report"];
        let Some(value) = at(r, key).as_f64() else {
            continue;
        };
        out.push(Row {
            stage: stage.into(),
            key: key.into(),
            name: with_fit_range(name, at(r, &format!("{key}_fit_k"))),
            value,
            se: if se.is_empty() {
                None
            } else {
                at(r, se).as_f64()
            },
            definition: def.into(),
        });
    }
    out
}

/// The key estimates a stage withheld, with its reason: (name, stage, key, reason)
/// where the value is null and the stage reports `<key>_note` (a fit its data do not
/// constrain, say).
pub fn withheld(rec: &RunRecords) -> Vec<(String, String, String, String)> {
    SPEC.iter()
        .filter_map(|&(stage, key, _, name, _)| {
            let r = &rec.stats.get(stage)?["report"];
            if at(r, key).as_f64().is_some() {
                return None;
            }
            let note = at(r, &format!("{key}_note")).as_str()?;
            Some((name.into(), stage.into(), key.into(), note.into()))
        })
        .collect()
}

/// The run's effective τ_η (global stage), where it has one.
fn tau_eta_effective(rec: &RunRecords) -> Option<f64> {
    rec.stats.get("global")?["report"]["tau_eta_effective"].as_f64()
}

/// A slope's name with the k range it was fitted over, where the report has one.
fn with_fit_range(name: &str, fit_k: &Value) -> String {
    match floats(fit_k).as_slice() {
        [k0, k1] if k0.is_finite() && k1.is_finite() => {
            format!("{name} (k {}–{})", tick(k0), tick(k1))
        }
        _ => name.into(),
    }
}

/// Six significant digits.
fn fmt(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if (1e-3..1e5).contains(&v.abs()) {
        let d = (5 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.d$}")
    } else {
        format!("{v:.5e}")
    }
}

/// `v ± e` to three decimals; `v` alone where the error is null (fewer than two
/// batches), "—" where the value is null (the reason is listed under the table).
fn value_with_error(v: &Value, e: &Value) -> String {
    match (
        v.as_f64().filter(|x| x.is_finite()),
        e.as_f64().filter(|x| x.is_finite()),
    ) {
        (Some(v), Some(e)) => format!("{v:.3} ± {e:.3}"),
        (Some(v), None) => format!("{v:.3} (no error: < 2 batches)"),
        (None, _) => "—".into(),
    }
}

/// The reasons behind a structure table's empty cells: each unserved lag bin's
/// `note`, and ζ_p's `zeta_note` where it differs from the bin's.
fn missing_notes(lags: &[Value], zeta: &[Value]) -> String {
    let mut out = String::new();
    for (i, l) in lags.iter().enumerate() {
        let label = l["tau_target"]
            .as_f64()
            .map(|t| format!("bin {}", fmt(t)))
            .unwrap_or_else(|| format!("lag {}", l["lag_frames"]));
        if let Some(n) = l["note"].as_str() {
            let _ = writeln!(out, "- {label}: {n}");
        } else if let Some(n) = zeta.iter().find_map(|z| z["zeta_note"][i].as_str()) {
            let _ = writeln!(out, "- {label}, ζ_p: {n}");
        }
    }
    if out.is_empty() {
        out
    } else {
        format!("\nEmpty cells (—):\n\n{out}")
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn spectrum_panel(r: &Value) -> Panel {
    let k = floats(&r["k"]);
    let series = |key: &str| -> Vec<(f64, f64)> {
        k.iter()
            .zip(floats(&r[key]))
            .filter(|(k, _)| **k >= 1.0)
            .map(|(&k, e)| (k, e))
            .collect()
    };
    let mut curves = vec![
        Curve::line("E(k), shell sum (M4′ deposit)", series("E_shell")),
        Curve::line("solenoidal", series("E_solenoidal")),
        Curve::line("dilatational", series("E_dilatational")),
    ];
    // The normalised interpolation's spectrum ÷ its lattice transfer (null shells,
    // transfer < 0.1, left out), where the stage has it.
    let interp: Vec<(f64, f64)> = k
        .iter()
        .zip(floats(&r["interpolated"]["E_shell"]))
        .filter(|(k, e)| **k >= 1.0 && e.is_finite())
        .map(|(&k, e)| (k, e))
        .collect();
    if !interp.is_empty() {
        curves.push(Curve::line("normalised interpolation ÷ transfer", interp));
    }
    let fit = floats(&r["slope_fit_k"]);
    if let (Some(slope), [k0, k1]) = (r["slope"].as_f64(), fit.as_slice()) {
        // The fitted power law through the fit-range points (least-squares intercept).
        let pts: Vec<(f64, f64)> = series("E_shell")
            .into_iter()
            .filter(|(k, e)| *k >= *k0 && *k <= *k1 && *e > 0.0)
            .collect();
        if !pts.is_empty() {
            let c = pts
                .iter()
                .map(|(k, e)| e.ln() - slope * k.ln())
                .sum::<f64>()
                / pts.len() as f64;
            let line = [*k0, *k1].map(|k| (k, (c + slope * k.ln()).exp())).to_vec();
            curves.push(Curve::line(
                &format!("fit, k {}–{}: slope {slope:.2}", tick(k0), tick(k1)),
                line,
            ));
        }
    }
    Panel {
        title: "Energy spectrum (eq 15)".into(),
        x_label: "k  [2π/L]".into(),
        y_label: "E(k)  [(L/T)² per unit mass]".into(),
        log_x: true,
        log_y: true,
        curves,
    }
}

fn density_panel(r: &Value) -> Panel {
    let s = floats(&r["pdf_per_volume"]["s"]);
    let d = floats(&r["pdf_per_volume"]["density"]);
    let mut curves = vec![Curve::markers(
        "PDF of s (volume-weighted)",
        s.iter().copied().zip(d.iter().copied()).collect(),
    )];
    if let (Some(m), Some(sig)) = (
        r["lognormal"]["mean_s"].as_f64(),
        r["lognormal"]["sigma"].as_f64(),
    ) {
        if sig > 0.0 {
            let g = s
                .iter()
                .map(|&x| {
                    let z = (x - m) / sig;
                    (
                        x,
                        (-0.5 * z * z).exp() / (sig * (2.0 * std::f64::consts::PI).sqrt()),
                    )
                })
                .collect();
            curves.push(Curve::line("lognormal fit (eq 17)", g));
        }
    }
    Panel {
        title: "Density PDF".into(),
        x_label: "s = ln(ρ/ρ0)  [dimensionless]".into(),
        y_label: "PDF".into(),
        log_x: false,
        log_y: true,
        curves,
    }
}

fn acceleration_panel(r: &Value) -> Panel {
    let a = floats(&r["pdf"]["a_over_rms"]);
    let d = floats(&r["pdf"]["density"]);
    let mut curves = vec![Curve::markers(
        "PDF of a′/a′_rms",
        a.iter().copied().zip(d.iter().copied()).collect(),
    )];
    let lp = &r["laporta"];
    if let (Some(beta), Some(sigma), Some(gamma)) = (
        lp["beta"].as_f64(),
        lp["sigma"].as_f64(),
        lp["gamma"].as_f64(),
    ) {
        let f = LaPorta { beta, sigma, gamma };
        let ln = f.ln_norm();
        curves.push(Curve::line(
            "La Porta fit (eq 22)",
            a.iter().map(|&x| (x, f.pdf_with(ln, x))).collect(),
        ));
    }
    curves.push(Curve::line(
        "Gaussian",
        a.iter()
            .map(|&x| {
                (
                    x,
                    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt(),
                )
            })
            .collect(),
    ));
    Panel {
        title: "Acceleration PDF (forcing subtracted)".into(),
        x_label: "a′/a′_rms  [dimensionless]".into(),
        y_label: "PDF".into(),
        log_x: false,
        log_y: true,
        curves,
    }
}

/// The structure figures; the τ axis in units of the effective τ_η (from ν + ν_AV
/// and the measured ε, the global stage's `tau_eta_effective`) where the run has
/// one, else of the nominal τ_η the stage reports, else in time.
fn structure_panels(r: &Value, tau_eta_effective: Option<f64>) -> Vec<Panel> {
    let lags = r["lags"].as_array().cloned().unwrap_or_default();
    let with_eta = lags
        .first()
        .is_some_and(|l| l["tau_over_tau_eta"].as_f64().is_some());
    let x_of = |l: &Value| match tau_eta_effective {
        Some(te) => l["tau"].as_f64().map_or(f64::NAN, |t| t / te),
        None if with_eta => l["tau_over_tau_eta"].as_f64().unwrap_or(f64::NAN),
        None => l["tau"].as_f64().unwrap_or(f64::NAN),
    };
    let x_label = match (tau_eta_effective, with_eta) {
        (Some(_), _) => "τ/τ_η,eff  [τ_η,eff = (ν_eff/ε)^½, ν_eff = ν + ν_AV, ε = ε_visc + ε_AV]",
        (None, true) => "τ/τ_η  [nominal τ_η = (ν/ε0)^½]",
        (None, false) => "τ  [T]",
    };
    let s_curves = (0..6)
        .map(|p| {
            let pts = lags
                .iter()
                .map(|l| (x_of(l), floats(&l["S"]).get(p).copied().unwrap_or(f64::NAN)))
                .collect();
            Curve::line(&format!("S_{}", p + 1), pts)
        })
        .collect();
    let zeta = r["zeta"].as_array().cloned().unwrap_or_default();
    let z_curves = zeta
        .iter()
        .map(|z| {
            let p = z["p"].as_u64().unwrap_or(0);
            let vals = floats(&z["zeta"]);
            let pts = lags.iter().zip(&vals).map(|(l, &v)| (x_of(l), v)).collect();
            let mut c = Curve::line(&format!("ζ_{p}"), pts);
            c.errors = Some(floats(&z["zeta_se"]));
            c
        })
        .collect();
    vec![
        Panel {
            title: "Lagrangian structure functions (eq 20)".into(),
            x_label: x_label.into(),
            y_label: "S_p(τ)  [(L/T)^p]".into(),
            log_x: true,
            log_y: true,
            curves: s_curves,
        },
        Panel {
            title: "Local scaling exponents ζ_p = d log S_p / d log S_2 (eq 19)".into(),
            x_label: x_label.into(),
            y_label: "ζ_p".into(),
            log_x: true,
            log_y: false,
            curves: z_curves,
        },
    ]
}

fn timeseries_panels(diags: &[Value]) -> Vec<Panel> {
    let series = |key: &str| -> Vec<(f64, f64)> {
        diags
            .iter()
            .filter_map(|d| Some((d["t"].as_f64()?, d[key].as_f64()?)))
            .collect()
    };
    [
        ("E_k", "e_kin", "E_k  [(L/T)² per unit mass]"),
        ("Ma", "mach", "Ma = v′/c_s"),
        (
            "noise",
            "noise_fraction",
            "noise_fraction (share of E_k at scales ≲ h)",
        ),
        (
            "close-pair ratio",
            "close_pair_ratio",
            "⟨|Δv|²⟩/2⟨|v|²⟩ of pairs closer than 0.25Δx",
        ),
        (
            "beyond |k| ≤ 3",
            "residual_beyond_k3",
            "share of Σ|v|² beyond a fit of the |k| ≤ 3 modes",
        ),
        ("Δt", "dt", "Δt  [T]"),
    ]
    .into_iter()
    .map(|(name, key, unit)| Panel {
        title: format!("{name} against time"),
        x_label: "t  [T]".into(),
        y_label: unit.into(),
        log_x: false,
        log_y: false,
        curves: vec![Curve::line(name, series(key))],
    })
    .collect()
}

/// Writes `DIR/report/` from `DIR/stats.jsonl`; returns the report's path.
pub fn write(dir: &Path) -> Result<PathBuf, ReportError> {
    let rec = read(&dir.join("stats.jsonl"))?;
    let out = dir.join("report");
    std::fs::create_dir_all(&out).map_err(|e| ReportError::Io {
        path: out.display().to_string(),
        source: e,
    })?;
    let mut figures = Vec::new();
    let mut fig = |name: &str, panels: Vec<Panel>| -> Result<(), ReportError> {
        write_svg(&out.join(name), &panels).map_err(ReportError::Plot)?;
        figures.push(name.to_string());
        Ok(())
    };
    let report_of = |s: &str| rec.stats.get(s).map(|r| &r["report"]);
    if let Some(r) = report_of("spectrum") {
        fig("spectrum.svg", vec![spectrum_panel(r)])?;
    }
    if let Some(r) = report_of("density") {
        fig("density_pdf.svg", vec![density_panel(r)])?;
    }
    if let Some(r) = report_of("acceleration") {
        fig("acceleration_pdf.svg", vec![acceleration_panel(r)])?;
    }
    for s in ["structure", "structure-unforced"] {
        if let Some(r) = report_of(s) {
            fig(
                &format!("{s}.svg"),
                structure_panels(r, tau_eta_effective(&rec)),
            )?;
        }
    }
    if !rec.diags.is_empty() {
        fig("timeseries.svg", timeseries_panels(&rec.diags))?;
    }
    let table = rows(&rec);
    let md = markdown(&rec, &table, &figures);
    let wr = |name: &str, text: String| {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(|e| ReportError::Io {
            path: p.display().to_string(),
            source: e,
        })
    };
    wr("report.md", md)?;
    let doc = json!({
        "rows": table,
        "withheld": withheld(&rec)
            .into_iter()
            .map(|(name, stage, key, reason)| json!({"name": name, "stage": stage, "key": key, "reason": reason}))
            .collect::<Vec<_>>(),
        "status": rec.summary.as_ref().map(|s| s["status"].clone()),
        "figures": figures,
    });
    wr(
        "report.json",
        serde_json::to_string_pretty(&doc).expect("report serialises") + "\n",
    )?;
    Ok(out.join("report.md"))
}

/// An ensemble's headline measures across its members (`member_scatter` blocks,
/// stats/member_scatter.rs); empty for a single run.
fn member_scatter_section(rec: &RunRecords) -> String {
    let mut s = String::new();
    let blocks: Vec<(&String, &Value)> = rec
        .stats
        .iter()
        .filter_map(|(st, v)| v["report"].get("member_scatter").map(|b| (st, b)))
        .collect();
    let Some(k) = blocks.first().map(|(_, b)| b["members"].clone()) else {
        return s;
    };
    let _ = writeln!(s, "\n## Across the {k} members\n");
    let _ = writeln!(
        s,
        "Each member's own value (its frames alone), their mean and its error from the members' scatter, sd/√K: independent realisations, so it holds the slow fluctuations (E_k's swings, rare shock events) that the batch-means errors above miss. `merged` pools every member's frames, as above.\n"
    );
    let _ = writeln!(
        s,
        "| stage | measure | merged | members' mean | ± (sd/√K) | sd | each member |"
    );
    let _ = writeln!(s, "| --- | --- | --- | --- | --- | --- | --- |");
    let num = |v: &Value| v.as_f64().map(fmt).unwrap_or_else(|| "—".into());
    for (st, b) in blocks {
        let Some(measures) = b["measures"].as_object() else {
            continue;
        };
        for (name, m) in measures {
            let each: Vec<String> = m["members"]
                .as_array()
                .map(|a| a.iter().map(num).collect())
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "| {st} | `{name}` | {} | {} | {} | {} | {} |",
                num(&m["merged"]),
                num(&m["mean"]),
                num(&m["se"]),
                num(&m["sd"]),
                each.join(", ")
            );
        }
    }
    s
}

fn markdown(rec: &RunRecords, table: &[Row], figures: &[String]) -> String {
    let mut s = String::new();
    let h = rec.header.as_ref();
    let name = h
        .and_then(|h| h["scene"]["name"].as_str())
        .unwrap_or("(unnamed scene)");
    let _ = writeln!(s, "# sphturb report: {name}\n");
    if let Some(h) = h {
        let _ = writeln!(
            s,
            "N = {} particles, c_s = {}, ν = {}, seed {}, stages {}; build {}.\n",
            h["n_particles"], h["cs"], h["nu"], h["seed"], h["stages"], h["build"]["git_revision"]
        );
        if let Some(e) = h.get("ensemble") {
            let _ = writeln!(
                s,
                "**Ensemble of {} members** (seeds {}): every statistic below merges all members' frames (docs/ensembles.md); the time series are member 0's.\n",
                e["members"], e["seeds"]
            );
        }
    }
    match &rec.summary {
        Some(sm) => {
            let _ = writeln!(
                s,
                "Status **{}** after {} steps, t = {}, {} frames analysed, wall time {:.1} s in this segment ({:.1} s in all).\n",
                sm["status"].as_str().unwrap_or("?"),
                sm["steps"],
                sm["t"],
                sm["frames"],
                sm["wall_s"].as_f64().unwrap_or(f64::NAN),
                sm["wall_s_total"].as_f64().or(sm["wall_s"].as_f64()).unwrap_or(f64::NAN),
            );
        }
        None => {
            let _ = writeln!(s, "Status: **running or stopped without a summary** — the numbers are those of the latest reports.\n");
        }
    }
    let _ = writeln!(s, "## Key estimates\n");
    let _ = writeln!(
        s,
        "Each value is the stage's latest report (step and time below); ± is the batch-means standard error.\n"
    );
    let _ = writeln!(s, "| quantity | value | ± | stage | definition |");
    let _ = writeln!(s, "| --- | --- | --- | --- | --- |");
    for r in table {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} (`{}`) | {} |",
            r.name,
            fmt(r.value),
            r.se.map(fmt).unwrap_or_else(|| "—".into()),
            r.stage,
            r.key,
            r.definition
        );
    }
    let withheld = withheld(rec);
    if !withheld.is_empty() {
        let _ = writeln!(
            s,
            "\nNot reported as numbers (the data do not constrain them):\n"
        );
        for (name, stage, key, why) in withheld {
            let _ = writeln!(s, "- {name} ({stage} `{key}`): not constrained — {why}");
        }
    }
    let _ = writeln!(s);
    for (stage, v) in &rec.stats {
        let _ = writeln!(
            s,
            "- `{stage}`: report of step {}, t = {} ({})",
            v["step"],
            v["t"],
            if v["final"].as_bool() == Some(true) {
                "final"
            } else {
                "interim"
            }
        );
    }
    s.push_str(&member_scatter_section(rec));
    for st in ["structure", "structure-unforced"] {
        let Some(r) = rec.stats.get(st).map(|v| &v["report"]) else {
            continue;
        };
        let _ = writeln!(
            s,
            "\n## Local scaling exponents ζ_p (eq 19), stage `{st}`\n"
        );
        let te = tau_eta_effective(rec);
        let _ = writeln!(
            s,
            "τ/τ_η: the nominal τ_η = (ν/ε0)^½; τ/τ_η,eff: the effective one, (ν_eff/ε)^½ with ν_eff = ν + ν_AV and ε = ε_visc + ε_AV measured ({}).\n",
            te.map(|t| format!("τ_η,eff = {}", fmt(t))).unwrap_or_else(|| "not measured in this run".into())
        );
        let _ = writeln!(
            s,
            "| lag (frames) | τ | τ/τ_η | τ/τ_η,eff | ζ_1 | ζ_2 | ζ_3 | ζ_4 | ζ_5 | ζ_6 |"
        );
        let _ = writeln!(
            s,
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        );
        let lags = r["lags"].as_array().cloned().unwrap_or_default();
        let zeta = r["zeta"].as_array().cloned().unwrap_or_default();
        for (i, l) in lags.iter().enumerate() {
            let mut row = format!(
                "| {} | {} | {} |",
                match (l["lag_frames"].as_u64(), l["tau_target"].as_f64()) {
                    (Some(f), _) => f.to_string(),
                    (None, Some(t)) => format!(
                        "— (bin {} ± {})",
                        fmt(t),
                        r["lag_tolerance"]
                            .as_f64()
                            .map(|x| format!("{:.0}%", 100.0 * x))
                            .unwrap_or_default()
                    ),
                    _ => "—".into(),
                },
                l["tau"].as_f64().map(fmt).unwrap_or_default(),
                l["tau_over_tau_eta"]
                    .as_f64()
                    .map(fmt)
                    .unwrap_or_else(|| "—".into())
            );
            let _ = write!(
                row,
                " {} |",
                match (l["tau"].as_f64(), te) {
                    (Some(t), Some(e)) => fmt(t / e),
                    _ => "—".into(),
                }
            );
            for z in &zeta {
                let _ = write!(
                    row,
                    " {} |",
                    value_with_error(&z["zeta"][i], &z["zeta_se"][i])
                );
            }
            let _ = writeln!(s, "{row}");
        }
        s.push_str(&missing_notes(&lags, &zeta));
    }
    let _ = writeln!(s, "\n## Figures\n");
    for f in figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    s
}
