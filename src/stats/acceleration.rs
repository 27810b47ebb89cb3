//! Acceleration statistics with the forcing subtracted (paper Sec. IV C, Figs. 4–7).
//!
//! The stage reads a′ = a^p + a^v, computed directly by the engine (never as a − F).
//! Per component c it accumulates the moments of a′_c about zero; the flatness is
//! F = ⟨a⁴⟩/⟨a²⟩², per component and pooled with each component normalised by its own
//! rms, F = (1/3) Σ_c ⟨a_c⁴⟩/⟨a_c²⟩² (3 for a Gaussian). The standard error comes from
//! batch means over frames. The forcing's own flatness is reported beside it (the
//! Kida–Orszag force is a sum of Gaussian fields: 3 on average).

use super::batch::BatchMeans;
use super::moments::PowerSums;
use crate::pipeline::{Frame, Needs, Stage};
use serde_json::{json, Value};

pub struct AccelerationStats {
    total: [PowerSums; 3],
    batch: [PowerSums; 3],
    forcing: [PowerSums; 3],
    in_batch: usize,
    frames: u64,
    errors: BatchMeans,
}

impl AccelerationStats {
    pub fn new(frames_per_batch: usize) -> Self {
        AccelerationStats {
            total: [PowerSums::with_shift(0.0); 3],
            batch: [PowerSums::with_shift(0.0); 3],
            forcing: [PowerSums::with_shift(0.0); 3],
            in_batch: 0,
            frames: 0,
            errors: BatchMeans::new(frames_per_batch),
        }
    }

    fn pooled(s: &[PowerSums; 3]) -> f64 {
        s.iter().map(|c| c.flatness_about_zero()).sum::<f64>() / 3.0
    }

    /// Pooled flatness of a′ so far.
    pub fn flatness(&self) -> f64 {
        Self::pooled(&self.total)
    }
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
        for c in 0..3 {
            for &a in &f.a[c] {
                self.total[c].add(a, 1.0);
                self.batch[c].add(a, 1.0);
            }
            for &a in &f.force[c] {
                self.forcing[c].add(a, 1.0);
            }
        }
        self.frames += 1;
        self.in_batch += 1;
        if self.in_batch == self.errors.frames_per_batch {
            self.errors.push(Self::pooled(&self.batch));
            self.batch = [PowerSums::with_shift(0.0); 3];
            self.in_batch = 0;
        }
        Ok(())
    }

    fn report(&self) -> Value {
        let per: Vec<f64> = self.total.iter().map(|c| c.flatness_about_zero()).collect();
        let rms: Vec<f64> = self.total.iter().map(|c| c.raw(2).sqrt()).collect();
        json!({
            "frames": self.frames,
            "flatness": self.flatness(),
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
