//! What calibrated a resolved scene before it ran: the pilot run that set c_s for a
//! target Mach number (`drivers/pilot.rs`) and the probe that fixed Δt for a stream
//! of an adaptive scene (`drivers/dt_probe.rs`). Plain records, kept in the scene and
//! written in headers and run directories; the drivers that measure them import
//! this file, never the reverse.

use serde::{Deserialize, Serialize};

/// The pilot run's measurement and the sound speed it chose.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PilotReport {
    pub n: usize,
    pub t_end: f64,
    pub steps: u64,
    /// v′ estimate before the pilot, (ε0 L)^(1/3).
    pub v_rms_estimate: f64,
    /// v′ averaged over the second half of the pilot.
    pub v_rms_pilot: f64,
    /// The sound speed the run then uses.
    pub cs: f64,
}

/// What the Mach pilot measured and the control target it chose (`eos.mach_pilot`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MachPilot {
    /// Particles per side of the pilot.
    pub n: usize,
    pub steps: u64,
    /// The fixed Δt it shared with the run.
    pub fixed_dt: f64,
    /// The window it averaged over: from the Mach control's freeze to the run's end.
    pub window: [f64; 2],
    /// Its mean Ma = v′/c_s over the window (time-weighted), with the scene's target.
    pub mach_window: f64,
    /// The scene's target Ma.
    pub target: f64,
    /// The run's control target, target²/mach_window: the window mean over the
    /// spin-up's control value is a property of the forcing history (see
    /// `drivers/pilot.rs`), so this aims the window at the target.
    pub control_target: f64,
    /// Pilots run: 1 for a single run, K for an ensemble's (its members' seeds in
    /// lock step with one shared control; mach_window is their mean). 1 in run
    /// directories written before it was recorded.
    #[serde(default = "one")]
    pub members: usize,
}

fn one() -> usize {
    1
}

/// What the probe measured and chose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DtProbe {
    /// The fixed Δt chosen: `factor` × `min_adaptive_dt`.
    pub fixed_dt: f64,
    /// The smallest adaptive Δt over t ∈ [t_until/2, t_until].
    pub min_adaptive_dt: f64,
    pub factor: f64,
    /// End of the probe (a quarter of the run).
    pub t_until: f64,
    pub steps: u64,
    /// The mean adaptive Δt over the probe's second half (its span over its steps):
    /// what the run would step at without the fixed Δt.
    pub mean_adaptive_dt: f64,
}

impl DtProbe {
    /// The run's steps at the fixed Δt over its steps at the adaptive one, estimated
    /// from the probe's second half (≥ 1/factor = 2 by construction).
    pub fn steps_ratio(&self) -> f64 {
        self.mean_adaptive_dt / self.fixed_dt
    }
}
