//! Acceleration statistics with the forcing subtracted (paper Sec. IV C, Figs. 4–7).
//!
//! The stage reads a′ = a^p + a^v, computed directly by the engine (never as a − F).
//! Per component c it accumulates the moments of a′_c about zero; the flatness is
//! F = ⟨a⁴⟩/⟨a²⟩², per component and pooled with each component normalised by its own
//! rms, F = (1/3) Σ_c ⟨a_c⁴⟩/⟨a_c²⟩² (3 for a Gaussian). The standard error comes from
//! batch means over frames. The forcing's own flatness is reported beside it (the
//! Kida–Orszag force is a sum of Gaussian fields: 3 on average).
//!
//! PDF: each component is binned (width 0.01 in units of s_c, the rms of the first
//! frame rounded up to a power of two, over ±400 s_c: bins of 0.01–0.02 rms; the
//! power of two lets histograms of ensemble members, `stats/merge.rs`, meet at a
//! common scale by whole doublings, exactly). A frame with a sample beyond the range doubles it first,
//! merging bins pairwise (exact for the counts, half the resolution), as often as
//! needed — so a run whose statistics start from rest, where the first frame's rms is
//! tiny, loses nothing; only non-finite samples are counted in `outside_range`. At report time every bin is re-expressed in units of the
//! component's current rms, ã = a/σ_c, and the three components are pooled into bins
//! of width 0.05 (`pdf`: bin centres and densities). The La Porta form is fitted to the
//! pooled counts by maximum likelihood (`laporta`: β, σ, γ and its flatness integrated
//! over all a, `flatness_fit`), as the paper does; its standard error comes from fits
//! of consecutive batches of 5 × `batch` frames (`flatness_fit_se`), and
//! `flatness_fit_beyond_data` is the share of the fitted ⟨a⁴⟩ from beyond the largest
//! |ã| observed (near 1: the fitted flatness extrapolates the tails). A fit whose data
//! do not constrain its flatness (more than half of the fitted ⟨a⁴⟩ beyond the data,
//! or a likelihood curvature that is singular or not positive definite:
//! `laporta::fit_judged`) reports `flatness_fit` null with the reason in
//! `flatness_fit_note`, never a number; batch fits that are not constrained are left
//! out of `flatness_fit_se` and counted in `flatness_fit_batches_unconstrained`.

use super::batch::BatchMeans;
use super::laporta;
use super::merge::{same, Merge};
use super::moments::PowerSums;
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

const BIN: f64 = 0.01;
const HALF_RANGE: f64 = 400.0;
const OUT_BIN: f64 = 0.05;
/// Error batches per fit batch for the error of the fitted flatness.
const FIT_BATCHES: usize = 5;

#[derive(serde::Serialize, serde::Deserialize)]
pub struct AccelerationStats {
    /// Per-component histogram in units of `scale[c]` (a power of two: the first
    /// frame's rms rounded up, doubled as the range widens).
    hist: [Vec<u64>; 3],
    scale: [f64; 3],
    outside: u64,
    total: [PowerSums; 3],
    batch: [PowerSums; 3],
    /// Fit batches (FIT_BATCHES × the error batch): their own histograms and sums,
    /// fitted when full; the spread of the fitted flatness gives its error.
    fit_hist: [Vec<u64>; 3],
    fit_sums: [PowerSums; 3],
    fit_frames: usize,
    fit_errors: BatchMeans,
    /// Batch fits left out of `fit_errors`: their data did not constrain the flatness.
    fit_unconstrained: u64,
    forcing: [PowerSums; 3],
    in_batch: usize,
    frames: u64,
    errors: BatchMeans,
}

impl AccelerationStats {
    pub fn new(frames_per_batch: usize) -> Self {
        AccelerationStats {
            hist: [0, 1, 2].map(|_| Vec::new()),
            scale: [0.0; 3],
            outside: 0,
            total: [PowerSums::with_shift(0.0); 3],
            batch: [PowerSums::with_shift(0.0); 3],
            fit_hist: [0, 1, 2].map(|_| Vec::new()),
            fit_sums: [PowerSums::with_shift(0.0); 3],
            fit_frames: 0,
            fit_errors: BatchMeans::new(FIT_BATCHES * frames_per_batch),
            fit_unconstrained: 0,
            forcing: [PowerSums::with_shift(0.0); 3],
            in_batch: 0,
            frames: 0,
            errors: BatchMeans::new(frames_per_batch),
        }
    }

    fn pooled(s: &[PowerSums; 3]) -> f64 {
        s.iter().map(|c| c.flatness_about_zero()).sum::<f64>() / 3.0
    }

    /// The pooled PDF of ã = a/σ_c: (bin centres, counts), bins of width `OUT_BIN`.
    pub fn pooled_pdf(&self) -> (Vec<f64>, Vec<f64>) {
        pool(&self.hist, &self.total, &self.scale)
    }

    /// The La Porta fit to the pooled PDF.
    pub fn laporta(&self) -> Option<laporta::LaPorta> {
        let (c, n) = self.pooled_pdf();
        laporta::fit(&c, &n, OUT_BIN)
    }

    /// Pooled flatness of a′ so far.
    pub fn flatness(&self) -> f64 {
        Self::pooled(&self.total)
    }
}

/// Doubles a symmetric histogram's range in place: new bin j (of nb, nb divisible by
/// 4) holds old bins 2j − nb/2 and 2j − nb/2 + 1; the outer quarters start empty.
fn widen(h: &mut [u64]) {
    let nb = h.len();
    debug_assert_eq!(nb % 4, 0);
    let merged: Vec<u64> = (0..nb / 2).map(|k| h[2 * k] + h[2 * k + 1]).collect();
    h.iter_mut().for_each(|x| *x = 0);
    h[nb / 4..nb / 4 + nb / 2].copy_from_slice(&merged);
}

/// Pools per-component histograms (in units of `scale`) into bins of ã = a/σ_c.
fn pool(hist: &[Vec<u64>; 3], sums: &[PowerSums; 3], scale: &[f64; 3]) -> (Vec<f64>, Vec<f64>) {
    let nb = (2.0 * HALF_RANGE / OUT_BIN).ceil() as usize;
    let mut out = vec![0.0f64; nb];
    for c in 0..3 {
        let sigma = sums[c].raw(2).sqrt();
        if hist[c].is_empty() || sigma <= 0.0 {
            continue;
        }
        for (b, &n) in hist[c].iter().enumerate() {
            if n == 0 {
                continue;
            }
            let a = (-HALF_RANGE + (b as f64 + 0.5) * BIN) * scale[c] / sigma;
            let k = ((a + HALF_RANGE) / OUT_BIN).floor();
            if k >= 0.0 && (k as usize) < nb {
                out[k as usize] += n as f64;
            }
        }
    }
    out.iter()
        .enumerate()
        .filter(|(_, &n)| n > 0.0)
        .map(|(k, &n)| (-HALF_RANGE + (k as f64 + 0.5) * OUT_BIN, n))
        .unzip()
}

impl Stage for AccelerationStats {
    fn name(&self) -> &'static str {
        "acceleration"
    }

    fn needs(&self) -> Needs {
        Needs {
            acceleration: true,
            forcing: true,
            ..Needs::default()
        }
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        if f.a[0].is_empty() {
            return Err("frames carry no acceleration".into());
        }
        let nb = (2.0 * HALF_RANGE / BIN) as usize;
        for c in 0..3 {
            if self.hist[c].is_empty() {
                let n = f.a[c].len() as f64;
                let rms = (f.a[c].iter().map(|a| a * a).sum::<f64>() / n).sqrt();
                self.scale[c] = if rms > 0.0 && rms.is_finite() {
                    2f64.powi(rms.log2().ceil() as i32)
                } else {
                    1.0
                };
                self.hist[c] = vec![0; nb];
                self.fit_hist[c] = vec![0; nb];
            }
            let max_abs = f.a[c]
                .iter()
                .filter(|a| a.is_finite())
                .fold(0.0f64, |m, a| m.max(a.abs()));
            while max_abs >= 0.999 * HALF_RANGE * self.scale[c] {
                widen(&mut self.hist[c]);
                widen(&mut self.fit_hist[c]);
                self.scale[c] *= 2.0;
            }
            let inv = 1.0 / (self.scale[c] * BIN);
            // The accumulators as locals, so that they live in registers through the
            // loop (through `self` the compiler must assume the histogram stores may
            // alias them and reloads them per particle); the same additions in the
            // same order, so bit for bit the same sums.
            let (mut total, mut batch, mut fit) = (self.total[c], self.batch[c], self.fit_sums[c]);
            let (hist, fit_hist) = (&mut self.hist[c][..nb], &mut self.fit_hist[c][..nb]);
            let mut outside = 0;
            for &a in &f.a[c] {
                total.add(a, 1.0);
                batch.add(a, 1.0);
                let b = (a * inv + HALF_RANGE / BIN).floor();
                fit.add(a, 1.0);
                if b >= 0.0 && (b as usize) < nb {
                    hist[b as usize] += 1;
                    fit_hist[b as usize] += 1;
                } else {
                    outside += 1;
                }
            }
            (self.total[c], self.batch[c], self.fit_sums[c]) = (total, batch, fit);
            self.outside += outside;
            for &a in &f.force[c] {
                self.forcing[c].add(a, 1.0);
            }
        }
        self.frames += 1;
        self.fit_frames += 1;
        if self.fit_frames == self.fit_errors.frames_per_batch {
            let (c, n) = pool(&self.fit_hist, &self.fit_sums, &self.scale);
            match laporta::fit_judged(&c, &n, OUT_BIN).map(|j| j.flatness()) {
                Some(Some(f)) => self.fit_errors.push(f),
                _ => self.fit_unconstrained += 1,
            }
            for h in &mut self.fit_hist {
                h.iter_mut().for_each(|x| *x = 0);
            }
            self.fit_sums = [PowerSums::with_shift(0.0); 3];
            self.fit_frames = 0;
        }
        self.in_batch += 1;
        if self.in_batch == self.errors.frames_per_batch {
            self.errors.push(Self::pooled(&self.batch));
            self.batch = [PowerSums::with_shift(0.0); 3];
            self.in_batch = 0;
        }
        Ok(())
    }

    crate::serde_persistence!();

    fn share(&self) -> Vec<u8> {
        crate::pipeline::save_state(&(
            &self.hist,
            &self.scale,
            &self.outside,
            &self.total,
            &self.forcing,
            &self.frames,
            &self.errors,
            &self.fit_errors,
            &self.fit_unconstrained,
        ))
    }

    fn headlines(&self) -> &'static [&'static str] {
        &["/flatness", "/flatness_fit"]
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        type Share = (
            [Vec<u64>; 3],
            [f64; 3],
            u64,
            [PowerSums; 3],
            [PowerSums; 3],
            u64,
            BatchMeans,
            BatchMeans,
            u64,
        );
        let (
            mut hist,
            mut scale,
            outside,
            total,
            forcing,
            frames,
            errors,
            fit_errors,
            unconstrained,
        ): Share = crate::pipeline::load_state(self.name(), share)?;
        same(
            "batch length",
            &self.errors.frames_per_batch,
            &errors.frames_per_batch,
        )?;
        if frames == 0 {
            return Ok(());
        }
        if self.frames == 0 {
            // A freshly built stage takes the member's accumulators as they are.
            self.hist = hist;
            self.scale = scale;
            self.fit_hist = self.hist.clone().map(|h| vec![0; h.len()]);
        } else {
            for c in 0..3 {
                // Both scales are powers of two: widen the finer one to the coarser.
                let ratio = (scale[c] / self.scale[c]).log2();
                if ratio.fract() != 0.0 || hist[c].len() != self.hist[c].len() {
                    return Err(format!(
                        "acceleration histograms of scales {} and {} do not merge (not a power of two apart)",
                        self.scale[c], scale[c]
                    ));
                }
                while self.scale[c] < scale[c] {
                    widen(&mut self.hist[c]);
                    widen(&mut self.fit_hist[c]);
                    self.scale[c] *= 2.0;
                }
                while scale[c] < self.scale[c] {
                    widen(&mut hist[c]);
                    scale[c] *= 2.0;
                }
            }
            self.hist.merge(&hist)?;
        }
        self.outside += outside;
        self.total.merge(&total)?;
        self.forcing.merge(&forcing)?;
        self.frames += frames;
        self.errors.merge(&errors)?;
        self.fit_unconstrained += unconstrained;
        self.fit_errors.merge(&fit_errors)
    }

    fn report(&self) -> Value {
        let per: Vec<f64> = self.total.iter().map(|c| c.flatness_about_zero()).collect();
        let rms: Vec<f64> = self.total.iter().map(|c| c.raw(2).sqrt()).collect();
        let (centres, counts) = self.pooled_pdf();
        let total: f64 = counts.iter().sum();
        let judged = laporta::fit_judged(&centres, &counts, OUT_BIN);
        let fit = judged.as_ref().map(|j| j.fit);
        let fit_note = match &judged {
            None => Some("no fit: too few samples".to_string()),
            Some(j) => j.unconstrained.clone(),
        };
        let fit_se_note = (self.fit_errors.batches() < 2).then(|| {
            format!(
                "{} batch fits constrained ({} not), fewer than 2: no error",
                self.fit_errors.batches(),
                self.fit_unconstrained
            )
        });
        json!({
            "frames": self.frames,
            "flatness": self.flatness(),
            "pdf": {
                "a_over_rms": centres,
                "density": counts.iter().map(|n| n / (total * OUT_BIN)).collect::<Vec<_>>(),
                "bin_width": OUT_BIN,
            },
            "outside_range": self.outside,
            "laporta": fit,
            "flatness_fit": judged.as_ref().and_then(|j| j.flatness()),
            "flatness_fit_note": fit_note,
            "flatness_fit_beyond_data": judged.as_ref().map(|j| j.beyond_data),
            "flatness_fit_se": self.fit_errors.standard_error(),
            "flatness_fit_se_note": fit_se_note,
            "flatness_fit_batches_unconstrained": self.fit_unconstrained,
            "flatness_fit_se_frames_per_batch": self.fit_errors.frames_per_batch,
            "flatness_se": self.errors.standard_error(),
            "flatness_se_batches": self.errors.batches(),
            "flatness_se_frames_per_batch": self.errors.frames_per_batch,
            "flatness_components": per,
            "rms_components": rms,
            "forcing_flatness": if self.forcing[0].w > 0.0 { Some(Self::pooled(&self.forcing)) } else { None },
            "units": "flatness dimensionless; rms in box units per time²",
        })
    }
}
