//! Global diagnostics of the running simulation (the live `diag` records).
//!
//! Conventions (stated in docs/quantities.md): averages over particles are mass-weighted
//! (all masses are equal); energies are per unit mass, E/M with M = N m;
//! v′ is the 3D rms velocity with the mean removed, u′ = v′/√3, Ma = v′/c_s,
//! T_D = L/(2v′); ε_visc = −Σ m v·a^v / M is the explicit viscous dissipation rate;
//! λ = √(15 ν u′²/ε), Re_λ = u′λ/ν, with ε = ε_visc (measured) or ε0 = F_C + F_R
//! (nominal); Re = L v′/ν; τ_η = √(ν/ε0), η = (ν³/ε0)^¼.
//! With the artificial viscosity: `av_dissipated` = ∫ −P_AV dt / M (trapezoidal over
//! each step), `eps_av` = −P_AV / M now, P_AV = Σ m v·a^AV; `alpha_mean`, `alpha_max`
//! of the per-particle α; `nu_av` = ⟨α · 2c⟩ ⟨r⟩_W/30, the AV's shear viscosity in the
//! continuum limit (`artificial_viscosity/continuum_limit.rs`), and the effective
//! scales from ν_eff = ν + ν_AV and ε = ε_visc + ε_AV (measured, both channels):
//! `tau_eta_effective` = √(ν_eff/ε), `re_lambda_effective` = u′λ/ν_eff with
//! λ = √(15 ν_eff u′²/ε). `numerical_dissipated` = E(0) + injected − viscous − AV − E.
//! `noise_fraction` and `close_pair_ratio`: `sph/particle_noise.rs`;
//! `residual_beyond_k3`, `residual_beyond_k6`: `sph/large_scale_fit.rs`.

use crate::sph::artificial_viscosity::continuum_limit;
use crate::sph::engine::Simulation;
use crate::sph::integrator::Limiter;
use crate::sph::par::det_sum;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Diagnostics {
    pub record: &'static str,
    pub step: u64,
    pub t: f64,
    pub dt: f64,
    pub dt_limiter: Limiter,
    pub e_kin: f64,
    pub e_int: f64,
    pub e_total: f64,
    pub v_rms: f64,
    pub u_rms: f64,
    pub mach: f64,
    pub t_dyn: Option<f64>,
    pub mean_velocity: [f64; 3],
    pub rho_min: f64,
    pub rho_max: f64,
    pub rho_mean: f64,
    pub min_pair_distance: f64,
    /// Particles with no neighbour within h (ρ = m W(0)).
    pub isolated: usize,
    pub neighbours_min: u32,
    pub neighbours_max: u32,
    pub neighbours_mean: f64,
    pub injected: f64,
    pub injection_rate_nominal: Option<f64>,
    pub viscous_dissipated: f64,
    pub eps_visc: Option<f64>,
    pub av_dissipated: Option<f64>,
    pub eps_av: Option<f64>,
    pub alpha_mean: Option<f64>,
    pub alpha_max: Option<f64>,
    /// The AV's shear viscosity in the continuum limit, ⟨α · 2c⟩ ⟨r⟩_W/30
    /// (`artificial_viscosity/continuum_limit.rs`); `None` without the AV.
    pub nu_av: Option<f64>,
    /// τ_η and Re_λ from the effective viscosity ν + ν_AV and the measured
    /// dissipation ε_visc + ε_AV (instantaneous); `None` where either is not > 0.
    pub tau_eta_effective: Option<f64>,
    pub re_lambda_effective: Option<f64>,
    pub numerical_dissipated: f64,
    /// `None` where not computed (frames between samples, `pipeline.rs`).
    pub noise_fraction: Option<f64>,
    pub close_pair_ratio: Option<f64>,
    pub close_pairs: u64,
    /// The share of Σ|v|² beyond a least-squares fit of the Fourier modes |k| ≤ 3
    /// (`sph/large_scale_fit.rs`); `None` where not computed.
    pub residual_beyond_k3: Option<f64>,
    /// The same beyond |k| ≤ 6 (925 basis functions, about 0.2 s at 32³): sampled
    /// sparsely (`pipeline::LARGE_SCALE_K6_EVERY`); absent from the record elsewhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_beyond_k6: Option<f64>,
    pub re: Option<f64>,
    pub re_lambda: Option<f64>,
    pub re_lambda_nominal: Option<f64>,
    pub tau_eta: Option<f64>,
    pub eta: Option<f64>,
    pub neighbour_rebuilds: u64,
}

/// λ-based Reynolds number u′λ/ν with λ = √(15 ν u′²/ε).
pub fn re_lambda(u_rms: f64, nu: f64, eps: f64) -> Option<f64> {
    if nu > 0.0 && eps > 0.0 {
        let lambda = (15.0 * nu * u_rms * u_rms / eps).sqrt();
        Some(u_rms * lambda / nu)
    } else {
        None
    }
}

/// Which least-squares fits of the large-scale Fourier modes a diagnostics record runs
/// (`sph/large_scale_fit.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LargeScaleFit {
    None,
    /// |k| ≤ 3 (`residual_beyond_k3`).
    UpToK3,
    /// |k| ≤ 3 and |k| ≤ 6 (`residual_beyond_k6` too).
    UpToK6,
}

impl Diagnostics {
    /// Every diagnostic (the `diag` records), the large-scale fit up to |k| ≤ 3.
    pub fn of(sim: &Simulation) -> Diagnostics {
        Diagnostics::with(sim, true, true, LargeScaleFit::UpToK3)
    }

    /// The diagnostics without the three on-demand measures (neighbour counts,
    /// particle noise, large-scale fit): O(N) sums only, for loops that read bulk
    /// quantities (v′, Ma, ρ extremes) at every step.
    pub fn bulk(sim: &Simulation) -> Diagnostics {
        Diagnostics::with(sim, false, false, LargeScaleFit::None)
    }

    /// The diagnostics, with the three on-demand measures optional: the neighbour
    /// counts (`neighbours_*` are 0 without them), the particle-noise measures
    /// (`noise_fraction`, `close_pair_ratio` null without them) and the large-scale
    /// fits (`residual_beyond_k3` null, `residual_beyond_k6` absent without them).
    pub fn with(
        sim: &Simulation,
        counts: bool,
        noise: bool,
        large_scale: LargeScaleFit,
    ) -> Diagnostics {
        let p = &sim.p;
        let n = p.n;
        let total_mass = p.mass * n as f64;
        let v = &p.v;
        let visc = p.viscous();
        let counts = counts.then(|| sim.neighbour_counts());
        let count = |i: usize| counts.as_ref().map_or(0, |c| c[i]);
        let s = det_sum(n, |i| {
            let (vx, vy, vz) = (v[0][i], v[1][i], v[2][i]);
            let pv = if visc {
                vx * p.acc_v[0][i] + vy * p.acc_v[1][i] + vz * p.acc_v[2][i]
            } else {
                0.0
            };
            [
                vx,
                vy,
                vz,
                vx * vx + vy * vy + vz * vz,
                p.rho[i],
                count(i) as f64,
                pv,
            ]
        });
        let nf = n as f64;
        let mean_v = [s[0] / nf, s[1] / nf, s[2] / nf];
        let v2 = s[3] / nf;
        let v_rms = (v2 - mean_v.iter().map(|m| m * m).sum::<f64>())
            .max(0.0)
            .sqrt();
        let u_rms = v_rms / 3f64.sqrt();
        let e_kin = 0.5 * v2;
        let e_int = sim.internal_energy() / total_mass;
        let (mut rmin, mut rmax) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut nmin, mut nmax) = (u32::MAX, 0u32);
        for &r in &p.rho {
            rmin = rmin.min(r);
            rmax = rmax.max(r);
        }
        if let Some(c) = &counts {
            for &k in c {
                nmin = nmin.min(k);
                nmax = nmax.max(k);
            }
        } else {
            (nmin, nmax) = (0, 0);
        }
        let (isolated, min_r2, _) = sim.health();
        let nu = sim.cfg.nu;
        let eps0 = sim.cfg.forcing.map(|(fc, fr)| fc + fr);
        let eps_visc = nu.map(|_| -p.mass * s[6] / total_mass);
        let injected = sim.budget.injected / total_mass;
        let viscous_dissipated = -sim.budget.viscous_work / total_mass;
        let e0 = sim.budget.e0 / total_mass;
        let av_on = p.av();
        let av_dissipated = av_on.then(|| sim.budget.av_dissipated / total_mass);
        let numerical =
            e0 + injected - viscous_dissipated - av_dissipated.unwrap_or(0.0) - (e_kin + e_int);
        let (alpha_mean, alpha_max, nu_av) = if av_on {
            // c from ρ by the EOS (a decomposed run's gathered view carries ρ and α,
            // not the domains' sound-speed scratch).
            let eos = &sim.eos;
            let [sa, sac] = det_sum(n, |i| {
                [p.alpha[i], p.alpha[i] * 2.0 * eos.sound_speed(p.rho[i])]
            });
            let amax = p.alpha.iter().fold(0.0f64, |a, &b| a.max(b));
            let mean_r =
                sim.cfg.h * continuum_limit::mean_radius_over_h(sim.cfg.scene.particles.kernel);
            (
                Some(sa / nf),
                Some(amax),
                Some(continuum_limit::shear_viscosity(sac / nf, 1.0, mean_r)),
            )
        } else {
            (None, None, None)
        };
        let eps_av = av_on.then(|| -sim.budget.av_power / total_mass);
        let effective = continuum_limit::effective_scales(
            nu.unwrap_or(0.0) + nu_av.unwrap_or(0.0),
            eps_visc.unwrap_or(0.0) + eps_av.unwrap_or(0.0),
            u_rms,
        );
        let noise = noise.then(|| sim.particle_noise());
        let fit = |kf| crate::sph::large_scale_fit::residual_share(&p.x, &p.v, sim.cfg.l, kf);
        let residual_beyond_k3 = (large_scale != LargeScaleFit::None)
            .then(|| fit(3))
            .flatten();
        let residual_beyond_k6 = (large_scale == LargeScaleFit::UpToK6)
            .then(|| fit(6))
            .flatten();
        let l = sim.cfg.l;
        Diagnostics {
            record: "diag",
            step: sim.step,
            t: sim.t,
            dt: sim.last_dt,
            dt_limiter: sim.last_limiter,
            e_kin,
            e_int,
            e_total: e_kin + e_int,
            v_rms,
            u_rms,
            mach: v_rms / sim.cfg.cs,
            t_dyn: (v_rms > 0.0).then(|| l / (2.0 * v_rms)),
            mean_velocity: mean_v,
            rho_min: rmin,
            rho_max: rmax,
            rho_mean: s[4] / nf,
            min_pair_distance: min_r2.sqrt() / sim.cfg.dx,
            isolated,
            neighbours_min: nmin,
            neighbours_max: nmax,
            neighbours_mean: s[5] / nf,
            injected,
            injection_rate_nominal: eps0,
            viscous_dissipated,
            eps_visc,
            av_dissipated,
            eps_av,
            alpha_mean,
            alpha_max,
            nu_av,
            tau_eta_effective: effective.map(|e| e.0),
            re_lambda_effective: effective.map(|e| e.1),
            numerical_dissipated: numerical,
            noise_fraction: noise.map(|m| m.noise_fraction),
            close_pair_ratio: noise.and_then(|m| m.close_pair_ratio),
            close_pairs: noise.map_or(0, |m| m.close_pairs),
            residual_beyond_k3,
            residual_beyond_k6,
            re: nu.filter(|&nu| nu > 0.0).map(|nu| l * v_rms / nu),
            re_lambda: match (nu, eps_visc) {
                (Some(nu), Some(e)) => re_lambda(u_rms, nu, e),
                _ => None,
            },
            re_lambda_nominal: match (nu, eps0) {
                (Some(nu), Some(e)) => re_lambda(u_rms, nu, e),
                _ => None,
            },
            tau_eta: match (nu, eps0) {
                (Some(nu), Some(e)) => Some((nu / e).sqrt()),
                _ => None,
            },
            eta: match (nu, eps0) {
                (Some(nu), Some(e)) => Some((nu * nu * nu / e).powf(0.25)),
                _ => None,
            },
            neighbour_rebuilds: sim.nl.rebuilds,
        }
    }
}
