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
/// members may follow one another): with σ² the variance of the batch means about
/// their least-squares line (a trend is not a fluctuation) and τ_int = Δ(½ + Σ_{k≥1} ρ_k)
/// the residuals' integrated autocorrelation time (the sum stops before the first
/// ρ_k ≤ 0), the window holds n_eff = B Δ / (2τ_int) independent
/// samples and a least-squares slope over n_eff evenly spread independent samples
/// has var(D) = 12 (σ/⟨x⟩)² / n_eff. Returns (SE of D, τ_int, n_eff); None with fewer
/// than 8 batches or a zero mean. Over W = 20 τ_int the SE comes out about a fifth
/// low (tested on Ornstein–Uhlenbeck series). A drift well beyond 2 SE is a trend; one within
/// it is the fluctuation of a stationary flow sampled over too short a window.
pub fn drift_standard_error(values: &[f64], times: &[f64]) -> Option<(f64, f64, f64)> {
    let b = values.len();
    if b < 8 || times.len() != b {
        return None;
    }
    let mean = values.iter().sum::<f64>() / b as f64;
    if mean == 0.0 || !mean.is_finite() {
        return None;
    }
    // Residuals about the least-squares line: a trend is not a fluctuation.
    let tm = times.iter().sum::<f64>() / b as f64;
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
    Some(((var / (mean * mean) * 12.0 / n_eff).sqrt(), tau, n_eff))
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

    #[test]
    fn the_drift_error_matches_the_scatter_of_stationary_series() {
        // 400 stationary OU series over W = 20 τ: the spread of their drifts against
        // the mean of the estimated errors.
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (tau, dt, n, per_batch) = (1.0, 0.05, 400, 4);
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        let (mut drifts, mut ses, mut taus) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..400 {
            let x = ou(&mut rng, tau, dt, n);
            drifts.push(drift(&x, &t));
            let bv: Vec<f64> = x
                .chunks(per_batch)
                .map(|c| c.iter().sum::<f64>() / c.len() as f64)
                .collect();
            let bt: Vec<f64> = t
                .chunks(per_batch)
                .map(|c| c.iter().sum::<f64>() / c.len() as f64)
                .collect();
            let (se, ti, _) = drift_standard_error(&bv, &bt).unwrap();
            ses.push(se);
            taus.push(ti);
        }
        let m = drifts.iter().sum::<f64>() / drifts.len() as f64;
        let sd = (drifts.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (drifts.len() - 1) as f64)
            .sqrt();
        let se = ses.iter().sum::<f64>() / ses.len() as f64;
        let ti = taus.iter().sum::<f64>() / taus.len() as f64;
        // τ_int of an OU process is its τ (biased low over a finite window).
        assert!(ti > 0.6 * tau && ti < 1.2 * tau, "τ_int {ti}");
        // The sd of 400 drifts is known to 3.5%; the estimator to within 25%.
        assert!(
            (se / sd - 1.0).abs() < 0.25,
            "estimated {se} against the scatter {sd}"
        );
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
}
