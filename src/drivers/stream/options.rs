//! What a stream is asked for: the stages, the lags, the stride, the report
//! interval, the statistics window and the stages' own settings (`--lags`, …), and
//! the structure history's depth within its memory budget.

use crate::pipeline::Mode;
use crate::stats::structure::StructureFunctions;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StreamOptions {
    pub stages: Vec<String>,
    /// Lags in frames.
    pub lags: Vec<usize>,
    pub stride: u64,
    /// Report interval: every this many frames, or (if set) this much simulated time,
    /// or this many wall-clock seconds.
    pub every: u64,
    pub every_time: Option<f64>,
    pub every_wall: Option<f64>,
    pub mode: Mode,
    pub threads: usize,
    pub batch: usize,
    /// Simulated time from which frames are fed to the stages (the stationary
    /// window); earlier steps only advance the flow.
    pub start: f64,
    /// Start feeding frames when the E_k detector finds the flow stationary.
    pub start_auto: bool,
    /// Spectrum: transform every this many frames, on an n_g³ grid (default n), and fit
    /// the slope over [k_min, k_max] (default [2, n/3]).
    pub spectrum_every: u64,
    pub spectrum_grid: Option<usize>,
    pub spectrum_fit: Option<(f64, f64)>,
    /// Structure functions: history depth D per layer (see `stats/structure.rs`);
    /// None: the largest D ≤ 64 (halving) whose history fits `HISTORY_BUDGET`.
    pub history_depth: Option<usize>,
    /// Structure functions at lags in simulated time, binned by the frames' actual
    /// time differences (`--lags-time`; the Δt may stay adaptive); None: `lags` in
    /// frames.
    #[serde(default)]
    pub lags_time: Option<LagTimes>,
    /// Members of an ensemble (`--ensemble K`, `drivers/stream/ensemble.rs`); None: one
    /// run. Absent from run.json when None, so that earlier runs keep their fingerprint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<usize>,
}

/// `--lags-time`: bin centres in simulated time and the bins' relative half-width.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LagTimes {
    /// Bin centres in simulated time; empty when `first_spacings` sets them.
    pub taus: Vec<f64>,
    pub tolerance: f64,
    /// How the bins were chosen when the command line named no lags
    /// ([`default_lag_times`]); absent when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule: Option<String>,
    /// Bin centres as multiples of the statistics' first frame spacing (the stage
    /// sets its bins at its second frame); absent when `taus` are given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_spacings: Option<Vec<f64>>,
}

/// The default lags in time, in frame spacings: octaves from 4 to 128 (the frame
/// lags' default 1–32 frames at the probe's Δt, about a quarter of the adaptive one).
pub const DEFAULT_LAG_SPACINGS: [f64; 6] = [4.0, 8.0, 16.0, 32.0, 64.0, 128.0];

/// The lags a stream of an adaptive scene gets when it names none (no `--lags`,
/// `--lags-tau-eta` or `--lags-time`): bins in simulated time, so that Δt stays
/// adaptive and the statistics cost no extra steps, at [`DEFAULT_LAG_SPACINGS`] times
/// the first frame spacing the structure stage sees (the adaptive Δt × stride where
/// the statistics start: at `--start T` that of the developed flow), with the
/// default tolerance. The first bin spans 4 spacings, so that frame pairs serve it
/// whatever the step's fluctuation, none selected by the flow.
pub fn default_lag_times() -> LagTimes {
    LagTimes {
        taus: Vec::new(),
        tolerance: crate::stats::structure_time::DEFAULT_TOLERANCE,
        rule: Some(
            "no lags named: bins in simulated time at 4, 8, 16, 32, 64, 128 × the first frame spacing of the statistics (the adaptive Δt × stride there), set at the stage's second frame; Δt stays adaptive (--lags for frame lags on a probed fixed Δt, --lags-time to name the bins)"
                .into(),
        ),
        first_spacings: Some(DEFAULT_LAG_SPACINGS.to_vec()),
    }
}

/// The unit `--lags-time` was given in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LagUnit {
    /// Simulated time.
    Time,
    /// The nominal Kolmogorov time τ_η = (ν/ε0)^½.
    TauEta,
}

/// Parses `--lags-time`: `0.1,0.2,0.4` or `log:MIN:MAX:COUNT` in simulated time, or
/// either form after `tau_eta:` in units of τ_η (`tau_eta:0.5,1,2`,
/// `tau_eta:log:0.5:20:8`). Every value finite and > 0.
pub fn parse_lag_times(s: &str) -> Result<(LagUnit, Vec<f64>), String> {
    let bad = |m: &str| format!("invalid value for `--lags-time`: {s}; {m}");
    let (unit, rest) = match s.strip_prefix("tau_eta:") {
        Some(r) => (LagUnit::TauEta, r),
        None => (LagUnit::Time, s),
    };
    let num = |p: &str| -> Result<f64, String> {
        p.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x > 0.0)
            .ok_or_else(|| bad(&format!("`{p}` is not a finite number > 0")))
    };
    let v = if let Some(log) = rest.strip_prefix("log:") {
        let parts: Vec<&str> = log.split(':').collect();
        let [lo, hi, k] = parts.as_slice() else {
            return Err(bad("expected log:MIN:MAX:COUNT"));
        };
        let (lo, hi) = (num(lo)?, num(hi)?);
        let k: usize = k
            .parse()
            .ok()
            .filter(|k| *k >= 2)
            .ok_or_else(|| bad("COUNT must be a whole number ≥ 2"))?;
        if hi <= lo {
            return Err(bad("need MIN < MAX"));
        }
        (0..k)
            .map(|i| lo * (hi / lo).powf(i as f64 / (k - 1) as f64))
            .collect()
    } else {
        rest.split(',')
            .map(num)
            .collect::<Result<Vec<f64>, String>>()?
    };
    Ok((unit, v))
}

/// Parses `--lags`: a comma list (`1,2,4`) or `log:MIN:MAX:COUNT` (log-spaced,
/// rounded to whole frames, deduplicated).
pub fn parse_lags(s: &str) -> Result<Vec<usize>, String> {
    let bad = |m: &str| format!("invalid value for `--lags`: {s}; {m}");
    if let Some(rest) = s.strip_prefix("log:") {
        let parts: Vec<&str> = rest.split(':').collect();
        if parts.len() != 3 {
            return Err(bad("expected log:MIN:MAX:COUNT"));
        }
        let lo: usize = parts[0]
            .parse()
            .map_err(|_| bad("MIN must be a whole number ≥ 1"))?;
        let hi: usize = parts[1]
            .parse()
            .map_err(|_| bad("MAX must be a whole number"))?;
        let k: usize = parts[2]
            .parse()
            .map_err(|_| bad("COUNT must be a whole number ≥ 2"))?;
        if lo == 0 || hi < lo || k < 2 {
            return Err(bad("need 1 ≤ MIN ≤ MAX and COUNT ≥ 2"));
        }
        let mut v: Vec<usize> = (0..k)
            .map(|i| {
                let f = (lo as f64).ln() + (hi as f64 / lo as f64).ln() * i as f64 / (k - 1) as f64;
                f.exp().round() as usize
            })
            .collect();
        v.dedup();
        return Ok(v);
    }
    let v: Result<Vec<usize>, _> = s.split(',').map(|p| p.trim().parse::<usize>()).collect();
    let v = v.map_err(|_| bad("expected whole numbers of frames like 1,2,4 or log:1:100:12"))?;
    if v.is_empty() || v.contains(&0) {
        return Err(bad("every lag must be ≥ 1 frame"));
    }
    Ok(v)
}

/// Memory the structure-function history may take when its depth is automatic.
pub const HISTORY_BUDGET: usize = 1 << 30;

/// The history depth: as given, or the largest D ≤ 64 (halving, at least 2) whose
/// layered history for `n` particles fits [`HISTORY_BUDGET`].
pub fn history_depth(lags: &[usize], n: usize, given: Option<usize>) -> usize {
    if let Some(d) = given {
        return d;
    }
    let mut d = crate::stats::structure::DEFAULT_DEPTH;
    while d > 2 {
        match StructureFunctions::with_depth(lags.to_vec(), None, d) {
            Ok(sf) if sf.history_bytes(n) > HISTORY_BUDGET => d /= 2,
            _ => break,
        }
    }
    d
}
