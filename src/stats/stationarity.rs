//! The stationarity gate of `stream --start auto`: the statistics window opens when
//! E_k is steady and the energy budget balances (rule below). Its state is plain data
//! so that checkpoints keep it.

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
/// times `times` (batches of equal duration Δ; the series of several ensemble
/// members may follow one another, a time that goes back starting the next): with
/// σ² the variance of the batch means about their least-squares line (a trend is not
/// a fluctuation) and τ_int = Δ(½ + Σ_{k≥1} ρ_k) the residuals' integrated
/// autocorrelation time (the sum stops before the first ρ_k ≤ 0), the slope's
/// variance is σ² Σ_ij (t_i − t̄)(t_j − t̄) exp(−|t_i − t_j|/τ_int) / S_tt², pairs
/// within a member only (exact for an Ornstein–Uhlenbeck process of that τ_int; for
/// W ≫ τ_int it is 12 (σ/⟨x⟩)²/n_eff, n_eff = B Δ/(2τ_int) independent samples).
/// Returns (SE of D, τ_int, n_eff); None with fewer than 8 batches or a zero mean.
///
/// A window sees its own slow fluctuations only partly: on Ornstein–Uhlenbeck series
/// the SE is 0.74 of the true scatter over W = 20 τ and 0.42 over W = 4 τ (tested).
/// So with n_eff < 5 the SE is a lower bound and no trend test is made (the global
/// stage says so); the scatter of the members' drifts in an ensemble is the direct
/// measure there.
pub fn drift_standard_error(values: &[f64], times: &[f64]) -> Option<(f64, f64, f64)> {
    let b = values.len();
    if b < 8 || times.len() != b {
        return None;
    }
    // Residuals about the least-squares line: a trend is not a fluctuation.
    let Line {
        slope,
        mean,
        tm,
        stt,
    } = least_squares_slope(values, times);
    if mean == 0.0 || !mean.is_finite() {
        return None;
    }
    let res: Vec<f64> = times
        .iter()
        .zip(values)
        .map(|(t, v)| v - mean - slope * (t - tm))
        .collect();
    let var = res.iter().map(|r| r * r).sum::<f64>() / (b - 2) as f64;
    let mut gaps: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0.0)
        .collect();
    if gaps.is_empty() || var <= 0.0 {
        return None;
    }
    gaps.sort_by(f64::total_cmp);
    let dt = gaps[gaps.len() / 2];
    let c0 = res.iter().map(|r| r * r).sum::<f64>() / b as f64;
    let mut sum_rho = 0.0;
    for k in 1..b / 2 {
        let ck = (0..b - k).map(|i| res[i] * res[i + k]).sum::<f64>() / b as f64;
        let rho = ck / c0;
        if rho <= 0.0 {
            break;
        }
        sum_rho += rho;
    }
    let tau = dt * (0.5 + sum_rho);
    let n_eff = b as f64 * dt / (2.0 * tau);
    // The slope's variance for residuals correlated as σ² exp(−|Δt|/τ_int) within a
    // member's series (a time that goes back starts the next member: independent):
    // var(slope) = σ² Σ_ij (t_i − t̄)(t_j − t̄) ρ_ij / S_tt². Exact for an
    // Ornstein–Uhlenbeck series, and it stays right for windows of a few τ_int, where
    // the large-window form 12 (σ/⟨x⟩)²/n_eff overstates the drift's scatter.
    let mut member = vec![0usize; b];
    for i in 1..b {
        member[i] = member[i - 1] + usize::from(times[i] < times[i - 1]);
    }
    // Pairs more than CUTOFF τ_int apart weigh e^−40 ≈ 4e-18 of a diagonal term:
    // left out, the sum costs O(B × the batches within 40 τ_int) instead of O(B²)
    // (a week-long run has 10⁵ batches). A member's times increase, so each i walks
    // forward to the first partner beyond the cutoff or in the next member.
    const CUTOFF: f64 = 40.0;
    let dev: Vec<f64> = times.iter().map(|t| t - tm).collect();
    let mut sum = 0.0;
    for i in 0..b {
        let mut off = 0.0;
        for j in i + 1..b {
            let gap = times[j] - times[i];
            if member[j] != member[i] || gap > CUTOFF * tau {
                break;
            }
            off += dev[j] * (-gap / tau).exp();
        }
        sum += dev[i] * (dev[i] + 2.0 * off);
    }
    let var_slope = var * sum / (stt * stt);
    // The drift's window: one member's span (members share their times).
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &t| {
            (a.0.min(t), a.1.max(t))
        });
    let span = hi - lo + dt;
    Some((var_slope.sqrt() * span / mean.abs(), tau, n_eff))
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
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, &t| {
            (a.0.min(t), a.1.max(t))
        });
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
    let mut gaps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0.0)
        .collect();
    gaps.sort_by(f64::total_cmp);
    let dt = gaps.get(gaps.len() / 2).copied().unwrap_or(0.0);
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

    /// Over `n` frames of 0.05 τ (τ = 1), 400 stationary OU series: (sd of their
    /// drifts, mean estimated SE, mean τ_int).
    fn scatter_and_estimate(n: usize) -> (f64, f64, f64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (tau, dt, per_batch) = (1.0, 0.05, 4);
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
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        (var.sqrt(), mean(&ses), mean(&taus))
    }

    #[test]
    fn the_drift_error_matches_the_scatter_of_long_windows_and_is_a_lower_bound_for_short() {
        // The sd of 400 drifts is known to 3.5%. Measured: over W = 20 τ the estimate
        // is 0.228 against a scatter of 0.309 (τ_int comes out 0.68 τ: the ρ_k sum is
        // truncated and biased low by the fitted line); over W = 4 τ (the 4–5 T_D
        // window of a paper run, where τ_int of E_k is 1.25 T_D) 0.220 against 0.523:
        // a window that short cannot see its own slow fluctuations.
        let (sd, se, ti) = scatter_and_estimate(400);
        assert!(ti > 0.6 && ti < 1.2, "τ_int {ti}");
        let r = se / sd;
        assert!(
            r > 0.6 && r < 1.1,
            "W = 20 τ: estimated {se} against the scatter {sd}"
        );
        let (sd, se, _) = scatter_and_estimate(80);
        let r = se / sd;
        assert!(
            r > 0.2 && r < 0.7,
            "W = 4 τ: estimated {se} against the scatter {sd}"
        );
    }

    /// A series falling by 0.005 per unit time to t = 60, then rising by 0.01: over
    /// the last 40 only the rise is seen, D = 0.01 × W / ⟨x⟩ over that stretch
    /// exactly, and the whole window's drift is a different number; a span longer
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
        assert!(d.se.is_some());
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

    /// The slope variance's sum with the 40 τ_int cutoff equals the full double sum
    /// over every pair within a member (2 members, a window of 300 τ_int).
    #[test]
    fn drift_se_with_the_cutoff_equals_the_full_pair_sum() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (dt, n) = (0.05, 6000);
        let mut bv = Vec::new();
        let mut bt = Vec::new();
        for _ in 0..2 {
            let x = ou(&mut rng, 1.0, dt, n);
            for (k, c) in x.chunks(4).enumerate() {
                bv.push(c.iter().sum::<f64>() / 4.0);
                bt.push((4 * k) as f64 * dt + 1.5 * dt);
            }
        }
        let (se, tau, _) = drift_standard_error(&bv, &bt).unwrap();
        // The definition, every pair of a member.
        let b = bv.len();
        let mean = bv.iter().sum::<f64>() / b as f64;
        let tm = bt.iter().sum::<f64>() / b as f64;
        let stt: f64 = bt.iter().map(|t| (t - tm).powi(2)).sum();
        let slope = bt
            .iter()
            .zip(&bv)
            .map(|(t, v)| (t - tm) * (v - mean))
            .sum::<f64>()
            / stt;
        let res: Vec<f64> = bt
            .iter()
            .zip(&bv)
            .map(|(t, v)| v - mean - slope * (t - tm))
            .collect();
        let var = res.iter().map(|r| r * r).sum::<f64>() / (b - 2) as f64;
        let half = b / 2;
        let mut sum = 0.0;
        for i in 0..b {
            for j in 0..b {
                if (i < half) == (j < half) {
                    sum += (bt[i] - tm) * (bt[j] - tm) * (-(bt[i] - bt[j]).abs() / tau).exp();
                }
            }
        }
        let span = bt[half - 1] - bt[0] + 4.0 * dt;
        let direct = (var * sum).sqrt() / stt * span / mean.abs();
        assert!(
            (se / direct - 1.0).abs() < 1e-12,
            "cutoff {se} vs every pair {direct} (τ_int {tau})"
        );
    }
}
