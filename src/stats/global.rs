//! Global statistics of the stationary state: time averages, with batch-means
//! standard errors, of E_k, v′, Ma, the explicit viscous dissipation rate ε_visc and
//! the measured injection rate ε_inj (the forcing's work between frames divided by
//! the time between them), against ε0 = F_C + F_R; from them u′ = v′/√3,
//! λ = (15νu′²/ε)^½, Re_λ = u′λ/ν (with ε = ⟨ε_visc⟩ and with ε0), T_D = L/(2v′),
//! τ_η = (ν/ε)^½ and η = (ν³/ε)^¼ (measured ε), per docs/quantities.md; with the
//! artificial viscosity, the effective ones from ν + ν_AV (its continuum shear
//! viscosity, `sph/artificial_viscosity/continuum_limit.rs`) and ε_visc + ε_AV:
//! `tau_eta_effective`, `re_lambda_effective`.
//!
//! Stationarity: E_k is averaged over consecutive windows of `window` frames; the
//! flow is reported stationary from the end of the first window whose mean differs
//! from the previous window's by less than 5% (`stationary_since`). Averages start at
//! the stream's `--start` time; the detector tells the user where to put it.
//!
//! Over the whole statistics window the report also gives the particle-noise share
//! `noise_fraction` and the close-pair ratio ⟨|Δv|²⟩/2⟨|v|²⟩ of pairs closer than
//! 0.25Δx `close_pair_ratio` (where frames carry them, `sph/particle_noise.rs`), the
//! share of Σ|v|² beyond a fit of the |k| ≤ 3 modes `residual_beyond_k3` and of the |k| ≤ 6 modes
//! `residual_beyond_k6` (where frames carry them, `sph/large_scale_fit.rs`; batches of
//! two samples), the artificial
//! viscosity's rate ε_AV, the E_k drift (least-squares slope of E_k(t) times the
//! window's duration, over ⟨E_k⟩) with the standard error a stationary flow's
//! fluctuations give it (`stationarity::drift_standard_error`: the variance and the
//! correlation time τ of an Ornstein–Uhlenbeck fluctuation about a line, fitted to the
//! E_k batch means by restricted maximum likelihood; `e_kin_trend` says whether
//! |drift| exceeds 2 SE, with at least 5 independent samples), the same drift over the window's last
//! [`TAIL_T_DYN`] dynamical times `e_kin_drift_last_4_t_dyn` (T_D = L/(2⟨v′⟩) of the
//! window; from the E_k batch means, `stationarity::trailing_drift`; absent while the
//! window is shorter) and the energy balance between the first and the
//! last frame: injected work against viscous + AV dissipation + the change of
//! E_k + E_int, per unit mass, and `dissipated_over_injected`.

use super::batch::BatchMeans;
use super::merge::{same, Merge};
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

/// The trailing stretch of `e_kin_drift_last_4_t_dyn`, in dynamical times (issue 13's
/// target: E_k drifting less than 10% over the last 4 T_D).
pub const TAIL_T_DYN: f64 = 4.0;

#[derive(serde::Serialize, serde::Deserialize)]
struct Series {
    sum: f64,
    n: u64,
    batch_sum: f64,
    in_batch: usize,
    errors: BatchMeans,
}

impl Series {
    fn new(per_batch: usize) -> Self {
        Series {
            sum: 0.0,
            n: 0,
            batch_sum: 0.0,
            in_batch: 0,
            errors: BatchMeans::new(per_batch),
        }
    }
    fn push(&mut self, x: f64) {
        self.sum += x;
        self.n += 1;
        self.batch_sum += x;
        self.in_batch += 1;
        if self.in_batch == self.errors.frames_per_batch {
            self.errors.push(self.batch_sum / self.in_batch as f64);
            self.batch_sum = 0.0;
            self.in_batch = 0;
        }
    }
    fn mean(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
    fn json(&self) -> Value {
        json!({"mean": self.mean(), "se": self.errors.standard_error(), "batches": self.errors.batches()})
    }
}

/// The sums and the finished batches merge; a batch being filled stays its member's.
impl Merge for Series {
    fn merge(&mut self, o: &Series) -> Result<(), String> {
        self.sum += o.sum;
        self.n += o.n;
        self.errors.merge(&o.errors)
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
pub struct GlobalStats {
    l: f64,
    nu: Option<f64>,
    eps0: Option<f64>,
    e_kin: Series,
    /// The frames' times, batched as `e_kin` (the drift's error needs the batch times).
    t_batches: Series,
    v_rms: Series,
    mach: Series,
    eps_visc: Series,
    eps_inj: Series,
    noise: Series,
    /// `close_pair_ratio` where frames carry it (with `noise_fraction`).
    close_pair: Series,
    /// `residual_beyond_k3` where frames carry it.
    large_scale: Series,
    /// `residual_beyond_k6` where frames carry it.
    large_scale_k6: Series,
    eps_av: Series,
    /// The AV's continuum shear viscosity per frame (`diag.nu_av`).
    nu_av: Series,
    last: Option<(f64, f64)>,
    last_av: Option<(f64, f64)>,
    /// Members whose frames these accumulators hold (1; more after a merge). The
    /// budgets and the drift's window are their sums over the members.
    members: u64,
    /// (t, injected, viscous, AV, E_k + E_int) of the first frame and of the latest.
    first_budget: Option<[f64; 5]>,
    last_budget: Option<[f64; 5]>,
    /// Σ t, Σ t², Σ E_k, Σ t E_k over the frames (the drift's least squares).
    fit: [f64; 4],
    window: usize,
    win_sum: f64,
    win_n: usize,
    prev_window: Option<f64>,
    stationary_since: Option<f64>,
}

impl GlobalStats {
    pub fn new(
        l: f64,
        nu: Option<f64>,
        eps0: Option<f64>,
        per_batch: usize,
        window: usize,
    ) -> Self {
        GlobalStats {
            l,
            nu,
            eps0,
            e_kin: Series::new(per_batch),
            t_batches: Series::new(per_batch),
            v_rms: Series::new(per_batch),
            mach: Series::new(per_batch),
            eps_visc: Series::new(per_batch),
            eps_inj: Series::new(per_batch),
            // One sample every NOISE_EVERY (64) frames: batches of a quarter as many
            // samples as the other series' frames (≈ 16 × `per_batch` frames each).
            noise: Series::new((per_batch / 4).max(2)),
            close_pair: Series::new((per_batch / 4).max(2)),
            // One sample every LARGE_SCALE_EVERY frames (a turnover time or so apart),
            // every LARGE_SCALE_K6_EVERY for |k| ≤ 6: batches of two samples.
            large_scale: Series::new(2),
            large_scale_k6: Series::new(2),
            eps_av: Series::new(per_batch),
            nu_av: Series::new(per_batch),
            last: None,
            last_av: None,
            members: 1,
            first_budget: None,
            last_budget: None,
            fit: [0.0; 4],
            window: window.max(1),
            win_sum: 0.0,
            win_n: 0,
            prev_window: None,
            stationary_since: None,
        }
    }

    pub fn stationary_since(&self) -> Option<f64> {
        self.stationary_since
    }
}

impl Stage for GlobalStats {
    fn name(&self) -> &'static str {
        "global"
    }

    fn needs(&self) -> Needs {
        Needs {
            globals: true,
            ..Needs::default()
        }
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        let d = f
            .globals
            .as_ref()
            .ok_or("frames carry no global diagnostics")?;
        self.e_kin.push(d.e_kin);
        self.t_batches.push(f.t);
        self.v_rms.push(d.v_rms);
        self.mach.push(d.mach);
        if let Some(e) = d.eps_visc {
            self.eps_visc.push(e);
        }
        if let Some((t0, w0)) = self.last {
            if f.t > t0 && d.injection_rate_nominal.is_some() {
                self.eps_inj.push((d.injected - w0) / (f.t - t0));
            }
        }
        self.last = Some((f.t, d.injected));
        if let Some(x) = d.noise_fraction {
            self.noise.push(x);
        }
        if let Some(x) = d.close_pair_ratio {
            self.close_pair.push(x);
        }
        if let Some(x) = d.residual_beyond_k3 {
            self.large_scale.push(x);
        }
        if let Some(x) = d.residual_beyond_k6 {
            self.large_scale_k6.push(x);
        }
        if let Some(av) = d.av_dissipated {
            if let Some((t0, a0)) = self.last_av {
                if f.t > t0 {
                    self.eps_av.push((av - a0) / (f.t - t0));
                }
            }
            self.last_av = Some((f.t, av));
        }
        if let Some(x) = d.nu_av {
            self.nu_av.push(x);
        }
        let b = [
            f.t,
            d.injected,
            d.viscous_dissipated,
            d.av_dissipated.unwrap_or(0.0),
            d.e_total,
        ];
        self.first_budget.get_or_insert(b);
        self.last_budget = Some(b);
        let fit = &mut self.fit;
        fit[0] += f.t;
        fit[1] += f.t * f.t;
        fit[2] += d.e_kin;
        fit[3] += f.t * d.e_kin;
        self.win_sum += d.e_kin;
        self.win_n += 1;
        if self.win_n == self.window {
            let m = self.win_sum / self.win_n as f64;
            if let (Some(p), None) = (self.prev_window, self.stationary_since) {
                if (m - p).abs() < 0.05 * p.abs() {
                    self.stationary_since = Some(f.t);
                }
            }
            self.prev_window = Some(m);
            self.win_sum = 0.0;
            self.win_n = 0;
        }
        Ok(())
    }

    crate::serde_persistence!();

    fn share(&self) -> Vec<u8> {
        self.save()
    }

    fn headlines(&self) -> &'static [&'static str] {
        &[
            "/mach/mean",
            "/e_kin/mean",
            "/noise_fraction/mean",
            "/close_pair_ratio/mean",
            "/residual_beyond_k3/mean",
            "/residual_beyond_k6/mean",
            "/e_kin_drift",
            "/e_kin_drift_last_4_t_dyn/drift",
            "/energy_balance/dissipated_over_injected",
        ]
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        let o: GlobalStats = crate::pipeline::load_state(self.name(), share)?;
        same("box size L", &self.l, &o.l)?;
        same("ν", &self.nu, &o.nu)?;
        same("ε0", &self.eps0, &o.eps0)?;
        if self.e_kin.n == 0 {
            *self = o;
            return Ok(());
        }
        if o.e_kin.n == 0 {
            return Ok(());
        }
        for (a, b) in [
            (&mut self.e_kin, &o.e_kin),
            (&mut self.t_batches, &o.t_batches),
            (&mut self.v_rms, &o.v_rms),
            (&mut self.mach, &o.mach),
            (&mut self.eps_visc, &o.eps_visc),
            (&mut self.eps_inj, &o.eps_inj),
            (&mut self.noise, &o.noise),
            (&mut self.close_pair, &o.close_pair),
            (&mut self.large_scale, &o.large_scale),
            (&mut self.large_scale_k6, &o.large_scale_k6),
            (&mut self.eps_av, &o.eps_av),
            (&mut self.nu_av, &o.nu_av),
        ] {
            a.merge(b)?;
        }
        self.members += o.members;
        let add = |a: &mut Option<[f64; 5]>, b: Option<[f64; 5]>| {
            if let (Some(a), Some(b)) = (a.as_mut(), b) {
                a.merge(&b).expect("arrays of five");
            }
        };
        add(&mut self.first_budget, o.first_budget);
        add(&mut self.last_budget, o.last_budget);
        self.fit.merge(&o.fit)?;
        // Stationary once every member is: the latest of the members' times.
        self.stationary_since = match (self.stationary_since, o.stationary_since) {
            (Some(a), Some(b)) => Some(a.max(b)),
            _ => None,
        };
        Ok(())
    }

    fn report(&self) -> Value {
        let v = self.v_rms.mean();
        let u = v.map(|v| v / 3f64.sqrt());
        let eps = self.eps_visc.mean();
        let re_l = |e: Option<f64>| match (u, self.nu, e) {
            (Some(u), Some(nu), Some(e)) => crate::sph::diagnostics::re_lambda(u, nu, e),
            _ => None,
        };
        let (tau_eta, eta) = match (self.nu, eps) {
            (Some(nu), Some(e)) if e > 0.0 => {
                (Some((nu / e).sqrt()), Some((nu.powi(3) / e).powf(0.25)))
            }
            _ => (None, None),
        };
        // The effective scales: ν + ν_AV against the measured ε_visc + ε_AV (the
        // AV's rate from the work between frames, as the budget counts it).
        let nu_eff = self.nu.unwrap_or(0.0) + self.nu_av.mean().unwrap_or(0.0);
        let eps_total = eps.unwrap_or(0.0) + self.eps_av.mean().unwrap_or(0.0);
        let effective = u.and_then(|u| {
            crate::sph::artificial_viscosity::continuum_limit::effective_scales(
                nu_eff, eps_total, u,
            )
        });
        // Per member: the budgets are sums over the members.
        let per_member = |b: Option<[f64; 5]>| b.map(|b| b.map(|x| x / self.members as f64));
        let (first, last) = (per_member(self.first_budget), per_member(self.last_budget));
        let balance = match (first, last) {
            (Some(a), Some(b)) if b[0] > a[0] => {
                let inj = b[1] - a[1];
                let visc = b[2] - a[2];
                let av = b[3] - a[3];
                let de = b[4] - a[4];
                json!({
                    "t_from": a[0], "t_to": b[0],
                    "injected": inj, "viscous_dissipated": visc, "av_dissipated": av,
                    "energy_change": de, "numerical": inj - visc - av - de,
                    "dissipated_over_injected": (inj != 0.0).then(|| (visc + av) / inj),
                })
            }
            _ => Value::Null,
        };
        let nf = self.e_kin.n as f64;
        let drift = match (first, last, self.e_kin.mean()) {
            (Some(a), Some(b), Some(mean)) if self.e_kin.n > 2 && b[0] > a[0] && mean != 0.0 => {
                let [st, stt, se, ste] = self.fit;
                let den = nf * stt - st * st;
                (den > 0.0).then(|| (nf * ste - st * se) / den * (b[0] - a[0]) / mean)
            }
            _ => None,
        };
        let drift_error = super::stationarity::drift_standard_error(
            self.e_kin.errors.values(),
            self.t_batches.errors.values(),
        );
        let t_dyn = v.filter(|&v| v > 0.0).map(|v| self.l / (2.0 * v));
        let tail = t_dyn.and_then(|td| {
            super::stationarity::trailing_drift(
                self.e_kin.errors.values(),
                self.t_batches.errors.values(),
                TAIL_T_DYN * td,
            )
        });
        json!({
            "frames": self.e_kin.n,
            "members": self.members,
            "noise_fraction": self.noise.json(),
            "close_pair_ratio": self.close_pair.json(),
            "residual_beyond_k3": self.large_scale.json(),
            "residual_beyond_k6": self.large_scale_k6.json(),
            "eps_av": self.eps_av.json(),
            "e_kin_drift": drift,
            "e_kin_drift_se": drift_error.map(|e| e.0),
            "e_kin_tau_int": drift_error.map(|e| e.1),
            "e_kin_independent_samples": drift_error.map(|e| e.2),
            "e_kin_trend": match (drift, drift_error) {
                (Some(_), Some((_, _, n))) if n < 5.0 => Some("window too short to tell a trend from a fluctuation: fewer than 5 independent samples of E_k (the SE itself uncertain)"),
                (Some(d), Some((se, _, _))) if d.abs() > 2.0 * se => Some("significant: |drift| > 2 SE"),
                (Some(_), Some(_)) => Some("within the fluctuations of a stationary flow: |drift| ≤ 2 SE"),
                _ => None,
            },
            "e_kin_drift_last_4_t_dyn": tail.map(|d| json!({
                "drift": d.drift, "se": d.se, "t_from": d.from, "t_to": d.to, "batches": d.batches,
            })),
            "energy_balance": balance,
            "e_kin": self.e_kin.json(),
            "v_rms": self.v_rms.json(),
            "mach": self.mach.json(),
            "eps_visc": self.eps_visc.json(),
            "eps_injected": self.eps_inj.json(),
            "eps0": self.eps0,
            "re_lambda": re_l(eps),
            "re_lambda_nominal": re_l(self.eps0),
            "t_dyn": t_dyn,
            "tau_eta": tau_eta,
            "eta": eta,
            "nu_av": self.nu_av.json(),
            "nu_effective": (nu_eff > 0.0).then_some(nu_eff),
            "eps_total": (eps_total > 0.0).then_some(eps_total),
            "tau_eta_effective": effective.map(|e| e.0),
            "re_lambda_effective": effective.map(|e| e.1),
            "effective_definition": "nu_effective = ν + ⟨ν_AV⟩ (ν_AV = ⟨α·2c⟩⟨r⟩_W/30, the AV's continuum shear viscosity, src/sph/artificial_viscosity/continuum_limit.rs); eps_total = ⟨ε_visc⟩ + ⟨ε_AV⟩; tau_eta_effective = (nu_effective/eps_total)^½; re_lambda_effective = u′λ/nu_effective, λ = (15 nu_effective u′²/eps_total)^½",
            "stationary_since": self.stationary_since,
            "stationarity_window_frames": self.window,
            "units": "energies per unit mass; rates per unit mass and time; v′ in length/time",
        })
    }
}
