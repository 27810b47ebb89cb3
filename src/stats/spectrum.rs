//! Kinetic-energy spectrum (paper Sec. IV A, eq 15, Fig. 2).
//!
//! Velocities are deposited on an n_g³ grid (spacing Δ = L/n_g) with the M4′ kernel
//! of Cottet & Koumoutsakos, per axis W(s) = 1 − 5s²/2 + 3s³/2 (s < 1),
//! (2 − s)²(1 − s)/2 (1 ≤ s < 2), s = |x|/Δ, volume-weighted:
//! u(X) = Σ_i (m_i/ρ_i) v_i W(X − x_i) / Δ³, so that a disordered particle set does not
//! bias it. The FFT (rustfft) gives V(k) = n_g⁻³ Σ_X u(X) e^{−ik·X}, E(k) = ½|V(k)|²
//! (eq 15). Two forms are reported, time-averaged over the frames analysed:
//! * the shell sum E(k) = Σ_{k−½ ≤ |k| < k+½} ½|V(k)|², whose sum over shells equals the
//!   kinetic energy per unit volume of the gridded field, ½⟨|u|²⟩ (Parseval; tested);
//! * the paper's 4πk²⟨E(k)⟩, ⟨⟩ the mean over the modes of the shell.
//!
//! Also the solenoidal and dilatational parts, V_d = k(k·V)/|k|², V_s = V − V_d, and the
//! least-squares slope of ln E(k) against ln k over [k_min, k_max] (the paper fits up to
//! k ≈ 10 at 32³; slope −1.9 at Ma = 10), with a second fit over the range the particles
//! resolve (`with_resolved_fit`; the streams give 2 ≤ k ≤ n/6 for n³ particles: the
//! paper's range reaches the kernel scale, h = 3Δx, where the M4′ deposit and the SPH
//! smoothing attenuate E(k)), and the range over which the shell sums fall
//! monotonically from k = 1 (`E_shell_decreasing_to`).
//!
//! A second estimator (`with_interpolation`, on in the streams) interpolates the
//! velocities onto the same grid by normalised SPH interpolation with adaptive smoothing
//! lengths and divides its shell sums by the interpolation's lattice transfer
//! (sph_interpolation.rs): the deposit's shell sums carry a white floor from the
//! quadrature of the field over clustered particles (≈ E_k 4πk²/N per shell, there for
//! a smooth field as for noise), the interpolation's do not. Reported as `interpolated`.
//!
//! The stage transforms only every `every`-th frame it receives.

use super::batch::BatchMeans;
use super::merge::{same, Merge};
use super::sph_interpolation::{
    lattice_transfer, normalised_interpolation, shell_of, wavenumber, ETA,
};
use crate::pipeline::{Frame, Needs, Stage};
use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::sync::Arc;

/// M4′ weight at |x|/Δ = s.
#[inline]
pub fn m4prime(s: f64) -> f64 {
    let s = s.abs();
    if s < 1.0 {
        1.0 - 2.5 * s * s + 1.5 * s * s * s
    } else if s < 2.0 {
        0.5 * (2.0 - s) * (2.0 - s) * (1.0 - s)
    } else {
        0.0
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
pub struct Spectrum {
    ng: usize,
    l: f64,
    every: u64,
    seen: u64,
    analysed: u64,
    k_fit: (f64, f64),
    /// Work buffers and the FFT plan: rebuilt on restore, not checkpointed.
    #[serde(skip, default = "placeholder_plan")]
    fft: Arc<dyn Fft<f64>>,
    #[serde(skip)]
    grid: [Vec<Complex64>; 3],
    #[serde(skip)]
    line: Vec<Complex64>,
    /// Accumulated shell sums: total, solenoidal, dilatational; and mode counts.
    shell: [Vec<f64>; 3],
    modes: Vec<u64>,
    /// ½⟨|u|²⟩ of the gridded field, accumulated (Parseval check).
    grid_energy: f64,
    /// Slopes of single analysed frames, for a batch-means error of the slope.
    frame_shell: Vec<f64>,
    slope_errors: BatchMeans,
    /// Per-shell errors from the single-frame shell sums.
    shell_errors: Vec<BatchMeans>,
    /// The resolved range's fit and its single-frame slopes (none: not fitted).
    k_resolved: Option<(f64, f64)>,
    resolved_errors: BatchMeans,
    /// The normalised-interpolation estimator (none: not asked for).
    interp: Option<Interpolated>,
    /// Work space of the interpolation's denominators: not checkpointed.
    #[serde(skip)]
    den: Vec<f64>,
}

/// The second estimator's configuration and accumulators.
#[derive(serde::Serialize, serde::Deserialize, Clone)]
struct Interpolated {
    eta: f64,
    n_side: usize,
    /// Shell means of ĉ(k)², the lattice transfer it is divided by.
    transfer: Vec<f64>,
    /// Accumulated shell sums of the interpolated field (not divided by the transfer).
    shell: Vec<f64>,
    slope_errors: BatchMeans,
    resolved_errors: BatchMeans,
    /// Per shell k, the frames' E(k)/T(k) (shells with T ≥ [`MIN_TRANSFER`]): the
    /// shell's batch-means error.
    shell_errors: Vec<BatchMeans>,
    /// Per shell k, the frames' E(k+1)/T(k+1) − E(k)/T(k): the error of a step
    /// between neighbouring shells (the two shells' fluctuations are correlated).
    step_errors: Vec<BatchMeans>,
    /// Grid points no particle reached, summed over the frames analysed.
    empty_cells: u64,
}

/// Shells whose lattice transfer is below this are not divided by it (reported null).
const MIN_TRANSFER: f64 = 0.1;

impl Interpolated {
    /// E/T for shells with T ≥ [`MIN_TRANSFER`], NaN elsewhere (left out of fits).
    fn deconvolved(&self, e: &[f64]) -> Vec<f64> {
        e.iter()
            .zip(&self.transfer)
            .map(|(e, t)| if *t >= MIN_TRANSFER { e / t } else { f64::NAN })
            .collect()
    }
}

/// A plan of length 1, replaced by [`Spectrum::restore`]'s real one.
fn placeholder_plan() -> Arc<dyn Fft<f64>> {
    FftPlanner::new().plan_fft_forward(1)
}

impl Spectrum {
    pub fn new(ng: usize, l: f64, every: u64, k_fit: (f64, f64)) -> Result<Self, String> {
        if ng < 4 {
            return Err(format!("spectrum grid n_g = {ng}: must be ≥ 4"));
        }
        if !(k_fit.0 >= 1.0 && k_fit.1 > k_fit.0) {
            return Err(format!(
                "spectrum fit range [{}, {}]: need 1 ≤ k_min < k_max",
                k_fit.0, k_fit.1
            ));
        }
        let n3 = ng * ng * ng;
        let kmax = (3.0f64.sqrt() * (ng / 2) as f64).ceil() as usize + 2;
        Ok(Spectrum {
            ng,
            l,
            every: every.max(1),
            seen: 0,
            analysed: 0,
            k_fit,
            fft: FftPlanner::new().plan_fft_forward(ng),
            grid: [0, 1, 2].map(|_| vec![Complex64::new(0.0, 0.0); n3]),
            line: vec![Complex64::new(0.0, 0.0); ng],
            shell: [0, 1, 2].map(|_| vec![0.0; kmax]),
            modes: vec![0; kmax],
            grid_energy: 0.0,
            frame_shell: vec![0.0; kmax],
            slope_errors: BatchMeans::new(1),
            shell_errors: (0..kmax).map(|_| BatchMeans::new(1)).collect(),
            k_resolved: None,
            resolved_errors: BatchMeans::new(1),
            interp: None,
            den: Vec::new(),
        })
    }

    /// Adds the normalised-interpolation estimator (sph_interpolation.rs) for frames of
    /// n³ particles (n sets the lattice transfer it is divided by).
    pub fn with_interpolation(mut self, n_side: usize) -> Result<Self, String> {
        if n_side < 2 {
            return Err(format!(
                "spectrum interpolation: particles per side n = {n_side}; must be ≥ 2"
            ));
        }
        let shells = self.shell[0].len();
        self.interp = Some(Interpolated {
            eta: ETA,
            n_side,
            transfer: lattice_transfer(self.ng, n_side, self.l, ETA, shells),
            shell: vec![0.0; shells],
            slope_errors: BatchMeans::new(1),
            resolved_errors: BatchMeans::new(1),
            shell_errors: (0..shells).map(|_| BatchMeans::new(1)).collect(),
            step_errors: (0..shells).map(|_| BatchMeans::new(1)).collect(),
            empty_cells: 0,
        });
        Ok(self)
    }

    /// Adds a second slope fit over `range` (e.g. the range the particles resolve,
    /// 2 ≤ k ≤ n/6), reported as `slope_resolved` with its error; `None` (a range
    /// of fewer than two shells) leaves it out.
    pub fn with_resolved_fit(mut self, range: Option<(f64, f64)>) -> Result<Self, String> {
        if let Some(r) = range {
            if !(r.0 >= 1.0 && r.1 > r.0) {
                return Err(format!(
                    "spectrum resolved fit range [{}, {}]: need 1 ≤ k_min < k_max",
                    r.0, r.1
                ));
            }
        }
        self.k_resolved = range;
        Ok(self)
    }

    /// The FFT plan and the grid buffers, for the current n_g (after a restore).
    fn rebuild_work(&mut self) {
        let ng = self.ng;
        self.fft = FftPlanner::new().plan_fft_forward(ng);
        self.grid = [0, 1, 2].map(|_| vec![Complex64::new(0.0, 0.0); ng * ng * ng]);
        self.line = vec![Complex64::new(0.0, 0.0); ng];
    }

    /// Deposits (m/ρ) v W / Δ³ from particles (positions, velocities, volumes).
    pub fn deposit(&mut self, x: &[Vec<f64>; 3], v: &[Vec<f64>; 3], vol: &[f64]) {
        let ng = self.ng;
        let d = self.l / ng as f64;
        for g in &mut self.grid {
            g.iter_mut().for_each(|c| *c = Complex64::new(0.0, 0.0));
        }
        let inv_d3 = 1.0 / (d * d * d);
        for i in 0..vol.len() {
            let mut idx = [[0usize; 4]; 3];
            let mut w = [[0.0f64; 4]; 3];
            for a in 0..3 {
                let s = x[a][i] / d;
                let base = s.floor() as i64 - 1;
                for t in 0..4 {
                    let node = base + t as i64;
                    w[a][t] = m4prime(s - node as f64);
                    idx[a][t] = node.rem_euclid(ng as i64) as usize;
                }
            }
            let q = vol[i] * inv_d3;
            for tz in 0..4 {
                for ty in 0..4 {
                    let wyz = w[2][tz] * w[1][ty] * q;
                    let row = (idx[2][tz] * ng + idx[1][ty]) * ng;
                    for tx in 0..4 {
                        let ww = wyz * w[0][tx];
                        let cell = row + idx[0][tx];
                        for c in 0..3 {
                            self.grid[c][cell].re += ww * v[c][i];
                        }
                    }
                }
            }
        }
    }

    /// In-place 3D FFT of one grid, normalised by n_g³.
    fn transform(&mut self, c: usize) {
        let ng = self.ng;
        let g = &mut self.grid[c];
        // Along x (contiguous lines).
        for line in g.chunks_mut(ng) {
            self.fft.process(line);
        }
        // Along y (base z·n² + x, stride n) and z (base y·n + x, stride n²), through a
        // line buffer.
        for axis in [1, 2] {
            let stride = if axis == 1 { ng } else { ng * ng };
            for o in 0..ng * ng {
                let base = if axis == 1 {
                    (o / ng) * ng * ng + o % ng
                } else {
                    o
                };
                for t in 0..ng {
                    self.line[t] = g[base + t * stride];
                }
                self.fft.process(&mut self.line);
                for t in 0..ng {
                    g[base + t * stride] = self.line[t];
                }
            }
        }
        let norm = 1.0 / (ng * ng * ng) as f64;
        g.iter_mut().for_each(|z| *z *= norm);
    }

    /// Adds the shell sums of the current (deposited) grid.
    pub fn analyse_grid(&mut self) {
        let ng = self.ng;
        let e_grid: f64 = (0..ng * ng * ng)
            .map(|k| 0.5 * (0..3).map(|c| self.grid[c][k].re.powi(2)).sum::<f64>())
            .sum::<f64>()
            / (ng * ng * ng) as f64;
        self.grid_energy += e_grid;
        for c in 0..3 {
            self.transform(c);
        }
        let first_pass = self.analysed == 0;
        for iz in 0..ng {
            for iy in 0..ng {
                for ix in 0..ng {
                    let k = [ix, iy, iz].map(|i| wavenumber(i, ng));
                    let k2 = k[0] * k[0] + k[1] * k[1] + k[2] * k[2];
                    let shell = shell_of(k);
                    let cell = (iz * ng + iy) * ng + ix;
                    let vv = [self.grid[0][cell], self.grid[1][cell], self.grid[2][cell]];
                    let e: f64 = 0.5 * vv.iter().map(|z| z.norm_sqr()).sum::<f64>();
                    let ed = if k2 > 0.0 {
                        // |k·V|²/|k|² is the dilatational energy (×½).
                        let kv = vv[0] * k[0] + vv[1] * k[1] + vv[2] * k[2];
                        0.5 * kv.norm_sqr() / k2
                    } else {
                        0.0
                    };
                    self.shell[0][shell] += e;
                    self.frame_shell[shell] += e;
                    self.shell[1][shell] += e - ed;
                    self.shell[2][shell] += ed;
                    if first_pass {
                        self.modes[shell] += 1;
                    }
                }
            }
        }
        self.analysed += 1;
        // The slope of this frame alone (its spread gives the error of the mean slope).
        let one = fit_slope(&self.frame_shell, self.k_fit);
        if let Some(sl) = one {
            self.slope_errors.push(sl);
        }
        if let Some(sl) = self
            .k_resolved
            .and_then(|r| fit_slope(&self.frame_shell, r))
        {
            self.resolved_errors.push(sl);
        }
        for (e, b) in self.frame_shell.iter().zip(self.shell_errors.iter_mut()) {
            b.push(*e);
        }
        self.frame_shell.iter_mut().for_each(|e| *e = 0.0);
    }

    /// Interpolates one frame (sph_interpolation.rs) and adds its shell sums to the
    /// second estimator's; nothing without [`Spectrum::with_interpolation`].
    pub fn analyse_interpolated(
        &mut self,
        x: &[Vec<f64>; 3],
        v: &[Vec<f64>; 3],
        vol: &[f64],
    ) -> Result<(), String> {
        let Some(eta) = self.interp.as_ref().map(|i| i.eta) else {
            return Ok(());
        };
        let empty =
            normalised_interpolation(x, v, vol, self.l, eta, &mut self.grid, &mut self.den)?;
        for c in 0..3 {
            self.transform(c);
        }
        let ng = self.ng;
        // The single-frame shell sums reuse the deposit's buffer (zero after analyse_grid).
        let mut frame = std::mem::take(&mut self.frame_shell);
        frame.iter_mut().for_each(|e| *e = 0.0);
        for iz in 0..ng {
            for iy in 0..ng {
                for ix in 0..ng {
                    let shell = shell_of([ix, iy, iz].map(|i| wavenumber(i, ng)));
                    let cell = (iz * ng + iy) * ng + ix;
                    frame[shell] +=
                        0.5 * (0..3).map(|c| self.grid[c][cell].norm_sqr()).sum::<f64>();
                }
            }
        }
        let k_fit = self.k_fit;
        let k_resolved = self.k_resolved;
        let it = self.interp.as_mut().expect("checked above");
        it.empty_cells += empty as u64;
        it.shell.iter_mut().zip(&frame).for_each(|(a, e)| *a += e);
        let dec = it.deconvolved(&frame);
        if let Some(sl) = fit_slope(&dec, k_fit) {
            it.slope_errors.push(sl);
        }
        if let Some(sl) = k_resolved.and_then(|r| fit_slope(&dec, r)) {
            it.resolved_errors.push(sl);
        }
        for (k, e) in dec.iter().enumerate() {
            if e.is_finite() {
                it.shell_errors[k].push(*e);
                if let Some(next) = dec.get(k + 1).filter(|x| x.is_finite()) {
                    it.step_errors[k].push(next - e);
                }
            }
        }
        frame.iter_mut().for_each(|e| *e = 0.0);
        self.frame_shell = frame;
        Ok(())
    }

    /// The second estimator's time-averaged shell sums divided by its lattice transfer
    /// (NaN where the transfer is below 0.1); none without it.
    pub fn interpolated_shell_sum(&self) -> Option<Vec<f64>> {
        let a = self.analysed.max(1) as f64;
        self.interp.as_ref().map(|it| {
            let e: Vec<f64> = it.shell.iter().map(|e| e / a).collect();
            it.deconvolved(&e)
        })
    }

    /// The report's `interpolated` block (null without the estimator).
    fn interpolated_report(&self) -> Value {
        let (Some(it), Some(e)) = (self.interp.as_ref(), self.interpolated_shell_sum()) else {
            return Value::Null;
        };
        let a = self.analysed.max(1) as f64;
        let finite = |x: &f64| x.is_finite().then_some(*x);
        json!({
            "method": "normalised SPH interpolation (Shepard; SPLASH's normalised interpolation) with the Lucy kernel, h_j = η (m/ρ_j)^(1/3), divided by its lattice transfer (src/stats/sph_interpolation.rs)",
            "eta": it.eta,
            "E_shell": e.iter().map(finite).collect::<Vec<_>>(),
            "E_shell_note": "shell sums of the interpolated field divided by the lattice transfer; null where the transfer is below 0.1; beyond n/6 on clustered positions the estimator's own floor is a sizeable share (Ma 10: +27% of the signal at n/4 for 32³, +47% for 64³; measure it on a run with examples/spectrum_bias.rs)",
            "E_shell_smoothed": it.shell.iter().map(|x| x / a).collect::<Vec<_>>(),
            "transfer": it.transfer,
            "slope": fit_slope(&e, self.k_fit),
            "slope_se": it.slope_errors.standard_error(),
            "slope_fit_k": [self.k_fit.0, self.k_fit.1],
            "slope_resolved": self.k_resolved.and_then(|r| fit_slope(&e, r)),
            "slope_resolved_se": self.k_resolved.and(it.resolved_errors.standard_error()),
            "slope_resolved_fit_k": self.k_resolved.map(|r| [r.0, r.1]),
            "E_shell_se": it.shell_errors.iter().map(|b| b.standard_error()).collect::<Vec<_>>(),
            "E_shell_decreasing_to": decreasing_to(&e),
            "first_rise": first_rise(&e, &it.step_errors),
            "empty_cells_fraction": it.empty_cells as f64 / (a * (self.ng * self.ng * self.ng) as f64),
        })
    }

    /// Time-averaged shell sums E(k) (total).
    pub fn shell_sum(&self) -> Vec<f64> {
        self.shell[0]
            .iter()
            .map(|e| e / self.analysed.max(1) as f64)
            .collect()
    }

    /// Time-averaged ½⟨|u|²⟩ of the gridded field.
    pub fn grid_energy(&self) -> f64 {
        self.grid_energy / self.analysed.max(1) as f64
    }

    /// Least-squares slope of ln E against ln k over the fit range.
    pub fn slope(&self) -> Option<f64> {
        fit_slope(&self.shell_sum(), self.k_fit)
    }

    /// The same over the resolved range, if one was set.
    pub fn slope_resolved(&self) -> Option<f64> {
        self.k_resolved
            .and_then(|r| fit_slope(&self.shell_sum(), r))
    }

    /// The largest K with E(1) > E(2) > … > E(K) (time-averaged shell sums);
    /// 0 before any frame.
    pub fn decreasing_to(&self) -> usize {
        decreasing_to(&self.shell_sum())
    }
}

/// The resolved fit range for n³ particles, 2 ≤ k ≤ n/6 (k = 2–5 at 32³, 2–10 at
/// 64³): the scales the particles resolve, below the kernel's (h = 3Δx sits at
/// k = n/6 … n/3); none below n = 18 (fewer than two shells).
pub fn resolved_range(n_side: usize) -> Option<(f64, f64)> {
    let k_max = n_side as f64 / 6.0;
    (k_max >= 3.0).then_some((2.0, k_max))
}

/// The largest K ≥ 1 with e[1] > e[2] > … > e[K] (0 if e[1] is not positive).
pub fn decreasing_to(e: &[f64]) -> usize {
    if e.len() < 2 || e[1].is_nan() || e[1] <= 0.0 {
        return 0;
    }
    let mut k = 1;
    while k + 1 < e.len() && e[k + 1] < e[k] {
        k += 1;
    }
    k
}

/// Where the shell sums `e` first stop falling, K = [`decreasing_to`]: the step
/// E(K+1) − E(K) ≥ 0, relative to E(K), and in units of its batch-means error (from the
/// frames' own steps `steps[K]`, which holds the two shells' correlation); z < 2: the
/// rise is within the frames' fluctuations. Null while the sums fall to the last finite
/// shell, or before a frame.
fn first_rise(e: &[f64], steps: &[BatchMeans]) -> Value {
    let k = decreasing_to(e);
    let (Some(&ek), Some(&next)) = (e.get(k), e.get(k + 1)) else {
        return Value::Null;
    };
    if k == 0 || !next.is_finite() {
        return Value::Null;
    }
    let se = steps.get(k).and_then(BatchMeans::standard_error);
    json!({
        "k": k + 1,
        "rise": (next - ek) / ek,
        "rise_se": se.map(|s| s / ek),
        "z": se.filter(|s| *s > 0.0).map(|s| (next - ek) / s),
        "definition": "first shell k = K + 1 past E_shell_decreasing_to = K: rise = E(k)/E(K) − 1, rise_se its batch-means error from the frames' own E(k) − E(K), z = (E(k) − E(K))/SE",
    })
}

/// Least-squares slope of ln E(k) against ln k for k in `range`.
fn fit_slope(e: &[f64], range: (f64, f64)) -> Option<f64> {
    let pts: Vec<(f64, f64)> = e
        .iter()
        .enumerate()
        .filter(|(k, v)| (*k as f64) >= range.0 && (*k as f64) <= range.1 && **v > 0.0)
        .map(|(k, v)| ((k as f64).ln(), v.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let num: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let den: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    Some(num / den)
}

impl Stage for Spectrum {
    fn name(&self) -> &'static str {
        "spectrum"
    }

    fn needs(&self) -> Needs {
        Needs {
            velocity: true,
            density: true,
            position: true,
            ..Needs::default()
        }
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        self.seen += 1;
        if !(self.seen - 1).is_multiple_of(self.every) {
            return Ok(());
        }
        if f.x[0].is_empty() || f.rho.is_empty() || f.v[0].is_empty() {
            return Err("frames need positions, velocities and densities".into());
        }
        let n = f.rho.len() as f64;
        // m/ρ with m = ρ0 L³/N (equal masses).
        let m = f.rho0 * self.l.powi(3) / n;
        let vol: Vec<f64> = f.rho.iter().map(|r| m / r).collect();
        self.deposit(&f.x, &f.v, &vol);
        self.analyse_grid();
        self.analyse_interpolated(&f.x, &f.v, &vol)
    }

    fn save(&self) -> Vec<u8> {
        crate::pipeline::save_state(self)
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), String> {
        *self = crate::pipeline::load_state(self.name(), bytes)?;
        self.rebuild_work();
        Ok(())
    }

    fn share(&self) -> Vec<u8> {
        crate::pipeline::save_state(&(
            (self.ng, self.l, self.every, self.k_fit),
            self.seen,
            self.analysed,
            &self.shell,
            &self.modes,
            self.grid_energy,
            &self.slope_errors,
            &self.shell_errors,
            (self.k_resolved, &self.resolved_errors),
            &self.interp,
        ))
    }

    fn headlines(&self) -> &'static [&'static str] {
        &[
            "/slope",
            "/slope_resolved",
            "/E_shell_decreasing_to",
            "/interpolated/slope",
            "/interpolated/slope_resolved",
            "/interpolated/E_shell_decreasing_to",
        ]
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        type Share = (
            (usize, f64, u64, (f64, f64)),
            u64,
            u64,
            [Vec<f64>; 3],
            Vec<u64>,
            f64,
            BatchMeans,
            Vec<BatchMeans>,
            (Option<(f64, f64)>, BatchMeans),
            Option<Interpolated>,
        );
        let (
            config,
            seen,
            analysed,
            shell,
            modes,
            grid_energy,
            slope_errors,
            shell_errors,
            (k_resolved, resolved_errors),
            interp,
        ): Share = crate::pipeline::load_state(self.name(), share)?;
        same(
            "spectrum grid, box, frame interval and fit range",
            &(self.ng, self.l, self.every, self.k_fit),
            &config,
        )?;
        same("spectrum resolved fit range", &self.k_resolved, &k_resolved)?;
        same(
            "spectrum interpolation (η, particles per side)",
            &self.interp.as_ref().map(|i| (i.eta, i.n_side)),
            &interp.as_ref().map(|i| (i.eta, i.n_side)),
        )?;
        if analysed == 0 {
            return Ok(());
        }
        if self.analysed == 0 {
            self.modes = modes;
        } else {
            // Modes per shell belong to the grid: the same for every member.
            same("modes per shell", &self.modes, &modes)?;
        }
        self.seen += seen;
        self.analysed += analysed;
        self.shell.merge(&shell)?;
        self.grid_energy += grid_energy;
        self.slope_errors.merge(&slope_errors)?;
        self.resolved_errors.merge(&resolved_errors)?;
        if let (Some(mine), Some(theirs)) = (self.interp.as_mut(), interp.as_ref()) {
            mine.shell.merge(&theirs.shell)?;
            mine.slope_errors.merge(&theirs.slope_errors)?;
            mine.resolved_errors.merge(&theirs.resolved_errors)?;
            mine.shell_errors.merge(&theirs.shell_errors)?;
            mine.step_errors.merge(&theirs.step_errors)?;
            mine.empty_cells += theirs.empty_cells;
        }
        self.shell_errors.merge(&shell_errors)
    }

    fn report(&self) -> Value {
        let a = self.analysed.max(1) as f64;
        let shells = self.shell[0].len();
        let paper: Vec<Option<f64>> = (0..shells)
            .map(|k| {
                (self.modes[k] > 0).then(|| {
                    4.0 * PI * (k * k) as f64 * self.shell[0][k] / a / self.modes[k] as f64
                })
            })
            .collect();
        json!({
            "frames_analysed": self.analysed,
            "grid": self.ng,
            "k": (0..shells).collect::<Vec<_>>(),
            "E_shell": self.shell_sum(),
            "E_shell_se": self.shell_errors.iter().map(|b| b.standard_error()).collect::<Vec<_>>(),
            "E_solenoidal": self.shell[1].iter().map(|e| e / a).collect::<Vec<_>>(),
            "E_dilatational": self.shell[2].iter().map(|e| e / a).collect::<Vec<_>>(),
            "E_paper": paper,
            "modes_per_shell": self.modes,
            "grid_energy": self.grid_energy(),
            "slope": self.slope(),
            "slope_se": self.slope_errors.standard_error(),
            "slope_se_note": "spread of single-frame slopes / √frames (frames a spectrum stride apart)",
            "slope_fit_k": [self.k_fit.0, self.k_fit.1],
            "slope_resolved": self.slope_resolved(),
            "slope_resolved_se": self.k_resolved.and(self.resolved_errors.standard_error()),
            "slope_resolved_fit_k": self.k_resolved.map(|r| [r.0, r.1]),
            "slope_resolved_note": "the same fit over the range the particles resolve (2 ≤ k ≤ n/6 for n³ particles in the streams)",
            "E_shell_decreasing_to": self.decreasing_to(),
            "E_shell_decreasing_to_note": "largest K with E_shell(1) > E_shell(2) > … > E_shell(K)",
            "interpolated": self.interpolated_report(),
            "units": "E in (length/time)² per unit mass (shell sums); k in units of 2π/L",
        })
    }
}
