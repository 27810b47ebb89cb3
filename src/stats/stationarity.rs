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
