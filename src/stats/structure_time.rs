//! Lagrangian structure functions at lags in simulated time (paper eq 20, eq 19),
//! for frames at uneven times: an adaptive Δt, or a recording with irregular `t.npy`.
//!
//! Bin k collects the increments δw = w(t) − w(t′) of pairs of frames whose time
//! difference Δ = t − t′ lies in τ_k(1 ± tol) (tol = `--lag-tolerance`, default 0.1):
//! for every frame as the end t and every bin, the one stored frame whose Δ is nearest
//! to τ_k, if inside the bin; every particle contributes. w = v, or v − ∫F dt for the
//! `structure-unforced` variant (as in `structure.rs`). Per bin:
//! S_p = ⟨|δw|^p⟩ (p = 1…6, per component and averaged over the three), the signed
//! odd moments, and the moments of the Δ actually used — mean τ = ⟨Δ⟩, rms
//! τ = ⟨Δ²⟩^½, min and max — so that a binned S_p is read at the τ it measured. For
//! a signal linear in time, w = b t, S_2 = ⟨b²⟩ τ_rms² and S_1 = ⟨|b|⟩ τ_mean exactly.
//! With evenly spaced frames and τ_k a whole number of spacings the bins are exact
//! lags and the results equal `structure.rs`'s.
//!
//! History: a frame is kept as an origin while it may still serve a bin, thinned by
//! age on cells of absolute time: at age a ≥ τ_1 (the smallest bin) a frame is kept
//! only if it is the earliest kept frame in its cell of width s(a) = (tol/2) τ_1 2^ℓ,
//! ℓ = ⌊log₂(a/τ_1)⌋, so s(a) ≤ tol·a/2; younger frames are all kept. Cells of a level
//! nest in those of the next, so a dropped frame is never needed again, and kept
//! frames at age a are less than 2s(a) ≤ tol·a apart: the nearest to a target age a
//! lies within tol·a/2 of it, inside the bin whenever the frames themselves are that
//! dense. Frames older than τ_max(1 + tol) are dropped. The thinning looks at times
//! only, never at velocities, so it selects no particular increments (no bias).
//! Kept frames ≤ (frames younger than τ_1) + (2/tol + 1) per octave of τ_max/τ_1 (and
//! never more than the frames there are); their buffers are reused, nothing is
//! allocated per frame once the history is full.
//!
//! A bin narrower than the frame spacing is served only when one spacing happens to
//! fall inside it; with an adaptive Δt, which depends on the flow, those pairs select
//! flow states. `served_fraction` (frame pairs / frames) shows it: near 1 for a bin
//! several steps wide, small for such a bin.
//!
//! Bins may also be given as multiples of the first frame spacing
//! ([`TimeBinnedStructure::at_first_spacings`], the stream's default lags): the stage
//! keeps its first frame, sets τ_k = m_k × (t₂ − t₁) at its second, and goes on as
//! with bins given (`bins_from_spacing` in the report).
//!
//! ζ_p by centred differences of log S_p against log S_2 between neighbouring bins,
//! as in `structure.rs`, over the bins that frame pairs serve: a bin no pair has
//! served is skipped (its neighbours' stencil reaches past it), and its S_p and ζ_p
//! are null with the reason beside them (`note`, `zeta_note`), never NaN.
//! Standard errors by batch means over frames: a batch's ζ_p at bin k uses the same
//! stencil as the whole run's at the batch's close (the bins served so far) and is
//! kept when the batch has samples in both stencil bins.

use super::batch::BatchMeans;
use super::merge::{same, Merge};
use super::structure::{
    increment_sums, neighbours, stage_name, stage_needs, unforced_signal, zeta_json, ORDERS,
};
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};
use std::collections::VecDeque;

/// Default relative half-width of a lag bin.
pub const DEFAULT_TOLERANCE: f64 = 0.1;

/// One kept origin frame.
#[derive(serde::Serialize, serde::Deserialize)]
struct Origin {
    t: f64,
    w: [Vec<f64>; 3],
}

/// The sums one bin accumulates.
#[derive(Clone, Default, serde::Serialize, serde::Deserialize)]
struct Bin {
    /// |δw|^p sums, [component][p − 1].
    abs: [[f64; ORDERS]; 3],
    /// (δw)^p sums for p = 1, 3, 5, [component][k].
    signed: [[f64; 3]; 3],
    /// Particle samples (per component).
    samples: u64,
    /// Frame pairs, Σ Δ and Σ Δ² over them, the smallest and largest Δ.
    pairs: u64,
    sum_tau: f64,
    sum_tau2: f64,
    tau_min: f64,
    tau_max: f64,
}

impl Merge for Bin {
    fn merge(&mut self, o: &Bin) -> Result<(), String> {
        self.abs.merge(&o.abs)?;
        self.signed.merge(&o.signed)?;
        self.samples += o.samples;
        self.pairs += o.pairs;
        self.sum_tau += o.sum_tau;
        self.sum_tau2 += o.sum_tau2;
        self.tau_min = self.tau_min.min(o.tau_min);
        self.tau_max = self.tau_max.max(o.tau_max);
        Ok(())
    }
}

/// What a member shares for a merge: its configuration, to check, and its sums.
#[derive(serde::Serialize, serde::Deserialize)]
struct TimeShare {
    config: (Vec<f64>, f64, usize, bool, Option<f64>),
    bins: Vec<Bin>,
    frames_seen: u64,
    largest_history: usize,
    particles: usize,
    batch_errors: Vec<[BatchMeans; ORDERS]>,
    zeta_errors: Vec<[BatchMeans; ORDERS]>,
}

#[derive(serde::Serialize, serde::Deserialize)]
pub struct TimeBinnedStructure {
    /// Bin centres τ_k (simulated time), ascending.
    taus: Vec<f64>,
    tolerance: f64,
    bins: Vec<Bin>,
    history: VecDeque<Origin>,
    /// Buffers of dropped origins, reused.
    #[serde(skip)]
    spare: Vec<[Vec<f64>; 3]>,
    largest_history: usize,
    last_t: Option<f64>,
    frames_seen: u64,
    tau_eta: Option<f64>,
    subtract_forcing: bool,
    integral: [Vec<f64>; 3],
    signal: [Vec<f64>; 3],
    /// Batch means: the current batch's Σ|δw|^p (component-summed) and count per bin.
    batch_abs: Vec<[f64; ORDERS]>,
    batch_count: Vec<u64>,
    batch_errors: Vec<[BatchMeans; ORDERS]>,
    zeta_errors: Vec<[BatchMeans; ORDERS]>,
    frames_per_batch: usize,
    in_batch: usize,
    /// Particles per frame (0 before the first).
    particles: usize,
    /// Time of the first frame and the smallest and largest spacing between
    /// consecutive frames (for the reason a bin went unserved).
    first_t: Option<f64>,
    min_spacing: f64,
    max_spacing: f64,
    /// Bins waiting for the first frame spacing: their multiples of it (None once
    /// set, or when the bins were given).
    pending_spacings: Option<Vec<f64>>,
    /// The spacing the bins were set from (None when given).
    bins_from_spacing: Option<f64>,
}

/// Refuses an empty list or a value that is not a finite number > 0.
fn check_lags(v: &[f64], what: &str) -> Result<(), String> {
    if let Some(bad) = v.iter().find(|t| !t.is_finite() || **t <= 0.0) {
        return Err(format!("invalid lag time {bad}: {what}"));
    }
    if v.is_empty() {
        return Err("`--lags-time` needs at least one lag".into());
    }
    Ok(())
}

/// The bins a centred difference at bin `k` uses among the `served` ones (one-sided
/// at the ends of the served range); None when bin k is unserved or fewer than two
/// bins are served.
pub(crate) fn served_stencil(k: usize, served: &[bool]) -> Option<(usize, usize)> {
    if !served.get(k).copied().unwrap_or(false) {
        return None;
    }
    let idx: Vec<usize> = (0..served.len()).filter(|&i| served[i]).collect();
    if idx.len() < 2 {
        return None;
    }
    let at = idx.iter().position(|&i| i == k)?;
    let (a, b) = neighbours(at, idx.len());
    Some((idx[a], idx[b]))
}

impl TimeBinnedStructure {
    /// Bins centred on `taus` (simulated time, each finite and > 0) with relative
    /// half-width `tolerance` (0 < tol < 1); `tau_eta` for τ/τ_η.
    pub fn new(taus: Vec<f64>, tolerance: f64, tau_eta: Option<f64>) -> Result<Self, String> {
        check_lags(
            &taus,
            "every lag in `--lags-time` must be a finite time > 0",
        )?;
        let mut s = Self::empty(tolerance, tau_eta)?;
        s.set_bins(taus);
        Ok(s)
    }

    /// Bins at `multiples` (each finite and > 0) of the first frame spacing, set when
    /// the second frame arrives (the stream's default lags).
    pub fn at_first_spacings(
        multiples: Vec<f64>,
        tolerance: f64,
        tau_eta: Option<f64>,
    ) -> Result<Self, String> {
        check_lags(
            &multiples,
            "every multiple of the frame spacing must be finite and > 0",
        )?;
        let mut s = Self::empty(tolerance, tau_eta)?;
        s.pending_spacings = Some(multiples);
        Ok(s)
    }

    /// A stage with no bins yet.
    fn empty(tolerance: f64, tau_eta: Option<f64>) -> Result<Self, String> {
        if !tolerance.is_finite() || tolerance <= 0.0 || tolerance >= 1.0 {
            return Err(format!(
                "invalid value for `--lag-tolerance`: {tolerance}; allowed: 0 < tol < 1"
            ));
        }
        Ok(TimeBinnedStructure {
            taus: Vec::new(),
            tolerance,
            bins: Vec::new(),
            history: VecDeque::new(),
            spare: Vec::new(),
            largest_history: 0,
            last_t: None,
            frames_seen: 0,
            tau_eta,
            subtract_forcing: false,
            integral: [vec![], vec![], vec![]],
            signal: [vec![], vec![], vec![]],
            batch_abs: Vec::new(),
            batch_count: Vec::new(),
            batch_errors: Vec::new(),
            zeta_errors: Vec::new(),
            frames_per_batch: 20,
            in_batch: 0,
            particles: 0,
            first_t: None,
            min_spacing: f64::INFINITY,
            max_spacing: 0.0,
            pending_spacings: None,
            bins_from_spacing: None,
        })
    }

    /// Sets the bin centres (sorted, duplicates dropped) and sizes their sums.
    fn set_bins(&mut self, mut taus: Vec<f64>) {
        taus.sort_by(f64::total_cmp);
        taus.dedup();
        let k = taus.len();
        let f = self.frames_per_batch;
        let bm = || std::array::from_fn(|_| BatchMeans::new(f));
        self.taus = taus;
        self.bins = vec![
            Bin {
                tau_min: f64::INFINITY,
                tau_max: 0.0,
                ..Bin::default()
            };
            k
        ];
        self.batch_abs = vec![[0.0; ORDERS]; k];
        self.batch_count = vec![0; k];
        self.batch_errors = (0..k).map(|_| bm()).collect();
        self.zeta_errors = (0..k).map(|_| bm()).collect();
    }

    /// What two members must share to merge: bins, batch length, signal, τ_η.
    fn config(&self) -> (Vec<f64>, f64, usize, bool, Option<f64>) {
        (
            self.taus.clone(),
            self.tolerance,
            self.frames_per_batch,
            self.subtract_forcing,
            self.tau_eta,
        )
    }

    /// Frames per batch for the standard errors.
    pub fn set_batch(&mut self, frames: usize) {
        self.frames_per_batch = frames.max(1);
        let f = self.frames_per_batch;
        for e in self
            .batch_errors
            .iter_mut()
            .chain(self.zeta_errors.iter_mut())
        {
            *e = std::array::from_fn(|_| BatchMeans::new(f));
        }
    }

    /// Analyse v − ∫F dt (the `structure-unforced` stage).
    pub fn set_unforced(&mut self) {
        self.subtract_forcing = true;
    }

    /// S_p of bin k averaged over components (None without samples).
    pub fn s(&self, k: usize, p: usize) -> Option<f64> {
        let b = &self.bins[k];
        (b.samples > 0)
            .then(|| (0..3).map(|c| b.abs[c][p - 1]).sum::<f64>() / (3 * b.samples) as f64)
    }

    /// Mean and rms Δ of the frame pairs in bin k.
    pub fn tau_moments(&self, k: usize) -> Option<(f64, f64)> {
        let b = &self.bins[k];
        (b.pairs > 0).then(|| {
            let n = b.pairs as f64;
            (b.sum_tau / n, (b.sum_tau2 / n).sqrt())
        })
    }

    /// The index of the kept origin whose Δ = t − t′ is nearest to `tau`, if inside
    /// the bin τ(1 ± tol).
    fn nearest_origin(&self, t: f64, tau: f64) -> Option<usize> {
        let target = t - tau;
        // First origin with t′ ≥ target (times ascend from front to back).
        let i = self.history.partition_point(|o| o.t < target);
        let candidates = [i.checked_sub(1), (i < self.history.len()).then_some(i)];
        let best = candidates.into_iter().flatten().min_by(|&a, &b| {
            let da = (self.history[a].t - target).abs();
            let db = (self.history[b].t - target).abs();
            da.total_cmp(&db).then(a.cmp(&b))
        })?;
        let delta = t - self.history[best].t;
        ((delta - tau).abs() <= self.tolerance * tau && delta > 0.0).then_some(best)
    }

    /// Adds frame pair increments to every bin that a kept origin serves.
    fn accumulate(&mut self, t: f64, signal: &[Vec<f64>; 3]) {
        let n = signal[0].len() as u64;
        for k in 0..self.taus.len() {
            let Some(j) = self.nearest_origin(t, self.taus[k]) else {
                continue;
            };
            let o = &self.history[j];
            let delta = t - o.t;
            let b = &mut self.bins[k];
            for c in 0..3 {
                let (a, sg) = increment_sums(&signal[c], &o.w[c]);
                for p in 0..ORDERS {
                    b.abs[c][p] += a[p];
                    self.batch_abs[k][p] += a[p];
                }
                for q in 0..3 {
                    b.signed[c][q] += sg[q];
                }
            }
            b.samples += n;
            b.pairs += 1;
            b.sum_tau += delta;
            b.sum_tau2 += delta * delta;
            b.tau_min = b.tau_min.min(delta);
            b.tau_max = b.tau_max.max(delta);
            self.batch_count[k] += 3 * n;
        }
    }

    /// Keeps the new frame as an origin, then thins the history by age (see the
    /// module header) and drops what no bin can use.
    fn remember(&mut self, t: f64, signal: &[Vec<f64>; 3]) {
        let mut w = self.spare.pop().unwrap_or_else(|| [vec![], vec![], vec![]]);
        for c in 0..3 {
            w[c].clear();
            w[c].extend_from_slice(&signal[c]);
        }
        self.history.push_back(Origin { t, w });
        let tau_min = self.taus[0];
        let cell0 = 0.5 * self.tolerance * tau_min;
        let oldest_useful = self.taus[self.taus.len() - 1] * (1.0 + self.tolerance);
        // In place, oldest first (`retain_mut` visits in order): each frame is judged
        // against the last one kept before it.
        let mut older_kept: Option<f64> = None;
        let spare = &mut self.spare;
        self.history.retain_mut(|o| {
            let age = t - o.t;
            let keep = age <= oldest_useful
                && match older_kept {
                    None => true,
                    Some(older_t) => {
                        age < tau_min || {
                            let level = (age / tau_min).log2().floor() as i32;
                            let cell = cell0 * 2f64.powi(level);
                            (older_t / cell).floor() != (o.t / cell).floor()
                        }
                    }
                };
            if keep {
                older_kept = Some(o.t);
            } else {
                spare.push(std::mem::take(&mut o.w));
            }
            keep
        });
        self.largest_history = self.largest_history.max(self.history.len());
    }

    /// Closes a batch of frames: S_p and ζ_p of the batch alone into the batch means.
    fn close_batch(&mut self) {
        let nl = self.taus.len();
        let sb = |s: &Self, k: usize, p: usize| s.batch_abs[k][p - 1] / s.batch_count[k] as f64;
        let served = self.served();
        for k in 0..nl {
            let Some((a, b)) = served_stencil(k, &served) else {
                continue;
            };
            if self.batch_count[a] == 0 || self.batch_count[b] == 0 {
                continue;
            }
            for p in 1..=ORDERS {
                let z = (sb(self, b, p).ln() - sb(self, a, p).ln())
                    / (sb(self, b, 2).ln() - sb(self, a, 2).ln());
                self.zeta_errors[k][p - 1].push(z);
            }
        }
        for k in 0..nl {
            if self.batch_count[k] > 0 {
                for p in 1..=ORDERS {
                    let v = sb(self, k, p);
                    self.batch_errors[k][p - 1].push(v);
                }
            }
            self.batch_abs[k] = [0.0; ORDERS];
            self.batch_count[k] = 0;
        }
        self.in_batch = 0;
    }

    /// Which bins frame pairs have served.
    fn served(&self) -> Vec<bool> {
        self.bins.iter().map(|b| b.samples > 0).collect()
    }

    /// ζ_p at every bin over the served bins' stencil ([`served_stencil`]).
    fn zeta_served(&self, p: usize) -> Vec<Option<f64>> {
        let served = self.served();
        (0..self.taus.len())
            .map(|k| {
                let (a, b) = served_stencil(k, &served)?;
                let (sa, sb) = (self.s(a, p)?, self.s(b, p)?);
                let (s2a, s2b) = (self.s(a, 2)?, self.s(b, 2)?);
                let z = (sb.ln() - sa.ln()) / (s2b.ln() - s2a.ln());
                z.is_finite().then_some(z)
            })
            .collect()
    }

    /// Why bin k holds no frame pair (None when it holds some).
    fn unserved_reason(&self, k: usize) -> Option<String> {
        if self.bins[k].pairs > 0 {
            return None;
        }
        let (tau, tol) = (self.taus[k], self.tolerance);
        let (lo, hi) = ((1.0 - tol) * tau, (1.0 + tol) * tau);
        let (Some(t0), Some(t1)) = (self.first_t, self.last_t) else {
            return Some("no frames yet".into());
        };
        Some(if self.frames_seen < 2 {
            "one frame only: no frame pair yet".into()
        } else if hi < self.min_spacing {
            format!(
                "no frame pair can serve it: the bin [{lo:.4}, {hi:.4}] lies below the smallest frame spacing {:.4} (the smallest servable bin centre is {:.4} = spacing/(1 + tol); give larger lags or a smaller --stride)",
                self.min_spacing,
                self.min_spacing / (1.0 + tol)
            )
        } else if lo > t1 - t0 {
            format!(
                "the frames span {:.4} so far, less than the bin's lower edge {lo:.4}",
                t1 - t0
            )
        } else {
            format!(
                "no frame pair fell inside [{lo:.4}, {hi:.4}]: frame spacings {:.4}–{:.4} step past a bin this narrow (widen --lag-tolerance or choose lags several spacings wide)",
                self.min_spacing, self.max_spacing
            )
        })
    }

    /// Why ζ_p is null at bin k (None where it has a value).
    fn zeta_reason(&self, k: usize, has_value: bool) -> Option<String> {
        if has_value {
            return None;
        }
        if let Some(r) = self.unserved_reason(k) {
            return Some(format!("bin unserved: {r}"));
        }
        let served = self.served().iter().filter(|&&s| s).count();
        Some(if served < 2 {
            "fewer than two bins served: no difference to take".into()
        } else {
            "log S_2 equal in the stencil's bins: the slope is undefined".into()
        })
    }
}

impl Stage for TimeBinnedStructure {
    fn name(&self) -> &'static str {
        stage_name(self.subtract_forcing)
    }

    fn needs(&self) -> Needs {
        stage_needs(self.subtract_forcing)
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        if f.v[0].is_empty() {
            return Err("frames carry no velocity".into());
        }
        if let Some(t0) = self.last_t {
            if f.t.partial_cmp(&t0) != Some(std::cmp::Ordering::Greater) {
                return Err(format!(
                    "frame times must increase: t = {} after t = {t0} (step {})",
                    f.t, f.step
                ));
            }
        }
        let since_last = self.last_t.map(|t0| f.t - t0).unwrap_or(f.dt);
        if self.last_t.is_some() {
            self.min_spacing = self.min_spacing.min(since_last);
            self.max_spacing = self.max_spacing.max(since_last);
        }
        self.first_t.get_or_insert(f.t);
        self.last_t = Some(f.t);
        self.particles = f.v[0].len();
        let mut signal = std::mem::take(&mut self.signal);
        let w: &[Vec<f64>; 3] = if self.subtract_forcing {
            unforced_signal(&mut self.integral, &mut signal, f, since_last)?;
            &signal
        } else {
            &f.v
        };
        if let Some(multiples) = &self.pending_spacings {
            if self.history.is_empty() {
                // The first frame: kept as an origin until the bins exist.
                self.history.push_back(Origin {
                    t: f.t,
                    w: w.clone(),
                });
                self.largest_history = 1;
            } else {
                let taus = multiples.iter().map(|m| m * since_last).collect();
                self.bins_from_spacing = Some(since_last);
                self.pending_spacings = None;
                self.set_bins(taus);
            }
        }
        if self.pending_spacings.is_none() {
            self.accumulate(f.t, w);
            self.remember(f.t, w);
        }
        self.signal = signal;
        self.frames_seen += 1;
        self.in_batch += 1;
        if self.in_batch == self.frames_per_batch {
            self.close_batch();
        }
        Ok(())
    }

    crate::serde_persistence!();

    fn share(&self) -> Vec<u8> {
        crate::pipeline::save_state(&TimeShare {
            config: self.config(),
            bins: self.bins.clone(),
            frames_seen: self.frames_seen,
            largest_history: self.largest_history,
            particles: self.particles,
            batch_errors: self.batch_errors.clone(),
            zeta_errors: self.zeta_errors.clone(),
        })
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        let o: TimeShare = crate::pipeline::load_state(self.name(), share)?;
        same(
            "lag bins, tolerance, batch length, signal or τ_η",
            &self.config(),
            &o.config,
        )?;
        if self.particles == 0 {
            self.particles = o.particles;
        }
        self.bins.merge(&o.bins)?;
        self.frames_seen += o.frames_seen;
        self.largest_history = self.largest_history.max(o.largest_history);
        self.batch_errors.merge(&o.batch_errors)?;
        self.zeta_errors.merge(&o.zeta_errors)
    }

    fn report(&self) -> Value {
        let lags: Vec<Value> = (0..self.taus.len())
            .map(|k| {
                let b = &self.bins[k];
                let c = b.samples as f64;
                let has = b.samples > 0;
                let moments = self.tau_moments(k);
                let tau = moments.map(|m| m.0);
                let sp: Vec<Option<f64>> = (1..=ORDERS).map(|p| self.s(k, p)).collect();
                let s2c: Vec<Option<f64>> =
                    (0..3).map(|q| has.then(|| b.abs[q][1] / c)).collect();
                let signed: Vec<Option<f64>> = (0..3)
                    .map(|q| has.then(|| (0..3).map(|i| b.signed[i][q]).sum::<f64>() / (3.0 * c)))
                    .collect();
                let per_component: Vec<Vec<Option<f64>>> = (0..3)
                    .map(|q| (0..ORDERS).map(|p| has.then(|| b.abs[q][p] / c)).collect())
                    .collect();
                json!({
                    "lag_frames": null,
                    "tau_target": self.taus[k],
                    "tau": tau,
                    "tau_rms": moments.map(|m| m.1),
                    "tau_min": (b.pairs > 0).then_some(b.tau_min),
                    "tau_max": (b.pairs > 0).then_some(b.tau_max),
                    "frame_pairs": b.pairs,
                    "served_fraction": (self.frames_seen > 0).then(|| b.pairs as f64 / self.frames_seen as f64),
                    "tau_over_tau_eta": match (tau, self.tau_eta) { (Some(t), Some(e)) => Some(t / e), _ => None },
                    "samples": b.samples,
                    "S": sp,
                    "S_se": self.batch_errors[k].iter().map(|e| e.standard_error()).collect::<Vec<_>>(),
                    "S2_components": s2c,
                    "S3_signed": signed[1],
                    "S_signed_odd": signed,
                    "S_components": per_component,
                    "note": self.unserved_reason(k),
                })
            })
            .collect();
        let mut zeta = zeta_json(|p| self.zeta_served(p), &self.zeta_errors);
        let served = self.served();
        for (p, z) in zeta.iter_mut().enumerate() {
            let vals = self.zeta_served(p + 1);
            let notes: Vec<Option<String>> = (0..self.taus.len())
                .map(|k| self.zeta_reason(k, vals[k].is_some()))
                .collect();
            let stencil: Vec<Option<[usize; 2]>> = (0..self.taus.len())
                .map(|k| served_stencil(k, &served).map(|(a, b)| [a, b]))
                .collect();
            z["zeta_note"] = json!(notes);
            z["zeta_stencil"] = json!(stencil);
        }
        let n = self.particles;
        json!({
            "lags_in": "time",
            "lag_tolerance": self.tolerance,
            "bins_from_spacing": self.bins_from_spacing,
            "bins_pending": self.pending_spacings.as_ref().map(|m| json!({
                "multiples_of_first_spacing": m,
                "note": "the bins are set at the stage's second frame from its first frame spacing",
            })),
            "lags": lags,
            "zeta": zeta,
            "frames_seen": self.frames_seen,
            "history_frames": self.history.len(),
            "history_frames_max": self.largest_history,
            "history_bytes": self.largest_history * 24 * n,
            "units": "bins of the frame-pair time difference Δ within tau_target(1 ± lag_tolerance); tau = mean Δ, tau_rms = ⟨Δ²⟩^½ over the frame pairs used; S_p in (box units/time)^p, averaged over components; zeta by centred differences of log S_p against log S_2 between the served bins (zeta_stencil: the two bins used), its se from batch means of the batches' own zeta; null entries carry their reason (note, zeta_note)",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t: f64, v: [Vec<f64>; 3]) -> Frame {
        Frame {
            t,
            dt: 0.01,
            v,
            ..Frame::default()
        }
    }

    /// Irregular times: gaps drawn from {0.007, 0.01, 0.013, 0.021} by a fixed rule.
    fn irregular_times(count: usize) -> Vec<f64> {
        let gaps = [0.007, 0.01, 0.013, 0.021];
        let mut t = 0.0;
        (0..count)
            .map(|i| {
                t += gaps[(i * 7 + i / 3) % 4];
                t
            })
            .collect()
    }

    #[test]
    fn linear_signal_gives_the_exact_binned_s1_and_s2() {
        // w = b t per particle and component: δw = b Δ, so over a bin
        // S_2 = ⟨b²⟩ ⟨Δ²⟩ and S_1 = ⟨|b|⟩ ⟨Δ⟩, whatever the times.
        let b: [Vec<f64>; 3] = [
            vec![1.0, -2.0, 0.5],
            vec![0.25, 3.0, -1.5],
            vec![-0.75, 1.25, 2.0],
        ];
        let mean_b2 = b.iter().flatten().map(|x| x * x).sum::<f64>() / 9.0;
        let mean_b1 = b.iter().flatten().map(|x| x.abs()).sum::<f64>() / 9.0;
        let mut s = TimeBinnedStructure::new(vec![0.05, 0.1, 0.2, 0.4], 0.1, None).unwrap();
        for t in irregular_times(400) {
            let v = std::array::from_fn(|c| b[c].iter().map(|x| x * t).collect());
            s.consume(&frame(t, v)).unwrap();
        }
        for k in 0..4 {
            let (mean, rms) = s.tau_moments(k).expect("every bin served");
            let tau = s.taus[k];
            assert!((mean - tau).abs() <= 0.1 * tau, "bin {k}: mean Δ {mean}");
            let s2 = s.s(k, 2).unwrap();
            let s1 = s.s(k, 1).unwrap();
            assert!(
                (s2 / (mean_b2 * rms * rms) - 1.0).abs() < 1e-12,
                "bin {k}: S2 {s2}"
            );
            assert!(
                (s1 / (mean_b1 * mean) - 1.0).abs() < 1e-12,
                "bin {k}: S1 {s1}"
            );
            let b = &s.bins[k];
            assert!(b.tau_min >= 0.9 * tau - 1e-12 && b.tau_max <= 1.1 * tau + 1e-12);
        }
    }

    #[test]
    fn the_thinned_history_serves_every_end_frame_of_a_dense_recording() {
        // Frames every 0.01: each end frame from t ≥ 0.4 · 1.1 on finds an origin
        // inside each bin, and the history stays within the header's bound.
        let mut s = TimeBinnedStructure::new(vec![0.05, 0.4, 1.6], 0.1, None).unwrap();
        let n_frames = 1000;
        for i in 1..=n_frames {
            let t = 0.01 * i as f64;
            s.consume(&frame(t, [vec![t], vec![0.0], vec![0.0]]))
                .unwrap();
        }
        // Bin k can first be served at t ≈ τ_k(1 − tol); allow one frame's slack.
        for (k, &tau) in s.taus.iter().enumerate() {
            let possible = n_frames as f64 - (0.9 * tau / 0.01).ceil() - 1.0;
            assert!(
                s.bins[k].pairs as f64 >= possible,
                "bin {k}: {} pairs of {possible}",
                s.bins[k].pairs
            );
        }
        // The header's bound: frames younger than τ_1, plus 2/tol + 1 per octave.
        let octaves = (1.6 * 1.1 / 0.05f64).log2().ceil();
        let bound = (0.05 / 0.01) as usize + 1 + (21.0 * octaves) as usize;
        assert!(
            s.largest_history <= bound,
            "history {} > {bound}",
            s.largest_history
        );
        assert!(s.largest_history < 176, "thinning kept every frame");
    }

    #[test]
    fn evenly_spaced_frames_equal_the_frame_lag_stage() {
        // With a fixed spacing and τ_k whole multiples of it, the bins are exact lags
        // and every S_p equals the frame-lag stage's to round-off.
        use crate::stats::structure::StructureFunctions;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let dt = 0.02;
        let mut bins =
            TimeBinnedStructure::new(vec![dt, 2.0 * dt, 4.0 * dt, 8.0 * dt], 0.1, None).unwrap();
        let mut lags = StructureFunctions::new(vec![1, 2, 4, 8], None).unwrap();
        let mut v = [vec![0.0; 50], vec![0.0; 50], vec![0.0; 50]];
        for i in 1..=120 {
            for c in &mut v {
                for x in c.iter_mut() {
                    *x += (rng.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0;
                }
            }
            let f = Frame {
                step: i,
                t: dt * i as f64,
                dt,
                v: v.clone(),
                ..Frame::default()
            };
            bins.consume(&f).unwrap();
            lags.consume(&f).unwrap();
        }
        for k in 0..4 {
            for p in 1..=ORDERS {
                let (a, b) = (bins.s(k, p).unwrap(), lags.s(k, p));
                assert!((a / b - 1.0).abs() < 1e-12, "bin {k} p {p}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn a_restored_stage_continues_bit_for_bit() {
        let times = irregular_times(300);
        let v = |t: f64| {
            [
                vec![t.sin(), t * t],
                vec![t.cos(), -t],
                vec![1.0 / (1.0 + t), t],
            ]
        };
        let mut a = TimeBinnedStructure::new(vec![0.05, 0.2], 0.1, None).unwrap();
        for &t in &times[..150] {
            a.consume(&frame(t, v(t))).unwrap();
        }
        let mut b = TimeBinnedStructure::new(vec![0.05, 0.2], 0.1, None).unwrap();
        b.restore(&a.save()).unwrap();
        for &t in &times[150..] {
            a.consume(&frame(t, v(t))).unwrap();
            b.consume(&frame(t, v(t))).unwrap();
        }
        assert_eq!(a.report().to_string(), b.report().to_string());
    }

    /// Brownian paths sampled at the irregular times: each particle's w gains an
    /// independent N(0, gap) increment per component between frames, so over a lag Δ
    /// δw ~ N(0, Δ), S_p ∝ Δ^{p/2} and ζ_p = d log S_p / d log S_2 = p/2 exactly.
    fn brownian_stage(seed: u64, taus: Vec<f64>) -> TimeBinnedStructure {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut s = TimeBinnedStructure::new(taus, 0.1, None).unwrap();
        let n = 64;
        let mut w = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut last = 0.0;
        for t in irregular_times(600) {
            let sd = (t - last).sqrt();
            last = t;
            for c in &mut w {
                for x in c.iter_mut() {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *x += sd * z;
                }
            }
            s.consume(&frame(t, w.clone())).unwrap();
        }
        s
    }

    #[test]
    fn time_bin_zeta_has_errors_that_cover_its_scatter_on_brownian_paths() {
        // ζ_p = p/2 for Brownian motion. Over 16 realisations the batch-means error of
        // ζ_4 at each bin is within a factor 2 of the realisations' scatter, and each
        // realisation's ζ_p lies within 5 of its own errors of p/2 (the bins' spread
        // of Δ, ±10%, biases log S_p by < 0.3%: inside that).
        let taus = vec![0.05, 0.1, 0.2, 0.4];
        let runs: Vec<TimeBinnedStructure> = (0..16)
            .map(|seed| brownian_stage(seed, taus.clone()))
            .collect();
        for k in 0..taus.len() {
            let z4: Vec<f64> = runs.iter().map(|r| r.zeta_served(4)[k].unwrap()).collect();
            let se: Vec<f64> = runs
                .iter()
                .map(|r| {
                    r.zeta_errors[k][3]
                        .standard_error()
                        .expect("ζ errors in time bins")
                })
                .collect();
            let mean = z4.iter().sum::<f64>() / 16.0;
            let sd = (z4.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / 15.0).sqrt();
            let mean_se = se.iter().sum::<f64>() / 16.0;
            assert!(
                (0.5..2.0).contains(&(mean_se / sd)),
                "bin {k}: mean se {mean_se} against scatter {sd}"
            );
            assert!(
                (mean - 2.0).abs() < 4.0 * sd / 4.0 + 0.01,
                "bin {k}: ⟨ζ_4⟩ {mean}"
            );
        }
        let r = &runs[0];
        for p in 1..=ORDERS {
            for k in 0..taus.len() {
                let z = r.zeta_served(p)[k].unwrap();
                let e = r.zeta_errors[k][p - 1].standard_error().unwrap();
                let want = p as f64 / 2.0;
                assert!(
                    (z - want).abs() < 5.0 * e + 0.005 * want,
                    "p {p} bin {k}: {z} ± {e}"
                );
            }
        }
    }

    #[test]
    fn an_unservable_bin_is_reported_with_its_reason_and_no_nan() {
        // Regression: a bin below the frame spacing (0.002 < the smallest gap 0.007)
        // left every ζ_p's error null and its neighbour's ζ NaN in the report.
        let s = brownian_stage(3, vec![0.002, 0.05, 0.1, 0.2]);
        let r = s.report();
        let text = r.to_string();
        assert!(!text.contains("NaN") && !text.contains("nan"), "{text}");
        let lag0 = &r["lags"][0];
        assert!(lag0["S"][1].is_null());
        let note = lag0["note"].as_str().expect("the unserved bin's reason");
        assert!(note.contains("below the smallest frame spacing"), "{note}");
        assert!(
            note.contains("0.0064"),
            "smallest servable centre 0.007/1.1: {note}"
        );
        for z in r["zeta"].as_array().unwrap() {
            assert!(z["zeta"][0].is_null());
            assert!(z["zeta_note"][0]
                .as_str()
                .unwrap()
                .starts_with("bin unserved"));
            for k in 1..4 {
                assert!(z["zeta"][k].as_f64().is_some_and(f64::is_finite), "{z}");
                // ζ_2 = 1 by definition: its error is exactly 0.
                let positive = z["p"] != 2;
                assert!(
                    z["zeta_se"][k]
                        .as_f64()
                        .is_some_and(|e| (e > 0.0) == positive),
                    "{z}"
                );
                assert!(z["zeta_note"][k].is_null());
            }
            // The first served bin's stencil is one-sided over the served bins.
            assert_eq!(z["zeta_stencil"][1], json!([1, 2]));
        }
    }

    #[test]
    fn a_bin_beyond_the_frames_span_says_so() {
        let s = brownian_stage(1, vec![0.05, 0.1, 50.0]);
        let note = s.report()["lags"][2]["note"].as_str().unwrap().to_string();
        assert!(note.contains("span"), "{note}");
    }

    #[test]
    fn bins_at_multiples_of_the_first_spacing_equal_the_same_bins_given() {
        // The first gap of `irregular_times` is 0.007: bins 4 × and 16 × 0.007 set at
        // the second frame give the report of the stage built with those bins.
        let times = irregular_times(300);
        let v = |t: f64| {
            [
                vec![t.sin(), t * t],
                vec![t.cos(), -t],
                vec![(2.0 * t).sin(), t],
            ]
        };
        let mut a = TimeBinnedStructure::at_first_spacings(vec![16.0, 4.0], 0.1, None).unwrap();
        assert!(a.report()["bins_pending"].is_object());
        let spacing = times[1] - times[0];
        let mut b =
            TimeBinnedStructure::new(vec![4.0 * spacing, 16.0 * spacing], 0.1, None).unwrap();
        for &t in &times {
            a.consume(&frame(t, v(t))).unwrap();
            b.consume(&frame(t, v(t))).unwrap();
        }
        assert_eq!(a.taus, b.taus);
        let (ra, rb) = (a.report(), b.report());
        assert_eq!(ra["bins_from_spacing"], json!(spacing));
        assert!(ra["bins_pending"].is_null());
        assert_eq!(ra["lags"].to_string(), rb["lags"].to_string());
        assert_eq!(ra["zeta"].to_string(), rb["zeta"].to_string());
        assert!(a.bins.iter().all(|b| b.pairs > 0));
        assert!(TimeBinnedStructure::at_first_spacings(vec![0.0], 0.1, None).is_err());
    }

    #[test]
    fn refuses_bad_lags_tolerance_and_times() {
        let err =
            |taus: Vec<f64>, tol: f64| TimeBinnedStructure::new(taus, tol, None).err().unwrap();
        assert!(err(vec![0.1, -1.0], 0.1).contains("-1"));
        assert!(err(vec![f64::NAN], 0.1).contains("NaN"));
        assert!(err(vec![], 0.1).contains("at least one"));
        assert!(err(vec![0.1], 1.5).contains("--lag-tolerance"));
        let mut s = TimeBinnedStructure::new(vec![0.1], 0.1, None).unwrap();
        s.consume(&frame(1.0, [vec![0.0], vec![0.0], vec![0.0]]))
            .unwrap();
        let e = s
            .consume(&frame(1.0, [vec![0.0], vec![0.0], vec![0.0]]))
            .unwrap_err();
        assert!(e.contains("must increase"), "{e}");
    }
}
