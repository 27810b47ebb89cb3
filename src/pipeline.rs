//! Frames, stages and their wiring: the simulation publishes a [`Frame`] every
//! sampled step; consumer [`Stage`]s keep only what they need and report JSON.
//!
//! * A frame is built once per sampled step, in permanent-id order, with only the
//!   fields some active stage needs, and shared read-only (`Arc`) by all stages.
//! * [`Mode::Threaded`]: every stage runs on its own thread behind a bounded
//!   crossbeam channel. When a stage falls behind, the simulation waits — no frame is
//!   ever dropped — and the time it spent waiting is recorded per stage.
//! * [`Mode::Inline`]: the same stages called on the simulation thread (for tests and
//!   to measure what the concurrency buys). Both modes give identical results:
//!   frames arrive in order, each stage sees every frame.
//! * Report requests travel through the same channels as the frames, so a report
//!   reflects exactly the frames sent before it.

use crate::sph::engine::Simulation;
use crossbeam_channel::{bounded, Receiver, Sender};
use rayon::prelude::*;
use serde_json::Value;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What a stage reads from a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Needs {
    pub velocity: bool,
    pub acceleration: bool,
    pub forcing: bool,
    pub density: bool,
    pub position: bool,
    /// The global diagnostics of the step (`diagnostics::Diagnostics`).
    pub globals: bool,
}

impl Needs {
    pub fn union(self, o: Needs) -> Needs {
        Needs {
            velocity: self.velocity || o.velocity,
            acceleration: self.acceleration || o.acceleration,
            forcing: self.forcing || o.forcing,
            density: self.density || o.density,
            position: self.position || o.position,
            globals: self.globals || o.globals,
        }
    }
}

/// One sampled step, in permanent-id order. Absent fields are empty.
/// Frames of steps that are multiples of this carry the particle-noise measures.
pub const NOISE_EVERY: u64 = 64;
/// Frames of steps that are multiples of this carry `residual_beyond_k3` (the
/// large-scale fit, about half a 32³ step).
pub const LARGE_SCALE_EVERY: u64 = 256;
/// Frames of steps that are multiples of this carry `residual_beyond_k6` too (the fit
/// of 925 functions: about 0.2 s at 32³, 8 steps' worth, so a quarter as often).
pub const LARGE_SCALE_K6_EVERY: u64 = 1024;

#[derive(Clone, Debug, Default)]
pub struct Frame {
    pub step: u64,
    pub t: f64,
    /// Δt of the step that produced this frame.
    pub dt: f64,
    /// Reference sound speed c_s (for Mach numbers).
    pub cs: f64,
    pub rho0: f64,
    pub v: [Vec<f64>; 3],
    /// a′ = a^p + a^v, the acceleration without the forcing (Sec. IV C).
    pub a: [Vec<f64>; 3],
    /// The Kida–Orszag force per unit mass.
    pub force: [Vec<f64>; 3],
    pub rho: Vec<f64>,
    pub x: [Vec<f64>; 3],
    pub globals: Option<crate::sph::diagnostics::Diagnostics>,
}

impl Frame {
    pub fn n(&self) -> usize {
        self.v[0].len().max(self.a[0].len()).max(self.rho.len())
    }

    /// Builds a frame from the engine state with the fields `needs` asks for.
    pub fn from_sim(sim: &Simulation, needs: Needs) -> Frame {
        let mut fr = Frame::default();
        fr.fill_from_sim(sim, needs);
        fr
    }

    /// Refills this frame from the engine state with the fields `needs` asks for,
    /// reusing its buffers (no allocation once they are sized: frames come back
    /// through [`Pipeline::take_frame`]); fields not asked for are left empty.
    pub fn fill_from_sim(&mut self, sim: &Simulation, needs: Needs) {
        let n = sim.p.n;
        (self.step, self.t, self.dt) = (sim.step, sim.t, sim.last_dt);
        (self.cs, self.rho0) = (sim.cfg.cs, sim.cfg.rho0);
        // Components gathered into id order in parallel (three independent scatters).
        let gather3 = |out: &mut [Vec<f64>; 3], f: &[Vec<f64>; 3]| {
            out.par_iter_mut().zip(f.par_iter()).for_each(|(o, src)| {
                o.resize(n, 0.0);
                sim.by_id(src, o);
            });
        };
        let clear3 = |out: &mut [Vec<f64>; 3]| out.iter_mut().for_each(Vec::clear);
        if needs.velocity {
            gather3(&mut self.v, &sim.p.v);
        } else {
            clear3(&mut self.v);
        }
        if needs.acceleration {
            // a′ = a^p + a^v, summed in array order while scattering (the same sums).
            gather3(&mut self.a, &sim.p.acc_p);
            if sim.p.viscous() {
                self.a
                    .par_iter_mut()
                    .zip(sim.p.acc_v.par_iter())
                    .for_each(|(o, src)| sim.p.add_by_id(src, o));
            }
        } else {
            clear3(&mut self.a);
        }
        if needs.forcing && sim.p.forced() {
            gather3(&mut self.force, &sim.p.force);
        } else {
            clear3(&mut self.force);
        }
        if needs.density {
            self.rho.resize(n, 0.0);
            sim.by_id(&sim.p.rho, &mut self.rho);
        } else {
            self.rho.clear();
        }
        if needs.position {
            gather3(&mut self.x, &sim.p.x);
        } else {
            clear3(&mut self.x);
        }
        self.globals = needs.globals.then(|| {
            // Without the neighbour counts (no stage reads them); the particle-noise
            // pass at every NOISE_EVERY-th step only (a second pair pass), the
            // large-scale fit at every LARGE_SCALE_EVERY-th (to |k| ≤ 6 at every
            // LARGE_SCALE_K6_EVERY-th).
            use crate::sph::diagnostics::{Diagnostics, LargeScaleFit};
            let noise = sim.step.is_multiple_of(NOISE_EVERY);
            let large = if sim.step.is_multiple_of(LARGE_SCALE_K6_EVERY) {
                LargeScaleFit::UpToK6
            } else if sim.step.is_multiple_of(LARGE_SCALE_EVERY) {
                LargeScaleFit::UpToK3
            } else {
                LargeScaleFit::None
            };
            Diagnostics::with(sim, false, noise, large)
        });
    }
}

/// An online statistic: takes frames one at a time, reports its current estimates.
pub trait Stage: Send {
    fn name(&self) -> &'static str;
    fn needs(&self) -> Needs;
    /// Takes one frame; an error (e.g. a frame without a needed field) stops the run.
    fn consume(&mut self, frame: &Frame) -> Result<(), String>;
    /// The current estimates, with their definitions' units, as one JSON object.
    fn report(&self) -> Value;
    /// Every accumulator and history buffer, as bytes (for a checkpoint).
    fn save(&self) -> Vec<u8>;
    /// Replaces the whole state with bytes from [`Stage::save`] of the same stage.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), String>;
    /// The accumulators [`Stage::report`] reads, as bytes, for merging across
    /// ensemble members (`stats/merge.rs`): no history, no batch still being filled.
    fn share(&self) -> Vec<u8>;
    /// Folds another member's [`Stage::share`] (the same stage, built with the same
    /// options) into this stage's accumulators; the report is then the ensemble's.
    /// Into a freshly built stage, one member's share reports exactly as that member.
    fn merge(&mut self, share: &[u8]) -> Result<(), String>;
    /// The report's headline scalars, as JSON pointers into [`Stage::report`]: an
    /// ensemble's merged report carries each member's value of these, their mean and
    /// the members' scatter (`stats/member_scatter.rs`). None by default.
    fn headlines(&self) -> &'static [&'static str] {
        &[]
    }
}

/// Implements [`Stage::save`] and [`Stage::restore`] for a stage whose whole state is
/// its serde fields (put inside the `impl Stage for …` block).
#[macro_export]
macro_rules! serde_persistence {
    () => {
        fn save(&self) -> Vec<u8> {
            $crate::pipeline::save_state(self)
        }

        fn restore(&mut self, bytes: &[u8]) -> Result<(), String> {
            *self = $crate::pipeline::load_state(self.name(), bytes)?;
            Ok(())
        }
    };
}

/// A stage's state as bytes (postcard: floats stored bit for bit).
pub fn save_state<T: serde::Serialize>(t: &T) -> Vec<u8> {
    postcard::to_stdvec(t).expect("stage state serialises")
}

/// Decodes [`save_state`]'s bytes, naming the stage when they do not decode.
pub fn load_state<T: serde::de::DeserializeOwned>(name: &str, bytes: &[u8]) -> Result<T, String> {
    postcard::from_bytes(bytes)
        .map_err(|e| format!("stage {name}: saved state does not decode: {e}"))
}

/// Restores freshly built stages from saved states (same names, same order).
pub fn restore_stages(
    stages: &mut [Box<dyn Stage>],
    saved: &[(String, Vec<u8>)],
) -> Result<(), String> {
    let names: Vec<&str> = stages.iter().map(|s| s.name()).collect();
    let saved_names: Vec<&str> = saved.iter().map(|(n, _)| n.as_str()).collect();
    if names != saved_names {
        return Err(format!(
            "the checkpoint holds stages {saved_names:?}, the run has {names:?}"
        ));
    }
    for (s, (_, bytes)) in stages.iter_mut().zip(saved) {
        s.restore(bytes)?;
    }
    Ok(())
}

enum Msg {
    Frame(Arc<Frame>),
    Report(Sender<Result<Value, String>>),
    Save(Sender<Result<Vec<u8>, String>>),
    Share(Sender<Result<Vec<u8>, String>>),
    /// Answered once every frame sent before it has been consumed.
    Barrier(Sender<()>),
}

/// How the stages run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    Inline,
    /// One thread per stage, each behind a bounded channel of this capacity.
    Threaded {
        capacity: usize,
    },
}

struct Worker {
    name: &'static str,
    tx: Sender<Msg>,
    handle: JoinHandle<()>,
    waited: Duration,
    /// Nanoseconds the stage's thread spent in `consume`.
    busy: Arc<std::sync::atomic::AtomicU64>,
}

/// The stages of a run, inline or each on its own thread.
pub struct Pipeline {
    needs: Needs,
    inline: Vec<Box<dyn Stage>>,
    /// Time each inline stage spent in `consume`.
    inline_busy: Vec<Duration>,
    workers: Vec<Worker>,
    frames: u64,
    /// Frames every stage is done with, for reuse (no allocation per frame).
    pool: Vec<Frame>,
    /// Frames handed to threaded stages, oldest first, until every stage drops them.
    in_flight: std::collections::VecDeque<Arc<Frame>>,
}

fn spawn(mut stage: Box<dyn Stage>, capacity: usize) -> Worker {
    let (tx, rx): (Sender<Msg>, Receiver<Msg>) = bounded(capacity);
    let name = stage.name();
    let busy = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let busy_in = Arc::clone(&busy);
    let handle = std::thread::Builder::new()
        .name(format!("stage-{name}"))
        .spawn(move || {
            let mut failed: Option<String> = None;
            for msg in rx {
                match msg {
                    Msg::Frame(f) => {
                        if failed.is_none() {
                            let t = Instant::now();
                            if let Err(e) = stage.consume(&f) {
                                failed = Some(e);
                            }
                            busy_in.fetch_add(
                                t.elapsed().as_nanos() as u64,
                                std::sync::atomic::Ordering::Relaxed,
                            );
                        }
                    }
                    // A failed stage answers every request with its failure.
                    Msg::Report(reply) => {
                        let _ = reply.send(failed.clone().map_or_else(|| Ok(stage.report()), Err));
                    }
                    Msg::Save(reply) => {
                        let _ = reply.send(failed.clone().map_or_else(|| Ok(stage.save()), Err));
                    }
                    Msg::Share(reply) => {
                        let _ = reply.send(failed.clone().map_or_else(|| Ok(stage.share()), Err));
                    }
                    Msg::Barrier(reply) => {
                        let _ = reply.send(());
                    }
                }
            }
        })
        .expect("spawn a stage thread");
    Worker {
        name,
        tx,
        handle,
        waited: Duration::ZERO,
        busy,
    }
}

impl Pipeline {
    pub fn new(stages: Vec<Box<dyn Stage>>, mode: Mode) -> Pipeline {
        let needs = stages
            .iter()
            .fold(Needs::default(), |a, s| a.union(s.needs()));
        match mode {
            Mode::Inline => Pipeline {
                needs,
                inline_busy: vec![Duration::ZERO; stages.len()],
                inline: stages,
                workers: Vec::new(),
                frames: 0,
                pool: Vec::new(),
                in_flight: Default::default(),
            },
            Mode::Threaded { capacity } => Pipeline {
                needs,
                inline: Vec::new(),
                inline_busy: Vec::new(),
                workers: stages
                    .into_iter()
                    .map(|s| spawn(s, capacity.max(1)))
                    .collect(),
                frames: 0,
                pool: Vec::new(),
                in_flight: Default::default(),
            },
        }
    }

    pub fn needs(&self) -> Needs {
        self.needs
    }

    pub fn is_empty(&self) -> bool {
        self.inline.is_empty() && self.workers.is_empty()
    }

    /// A frame to fill ([`Frame::fill_from_sim`]) and push: one that every stage is
    /// done with, its buffers kept, or a new empty one.
    pub fn take_frame(&mut self) -> Frame {
        while self
            .in_flight
            .front()
            .is_some_and(|f| Arc::strong_count(f) == 1)
        {
            let f = self.in_flight.pop_front().expect("checked");
            if let Ok(fr) = Arc::try_unwrap(f) {
                self.pool.push(fr);
            }
        }
        self.pool.pop().unwrap_or_default()
    }

    /// Hands one frame to every stage (blocking while a threaded stage is full).
    pub fn push(&mut self, frame: Frame) -> Result<(), String> {
        self.frames += 1;
        if !self.inline.is_empty() {
            // Inline stages run side by side on the caller's rayon pool (the engine's,
            // between its steps): each stage still consumes its frames in order on one
            // thread, so every result is the same as one after the other.
            let fr = &frame;
            let spent: Vec<Result<Duration, String>> = self
                .inline
                .par_iter_mut()
                .map(|s| {
                    let t = Instant::now();
                    s.consume(fr)
                        .map_err(|e| format!("stage {}: {e}", s.name()))?;
                    Ok(t.elapsed())
                })
                .collect();
            for (busy, r) in self.inline_busy.iter_mut().zip(spent) {
                *busy += r?;
            }
        }
        if self.workers.is_empty() {
            self.pool.push(frame);
        } else {
            let f = Arc::new(frame);
            for w in &mut self.workers {
                let t = Instant::now();
                w.tx.send(Msg::Frame(Arc::clone(&f)))
                    .map_err(|_| format!("stage {} stopped", w.name))?;
                w.waited += t.elapsed();
            }
            self.in_flight.push_back(f);
        }
        Ok(())
    }

    /// Asks every stage, in stage order: inline stages directly, threaded ones through
    /// their channel (behind the frames already sent) with `request`.
    fn ask<T>(
        &mut self,
        local: impl Fn(&dyn Stage) -> T,
        request: impl Fn(Sender<Result<T, String>>) -> Msg,
    ) -> Result<Vec<(&'static str, T)>, String> {
        let mut out = Vec::new();
        for s in &self.inline {
            out.push((s.name(), local(s.as_ref())));
        }
        for w in &mut self.workers {
            let (tx, rx) = bounded(1);
            let t = Instant::now();
            w.tx.send(request(tx))
                .map_err(|_| format!("stage {} stopped", w.name))?;
            let r = rx.recv().map_err(|_| format!("stage {} stopped", w.name))?;
            w.waited += t.elapsed();
            out.push((w.name, r.map_err(|e| format!("stage {}: {e}", w.name))?));
        }
        Ok(out)
    }

    /// Every stage's report, in stage order, as (name, report).
    pub fn reports(&mut self) -> Result<Vec<(&'static str, Value)>, String> {
        self.ask(|s| s.report(), Msg::Report)
    }

    /// Every stage's saved state, in stage order. Like a report, the request travels
    /// behind the frames already sent, so the state includes every one of them (the
    /// stages are drained).
    pub fn save(&mut self) -> Result<Vec<(&'static str, Vec<u8>)>, String> {
        self.ask(|s| s.save(), Msg::Save)
    }

    /// Every stage's [`Stage::share`] (for an ensemble's merged report), in stage
    /// order, including every frame sent so far.
    pub fn shares(&mut self) -> Result<Vec<(&'static str, Vec<u8>)>, String> {
        self.ask(|s| s.share(), Msg::Share)
    }

    /// Returns once every threaded stage has consumed every frame pushed so far (the
    /// whole cost of those frames, for timing); inline stages are always drained.
    pub fn drain(&mut self) -> Result<(), String> {
        for w in &mut self.workers {
            let (tx, rx) = bounded(1);
            w.tx.send(Msg::Barrier(tx))
                .map_err(|_| format!("stage {} stopped", w.name))?;
            rx.recv().map_err(|_| format!("stage {} stopped", w.name))?;
        }
        Ok(())
    }

    /// Sets the frame count (after a restore: the report schedule counts frames).
    pub fn set_frames(&mut self, frames: u64) {
        self.frames = frames;
    }

    /// Seconds the simulation spent waiting on each threaded stage.
    pub fn waits(&self) -> Vec<(&'static str, f64)> {
        self.workers
            .iter()
            .map(|w| (w.name, w.waited.as_secs_f64()))
            .collect()
    }

    /// Seconds each stage spent consuming frames (its own cost, inline or on its
    /// thread), in stage order.
    pub fn busy(&self) -> Vec<(&'static str, f64)> {
        let inline = self
            .inline
            .iter()
            .zip(&self.inline_busy)
            .map(|(s, b)| (s.name(), b.as_secs_f64()));
        let threaded = self.workers.iter().map(|w| {
            (
                w.name,
                w.busy.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9,
            )
        });
        inline.chain(threaded).collect()
    }

    /// Seconds waited on all threaded stages together (None when inline).
    pub fn waited_total(&self) -> Option<f64> {
        (!self.workers.is_empty())
            .then(|| self.workers.iter().map(|w| w.waited.as_secs_f64()).sum())
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Final reports, then the stage threads are joined.
    pub fn finish(mut self) -> Result<Vec<(&'static str, Value)>, String> {
        let r = self.reports();
        for w in self.workers.drain(..) {
            drop(w.tx);
            let _ = w.handle.join();
        }
        r
    }
}
