//! Lagrangian velocity structure functions (paper eq 20) and local scaling exponents
//! (eq 19).
//!
//! S_p(τ) = ⟨|v(t + τ) − v(t)|^p⟩ for p = 1…6, per component and averaged over the
//! three, over every particle and every time origin t available; the signed
//! ⟨(δv)^p⟩ for odd p. Lags are whole numbers of frames; τ = lag × (frame spacing),
//! and the stage requires a fixed Δt (`time.fixed_dt`), since with an adaptive Δt a
//! lag in frames is not a fixed τ. The velocity history is a ring of the last
//! max(lag) + 1 frames, in f64, never averaged (averaging would bias S_p for p > 2);
//! its size is reported (`history_bytes`).
//!
//! ζ_p(τ) = d log S_p / d log S_2 (eq 19) by centred differences between the
//! neighbouring lags (one-sided at the first and last lag).
//!
//! The `structure-unforced` variant analyses w = v − ∫F dt instead of v: the white-noise
//! forcing adds random-walk increments to v, comparable to the flow's own near τ_η. The
//! integral is accumulated per particle as Σ F(frame) × (time since the previous frame),
//! with F the force at the end of each frame's step (exact for a force constant along
//! the step; first-order otherwise).

use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

pub const ORDERS: usize = 6;

pub struct StructureFunctions {
    lags: Vec<usize>,
    depth: usize,
    /// Ring of past velocity frames (component-major), `depth` slots.
    ring: Vec<[Vec<f64>; 3]>,
    filled: usize,
    head: usize,
    /// |δv|^p sums, [lag][component][p − 1].
    abs: Vec<[[f64; ORDERS]; 3]>,
    /// (δv)^p sums for p = 1, 3, 5, [lag][component][k].
    signed: Vec<[[f64; 3]; 3]>,
    count: Vec<u64>,
    dt: Option<f64>,
    frame_dt: Option<f64>,
    last_t: Option<f64>,
    tau_eta: Option<f64>,
    /// Analyse v − ∫F dt (the `structure-unforced` stage).
    subtract_forcing: bool,
    integral: [Vec<f64>; 3],
    signal: [Vec<f64>; 3],
}

impl StructureFunctions {
    /// The `structure-unforced` variant: structure functions of v − ∫F dt.
    pub fn unforced(lags: Vec<usize>, tau_eta: Option<f64>) -> Result<Self, String> {
        let mut s = Self::new(lags, tau_eta)?;
        s.subtract_forcing = true;
        Ok(s)
    }

    /// `lags` in frames (sorted, deduplicated, each ≥ 1); `tau_eta` for τ/τ_η.
    pub fn new(mut lags: Vec<usize>, tau_eta: Option<f64>) -> Result<Self, String> {
        lags.sort_unstable();
        lags.dedup();
        if lags.is_empty() || lags[0] == 0 {
            return Err("lags must be whole numbers of frames ≥ 1".into());
        }
        let depth = lags[lags.len() - 1] + 1;
        let k = lags.len();
        Ok(StructureFunctions {
            lags,
            depth,
            ring: Vec::new(),
            filled: 0,
            head: 0,
            abs: vec![[[0.0; ORDERS]; 3]; k],
            signed: vec![[[0.0; 3]; 3]; k],
            count: vec![0; k],
            dt: None,
            frame_dt: None,
            last_t: None,
            tau_eta,
            subtract_forcing: false,
            integral: [vec![], vec![], vec![]],
            signal: [vec![], vec![], vec![]],
        })
    }

    /// Bytes of velocity history for `n` particles and these lags.
    pub fn history_bytes_for(n: usize, max_lag: usize) -> usize {
        (max_lag + 1) * 3 * n * 8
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
        let k = self.lags.len();
        (0..k)
            .map(|i| {
                if k < 2 {
                    return None;
                }
                let (a, b) = if i == 0 {
                    (0, 1)
                } else if i == k - 1 {
                    (k - 2, k - 1)
                } else {
                    (i - 1, i + 1)
                };
                if self.count[a] == 0 || self.count[b] == 0 {
                    return None;
                }
                let num = self.s(b, p).ln() - self.s(a, p).ln();
                let den = self.s(b, 2).ln() - self.s(a, 2).ln();
                let z = num / den;
                z.is_finite().then_some(z)
            })
            .collect()
    }
}

impl Stage for StructureFunctions {
    fn name(&self) -> &'static str {
        if self.subtract_forcing {
            "structure-unforced"
        } else {
            "structure"
        }
    }

    fn needs(&self) -> Needs {
        Needs {
            velocity: true,
            forcing: self.subtract_forcing,
            ..Needs::default()
        }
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
            if f.force[0].len() != n {
                return Err(
                    "structure-unforced needs the forcing in the frames (a forced scene)".into(),
                );
            }
            if self.integral[0].is_empty() {
                self.integral = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
                self.signal = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            }
            for c in 0..3 {
                for i in 0..n {
                    self.integral[c][i] += f.force[c][i] * since_last;
                    self.signal[c][i] = f.v[c][i] - self.integral[c][i];
                }
            }
            &self.signal
        } else {
            &f.v
        };
        if self.ring.is_empty() {
            self.ring = (0..self.depth)
                .map(|_| [vec![0.0; n], vec![0.0; n], vec![0.0; n]])
                .collect();
        }
        // Increments against the stored past frames.
        for (li, &lag) in self.lags.iter().enumerate() {
            if lag > self.filled {
                continue;
            }
            let past = &self.ring[(self.head + self.depth - lag) % self.depth];
            for c in 0..3 {
                let (mut a, mut sg) = ([0.0; ORDERS], [0.0; 3]);
                for (vn, vo) in signal[c].iter().zip(&past[c]) {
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
                for p in 0..ORDERS {
                    self.abs[li][c][p] += a[p];
                }
                for k in 0..3 {
                    self.signed[li][c][k] += sg[k];
                }
            }
            self.count[li] += n as u64;
        }
        for c in 0..3 {
            self.ring[self.head][c].copy_from_slice(&signal[c]);
        }
        self.head = (self.head + 1) % self.depth;
        self.filled = (self.filled + 1).min(self.depth - 1);
        Ok(())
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
                let s3signed: Option<f64> = (c > 0.0).then(|| (0..3).map(|k| self.signed[i][k][1]).sum::<f64>() / (3.0 * c));
                json!({
                    "lag_frames": lag,
                    "tau": tau,
                    "tau_over_tau_eta": match (tau, self.tau_eta) { (Some(t), Some(e)) => Some(t / e), _ => None },
                    "samples": self.count[i],
                    "S": sp,
                    "S2_components": s2c,
                    "S3_signed": s3signed,
                })
            })
            .collect();
        let zeta: Vec<Value> = (1..=ORDERS)
            .map(|p| json!({"p": p, "zeta": self.zeta(p)}))
            .collect();
        json!({
            "lags": lags,
            "zeta": zeta,
            "history_bytes": self.ring.iter().map(|r| 24 * r[0].len()).sum::<usize>(),
            "units": "S_p in (box units/time)^p, averaged over components; tau in time units; zeta by centred differences of log S_p against log S_2",
        })
    }
}
