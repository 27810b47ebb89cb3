//! Lagrangian velocity structure functions (paper eq 20) and local scaling exponents
//! (eq 19).
//!
//! S_p(τ) = ⟨|v(t + τ) − v(t)|^p⟩ for p = 1…6, per component and averaged over the
//! three, over every particle and every time origin t available; the signed
//! ⟨(δv)^p⟩ for odd p. Lags are whole numbers of frames; τ = lag × (frame spacing),
//! and the stage requires a fixed Δt (`time.fixed_dt`), since with an adaptive Δt a
//! lag in frames is not a fixed τ.
//!
//! History: layered rings of past frames, in f64, never averaged (averaging would
//! bias S_p for p > 2). Level ℓ keeps the last D + 1 frames whose index is a multiple
//! of 2^ℓ (D = the history depth); a lag L ≤ D is served exactly by level 0 from every
//! time origin; a longer lag by the first level with L ≤ D·2^ℓ, rounded to a multiple of
//! 2^ℓ (relative change ≤ 1/D; the lags used are reported), from every 2^ℓ-th time
//! origin only (fewer origins, same frames: no bias). Memory: levels × (D + 1) × 24 N
//! bytes (`history_bytes`), instead of (max lag + 1) × 24 N for one flat ring.
//!
//! ζ_p(τ) = d log S_p / d log S_2 (eq 19) by centred differences between the
//! neighbouring lags (one-sided at the first and last lag).
//!
//! The `structure-unforced` variant analyses w = v − ∫F dt instead of v: the white-noise
//! forcing adds random-walk increments to v, comparable to the flow's own near τ_η. The
//! integral is accumulated per particle as Σ F(frame) × (time since the previous frame),
//! with F the force at the end of each frame's step (exact for a force constant along
//! the step; first-order otherwise).

use super::batch::BatchMeans;
use super::merge::{agree, same, Merge};
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

pub const ORDERS: usize = 6;

/// Default history depth D (lags up to D frames are exact, from every origin).
pub const DEFAULT_DEPTH: usize = 64;

/// One layer of the history: frames whose index is a multiple of `stride`.
#[derive(serde::Serialize, serde::Deserialize)]
struct Level {
    stride: usize,
    slots: usize,
    ring: Vec<[Vec<f64>; 3]>,
    filled: usize,
    head: usize,
}

/// Σ|δ|^p for p = 1…6 and Σδ^p for p = 1, 3, 5 over δ = now − past (one component).
pub(crate) fn increment_sums(now: &[f64], past: &[f64]) -> ([f64; ORDERS], [f64; 3]) {
    let (mut a, mut sg) = ([0.0; ORDERS], [0.0; 3]);
    for (vn, vo) in now.iter().zip(past) {
        let d = vn - vo;
        let ad = d.abs();
        let d2 = d * d;
        let d3 = d2 * d;
        a[0] += ad;
        a[1] += d2;
        a[2] += d2 * ad;
        a[3] += d2 * d2;
        a[4] += d2 * d2 * ad;
        a[5] += d3 * d3;
        sg[0] += d;
        sg[1] += d3;
        sg[2] += d3 * d2;
    }
    (a, sg)
}

/// Advances the forcing integral ∫F dt by F × `since_last` and writes w = v − ∫F dt
/// into `signal` (buffers sized on the first call).
pub(crate) fn unforced_signal(
    integral: &mut [Vec<f64>; 3],
    signal: &mut [Vec<f64>; 3],
    f: &Frame,
    since_last: f64,
) -> Result<(), String> {
    let n = f.v[0].len();
    if f.force[0].len() != n {
        return Err("structure-unforced needs the forcing in the frames (a forced scene)".into());
    }
    if integral[0].len() != n {
        *integral = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        *signal = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    }
    for c in 0..3 {
        for i in 0..n {
            integral[c][i] += f.force[c][i] * since_last;
            signal[c][i] = f.v[c][i] - integral[c][i];
        }
    }
    Ok(())
}

/// The stage's name: `structure`, or `structure-unforced` for w = v − ∫F dt.
pub(crate) fn stage_name(unforced: bool) -> &'static str {
    if unforced {
        "structure-unforced"
    } else {
        "structure"
    }
}

/// The frame fields the stage reads: velocities, and the forcing when unforced.
pub(crate) fn stage_needs(unforced: bool) -> Needs {
    Needs {
        velocity: true,
        forcing: unforced,
        ..Needs::default()
    }
}

/// ζ_p at each of `k` lags by centred differences of ln S_p against ln S_2 between
/// the neighbouring lags (one-sided at the ends); `s(lag, p)` is None without samples.
pub(crate) fn local_exponents(
    k: usize,
    p: usize,
    s: impl Fn(usize, usize) -> Option<f64>,
) -> Vec<Option<f64>> {
    (0..k)
        .map(|i| {
            if k < 2 {
                return None;
            }
            let (a, b) = neighbours(i, k);
            let (sa, sb) = (s(a, p)?, s(b, p)?);
            let (s2a, s2b) = (s(a, 2)?, s(b, 2)?);
            let z = (sb.ln() - sa.ln()) / (s2b.ln() - s2a.ln());
            z.is_finite().then_some(z)
        })
        .collect()
}

/// The report's `zeta` entries: per order p, ζ_p at every lag and the batch-means
/// standard errors of the batches' own ζ_p.
pub(crate) fn zeta_json(
    zeta: impl Fn(usize) -> Vec<Option<f64>>,
    errors: &[[BatchMeans; ORDERS]],
) -> Vec<Value> {
    (1..=ORDERS)
        .map(|p| {
            let se: Vec<Option<f64>> = errors.iter().map(|e| e[p - 1].standard_error()).collect();
            json!({"p": p, "zeta": zeta(p), "zeta_se": se})
        })
        .collect()
}

/// The lags a centred difference at lag index i uses (one-sided at the ends).
pub(crate) fn neighbours(i: usize, k: usize) -> (usize, usize) {
    if i == 0 {
        (0, 1)
    } else if i == k - 1 {
        (k - 2, k - 1)
    } else {
        (i - 1, i + 1)
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
pub struct StructureFunctions {
    lags: Vec<usize>,
    requested: Vec<usize>,
    levels: Vec<Level>,
    /// For each lag: (level, lag in units of the level's stride).
    served: Vec<(usize, usize)>,
    frames_seen: usize,
    /// |δv|^p sums, [lag][component][p − 1].
    abs: Vec<[[f64; ORDERS]; 3]>,
    /// (δv)^p sums for p = 1, 3, 5, [lag][component][k].
    signed: Vec<[[f64; 3]; 3]>,
    count: Vec<u64>,
    /// Batch means: per lag, the current batch's Σ|δv|^p (component-summed) and count,
    /// and the batch values of S_p.
    batch_abs: Vec<[f64; ORDERS]>,
    batch_count: Vec<u64>,
    batch_errors: Vec<[BatchMeans; ORDERS]>,
    frames_per_batch: usize,
    in_batch: usize,
    /// Batch values of ζ_p per lag, [lag][p − 1].
    zeta_errors: Vec<[BatchMeans; ORDERS]>,
    dt: Option<f64>,
    frame_dt: Option<f64>,
    last_t: Option<f64>,
    tau_eta: Option<f64>,
    /// Analyse v − ∫F dt (the `structure-unforced` stage).
    subtract_forcing: bool,
    integral: [Vec<f64>; 3],
    signal: [Vec<f64>; 3],
    /// Particles per frame (0 before the first): the history's size.
    particles: usize,
}

type StructureConfig = (
    Vec<usize>,
    Vec<usize>,
    Vec<(usize, usize)>,
    Vec<(usize, usize)>,
    (usize, bool),
);

/// What a member shares for a merge: its configuration, to check, and its sums.
#[derive(serde::Serialize, serde::Deserialize)]
struct StructureShare {
    config: StructureConfig,
    tau_eta: Option<f64>,
    dt: Option<f64>,
    frame_dt: Option<f64>,
    particles: usize,
    frames_seen: usize,
    abs: Vec<[[f64; ORDERS]; 3]>,
    signed: Vec<[[f64; 3]; 3]>,
    count: Vec<u64>,
    batch_errors: Vec<[BatchMeans; ORDERS]>,
    zeta_errors: Vec<[BatchMeans; ORDERS]>,
}

impl StructureFunctions {
    /// The `structure-unforced` variant: structure functions of v − ∫F dt.
    pub fn unforced(lags: Vec<usize>, tau_eta: Option<f64>) -> Result<Self, String> {
        let mut s = Self::new(lags, tau_eta)?;
        s.subtract_forcing = true;
        Ok(s)
    }

    /// Frames per batch for the standard errors of S_p (default 20).
    pub fn set_batch(&mut self, frames: usize) {
        self.frames_per_batch = frames.max(1);
        for e in &mut self.batch_errors {
            *e = std::array::from_fn(|_| BatchMeans::new(self.frames_per_batch));
        }
        for e in &mut self.zeta_errors {
            *e = std::array::from_fn(|_| BatchMeans::new(self.frames_per_batch));
        }
    }

    /// Turns this stage into the `structure-unforced` variant.
    pub fn set_unforced(&mut self) {
        self.subtract_forcing = true;
    }

    /// `lags` in frames (sorted, deduplicated, each ≥ 1); `tau_eta` for τ/τ_η.
    pub fn new(lags: Vec<usize>, tau_eta: Option<f64>) -> Result<Self, String> {
        Self::with_depth(lags, tau_eta, DEFAULT_DEPTH)
    }

    /// With history depth `depth` (see the module header).
    pub fn with_depth(
        mut requested: Vec<usize>,
        tau_eta: Option<f64>,
        depth: usize,
    ) -> Result<Self, String> {
        requested.sort_unstable();
        requested.dedup();
        if requested.is_empty() || requested[0] == 0 {
            return Err("lags must be whole numbers of frames ≥ 1".into());
        }
        if depth == 0 {
            return Err("history depth must be ≥ 1".into());
        }
        let mut pairs: Vec<(usize, usize, usize)> = requested
            .iter()
            .map(|&l| {
                let mut lev = 0;
                while l > depth << lev {
                    lev += 1;
                }
                let stride = 1usize << lev;
                let m = ((l as f64 / stride as f64).round() as usize).max(1);
                (m * stride, lev, m)
            })
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        let nlev = pairs.iter().map(|p| p.1).max().unwrap_or(0) + 1;
        let levels = (0..nlev)
            .map(|l| Level {
                stride: 1 << l,
                slots: depth.min(requested[requested.len() - 1]) + 1,
                ring: Vec::new(),
                filled: 0,
                head: 0,
            })
            .collect();
        let lags: Vec<usize> = pairs.iter().map(|p| p.0).collect();
        let served = pairs.iter().map(|p| (p.1, p.2)).collect();
        let k = lags.len();
        Ok(StructureFunctions {
            lags,
            requested,
            levels,
            served,
            frames_seen: 0,
            abs: vec![[[0.0; ORDERS]; 3]; k],
            signed: vec![[[0.0; 3]; 3]; k],
            count: vec![0; k],
            batch_abs: vec![[0.0; ORDERS]; k],
            batch_count: vec![0; k],
            batch_errors: (0..k)
                .map(|_| std::array::from_fn(|_| BatchMeans::new(20)))
                .collect(),
            frames_per_batch: 20,
            in_batch: 0,
            zeta_errors: (0..k)
                .map(|_| std::array::from_fn(|_| BatchMeans::new(20)))
                .collect(),
            dt: None,
            frame_dt: None,
            last_t: None,
            tau_eta,
            subtract_forcing: false,
            integral: [vec![], vec![], vec![]],
            signal: [vec![], vec![], vec![]],
            particles: 0,
        })
    }

    /// What two members must share to merge: lags (requested and served), the
    /// history levels (stride, slots), the batch length and the signal.
    fn config(&self) -> StructureConfig {
        (
            self.lags.clone(),
            self.requested.clone(),
            self.served.clone(),
            self.levels.iter().map(|l| (l.stride, l.slots)).collect(),
            (self.frames_per_batch, self.subtract_forcing),
        )
    }

    /// Bytes of velocity history this stage will hold for `n` particles.
    pub fn history_bytes(&self, n: usize) -> usize {
        self.levels.iter().map(|l| l.slots * 3 * n * 8).sum()
    }

    /// S_p(lag) averaged over components (p = 1…6).
    pub fn s(&self, lag_index: usize, p: usize) -> f64 {
        let c = self.count[lag_index] as f64;
        (0..3).map(|k| self.abs[lag_index][k][p - 1]).sum::<f64>() / (3.0 * c)
    }

    pub fn lags(&self) -> &[usize] {
        &self.lags
    }

    fn zeta(&self, p: usize) -> Vec<Option<f64>> {
        local_exponents(self.lags.len(), p, |i, q| {
            (self.count[i] > 0).then(|| self.s(i, q))
        })
    }
}

impl Stage for StructureFunctions {
    fn name(&self) -> &'static str {
        stage_name(self.subtract_forcing)
    }

    fn needs(&self) -> Needs {
        stage_needs(self.subtract_forcing)
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        let n = f.v[0].len();
        if n == 0 {
            return Err("frames carry no velocity".into());
        }
        // Fixed Δt and fixed frame spacing.
        match self.dt {
            None => self.dt = Some(f.dt),
            Some(dt) if (f.dt - dt).abs() > 1e-9 * dt => {
                return Err(format!(
                    "structure functions need a fixed time step (set time.fixed_dt): Δt changed from {dt} to {} at step {}",
                    f.dt, f.step
                ))
            }
            _ => {}
        }
        if let Some(t0) = self.last_t {
            let gap = f.t - t0;
            match self.frame_dt {
                None => self.frame_dt = Some(gap),
                Some(g) if (gap - g).abs() > 1e-6 * g => {
                    return Err(format!(
                        "frames must be evenly spaced in time: {g} then {gap}"
                    ))
                }
                _ => {}
            }
        }
        let since_last = self.last_t.map(|t0| f.t - t0).unwrap_or(f.dt);
        self.last_t = Some(f.t);
        // The signal: v, or v − ∫F dt.
        let signal: &[Vec<f64>; 3] = if self.subtract_forcing {
            unforced_signal(&mut self.integral, &mut self.signal, f, since_last)?;
            &self.signal
        } else {
            &f.v
        };
        if self.levels[0].ring.is_empty() {
            self.particles = n;
            for lv in &mut self.levels {
                lv.ring = (0..lv.slots)
                    .map(|_| [vec![0.0; n], vec![0.0; n], vec![0.0; n]])
                    .collect();
            }
        }
        let k = self.frames_seen;
        self.frames_seen += 1;
        // Increments against the stored past frames, level by level.
        for (li, &(lev, m)) in self.served.iter().enumerate() {
            let lv = &self.levels[lev];
            if !k.is_multiple_of(lv.stride) || m > lv.filled {
                continue;
            }
            let past = &lv.ring[(lv.head + lv.slots - m) % lv.slots];
            for c in 0..3 {
                let (a, sg) = increment_sums(&signal[c], &past[c]);
                for p in 0..ORDERS {
                    self.abs[li][c][p] += a[p];
                    self.batch_abs[li][p] += a[p];
                }
                for q in 0..3 {
                    self.signed[li][c][q] += sg[q];
                }
            }
            self.count[li] += n as u64;
            self.batch_count[li] += 3 * n as u64;
        }
        self.in_batch += 1;
        if self.in_batch == self.frames_per_batch {
            // ζ_p of this batch alone, from its S_p (where every lag has samples).
            let nl = self.lags.len();
            if nl >= 2 && self.batch_count.iter().all(|&c| c > 0) {
                let sb =
                    |li: usize, p: usize| self.batch_abs[li][p - 1] / self.batch_count[li] as f64;
                for li in 0..nl {
                    let (a, b) = neighbours(li, nl);
                    for p in 1..=ORDERS {
                        let z = (sb(b, p).ln() - sb(a, p).ln()) / (sb(b, 2).ln() - sb(a, 2).ln());
                        self.zeta_errors[li][p - 1].push(z);
                    }
                }
            }
            for li in 0..self.lags.len() {
                if self.batch_count[li] > 0 {
                    for p in 0..ORDERS {
                        self.batch_errors[li][p]
                            .push(self.batch_abs[li][p] / self.batch_count[li] as f64);
                    }
                }
                self.batch_abs[li] = [0.0; ORDERS];
                self.batch_count[li] = 0;
            }
            self.in_batch = 0;
        }
        for lv in &mut self.levels {
            if k.is_multiple_of(lv.stride) {
                for c in 0..3 {
                    lv.ring[lv.head][c].copy_from_slice(&signal[c]);
                }
                lv.head = (lv.head + 1) % lv.slots;
                lv.filled = (lv.filled + 1).min(lv.slots - 1);
            }
        }
        Ok(())
    }

    crate::serde_persistence!();

    fn share(&self) -> Vec<u8> {
        crate::pipeline::save_state(&StructureShare {
            config: self.config(),
            tau_eta: self.tau_eta,
            dt: self.dt,
            frame_dt: self.frame_dt,
            particles: self.particles,
            frames_seen: self.frames_seen,
            abs: self.abs.clone(),
            signed: self.signed.clone(),
            count: self.count.clone(),
            batch_errors: self.batch_errors.clone(),
            zeta_errors: self.zeta_errors.clone(),
        })
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        let o: StructureShare = crate::pipeline::load_state(self.name(), share)?;
        same(
            "lags, history levels, batch length or signal",
            &self.config(),
            &o.config,
        )?;
        same("τ_η", &self.tau_eta, &o.tau_eta)?;
        // Lags in frames mean the same τ only with the same Δt and frame spacing.
        agree("time step Δt", &mut self.dt, &o.dt)?;
        agree("frame spacing", &mut self.frame_dt, &o.frame_dt)?;
        if self.particles == 0 {
            self.particles = o.particles;
        }
        self.frames_seen += o.frames_seen;
        self.abs.merge(&o.abs)?;
        self.signed.merge(&o.signed)?;
        self.count.merge(&o.count)?;
        self.batch_errors.merge(&o.batch_errors)?;
        self.zeta_errors.merge(&o.zeta_errors)
    }

    fn report(&self) -> Value {
        let spacing = self.frame_dt;
        let lags: Vec<Value> = self
            .lags
            .iter()
            .enumerate()
            .map(|(i, &lag)| {
                let tau = spacing.map(|s| s * lag as f64);
                let c = self.count[i] as f64;
                let sp: Vec<Option<f64>> = (1..=ORDERS).map(|p| (c > 0.0).then(|| self.s(i, p))).collect();
                let s2c: Vec<Option<f64>> = (0..3).map(|k| (c > 0.0).then(|| self.abs[i][k][1] / c)).collect();
                let signed: Vec<Option<f64>> = (0..3)
                    .map(|q| (c > 0.0).then(|| (0..3).map(|k| self.signed[i][k][q]).sum::<f64>() / (3.0 * c)))
                    .collect();
                let per_component: Vec<Vec<Option<f64>>> = (0..3)
                    .map(|k| (0..ORDERS).map(|p| (c > 0.0).then(|| self.abs[i][k][p] / c)).collect())
                    .collect();
                let (lev, _) = self.served[i];
                json!({
                    "lag_frames": lag,
                    "origin_every_frames": self.levels[lev].stride,
                    "tau": tau,
                    "tau_over_tau_eta": match (tau, self.tau_eta) { (Some(t), Some(e)) => Some(t / e), _ => None },
                    "samples": self.count[i],
                    "S": sp,
                    "S_se": self.batch_errors[i].iter().map(|e| e.standard_error()).collect::<Vec<_>>(),
                    "S2_components": s2c,
                    "S3_signed": signed[1],
                    "S_signed_odd": signed,
                    "S_components": per_component,
                })
            })
            .collect();
        let zeta = zeta_json(|p| self.zeta(p), &self.zeta_errors);
        json!({
            "lags": lags,
            "zeta": zeta,
            "history_bytes": self.history_bytes(self.particles),
            "history_levels": self.levels.len(),
            "history_depth": self.levels.first().map(|l| l.slots - 1),
            "lags_requested": self.requested,
            "units": "S_p in (box units/time)^p, averaged over components; tau in time units; zeta by centred differences of log S_p against log S_2",
        })
    }
}
