//! Mach-number control: with `eos.target_mach` and `eos.mach_control_until`, the
//! engine adjusts the reference sound speed c_s of the Tait EOS (eq 5) during the
//! spin-up so that the rms Mach number Ma = v′/c_s reaches its target, then freezes
//! it. The estimate v′_est = (ε0 L)^(1/3) that sets the initial c_s misses the
//! forced state's v′ by tens of per cent (and by more when particle noise inflates
//! it, docs/artificial-viscosity.md), which is why the paper's runs reached Ma 12.6 for a target of 10.
//!
//! Rule: over consecutive intervals of `mach_control_interval` T_D (T_D = L/(2v′_est))
//! the time average of v′² (mean velocity removed) is accumulated; at each interval's
//! end c_s ← √⟨v′²⟩_mem / Ma_target, where ⟨v′²⟩_mem is the time average over the
//! intervals of the last `mach_control_memory` T_D (the forced E_k of a 32³ box
//! swings by ±30% within a T_D: one interval's mean would freeze c_s on a swing);
//! each change is recorded (`schedule`). At t ≥ `mach_control_until` T_D a last
//! adjustment is made and c_s stays fixed from then on: the statistics window
//! (`stream --start auto`) opens only after that.
//! The controller is engine state (checkpointed, resumed exactly).

use serde::{Deserialize, Serialize};

/// One adjustment of c_s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adjustment {
    /// Time of the change.
    pub t: f64,
    /// √⟨v′²⟩ over the interval that ended then.
    pub v_rms: f64,
    /// c_s before and after.
    pub cs_before: f64,
    pub cs: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MachControl {
    pub target: f64,
    /// Interval length and end of the control, in simulation time.
    pub interval: f64,
    pub until: f64,
    /// The current c_s.
    pub cs: f64,
    /// Whether c_s may still change.
    pub active: bool,
    /// The averaging memory, in simulation time.
    pub memory: f64,
    window_start: f64,
    sum_v2_dt: f64,
    sum_dt: f64,
    /// (end time, Σ v′² dt, Σ dt) of the past intervals within the memory.
    past: Vec<(f64, f64, f64)>,
    pub schedule: Vec<Adjustment>,
}

impl MachControl {
    pub fn new(target: f64, interval: f64, until: f64, memory: f64, cs: f64) -> MachControl {
        // Sized once, so that the step loop never allocates (`tests/no_alloc.rs`).
        let slots = |span: f64| {
            ((span / interval).ceil() as usize)
                .saturating_add(2)
                .min(1 << 20)
        };
        MachControl {
            target,
            interval,
            until,
            cs,
            active: true,
            memory,
            past: Vec::with_capacity(slots(memory)),
            window_start: 0.0,
            sum_v2_dt: 0.0,
            sum_dt: 0.0,
            schedule: Vec::with_capacity(slots(until)),
        }
    }

    /// Accounts a step of length `dt` ending at `t` with mean-removed ⟨|v|²⟩ `v2`;
    /// returns the new c_s when it changes.
    pub fn after_step(&mut self, t: f64, dt: f64, v2: f64) -> Option<f64> {
        if !self.active {
            return None;
        }
        self.sum_v2_dt += v2 * dt;
        self.sum_dt += dt;
        let last = t >= self.until;
        if t - self.window_start < self.interval && !last {
            return None;
        }
        self.past.push((t, self.sum_v2_dt, self.sum_dt));
        // Keep the intervals that ended within the memory (the newest always).
        let keep_from = t - self.memory;
        let first = self
            .past
            .iter()
            .position(|&(end, _, _)| end > keep_from)
            .unwrap_or(self.past.len() - 1);
        self.past.drain(..first);
        let (s, d) = self
            .past
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.1, a.1 + p.2));
        let v_rms = (s / d).sqrt();
        self.window_start = t;
        self.sum_v2_dt = 0.0;
        self.sum_dt = 0.0;
        if last {
            self.active = false;
        }
        if !(v_rms > 0.0 && v_rms.is_finite()) {
            return None;
        }
        let cs = v_rms / self.target;
        self.schedule.push(Adjustment {
            t,
            v_rms,
            cs_before: self.cs,
            cs,
        });
        self.cs = cs;
        Some(cs)
    }
}
