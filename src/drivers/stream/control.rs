//! What a stream does besides statistics: the stop flag, the run directory (with
//! the checkpoint to resume from) and the progress bar; and the checkpoint writer.

use super::records::Sink;
use crate::drivers::rundir::{RunDir, RunSpec};
use crate::io::checkpoint::{self, DriverState, Header, Payload};
use crate::pipeline::Pipeline;
use crate::sph::engine::Simulation;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// A run directory's part of a stream.
pub struct DirControl {
    pub dir: RunDir,
    pub spec: RunSpec,
    pub fingerprint: String,
    /// The checkpoint to continue from (`sphturb resume`).
    pub resume: Option<Payload>,
    /// A line for the stats file saying what the resume dropped or changed.
    pub resume_notice: Option<String>,
}

/// What a stream does besides computing statistics.
#[derive(Default)]
pub struct Control {
    /// Set by SIGINT/SIGTERM: stop after the current step (checkpoint first).
    pub stop: Option<Arc<AtomicBool>>,
    pub dir: Option<DirControl>,
    /// Draw a progress bar on stderr (when it is a terminal).
    pub progress: bool,
}

/// The engine's part of a checkpoint: its bytes and the step and time they hold.
pub(super) struct EngineState {
    pub bytes: Vec<u8>,
    pub step: u64,
    pub t: f64,
}

impl EngineState {
    /// One simulation's state ([`Simulation::save`]).
    pub fn of(sim: &Simulation) -> EngineState {
        EngineState {
            bytes: sim.save(),
            step: sim.step,
            t: sim.t,
        }
    }
}

/// Saves the engine, the (drained) stages and the driver's state; the stats written
/// so far are made durable first, so the offset the checkpoint records is on disk.
pub(super) fn write_checkpoint(
    engine: EngineState,
    pipe: &mut Pipeline,
    driver: DriverState,
    d: &DirControl,
    out: &mut Sink,
    finished: bool,
) -> Result<(), String> {
    let stages = pipe.save()?;
    write_checkpoint_with(engine, stages, driver, d, out, finished)
}

/// As [`write_checkpoint`], with the stages' states already saved.
pub(super) fn write_checkpoint_with(
    engine: EngineState,
    stages: Vec<(&'static str, Vec<u8>)>,
    driver: DriverState,
    d: &DirControl,
    out: &mut Sink,
    finished: bool,
) -> Result<(), String> {
    let payload = Payload {
        engine: engine.bytes,
        stages: stages
            .into_iter()
            .map(|(n, b)| (n.to_string(), b))
            .collect(),
        driver,
        members: Vec::new(),
    };
    write_payload(engine.step, engine.t, payload, d, out, finished)
}

/// Writes a checkpoint of `payload` taken at (`step`, `t`), after making the stats
/// written so far durable.
pub(super) fn write_payload(
    step: u64,
    t: f64,
    payload: Payload,
    d: &DirControl,
    out: &mut Sink,
    finished: bool,
) -> Result<(), String> {
    out.sync()
        .map_err(|e| format!("cannot sync {}: {e}", d.dir.stats().display()))?;
    let mut header = Header::new(d.fingerprint.clone(), step, t, out.written());
    header.finished = finished;
    let path = d.dir.checkpoint();
    checkpoint::write_atomic(&path, &checkpoint::encode(&header, &payload))
        .map_err(|e| format!("cannot write checkpoint {}: {e}", path.display()))
}
