//! Density statistics (paper Sec. IV B, eqs 16–18, Fig. 3).
//!
//! s = ln(ρ/ρ0). Moments of s and of ρ/ρ0 are accumulated two ways: per mass (every
//! particle weight 1: particle averages are mass averages) and per volume (weight
//! m/ρ ∝ 1/ρ). For each: mean, variance σ², skewness, kurtosis (3 for a Gaussian).
//! The paper does not say which its skewness (0.833) is; all four are reported.
//! The lognormal parameter b of eq 18, σ² = ln(1 + b²M²), is reported with
//! M = the time average of the rms Mach number v′/c_s of the frames (v′ the 3D rms
//! velocity, mean removed) and σ² the per-volume variance of s (eq 17 is a
//! volume-weighted statement: ⟨s⟩_V = −σ²/2).

use super::batch::BatchMeans;
use super::merge::{same, Merge};
use super::moments::PowerSums;
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

/// PDF bins of s = ln(ρ/ρ0): width and half-range.
const S_BIN: f64 = 0.02;
const S_RANGE: f64 = 10.0;

#[derive(serde::Serialize, serde::Deserialize)]
pub struct DensityStats {
    /// Histograms of s, per mass and per volume (weights 1/ρ), and what fell outside.
    hist: [Vec<f64>; 2],
    outside: u64,
    s_mass: PowerSums,
    s_vol: PowerSums,
    r_mass: PowerSums,
    r_vol: PowerSums,
    mach_sum: f64,
    frames: u64,
    /// Batch means of the per-batch mean, variance, skewness and kurtosis of s, per mass
    /// and per volume, and of b.
    batch: [PowerSums; 2],
    batch_mach: f64,
    in_batch: usize,
    errors: [[BatchMeans; 4]; 2],
    b_errors: BatchMeans,
    frames_per_batch: usize,
}

impl Default for DensityStats {
    fn default() -> Self {
        let nb = (2.0 * S_RANGE / S_BIN) as usize;
        DensityStats {
            hist: [vec![0.0; nb], vec![0.0; nb]],
            outside: 0,
            s_mass: PowerSums::default(),
            s_vol: PowerSums::default(),
            r_mass: PowerSums::default(),
            r_vol: PowerSums::default(),
            mach_sum: 0.0,
            frames: 0,
            batch: [PowerSums::default(); 2],
            batch_mach: 0.0,
            in_batch: 0,
            errors: std::array::from_fn(|_| std::array::from_fn(|_| BatchMeans::new(20))),
            b_errors: BatchMeans::new(20),
            frames_per_batch: 20,
        }
    }
}

fn se4(e: &[BatchMeans; 4]) -> Value {
    json!({"mean": e[0].standard_error(), "variance": e[1].standard_error(), "skewness": e[2].standard_error(), "kurtosis": e[3].standard_error()})
}

fn summary(p: &PowerSums) -> Value {
    json!({"mean": p.mean(), "variance": p.variance(), "skewness": p.skewness(), "kurtosis": p.kurtosis()})
}

impl DensityStats {
    /// With `frames` per batch for the standard errors.
    pub fn with_batch(frames: usize) -> Self {
        let f = frames.max(1);
        DensityStats {
            errors: std::array::from_fn(|_| std::array::from_fn(|_| BatchMeans::new(f))),
            b_errors: BatchMeans::new(f),
            frames_per_batch: f,
            ..Default::default()
        }
    }

    /// b of eq 18 from the per-volume variance of s and the mean rms Mach number.
    pub fn b(&self) -> Option<f64> {
        let m = self.mach_sum / self.frames as f64;
        let s2 = self.s_vol.variance();
        (m > 0.0 && s2 > 0.0).then(|| ((s2.exp() - 1.0).sqrt()) / m)
    }

    pub fn ln_rho_per_mass(&self) -> &PowerSums {
        &self.s_mass
    }

    pub fn ln_rho_per_volume(&self) -> &PowerSums {
        &self.s_vol
    }
}

impl Stage for DensityStats {
    fn name(&self) -> &'static str {
        "density"
    }

    fn needs(&self) -> Needs {
        Needs {
            density: true,
            velocity: true,
            ..Needs::default()
        }
    }

    fn consume(&mut self, f: &Frame) -> Result<(), String> {
        if f.rho.is_empty() {
            return Err("frames carry no density".into());
        }
        // The accumulators as locals (registers, not reloaded through `self` after
        // each histogram store); the same additions in the same order.
        let (mut s_mass, mut s_vol, mut r_mass, mut r_vol) =
            (self.s_mass, self.s_vol, self.r_mass, self.r_vol);
        let [mut b_mass, mut b_vol] = self.batch;
        let [h_mass, h_vol] = &mut self.hist;
        let nb = h_mass.len().min(h_vol.len());
        let (h_mass, h_vol) = (&mut h_mass[..nb], &mut h_vol[..nb]);
        let mut outside = 0;
        for &rho in &f.rho {
            let x = rho / f.rho0;
            let s = x.ln();
            s_mass.add(s, 1.0);
            s_vol.add(s, 1.0 / x);
            b_mass.add(s, 1.0);
            b_vol.add(s, 1.0 / x);
            let b = ((s + S_RANGE) / S_BIN).floor();
            if b >= 0.0 && (b as usize) < nb {
                h_mass[b as usize] += 1.0;
                h_vol[b as usize] += 1.0 / x;
            } else {
                outside += 1;
            }
            r_mass.add(x, 1.0);
            r_vol.add(x, 1.0 / x);
        }
        (self.s_mass, self.s_vol, self.r_mass, self.r_vol) = (s_mass, s_vol, r_mass, r_vol);
        self.batch = [b_mass, b_vol];
        self.outside += outside;
        if !f.v[0].is_empty() && f.cs > 0.0 {
            let n = f.v[0].len() as f64;
            let mut v2 = 0.0;
            for c in 0..3 {
                let mean = f.v[c].iter().sum::<f64>() / n;
                v2 += f.v[c].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            }
            self.mach_sum += v2.sqrt() / f.cs;
            self.batch_mach += v2.sqrt() / f.cs;
        }
        self.frames += 1;
        self.in_batch += 1;
        if self.in_batch == self.frames_per_batch {
            let m = self.batch_mach / self.in_batch as f64;
            let s2 = self.batch[1].variance();
            if m > 0.0 && s2 > 0.0 {
                self.b_errors.push((s2.exp() - 1.0).sqrt() / m);
            }
            for w in 0..2 {
                let b = &self.batch[w];
                for (k, v) in [b.mean(), b.variance(), b.skewness(), b.kurtosis()]
                    .into_iter()
                    .enumerate()
                {
                    self.errors[w][k].push(v);
                }
                self.batch[w] = PowerSums::default();
            }
            self.batch_mach = 0.0;
            self.in_batch = 0;
        }
        Ok(())
    }

    crate::serde_persistence!();

    fn share(&self) -> Vec<u8> {
        self.save()
    }

    fn headlines(&self) -> &'static [&'static str] {
        &["/b", "/lognormal/sigma", "/ln_rho_per_volume/skewness"]
    }

    fn merge(&mut self, share: &[u8]) -> Result<(), String> {
        let o: DensityStats = crate::pipeline::load_state(self.name(), share)?;
        same("batch length", &self.frames_per_batch, &o.frames_per_batch)?;
        if self.frames == 0 {
            *self = o;
            return Ok(());
        }
        self.hist.merge(&o.hist)?;
        self.outside += o.outside;
        self.s_mass.merge(&o.s_mass);
        self.s_vol.merge(&o.s_vol);
        self.r_mass.merge(&o.r_mass);
        self.r_vol.merge(&o.r_vol);
        self.mach_sum += o.mach_sum;
        self.frames += o.frames;
        self.errors.merge(&o.errors)?;
        self.b_errors.merge(&o.b_errors)
    }

    fn report(&self) -> Value {
        let pdf = |h: &Vec<f64>| -> Value {
            let total: f64 = h.iter().sum();
            let (s, p): (Vec<f64>, Vec<f64>) = h
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0.0)
                .map(|(k, &c)| (-S_RANGE + (k as f64 + 0.5) * S_BIN, c / (total * S_BIN)))
                .unzip();
            json!({"s": s, "density": p, "bin_width": S_BIN})
        };
        // The lognormal fit of eqs 16–17: s Gaussian with the measured mean and σ
        // (the maximum-likelihood Gaussian), per volume.
        let lognormal = json!({
            "mean_s": self.s_vol.mean(),
            "sigma": self.s_vol.variance().sqrt(),
            "eq17_mean_s": -0.5 * self.s_vol.variance(),
        });
        json!({
            "frames": self.frames,
            "pdf_per_mass": pdf(&self.hist[0]),
            "pdf_per_volume": pdf(&self.hist[1]),
            "outside_range": self.outside,
            "lognormal": lognormal,
            "ln_rho_per_mass": summary(&self.s_mass),
            "ln_rho_per_volume": summary(&self.s_vol),
            "rho_per_mass": summary(&self.r_mass),
            "rho_per_volume": summary(&self.r_vol),
            "mach_rms_mean": if self.frames > 0 { Some(self.mach_sum / self.frames as f64) } else { None },
            "b": self.b(),
            "b_se": self.b_errors.standard_error(),
            "ln_rho_se": {
                "per_mass": se4(&self.errors[0]),
                "per_volume": se4(&self.errors[1]),
                "frames_per_batch": self.frames_per_batch,
            },
            "units": "s = ln(ρ/ρ0) dimensionless; b from σ² = ln(1 + b²M²), σ² per volume, M = ⟨v′/c_s⟩",
        })
    }
}
