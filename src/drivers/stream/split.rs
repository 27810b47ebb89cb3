//! A stream of one run split into domains (`sph/decomposed.rs`): `stream --domains R`
//! in one process, or `mpirun -n R sphturb stream SCENE` with one slab per rank.
//!
//! The stages run on process 0 alone, on frames of the whole state gathered there by
//! id at every `stride`-th step (`Decomposed::gather_into`): the alternative — the
//! structure stage's history rows travelling with their particles at each migration —
//! would move the stages' state (up to 0.7 GiB at 64³) between ranks and make every
//! stage a distributed one; the gather costs O(N) values a frame on process 0, which
//! the stages read anyway (measured in docs/ensembles.md).
//!
//! Every process runs the same sequence of collectives: at the top of each step the
//! processes agree ([`Split::agree`]) on a snapshot and a checkpoint of the state as
//! it stands (ones that process 0's schedule found due after the step before: a
//! gather, a save) and on a stop (process
//! 0's stop flag, a stage's failure), then step (an instability is found
//! collectively, so all break together), then gather at the frame steps; after the
//! loop a last gather gives process 0 the final state, and with a run directory
//! every process saves its domains once more (the interrupted or finished run's
//! checkpoint). A checkpoint holds every domain's engine state, ghost mask and
//! exchange lists (`Decomposed::save`), so the run resumes bit for bit over the same
//! R, in one process or over R ranks. Process 0 runs the stream driver's loop with
//! the gathered state as its `Simulation` ([`Split`]); the others run [`follow`].

use super::{Control, Sink, StreamEnd, StreamOptions};
use crate::error::Unstable;
use crate::scene::Resolved;
use crate::sph::decomposed::Decomposed;
use crate::sph::engine::Simulation;
use crate::sph::transport::Transport;
use std::io;

/// A decomposed run as the stream driver steps it; every method is collective.
pub trait Split {
    fn step(&mut self) -> Result<(), Unstable>;
    /// (t, steps so far).
    fn clock(&self) -> (f64, u64);
    /// The bitwise OR of every process's `code` ([`STOP`], [`SAVE`]).
    fn agree(&mut self, code: u8) -> u8;
    /// The run's state as bytes on process 0 (`Decomposed::save`).
    fn save(&mut self) -> Option<Vec<u8>>;
    /// The whole state into `view` on process 0 (true there).
    fn gather_into(&mut self, view: &mut Simulation) -> bool;
    fn ranks(&self) -> usize;
    /// The summary's `decomposition` record.
    fn summary(&self) -> serde_json::Value;
}

impl<T: Transport> Split for Decomposed<T> {
    fn step(&mut self) -> Result<(), Unstable> {
        Decomposed::step(self)
    }
    fn clock(&self) -> (f64, u64) {
        (self.t, self.step)
    }
    fn agree(&mut self, code: u8) -> u8 {
        Decomposed::or_all(self, code)
    }
    fn save(&mut self) -> Option<Vec<u8>> {
        Decomposed::save(self)
    }
    fn gather_into(&mut self, view: &mut Simulation) -> bool {
        Decomposed::gather_into(self, view)
    }
    fn ranks(&self) -> usize {
        Decomposed::ranks(self)
    }
    fn summary(&self) -> serde_json::Value {
        crate::drivers::run::decomposition_record(self)
    }
}

/// [`Split::agree`]'s bits: stop before this step; save the state now; gather it
/// now for a snapshot.
pub const STOP: u8 = 1;
pub const SAVE: u8 = 2;
pub const SNAPSHOT: u8 = 4;

/// The steps of a process other than 0: the same collectives as process 0's loop.
pub fn follow(split: &mut dyn Split, cfg: &Resolved, opts: &StreamOptions, idle: &mut Simulation) {
    let max_steps = cfg.scene.time.max_steps.unwrap_or(u64::MAX);
    loop {
        let (t, step) = split.clock();
        if !(t < cfg.t_end && step < max_steps) {
            break;
        }
        let code = split.agree(0);
        if code & SNAPSHOT != 0 {
            split.gather_into(idle);
        }
        if code & SAVE != 0 {
            split.save();
        }
        if code & STOP != 0 || split.step().is_err() {
            break;
        }
        if split.clock().1.is_multiple_of(opts.stride) {
            split.gather_into(idle);
        }
    }
    split.gather_into(idle);
    if split.agree(0) & SAVE != 0 {
        split.save();
    }
}

/// A split stream on this process: process 0 streams to `out` (into its run
/// directory when `ctl` holds one), the others follow. `sim` is process 0's view of
/// the run until the first gather: the initial state, or a resumed run's whole state
/// (`Decomposed::whole`); elsewhere any state (it is not read).
pub fn stream_split(
    cfg: &Resolved,
    opts: &StreamOptions,
    split: &mut dyn Split,
    mut sim: Simulation,
    root: bool,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    if !root {
        follow(split, cfg, opts, &mut sim);
        return Ok(StreamEnd::Completed);
    }
    super::stream_scene_with(cfg, opts, ctl, out, Some((split, sim)))
}
