//! The stationarity gate of `stream --start auto`: the statistics window opens when
//! E_k is steady and the energy budget balances (rule below). Its state is plain data
//! so that checkpoints keep it.
//!
//! And the error of E_k's drift over a window (`drift_standard_error`, the global
//! stage's `e_kin_drift_se` and the last 4 T_D's `se`): the scatter a stationary flow
//! would give it, from a line plus an Ornstein–Uhlenbeck fluctuation fitted to the
//! E_k batch means by restricted maximum likelihood (Patterson & Thompson 1971,
//! Biometrika 58, 545), the batch means treated as averages of the process over their
//! batch. Invariants (tested): on OU series the SE follows the drifts' scatter from
//! windows of 2 to 80 τ; round-off in the data moves it by round-off.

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

/// The standard error of a relative drift D = (slope of x(t)) × W / ⟨x⟩ that a
/// *stationary* correlated series would show, from its batch means `values` at
/// times `times` (the series of several ensemble members may follow one another, a
/// time that goes back starting the next; members are independent): x(t) is modelled
/// as a line plus an Ornstein–Uhlenbeck fluctuation of variance σ² and correlation
/// time τ, both fitted to the batch means by restricted maximum likelihood
/// ([`fit_ou`]), and the least-squares slope's variance is Σ_kl w_k w_l C_kl, w_k =
/// (t_k − t̄)/S_tt, with C the covariance of the OU process's batch means
/// ([`BatchCovariance`]; pairs within a member). Returns (SE of D, τ, n_eff = B Δ/(2τ)
/// independent samples, Δ one batch's duration); None with fewer than 8 batches or a
/// zero mean.
///
/// Why this form: the residuals about a line fitted to a window of a few τ have a
/// smaller variance and a shorter correlation time than the process (the line absorbs
/// the slow part of the fluctuation). Moment estimates from them — the residuals'
/// variance and the sum of their autocorrelations, used here until 2026-12-24 — gave
/// 0.74 of the drift's true scatter over W = 20 τ and 0.42 over W = 4 τ; on 48 paper
/// runs the last 4 T_D's SE was 0.05 against a scatter of 0.13 between the runs. The
/// restricted likelihood counts the two degrees of freedom the line takes (Patterson
/// & Thompson 1971, Biometrika 58, 545), and modelling the batch means as averages of
/// the process (not as samples of it, whose exponential fit reads τ 1.5 times too
/// long) keeps τ unbiased; on Ornstein–Uhlenbeck series the SE then follows the
/// drift's scatter from W = 2 τ to 80 τ (the test states the agreement).
pub fn drift_standard_error(values: &[f64], times: &[f64]) -> Option<(f64, f64, f64)> {
    let b = values.len();
    if b < 8 || times.len() != b {
        return None;
    }
    let Line { mean, tm, stt, .. } = least_squares_slope(values, times);
    if mean == 0.0 || !mean.is_finite() || stt <= 0.0 {
        return None;
    }
    let dt = median_gap(times)?;
    let fit = fit_ou(values, times)?;
    let w: Vec<f64> = times.iter().map(|t| (t - tm) / stt).collect();
    let c = BatchCovariance::new(dt / fit.tau);
    let form = c.variance * w.iter().map(|w| w * w).sum::<f64>()
        + c.lagged * exponential_pair_sum(&w, times, fit.tau);
    let var_slope = fit.variance * form;
    // The drift's window: one member's span (members share their times).
    let span = window_span(times, dt);
    let n_eff = b as f64 * dt / (2.0 * fit.tau);
    Some((
        var_slope.max(0.0).sqrt() * span / mean.abs(),
        fit.tau,
        n_eff,
    ))
}

/// The earliest and the latest of `times`.
fn time_range(times: &[f64]) -> (f64, f64) {
    times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &t| {
            (a.0.min(t), a.1.max(t))
        })
}

/// A window's duration W: first to last batch time plus one batch of duration `dt`.
fn window_span(times: &[f64], dt: f64) -> f64 {
    let (lo, hi) = time_range(times);
    hi - lo + dt
}

/// One batch's duration: the median of the positive gaps between consecutive times.
fn median_gap(times: &[f64]) -> Option<f64> {
    let mut gaps: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0.0)
        .collect();
    if gaps.is_empty() {
        return None;
    }
    gaps.sort_by(f64::total_cmp);
    Some(gaps[gaps.len() / 2])
}

/// Σ_{i≠j} w_i w_j exp(−|t_i − t_j|/τ) over the pairs within a member (a time that
/// does not increase starts the next member), in O(B): within a member the sum over
/// earlier partners obeys S_j = e^{−(t_j − t_{j−1})/τ} (S_{j−1} + w_{j−1}), and the
/// pair sum is 2 Σ_j w_j S_j. Exact (no cutoff), each factor ≤ 1.
pub fn exponential_pair_sum(w: &[f64], times: &[f64], tau: f64) -> f64 {
    let mut pairs = 0.0;
    let mut s = 0.0;
    for j in 0..w.len() {
        if j == 0 || times[j] <= times[j - 1] {
            s = 0.0;
        } else {
            s = (-(times[j] - times[j - 1]) / tau).exp() * (s + w[j - 1]);
        }
        pairs += 2.0 * w[j] * s;
    }
    pairs
}

/// The covariances, in units of σ², of the means over consecutive batches of duration
/// Δ of an Ornstein–Uhlenbeck process of variance σ² and correlation time τ (r = Δ/τ,
/// φ = e^{−r}): Var = 2(r − 1 + φ)/r², and for batches L ≥ 1 apart
/// Cov = `lagged` × φ^L, `lagged` = (1 − φ)²/(r² φ) (double integrals of e^{−|s−u|/τ}).
/// As r → 0 both tend to 1 (point samples).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchCovariance {
    pub variance: f64,
    pub lagged: f64,
}

impl BatchCovariance {
    pub fn new(r: f64) -> Self {
        let one_minus_phi = -(-r).exp_m1();
        BatchCovariance {
            variance: 2.0 * (r - one_minus_phi) / (r * r),
            lagged: one_minus_phi * one_minus_phi / (r * r) * r.exp(),
        }
    }
}

/// An Ornstein–Uhlenbeck fluctuation about a line, fitted to a series of batch means:
/// x(t) = a + b t + e(t), cov(e(s), e(u)) = σ² exp(−|s − u|/τ) within a member.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OuFit {
    /// σ², the fluctuation's stationary variance (not the residuals' about the line).
    pub variance: f64,
    /// τ, its correlation time (the integrated autocorrelation time of an OU process).
    pub tau: f64,
}

/// The restricted (residual) maximum-likelihood fit of [`OuFit`] to the batch means
/// `values` at `times` (members as in [`drift_standard_error`]; one line through all
/// of them; each batch's duration the gap to the previous time, a member's first
/// batch the median gap Δ):
/// −2 ℓ_R(τ) = (B − 2) ln σ̂²(τ) + ln |R_τ| + ln |Xᵀ R_τ⁻¹ X|, σ̂² = rᵀ R_τ⁻¹ r/(B − 2),
/// r the residuals of the generalised least-squares line, X = [1, t], R_τ the batch
/// means' correlation matrix. The batch means of an OU process are a hidden-state
/// model — the state x_k at a batch's end evolves as x_k = φ x_{k−1} + η_k, the
/// batch mean is y_k = a x_{k−1} + ζ_k with a = (1 − φ)/r, Var η = 1 − φ²,
/// Var ζ = 2(r − 1 + φ)/r² − a², Cov(η, ζ) = a (1 − φ) (units of σ²) — so a Kalman
/// filter gives the innovations that whiten R_τ and ln |R_τ| = Σ ln S_k, in O(B).
/// τ is maximised over [Δ/10, 100 W] (W the span): a grid of 64 logarithmic steps,
/// then golden sections about the best step and one parabolic step (so that τ is a
/// smooth function of the data: round-off in, round-off out). None with fewer than 4
/// batches, fewer than two distinct times or a series that a line fits exactly.
pub fn fit_ou(values: &[f64], times: &[f64]) -> Option<OuFit> {
    let b = values.len();
    if b < 4 || times.len() != b {
        return None;
    }
    let dt = median_gap(times)?;
    let span = window_span(times, dt);
    let tm = times.iter().sum::<f64>() / b as f64;
    let scale = values.iter().map(|v| v.abs()).fold(0.0, f64::max);
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let y: Vec<f64> = values.iter().map(|v| v / scale).collect();
    let t: Vec<f64> = times.iter().map(|t| (t - tm) / span).collect();
    let neg2ll = |tau: f64| ou_neg2ll(&y, &t, times, dt, tau);
    let (tau, _, var) = minimise_over_log_time(dt / 10.0, 100.0 * span, neg2ll)?;
    Some(OuFit {
        variance: var * scale * scale,
        tau,
    })
}

/// −2 ℓ_R of [`fit_ou`] at τ (σ² profiled out) and σ̂², for the scaled values `y` and
/// centred, scaled times `t` at the batch times `times` (members and gaps from them),
/// Δ = `dt` for a member's first batch; None for a degenerate design or a zero residual.
fn ou_neg2ll(y: &[f64], t: &[f64], times: &[f64], dt: f64, tau: f64) -> Option<(f64, f64)> {
    let b = y.len();
    let mut a = [[0.0; 2]; 2];
    let (mut r1, mut r2, mut yy, mut logdet) = (0.0, 0.0, 0.0, 0.0);
    // Filtered state means for the columns y, 1, t and the state variance.
    let (mut m, mut p) = ([0.0; 3], 1.0);
    for k in 0..b {
        let start = k == 0 || times[k] <= times[k - 1];
        let r = if start { dt } else { times[k] - times[k - 1] } / tau;
        if start {
            (m, p) = ([0.0; 3], 1.0);
        }
        let one_minus_phi = -(-r).exp_m1();
        let phi = 1.0 - one_minus_phi;
        let gain_a = one_minus_phi / r;
        let var_y = BatchCovariance::new(r).variance;
        let var_zeta = var_y - gain_a * gain_a;
        let s = gain_a * gain_a * p + var_zeta;
        let cross = phi * gain_a * p + gain_a * one_minus_phi;
        let kg = cross / s;
        let sq = s.sqrt();
        let col = [y[k], 1.0, t[k]];
        let mut u = [0.0; 3];
        for j in 0..3 {
            let innovation = col[j] - gain_a * m[j];
            u[j] = innovation / sq;
            m[j] = phi * m[j] + kg * innovation;
        }
        p = (phi * phi * p + (1.0 - phi * phi) - kg * kg * s).max(0.0);
        logdet += s.ln();
        a[0][0] += u[1] * u[1];
        a[0][1] += u[1] * u[2];
        a[1][1] += u[2] * u[2];
        r1 += u[1] * u[0];
        r2 += u[2] * u[0];
        yy += u[0] * u[0];
    }
    let det = a[0][0] * a[1][1] - a[0][1] * a[0][1];
    if det.is_nan() || det <= 0.0 {
        return None;
    }
    let rss = yy - (a[1][1] * r1 * r1 - 2.0 * a[0][1] * r1 * r2 + a[0][0] * r2 * r2) / det;
    let var = rss / (b - 2) as f64;
    if !(var > 0.0 && var.is_finite()) {
        return None;
    }
    Some(((b - 2) as f64 * var.ln() + logdet + det.ln(), var))
}

/// Minimises `neg2ll(τ)` (−2ℓ and the profiled variance; None where degenerate) over
/// τ ∈ [lo, hi]: a grid of 64 logarithmic steps, golden sections between the best
/// point's neighbours, one parabolic step, or the range's end where the likelihood still
/// falls there. Returns (τ, −2ℓ, variance).
fn minimise_over_log_time(
    lo: f64,
    hi: f64,
    neg2ll: impl Fn(f64) -> Option<(f64, f64)>,
) -> Option<(f64, f64, f64)> {
    const STEPS: usize = 64;
    let (ln_lo, ln_hi) = (lo.ln(), hi.ln());
    let at = |k: f64| (ln_lo + (ln_hi - ln_lo) * k / STEPS as f64).exp();
    let mut best: Option<(usize, f64)> = None;
    for k in 0..=STEPS {
        if let Some((v, _)) = neg2ll(at(k as f64)) {
            if best.is_none_or(|(_, bv)| v < bv) {
                best = Some((k, v));
            }
        }
    }
    let (k, _) = best?;
    // Golden sections on the grid coordinate between the best point's neighbours.
    let f = |x: f64| neg2ll(at(x)).map_or(f64::INFINITY, |v| v.0);
    let (mut lo_x, mut hi_x) = (k.saturating_sub(1) as f64, (k + 1).min(STEPS) as f64);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi_x - g * (hi_x - lo_x), lo_x + g * (hi_x - lo_x));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..40 {
        if f1 < f2 {
            hi_x = x2;
            (x2, f2) = (x1, f1);
            x1 = hi_x - g * (hi_x - lo_x);
            f1 = f(x1);
        } else {
            lo_x = x1;
            (x1, f1) = (x2, f2);
            x2 = lo_x + g * (hi_x - lo_x);
            f2 = f(x2);
        }
    }
    // The golden sections end where the likelihood's rounding hides its slope (√ε
    // of a step), so round-off in the data would move their end by that much: a last
    // parabolic step through three points a fixed 10⁻³ steps apart puts the minimum
    // where a smooth function of the data does (round-off moves it by ≈ ε/10⁻³).
    let mid = 0.5 * (lo_x + hi_x);
    let h = 1e-3;
    let end = STEPS as f64;
    let x = if k + 1 >= STEPS && f(end) < f(end - h) {
        // Still falling at the grid's end, where the likelihood flattens out (τ ≫ W:
        // a random walk's): the end itself, not where the sections stopped.
        end
    } else if k <= 1 && f(0.0) < f(h) {
        0.0
    } else if mid - h >= 0.0 && mid + h <= end {
        let (fm, f0, fp) = (f(mid - h), f(mid), f(mid + h));
        let curvature = fp - 2.0 * f0 + fm;
        let step = 0.5 * h * (fp - fm) / curvature;
        if curvature > 0.0 && step.abs() < 2.0 * h {
            mid - step
        } else {
            mid
        }
    } else {
        mid
    };
    let tau = at(x);
    let (v, var) = neg2ll(tau)?;
    Some((tau, v, var))
}

/// A least-squares line through (t_i, x_i): its slope (0 without two distinct times),
/// the means of x and t, and S_tt = Σ (t_i − t̄)².
struct Line {
    slope: f64,
    mean: f64,
    tm: f64,
    stt: f64,
}

/// The least-squares line of `values` on `times`.
fn least_squares_slope(values: &[f64], times: &[f64]) -> Line {
    let b = values.len() as f64;
    let mean = values.iter().sum::<f64>() / b;
    let tm = times.iter().sum::<f64>() / b;
    let stt: f64 = times.iter().map(|t| (t - tm).powi(2)).sum();
    let slope = if stt > 0.0 {
        times
            .iter()
            .zip(values)
            .map(|(t, v)| (t - tm) * (v - mean))
            .sum::<f64>()
            / stt
    } else {
        0.0
    };
    Line {
        slope,
        mean,
        tm,
        stt,
    }
}

/// The relative drift over the trailing stretch of a window (issue 13's "E_k drifting
/// less than 10% over the last 4 T_D"), from batch means as [`drift_standard_error`]
/// reads them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrailingDrift {
    /// D = (least-squares slope of the batch means on their times) × W / ⟨x⟩, W the
    /// stretch's span (first to last batch time plus one batch), ⟨x⟩ their mean.
    pub drift: f64,
    /// Its standard error for a stationary series ([`drift_standard_error`] on the
    /// same batches); None with fewer than 8.
    pub se: Option<f64>,
    /// Times of the first and the last batch in the stretch.
    pub from: f64,
    pub to: f64,
    pub batches: usize,
}

/// D over the batches whose time lies within `span` of the latest batch time (of any
/// member: members share their times, and a pooled line fits them together), or
/// None when the series spans less than `span` (the stretch would be the whole
/// window: not the measure asked for) or holds fewer than 3 batches in it.
pub fn trailing_drift(values: &[f64], times: &[f64], span: f64) -> Option<TrailingDrift> {
    if values.len() != times.len() || span.is_nan() || span <= 0.0 {
        return None;
    }
    let (lo, hi) = time_range(times);
    if hi - lo < span {
        return None;
    }
    let (v, t): (Vec<f64>, Vec<f64>) = values
        .iter()
        .zip(times)
        .filter(|(_, &t)| t > hi - span)
        .map(|(&v, &t)| (v, t))
        .unzip();
    let b = v.len();
    if b < 3 {
        return None;
    }
    let Line {
        slope, mean, stt, ..
    } = least_squares_slope(&v, &t);
    if stt <= 0.0 || mean == 0.0 || !mean.is_finite() {
        return None;
    }
    let from = t.iter().copied().fold(f64::INFINITY, f64::min);
    let to = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // One batch's duration: the median gap of a member's consecutive times.
    let dt = median_gap(&t).unwrap_or(0.0);
    Some(TrailingDrift {
        drift: slope * (to - from + dt) / mean,
        se: drift_standard_error(&v, &t).map(|e| e.0),
        from,
        to,
        batches: b,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// x = 1 + 0.3 y, y an Ornstein–Uhlenbeck process of unit variance and
    /// correlation time τ, sampled every `dt` over `n` frames (exact updates).
    fn ou(rng: &mut rand::rngs::StdRng, tau: f64, dt: f64, n: usize) -> Vec<f64> {
        let a = (-dt / tau).exp();
        let s = (1.0 - a * a).sqrt();
        let mut y: f64 = StandardNormal.sample(rng);
        (0..n)
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                y = a * y + s * z;
                1.0 + 0.3 * y
            })
            .collect()
    }

    fn drift(x: &[f64], t: &[f64]) -> f64 {
        let n = x.len() as f64;
        let (st, sx) = (t.iter().sum::<f64>(), x.iter().sum::<f64>());
        let stt = t.iter().map(|v| v * v).sum::<f64>();
        let stx = t.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
        let slope = (n * stx - st * sx) / (n * stt - st * st);
        slope * (t[t.len() - 1] - t[0]) / (sx / n)
    }

    /// Over `n` frames of 0.01 τ (τ = 1) in batches of 20 (the global stage's batches
    /// of a paper run: 20 frames, a tenth of τ), 400 stationary OU series: (sd of their
    /// drifts, mean estimated SE, median fitted τ, share with |D| > 2 SE).
    fn scatter_and_estimate(n: usize) -> (f64, f64, f64, f64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (tau, dt, per_batch) = (1.0, 0.01, 20);
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        let (mut drifts, mut ses, mut taus) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..400 {
            let x = ou(&mut rng, tau, dt, n);
            drifts.push(drift(&x, &t));
            let mean_of = |c: &[f64]| c.iter().sum::<f64>() / c.len() as f64;
            let bv: Vec<f64> = x.chunks(per_batch).map(mean_of).collect();
            let bt: Vec<f64> = t.chunks(per_batch).map(mean_of).collect();
            let (se, ti, _) = drift_standard_error(&bv, &bt).unwrap();
            ses.push(se);
            taus.push(ti);
        }
        let m = drifts.iter().sum::<f64>() / drifts.len() as f64;
        let var = drifts.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (drifts.len() - 1) as f64;
        let out = drifts
            .iter()
            .zip(&ses)
            .filter(|(d, se)| d.abs() > 2.0 * **se)
            .count() as f64
            / drifts.len() as f64;
        taus.sort_by(f64::total_cmp);
        let mean_se = ses.iter().sum::<f64>() / ses.len() as f64;
        (var.sqrt(), mean_se, taus[taus.len() / 2], out)
    }

    #[test]
    fn the_drift_error_follows_the_scatter_from_windows_of_two_to_eighty_tau() {
        // 400 drifts per window, their sd known to 3.5%. Measured (SE / scatter, median
        // fitted τ, share of |D| > 2 SE): W = 2 τ 0.83, 0.50, 0.24; 4 τ 0.94, 0.71,
        // 0.20; 20 τ 1.02, 0.94, 0.10; 80 τ 0.95, 0.97, 0.08. The moment estimate this
        // replaced gave 0.42 at 4 τ and 0.74 at 20 τ. In short windows the SE is right
        // on average but uncertain itself (τ's quartiles at 4 τ: 0.35 and 4.7), so
        // |D| > 2 SE is met by a fifth of stationary series there: the global stage
        // makes no trend test below 5 independent samples (W < 10 τ).
        for (w, lo, hi) in [
            (2.0, 0.75, 1.1),
            (4.0, 0.8, 1.1),
            (20.0, 0.85, 1.15),
            (80.0, 0.85, 1.15),
        ] {
            let (sd, se, tau, out) = scatter_and_estimate((w * 100.0) as usize);
            let r = se / sd;
            assert!(
                r > lo && r < hi,
                "W = {w} τ: estimated {se} against the scatter {sd}"
            );
            if w >= 20.0 {
                assert!((tau - 1.0).abs() < 0.15, "W = {w} τ: median τ {tau}");
                assert!(out < 0.12, "W = {w} τ: {out} of the drifts beyond 2 SE");
            }
        }
    }

    /// A series falling by 0.005 per unit time to t = 60, then rising by 0.01: over
    /// the last 40 only the rise is seen, D = 0.01 × W / ⟨x⟩ over that stretch
    /// exactly (and no SE: nothing fluctuates), and the whole window's drift is a
    /// different number; a span longer
    /// than the window has no trailing drift.
    #[test]
    fn trailing_drift_sees_only_the_last_stretch() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 + 0.5).collect();
        let x: Vec<f64> = t
            .iter()
            .map(|&t| 1.0 + 0.01 * (t - 60.0).max(0.0) + 0.005 * (60.0 - t).max(0.0))
            .collect();
        let d = trailing_drift(&x, &t, 40.0).unwrap();
        assert_eq!(d.batches, 40);
        assert_eq!((d.from, d.to), (60.5, 99.5));
        let mean = x[60..].iter().sum::<f64>() / 40.0;
        assert!((d.drift - 0.01 * 40.0 / mean).abs() < 1e-12, "{}", d.drift);
        // A line fitted exactly leaves no fluctuation to measure: no SE.
        assert_eq!(d.se, None);
        assert!((drift(&x, &t) - d.drift).abs() > 0.05);
        assert_eq!(trailing_drift(&x, &t, 100.0), None);
        // Two members with the same times: the pooled line, the same stretch.
        let (x2, t2) = (
            [x.clone(), x.clone()].concat(),
            [t.clone(), t.clone()].concat(),
        );
        let d2 = trailing_drift(&x2, &t2, 40.0).unwrap();
        assert_eq!(d2.batches, 80);
        assert!((d2.drift - d.drift).abs() < 1e-12);
    }

    #[test]
    fn a_real_trend_stands_out_of_its_error() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (dt, n) = (0.05, 400);
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        // Fluctuations of 5% rms (x − 1 = 0.3 y scaled by 1/6) on a rise by half over
        // the window: D ≈ 0.5/1.25 = 0.4.
        let w = t[n - 1];
        let x: Vec<f64> = ou(&mut rng, 1.0, dt, n)
            .iter()
            .zip(&t)
            .map(|(x, t)| 1.0 + (x - 1.0) / 6.0 + 0.5 * t / w)
            .collect();
        let bv: Vec<f64> = x.chunks(4).map(|c| c.iter().sum::<f64>() / 4.0).collect();
        let bt: Vec<f64> = t.chunks(4).map(|c| c.iter().sum::<f64>() / 4.0).collect();
        let (se, _, _) = drift_standard_error(&bv, &bt).unwrap();
        let d = drift(&x, &t);
        assert!((d - 0.4).abs() < 0.1, "drift {d}");
        assert!(d > 3.0 * se, "drift {d}, error {se}");
    }

    /// The O(B) pair sum equals the double sum over every pair within a member (two
    /// members, uneven times), and the SE is σ̂ (Σ_kl w_k w_l C_kl)^½ W/⟨x⟩ with the
    /// batch covariance written out pair by pair.
    #[test]
    fn drift_se_is_its_pair_sum_written_out() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (dt, n) = (0.05, 400);
        let mut bv = Vec::new();
        let mut bt = Vec::new();
        for _ in 0..2 {
            let x = ou(&mut rng, 1.0, dt, n);
            for (k, c) in x.chunks(4).enumerate() {
                bv.push(c.iter().sum::<f64>() / 4.0);
                bt.push((4 * k) as f64 * dt + 1.5 * dt);
            }
        }
        let b = bv.len();
        let half = b / 2;
        let w: Vec<f64> = (0..b).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        let mut uneven = bt.clone();
        uneven[3] += 0.07;
        let mut direct = 0.0;
        for i in 0..b {
            for j in 0..b {
                if i != j && (i < half) == (j < half) {
                    direct += w[i] * w[j] * (-(uneven[i] - uneven[j]).abs() / 0.7).exp();
                }
            }
        }
        let fast = exponential_pair_sum(&w, &uneven, 0.7);
        assert!((fast / direct - 1.0).abs() < 1e-12, "{fast} vs {direct}");

        let (se, tau, _) = drift_standard_error(&bv, &bt).unwrap();
        let fit = fit_ou(&bv, &bt).unwrap();
        assert_eq!(fit.tau, tau);
        let mean = bv.iter().sum::<f64>() / b as f64;
        let tm = bt.iter().sum::<f64>() / b as f64;
        let stt: f64 = bt.iter().map(|t| (t - tm).powi(2)).sum();
        let gap = 4.0 * dt;
        let c = BatchCovariance::new(gap / tau);
        let mut form = 0.0;
        for i in 0..b {
            for j in 0..b {
                if (i < half) == (j < half) {
                    let lag = ((bt[i] - bt[j]).abs() / gap).round();
                    let cov = if i == j {
                        c.variance
                    } else {
                        c.lagged * (-lag * gap / tau).exp()
                    };
                    form += (bt[i] - tm) * (bt[j] - tm) * cov;
                }
            }
        }
        let span = bt[half - 1] - bt[0] + gap;
        let want = (fit.variance * form).sqrt() / stt * span / mean.abs();
        assert!((se / want - 1.0).abs() < 1e-10, "{se} vs {want}");
    }

    /// Regression (2026-12-24): a decomposed run's E_k, equal to the undecomposed one's
    /// to round-off, gave an SE 1e-7 apart — the golden sections' end, where the
    /// likelihood is flat to rounding, moved with the data's last bits. Data perturbed
    /// by 1e-12 relative now move τ and the SE by less than 1e-9.
    #[test]
    fn the_drift_error_moves_with_round_off_by_round_off() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        for n in [400, 2000] {
            let x = ou(&mut rng, 1.0, 0.01, n);
            let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
            let mean_of = |c: &[f64]| c.iter().sum::<f64>() / c.len() as f64;
            let bv: Vec<f64> = x.chunks(20).map(mean_of).collect();
            let bt: Vec<f64> = t.chunks(20).map(mean_of).collect();
            let (se, tau, _) = drift_standard_error(&bv, &bt).unwrap();
            for k in 0..8 {
                let nudged: Vec<f64> = bv
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v * (1.0 + 1e-12 * (((i * 31 + k * 17) % 7) as f64 - 3.0)))
                    .collect();
                let (se2, tau2, _) = drift_standard_error(&nudged, &bt).unwrap();
                assert!((se2 / se - 1.0).abs() < 1e-9, "n {n}: SE {se} → {se2}");
                assert!((tau2 / tau - 1.0).abs() < 1e-9, "n {n}: τ {tau} → {tau2}");
            }
        }
    }

    /// A series of B batch means, 1 + 0.3 tanh y with y an AR(1) of coefficient φ
    /// driven by the given innovations (any φ from white to nearly a random walk; the
    /// values positive and within ±30% of 1, as E_k's batch means are).
    fn ar_series(innovations: &[f64], phi: f64) -> Vec<f64> {
        let mut y = 0.0;
        innovations
            .iter()
            .map(|e| {
                y = phi * y + e;
                1.0 + 0.3 * y.tanh()
            })
            .collect()
    }

    proptest::proptest! {
        /// A relative drift's error is dimensionless: the same for x → c x and for
        /// t → a t + b (τ scaling with a), and never negative or NaN. To 10⁻³: times
        /// shifted by up to 10² keep their gaps to ≈ 10⁻¹² only, and where the
        /// likelihood is flat in τ (τ ≫ W, a random walk's) its maximum moves with
        /// that rounding — on one series τ = 3643 against 3193, the SE 3 × 10⁻⁴ apart
        /// (measured); a unit-dependent error would be off by O(1).
        #[test]
        fn the_drift_error_does_not_depend_on_units(
            e in proptest::collection::vec(-1.0f64..1.0, 8..160),
            phi in 0.0f64..0.999,
            c_exp in -10i32..10,
            a_exp in -6i32..6,
            shift in -1e2f64..1e2,
        ) {
            // Scalings by powers of two (exact), so that only the shift rounds.
            let (c, a) = (2f64.powi(c_exp), 2f64.powi(a_exp));
            let x = ar_series(&e, phi);
            let t: Vec<f64> = (0..x.len()).map(|i| i as f64 * 0.4 + 24.0).collect();
            let Some((se, tau, n)) = drift_standard_error(&x, &t) else { return Ok(()) };
            proptest::prop_assert!(se.is_finite() && se >= 0.0 && tau > 0.0 && n > 0.0);
            let xc: Vec<f64> = x.iter().map(|v| c * v).collect();
            let ta: Vec<f64> = t.iter().map(|t| a * t + shift).collect();
            let (se2, tau2, n2) = drift_standard_error(&xc, &ta).unwrap();
            proptest::prop_assert!((se2 / se - 1.0).abs() < 1e-3, "SE {} → {}", se, se2);
            // τ (and n_eff ∝ 1/τ) only where the window determines it (τ < W): beyond, the
            // likelihood is flat to 10⁻³ in τ (the SE is not).
            if tau < 0.4 * x.len() as f64 {
                proptest::prop_assert!((tau2 / (a * tau) - 1.0).abs() < 1e-4, "τ {} → {}", tau, tau2);
                proptest::prop_assert!((n2 / n - 1.0).abs() < 1e-4);
            }
        }

        /// Members are independent and unordered: two members' series in either order
        /// give the same error.
        #[test]
        fn the_drift_error_does_not_depend_on_the_members_order(
            e in proptest::collection::vec(-1.0f64..1.0, 16..80),
            f in proptest::collection::vec(-1.0f64..1.0, 16..80),
            phi in 0.0f64..0.99,
        ) {
            let n = e.len().min(f.len());
            let (x, y) = (ar_series(&e[..n], phi), ar_series(&f[..n], phi));
            let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.4).collect();
            let tt = [t.clone(), t.clone()].concat();
            let one = drift_standard_error(&[x.clone(), y.clone()].concat(), &tt);
            let two = drift_standard_error(&[y, x].concat(), &tt);
            match (one, two) {
                (Some(p), Some(q)) => proptest::prop_assert!((p.0 / q.0 - 1.0).abs() < 1e-6, "{:?} against {:?}", p, q),
                (p, q) => proptest::prop_assert_eq!(p.is_some(), q.is_some()),
            }
        }
    }

    /// The batch covariance's closed forms against the double integrals by the
    /// midpoint rule, and its point-sample limit.
    #[test]
    fn batch_covariance_is_the_double_integral_of_the_exponential() {
        for r in [1e-3, 0.2, 1.0, 5.0] {
            let c = BatchCovariance::new(r);
            let m = 2000;
            let h = r / m as f64;
            let (mut same, mut next) = (0.0, 0.0);
            for i in 0..m {
                let s = (i as f64 + 0.5) * h;
                for j in 0..m {
                    let u = (j as f64 + 0.5) * h;
                    same += (-(s - u).abs()).exp();
                    next += (-(u + r - s)).exp();
                }
            }
            let norm = (m * m) as f64;
            let (same, next) = (same / norm, next / norm / (-r).exp());
            assert!(
                (c.variance / same - 1.0).abs() < 1e-5,
                "r {r}: {} vs {same}",
                c.variance
            );
            assert!(
                (c.lagged / next - 1.0).abs() < 1e-5,
                "r {r}: {} vs {next}",
                c.lagged
            );
        }
        let c = BatchCovariance::new(1e-9);
        assert!((c.variance - 1.0).abs() < 1e-6 && (c.lagged - 1.0).abs() < 1e-6);
    }
}
