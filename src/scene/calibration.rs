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

/// What the probe measured and chose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DtProbe {
    /// The fixed Δt chosen: `factor` × `min_adaptive_dt`.
    pub fixed_dt: f64,
    /// The smallest adaptive Δt over t ∈ [t_until/2, t_until].
    pub min_adaptive_dt: f64,
    pub factor: f64,
    /// End of the probe (a quarter of the run).
    pub t_until: f64,
    pub steps: u64,
}
