//! The stationarity gate of a scene's stream: which frames reach the stages.

use super::options::StreamOptions;
use super::records::emit;
use crate::io::checkpoint::DriverState;
use crate::scene::Resolved;
use crate::sph::engine::Simulation;
use crate::stats::stationarity::StationarityDetector;
use serde_json::json;
use std::io::{self, Write};

/// The stationarity gate: with `--start auto`, frames reach the stages only once
/// the detector (`stats/stationarity.rs`) finds the flow stationary, and never while
/// the Mach control still adjusts c_s; otherwise from `--start` on.
pub(super) struct Gate {
    auto: bool,
    start: f64,
    pub(super) detector: StationarityDetector,
    pub(super) started: Option<f64>,
}

impl Gate {
    pub(super) fn new(opts: &StreamOptions, driver: &DriverState) -> Self {
        let mut detector = StationarityDetector::new(5 * opts.batch);
        detector.set_state(driver.detector);
        Gate {
            auto: opts.start_auto,
            start: opts.start,
            detector,
            started: driver.started,
        }
    }

    /// Whether the frame of this step goes to the stages; announces the opening of
    /// an automatic window with a notice.
    pub(super) fn admit(
        &mut self,
        sim: &Simulation,
        cfg: &Resolved,
        out: &mut dyn Write,
    ) -> io::Result<bool> {
        if self.auto && self.started.is_none() {
            // The window opens only once c_s is frozen (Mach control, `mach_control.rs`).
            if sim.mach_control_active() {
                return Ok(false);
            }
            let b = &sim.budget;
            let dissipated = -b.viscous_work + b.av_dissipated;
            let rate = cfg
                .forcing
                .map(|(fc, fr)| (fc + fr) * sim.p.mass * sim.p.n as f64);
            let Some(t) = self
                .detector
                .push(sim.t, sim.e_kin_per_mass(), rate, dissipated)
            else {
                return Ok(false);
            };
            self.started = Some(t);
            let bal = self.detector.last_balance();
            emit(
                out,
                &json!({"record": "notice", "message": format!("flow stationary at t = {t} (E_k steady within 5%, dissipated/injected = {}): statistics start", bal.map_or("– (unforced)".into(), |b| format!("{b:.3}"))), "t": t, "dissipated_over_injected": bal.filter(|b| b.is_finite())}),
            )?;
        }
        Ok(sim.t >= self.start)
    }

    /// When the statistics started (None: an automatic window that never opened).
    pub(super) fn started_at(&self) -> Option<f64> {
        self.started
            .or(if self.auto { None } else { Some(self.start) })
    }
}
