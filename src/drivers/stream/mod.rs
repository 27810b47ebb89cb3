//! The `stream` driver: runs a scene and feeds every `stride`-th step, as a frame,
//! to the requested online stages; writes JSON lines — a `header`, `stats` records
//! (one per stage) every `every` frames, and a `summary` with the final reports and
//! the time the simulation waited on each stage.

mod control;
mod ensemble;
mod gate;
#[cfg(feature = "mpi")]
mod mpi_link;
mod options;
mod recorded;
mod records;
mod schedule;
mod split;
mod stages;

pub use control::{Control, DirControl};
pub use ensemble::{
    member_scenes, member_seed, member_seeds, merged_reports, stream_ensemble, stream_member, Link,
};
#[cfg(feature = "mpi")]
pub use mpi_link::MpiLink;
pub use options::{
    default_lag_times, history_depth, parse_lag_times, parse_lags, LagTimes, LagUnit,
    StreamOptions, HISTORY_BUDGET,
};
pub use recorded::stream_recorded;
pub use records::Sink;
pub use split::{stream_split, Split};
pub use stages::{build_stage, build_stages, StageContext};

use control::{write_checkpoint, write_checkpoint_with, EngineState};
use gate::Gate;
use records::stream_header;
use records::{close_as, emit, stage_cost_json, stats_records, waits_json, Closed};
use schedule::{CheckpointClock, Reporter};

use crate::drivers::progress::Progress;
use crate::io::checkpoint::DriverState;
use crate::pipeline::restore_stages;
use crate::pipeline::{Needs, Pipeline};
use crate::scene::Resolved;
use crate::sph::decomposed::rebuild_view_list;
use crate::sph::diagnostics::Diagnostics;
use crate::sph::engine::Simulation;
use serde_json::json;
use std::io::{self, Write};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How a stream ended.
#[derive(Debug, PartialEq)]
pub enum StreamEnd {
    Completed,
    OutputClosed,
    Failed(String),
    /// Refused input (a bad recorded frame): the message names the file, frame,
    /// particle and what is allowed. Exit code 2, as for a bad scene.
    BadInput(String),
    /// Stopped on request (SIGINT/SIGTERM) at this step; with a run directory, after
    /// writing a checkpoint to resume from.
    Interrupted {
        step: u64,
        t: f64,
    },
}

/// Streams a scene to `out` (no run directory, no signal handling).
pub fn stream(cfg: &Resolved, opts: &StreamOptions, out: &mut dyn Write) -> io::Result<StreamEnd> {
    let mut sink = Sink::new(out);
    stream_with(cfg, opts, &mut Control::default(), &mut sink)
}

/// Streams a scene with the extras of `ctl`: a stop flag, a run directory
/// (checkpoints, snapshots, resume), progress on the terminal.
pub fn stream_with(
    cfg: &Resolved,
    opts: &StreamOptions,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    let r = match opts.ensemble {
        Some(k) => ensemble::stream_ensemble(cfg, opts, k, ctl, out),
        None => stream_inner(cfg, opts, ctl, out),
    };
    match r {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(StreamEnd::OutputClosed),
        r => r,
    }
}

/// A stream of a scene in progress: the simulation, the stages and the small parts
/// the driver composes (report schedule, stationarity gate, checkpoint clock).
struct SceneStream<'a> {
    cfg: &'a Resolved,
    opts: &'a StreamOptions,
    sim: Simulation,
    pipe: Pipeline,
    needs: Needs,
    rep: Reporter,
    gate: Gate,
    ckpt: Option<CheckpointClock>,
    snapshots: u64,
    /// Wall time of the earlier legs of a resumed run, and this leg's start.
    prior_wall_s: f64,
    wall: Instant,
    resumed_at: Option<u64>,
    /// Time spent building frames (gathers into id order, the global diagnostics).
    frame_build: Duration,
    /// A run split into domains (`split.rs`): `sim` is then the whole state gathered
    /// at the frame steps, its list built only when a measure needs one.
    split: Option<&'a mut dyn Split>,
    list_fresh: bool,
    /// Time in the gathers of a split run's state.
    gather: Duration,
    /// A split run's checkpoint and snapshot found due after a step, taken at the
    /// next step's top (where every process agrees on them, `split.rs`).
    save_due: bool,
    snapshot_due: bool,
    /// A split run's state saved after the loop (for the last checkpoint).
    saved: Option<EngineState>,
}

/// Why the step loop stopped early.
#[derive(Default)]
struct Stop {
    failure: Option<String>,
    interrupted: bool,
    checkpointed_at: Option<u64>,
}

impl<'a> SceneStream<'a> {
    /// Builds the stages and the simulation: a new one (the header written), or the
    /// checkpoint's (a notice written). `Err` is a stream that cannot start.
    fn open(
        cfg: &'a Resolved,
        opts: &'a StreamOptions,
        ctl: &mut Control,
        out: &mut Sink,
        split: Option<(&'a mut dyn Split, Simulation)>,
    ) -> io::Result<Result<Self, StreamEnd>> {
        let wall = Instant::now();
        let mut stages = match build_stages(cfg, opts) {
            Ok(s) => s,
            Err(e) => return Ok(Err(StreamEnd::Failed(e))),
        };
        let resume = ctl.dir.as_mut().and_then(|d| d.resume.take());
        let (sim, driver) = match resume {
            Some(p) => {
                // A split run's domains were restored by the caller (`split`'s view).
                let sim = match &split {
                    Some(_) => None,
                    None => match Simulation::restore(cfg, &p.engine) {
                        Ok(s) => Some(s),
                        Err(e) => return Ok(Err(StreamEnd::Failed(format!("cannot resume: {e}")))),
                    },
                };
                if let Err(e) = restore_stages(&mut stages, &p.stages) {
                    return Ok(Err(StreamEnd::Failed(format!("cannot resume: {e}"))));
                }
                let (step, t) = match (&sim, &split) {
                    (Some(s), _) => (s.step, s.t),
                    (None, Some((_, view))) => (view.step, view.t),
                    (None, None) => unreachable!("a resumed engine"),
                };
                let mut msg = format!("resumed from the checkpoint at step {step}, t = {t}");
                if let Some(n) = ctl.dir.as_ref().and_then(|d| d.resume_notice.as_ref()) {
                    msg.push_str(&format!("; {n}"));
                }
                emit(
                    out,
                    &json!({"record": "notice", "message": msg, "step": step, "t": t}),
                )?;
                (sim, p.driver)
            }
            None => {
                let mut head = stream_header(cfg, opts);
                if let Some((sp, _)) = &split {
                    head["domains"] = json!(sp.ranks());
                }
                emit(out, &head)?;
                let sim = match &split {
                    Some(_) => None,
                    None => Some(Simulation::new(cfg)),
                };
                (sim, DriverState::default())
            }
        };
        let (split, sim) = match (split, sim) {
            (Some((sp, initial)), _) => (Some(sp), initial),
            (None, Some(sim)) => (None, sim),
            (None, None) => unreachable!("a new or resumed engine"),
        };
        let mut pipe = Pipeline::new(stages, opts.mode);
        pipe.set_frames(driver.frames);
        let mut rep = Reporter::new(opts);
        rep.next_t = driver.next_report_t;
        Ok(Ok(SceneStream {
            cfg,
            opts,
            needs: pipe.needs(),
            pipe,
            rep,
            gate: Gate::new(opts, &driver),
            ckpt: ctl
                .dir
                .as_ref()
                .map(|d| CheckpointClock::new(&d.spec.checkpoint, driver.next_checkpoint_t)),
            snapshots: driver.snapshots,
            resumed_at: (driver.frames > 0 || sim.step > 0).then_some(sim.step),
            sim,
            prior_wall_s: driver.wall_s,
            wall,
            frame_build: Duration::ZERO,
            split,
            list_fresh: true,
            gather: Duration::ZERO,
            save_due: false,
            snapshot_due: false,
            saved: None,
        }))
    }

    /// The engine's state for the last checkpoint: a split run's saved after the
    /// loop, or the simulation's.
    fn engine_state(&mut self) -> EngineState {
        match self.saved.take() {
            Some(e) => e,
            None => {
                assert!(
                    self.split.is_none(),
                    "a split run saves its state after the loop"
                );
                EngineState::of(&self.sim)
            }
        }
    }

    /// The driver's state now, for a checkpoint.
    fn driver_state(&self) -> DriverState {
        DriverState {
            frames: self.pipe.frames(),
            next_report_t: self.rep.next_t,
            detector: self.gate.detector.state(),
            started: self.gate.started,
            next_checkpoint_t: self.ckpt.as_ref().and_then(|c| c.next_t),
            wall_s: self.prior_wall_s + self.wall.elapsed().as_secs_f64(),
            snapshots: self.snapshots,
        }
    }

    /// A split run's gathered state with its neighbour list (the neighbour counts and
    /// the particle noise read it); built once per gathered state.
    fn ensure_list(&mut self) {
        if self.split.is_some() && !self.list_fresh {
            let t = Instant::now();
            rebuild_view_list(&mut self.sim);
            self.gather += t.elapsed();
            self.list_fresh = true;
        }
    }

    /// A split run's whole state into `sim` (collective).
    fn gather_split(&mut self) {
        if let Some(sp) = self.split.as_mut() {
            let t = Instant::now();
            sp.gather_into(&mut self.sim);
            self.gather += t.elapsed();
            self.list_fresh = false;
        }
    }

    /// (t, steps so far) of the run (a split run's, not its last gathered state's).
    fn clock(&self) -> (f64, u64) {
        match &self.split {
            Some(sp) => sp.clock(),
            None => (self.sim.t, self.sim.step),
        }
    }

    /// Turns the current step into a frame for the stages and writes their reports
    /// (with the diagnostics) when due. Returns a stage's failure.
    fn publish(&mut self, out: &mut dyn Write) -> io::Result<Option<String>> {
        let due = self.rep.due(self.pipe.frames() + 1, self.sim.t, self.opts);
        let (step, t) = (self.sim.step, self.sim.t);
        if self.needs.globals && step.is_multiple_of(crate::pipeline::NOISE_EVERY) {
            self.ensure_list();
        }
        let tb = Instant::now();
        let mut frame = self.pipe.take_frame();
        frame.fill_from_sim(&self.sim, self.needs);
        self.frame_build += tb.elapsed();
        if let Err(e) = self.pipe.push(frame) {
            return Ok(Some(e));
        }
        if due {
            self.ensure_list();
            match self.pipe.reports() {
                Ok(r) => {
                    emit(
                        out,
                        &serde_json::to_value(Diagnostics::of(&self.sim)).expect("serialise"),
                    )?;
                    for rec in stats_records(step, t, false, r) {
                        emit(out, &rec)?;
                    }
                }
                Err(e) => return Ok(Some(e)),
            }
        }
        Ok(None)
    }

    /// The run directory's duties after a step: a snapshot and a checkpoint when
    /// due. A snapshot that cannot be written stops the run; a checkpoint that cannot
    /// be written is reported and the run goes on (the previous one is intact).
    fn dir_duties(
        &mut self,
        d: &DirControl,
        progress: &Progress,
        stop: &mut Stop,
        out: &mut Sink,
    ) -> io::Result<()> {
        let (t, step) = self.clock();
        if d.spec
            .snapshot_every
            .is_some_and(|k| step.is_multiple_of(k))
        {
            if self.split.is_some() {
                // Gathered and written at the next step's top, with the other processes.
                self.snapshot_due = true;
            } else if !self.snapshot(d, stop) {
                return Ok(());
            }
        }
        if self.ckpt.as_mut().is_some_and(|c| c.due(step, t)) {
            if self.split.is_some() {
                // Taken at the next step's top, with the other processes.
                self.save_due = true;
                return Ok(());
            }
            let engine = EngineState::of(&self.sim);
            self.checkpoint(engine, d, progress, stop, out)?;
        }
        Ok(())
    }

    /// Writes a snapshot of the (gathered) state; false, with the run's failure set,
    /// when it cannot be written.
    fn snapshot(&mut self, d: &DirControl, stop: &mut Stop) -> bool {
        match crate::io::snapshot::write(&self.sim, &d.dir.snapshots(), d.spec.formats()) {
            Ok(_) => {
                self.snapshots += 1;
                true
            }
            Err(e) => {
                let step = self.sim.step;
                stop.failure = Some(format!("cannot write the snapshot of step {step}: {e}"));
                false
            }
        }
    }

    /// A split run's duties agreed at a step's top (`code`, [`split::SNAPSHOT`] and
    /// [`split::SAVE`]): the state as it stands gathered for a snapshot, saved for a
    /// checkpoint (collective).
    fn agreed_duties(
        &mut self,
        code: u8,
        ctl: &Control,
        progress: &Progress,
        stop: &mut Stop,
        out: &mut Sink,
    ) -> io::Result<()> {
        let dir = ctl.dir.as_ref();
        if code & split::SNAPSHOT != 0 {
            self.snapshot_due = false;
            self.gather_split();
            self.snapshot(dir.expect("a run directory"), stop);
        }
        if code & split::SAVE != 0 {
            self.save_due = false;
            let engine = self.save_split().expect("process 0 holds the state");
            self.checkpoint(engine, dir.expect("a run directory"), progress, stop, out)?;
        }
        Ok(())
    }

    /// Writes a checkpoint of `engine` (reported, and the run going on, when it
    /// cannot be written: the previous one is intact).
    fn checkpoint(
        &mut self,
        engine: EngineState,
        d: &DirControl,
        progress: &Progress,
        stop: &mut Stop,
        out: &mut Sink,
    ) -> io::Result<()> {
        let step = engine.step;
        let st = self.driver_state();
        match write_checkpoint(engine, &mut self.pipe, st, d, out, false) {
            Ok(()) => stop.checkpointed_at = Some(step),
            Err(e) => {
                let msg = format!("{e}; the previous checkpoint is kept and the run goes on");
                progress.println(&format!("sphturb: {msg}"));
                emit(
                    out,
                    &json!({"record": "notice", "message": msg, "step": step}),
                )?;
            }
        }
        Ok(())
    }

    /// A split run's state, saved by every process (collective); process 0's part.
    fn save_split(&mut self) -> Option<EngineState> {
        let sp = self.split.as_mut()?;
        let bytes = sp.save()?;
        let (t, step) = sp.clock();
        Some(EngineState { bytes, step, t })
    }

    /// Steps to the end (or a stop request, an instability, a stage failure). A
    /// split run agrees on a stop at the top of every step and gathers its state at
    /// the frame steps and once at the end (`split.rs`: the other processes follow).
    fn step_loop(&mut self, ctl: &Control, out: &mut Sink) -> io::Result<Stop> {
        let mut stop = Stop::default();
        let max_steps = self.cfg.scene.time.max_steps.unwrap_or(u64::MAX);
        let progress = Progress::new(
            ctl.progress,
            self.cfg.t_end,
            self.sim.t,
            self.cfg.scene.time.max_steps,
        );
        loop {
            let (t, step) = self.clock();
            if !(t < self.cfg.t_end && step < max_steps) {
                break;
            }
            let requested = ctl.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed));
            let halt = requested || stop.failure.is_some();
            let code = (halt as u8 * split::STOP)
                | (self.save_due as u8 * split::SAVE)
                | (self.snapshot_due as u8 * split::SNAPSHOT);
            let agreed = match self.split.as_mut().map(|sp| sp.agree(code)) {
                Some(code) => {
                    self.agreed_duties(code, ctl, &progress, &mut stop, out)?;
                    code & split::STOP != 0
                }
                None => halt,
            };
            if agreed {
                stop.interrupted = stop.failure.is_none();
                break;
            }
            let stepped = match self.split.as_mut() {
                Some(sp) => sp.step(),
                None => self.sim.step(),
            };
            if let Err(u) = stepped {
                stop.failure = Some(u.to_string());
                break;
            }
            let step = self.clock().1;
            let frame_step = step.is_multiple_of(self.opts.stride);
            if frame_step {
                self.gather_split();
            }
            progress.update(
                self.sim.step,
                self.sim.t,
                self.sim.last_dt,
                self.pipe
                    .waited_total()
                    .map(|w| w / self.wall.elapsed().as_secs_f64().max(1e-9)),
            );
            if frame_step && self.gate.admit(&self.sim, self.cfg, out)? {
                if let Some(e) = self.publish(out)? {
                    // Stops at the next step's top (with the other processes, if split).
                    stop.failure = Some(e);
                    continue;
                }
            }
            if let Some(d) = &ctl.dir {
                self.dir_duties(d, &progress, &mut stop, out)?;
            }
        }
        if self.split.is_some() {
            self.gather_split();
            if self.snapshot_due && stop.failure.is_none() {
                // Due after the last step (the loop ended before another top).
                let d = ctl.dir.as_ref().expect("a run directory");
                self.snapshot(d, &mut stop);
            }
            self.ensure_list();
            // The last checkpoint's state (interrupted or finished), with the others.
            let want = ctl.dir.is_some() as u8 * split::SAVE;
            if self
                .split
                .as_mut()
                .is_some_and(|sp| sp.agree(want) & split::SAVE != 0)
            {
                self.saved = self.save_split();
            }
        }
        progress.finish();
        Ok(stop)
    }

    /// Final reports, the summary and, with a run directory, the last checkpoint
    /// (an interrupted run's first, so that it can resume; a finished run's marked
    /// finished, so that a resume refuses).
    fn close(mut self, ctl: &Control, mut stop: Stop, out: &mut Sink) -> io::Result<StreamEnd> {
        let interrupted = stop.interrupted;
        if interrupted && stop.failure.is_none() {
            if let Some(d) = &ctl.dir {
                if stop.checkpointed_at != Some(self.clock().1) {
                    let st = self.driver_state();
                    let engine = self.engine_state();
                    if let Err(e) = write_checkpoint(engine, &mut self.pipe, st, d, out, false) {
                        stop.failure = Some(e);
                    }
                }
            }
        }
        let st_end = self.driver_state();
        // The stages' states for the finished checkpoint (before `close_as` consumes them).
        let finished = if ctl.dir.is_some() && !interrupted {
            self.pipe.save().ok().map(|st| (st, self.engine_state()))
        } else {
            None
        };
        let SceneStream {
            cfg,
            sim,
            pipe,
            gate,
            prior_wall_s,
            wall,
            resumed_at,
            frame_build,
            split,
            gather,
            ..
        } = self;
        let mut failure = stop.failure;
        let Closed {
            frames,
            waits,
            busy,
        } = close_as(pipe, sim.step, sim.t, !interrupted, &mut failure, out)?;
        let secs = wall.elapsed().as_secs_f64();
        let status = if failure.is_some() {
            "failed"
        } else if interrupted {
            "interrupted"
        } else {
            "completed"
        };
        let mut summary = json!({
            "record": "summary",
            "status": status,
            "steps": sim.step,
            "frames": frames,
            "t": sim.t,
            "wall_s": secs,
            "wall_s_total": prior_wall_s + secs,
            "particle_steps_per_s": (sim.step - resumed_at.unwrap_or(0)) as f64 * cfg.n_particles as f64 / secs,
            "stage_wait_s": waits_json(waits),
            "stage_cost": stage_cost_json(&busy, frames, cfg.n_particles),
            "frame_build_s": frame_build.as_secs_f64(),
            "frame_build_us_per_particle_frame": (frames > 0).then(|| frame_build.as_secs_f64() * 1e6 / (frames as f64 * cfg.n_particles as f64)),
            "statistics_started_at": gate.started_at(),
            "final": Diagnostics::of(&sim),
        });
        if let Some(s) = resumed_at {
            summary["resumed_from_step"] = json!(s);
        }
        if let Some(sp) = &split {
            let mut d = sp.summary();
            // Process 0's time gathering the whole state for the frames (and building
            // its list where a measure needs one), outside the stages' cost.
            d["gather_s"] = json!(gather.as_secs_f64());
            summary["decomposition"] = d;
        }
        if interrupted {
            if let Some(d) = &ctl.dir {
                summary["resume"] = json!(format!("sphturb resume {}", d.dir.root.display()));
            }
        }
        emit(out, &summary)?;
        if let (Some(d), Some((stages, engine))) = (&ctl.dir, finished) {
            if let Err(e) = write_checkpoint_with(engine, stages, st_end, d, out, true) {
                eprintln!("sphturb: the final checkpoint: {e}");
            }
        }
        Ok(match failure {
            Some(e) => StreamEnd::Failed(e),
            None if interrupted => StreamEnd::Interrupted {
                step: sim.step,
                t: sim.t,
            },
            None => StreamEnd::Completed,
        })
    }
}

/// A scene's stream: open (new or resumed), step, close.
fn stream_inner(
    cfg: &Resolved,
    opts: &StreamOptions,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    stream_scene_with(cfg, opts, ctl, out, None)
}

/// [`stream_inner`], of a run split into domains when `split` holds it (and the
/// run's initial state: process 0's view of it until the first gather).
fn stream_scene_with<'a>(
    cfg: &'a Resolved,
    opts: &'a StreamOptions,
    ctl: &mut Control,
    out: &mut Sink,
    split: Option<(&'a mut dyn Split, Simulation)>,
) -> io::Result<StreamEnd> {
    let mut s = match SceneStream::open(cfg, opts, ctl, out, split)? {
        Ok(s) => s,
        Err(end) => return Ok(end),
    };
    let stop = s.step_loop(ctl, out)?;
    s.close(ctl, stop, out)
}
