//! The command line's MPI edge (feature `mpi`): an ensemble's members spread over
//! the ranks of `mpirun -n R`, K/R members each, or one run's box split over them,
//! one slab each (docs/ensembles.md).
//!
//! `mpirun -n R sphturb run|stream SCENE`: every rank resolves the scene (and its
//! pilot) alike and builds its slab's initial particles and ghosts only
//! (`Decomposed::from_scene` over [`MpiTransport`]); rank 0 alone writes the JSON
//! lines, those of `sphturb run|stream SCENE --domains R` bit for bit (the wall
//! times and thread count aside); `stream --out DIR` and `resume DIR` keep every
//! rank's domain in the run directory's checkpoints.
//!
//! `mpirun -n R sphturb stream SCENE --ensemble K [--out DIR]` and, for a run
//! directory, `mpirun -n R sphturb resume DIR`. Every rank resolves the scene (and
//! its pilot and Δt probe) alike; rank 0 alone writes: the JSON lines, and the run
//! directory with every member's state in its checkpoints. MPI is called from the
//! main thread only; the engine's parallel loops run on rayon's global pool, sized
//! for the ranks sharing a node (cores / `OMPI_COMM_WORLD_LOCAL_SIZE`).

use super::args::StreamArgs;
use super::support::{
    balance_of, into_dir, run_exit, stop_flag, stream_exit, with_output, write_dir_report, StartDir,
};
use crate::drivers::domain_mpi::MpiTransport;
use crate::drivers::longrun::Prepared;
use crate::drivers::run::{run_with, RunEnd, RunOptions};
use crate::drivers::rundir::SplitSpec;
use crate::drivers::stream::{stream_member, Control, Link, MpiLink, Sink, StreamOptions};
use crate::scene::Resolved;
use crate::sph::decomposed::Decomposed;
use crate::sph::domain::Balance;
use crate::sph::engine::Simulation;
use anyhow::{Context, Result};
use mpi::traits::Communicator;
use std::path::Path;
use std::process::ExitCode;

/// An initialised MPI world of more than one process (finalised on drop).
pub struct World {
    _universe: mpi::environment::Universe,
    link: MpiLink,
}

impl World {
    pub fn rank(&self) -> usize {
        self.link.rank()
    }

    pub fn size(&self) -> usize {
        self.link.size()
    }
}

/// MPI initialised; `None` when this process is alone (no mpirun, or `-n 1`).
pub fn world() -> Result<Option<World>> {
    let universe = mpi::initialize().context("MPI could not be initialised")?;
    let world = universe.world();
    if world.size() == 1 {
        return Ok(None);
    }
    Ok(Some(World {
        link: MpiLink::new(world),
        _universe: universe,
    }))
}

/// Rayon's global pool for this rank: `threads`, or the node's cores shared among
/// its ranks.
fn start_threads(threads: Option<usize>) -> Result<usize> {
    let local = std::env::var("OMPI_COMM_WORLD_LOCAL_SIZE")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    let threads = threads.unwrap_or_else(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / local).max(1)
    });
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("cannot start the worker threads")?;
    Ok(threads)
}

/// `run SCENE` with the box split over the ranks; `calibrate` resolves the
/// scene's pilot run (on every rank alike).
pub fn run_split(
    mut w: World,
    cfg: Resolved,
    threads: Option<usize>,
    timing: bool,
    output: &Option<String>,
    balance: Balance,
    calibrate: &dyn Fn(Resolved) -> Result<Resolved>,
) -> Result<ExitCode> {
    let threads = start_threads(threads)?;
    let ready = calibrate(cfg).and_then(|cfg| {
        let mut d = Decomposed::from_scene(&cfg, MpiTransport::new(&w._universe.world()))?;
        d.set_balance(balance);
        Ok((cfg, d))
    });
    let (cfg, d) = agree(&mut w, ready)?;
    let opts = RunOptions {
        threads,
        timing,
        domains: w.size(),
    };
    let end = if w.rank() == 0 {
        with_output(output, |out| run_with(&cfg, &opts, d, out))?
    } else {
        run_with(&cfg, &opts, d, &mut std::io::sink())?
    };
    Ok(match end {
        RunEnd::Unstable(_) if w.rank() != 0 => ExitCode::from(3),
        end => run_exit(end),
    })
}

/// `stream SCENE` (no `--ensemble`) with the box split over the ranks: every rank
/// steps its slab, rank 0 runs the stages on gathered frames and writes the JSON
/// lines (`drivers/stream/split.rs`), or into the run directory `prepare` creates
/// (called on rank 0 only).
pub fn stream_split(
    mut w: World,
    a: &StreamArgs,
    cfg: &Resolved,
    opts: &StreamOptions,
    prepare: Option<StartDir>,
) -> Result<ExitCode> {
    let mut opts = opts.clone();
    opts.threads = start_threads(a.threads)?;
    let prepared = prepare_dir(&mut w, &opts, prepare)?;
    let origin = Origin::New {
        balance: balance_of(&a.balance)?,
    };
    let out = (&a.output, a.long_run.quiet);
    split_stream(w, cfg, &opts, origin, prepared, out)
}

/// `resume DIR` of a run split into `spec.domains` domains, one per rank: rank 0
/// prepares the directory (checks, truncation) and sends every rank its domain's
/// state from the checkpoint.
pub fn resume_split(
    mut w: World,
    dir: &str,
    spec: SplitSpec,
    threads: Option<usize>,
    quiet: bool,
    prepare: &dyn Fn(usize) -> Result<Prepared>,
) -> Result<ExitCode> {
    if spec.domains != w.size() {
        anyhow::bail!(
            "{dir} holds a run split into {} domains: resume it under `mpirun -n {}`, or without mpirun (one process then holds every domain); this is mpirun -n {}",
            spec.domains,
            spec.domains,
            w.size()
        );
    }
    let (cfg, opts, prepared) = resumed(&mut w, dir, threads, quiet, prepare)?;
    split_stream(w, &cfg, &opts, Origin::Resumed, prepared, (&None, quiet))
}

/// How a split stream's domains start.
enum Origin {
    /// Split from the scene's initial state (slabs of equal height).
    New { balance: Balance },
    /// Restored from the checkpoint of rank 0's run directory.
    Resumed,
}

/// A split stream on this rank; rank 0 writes into `prepared` (its run directory)
/// or to `out.0` (stdout when `None`), `out.1` silencing the progress.
fn split_stream(
    mut w: World,
    cfg: &Resolved,
    opts: &StreamOptions,
    origin: Origin,
    prepared: Option<Prepared>,
    out: (&Option<String>, bool),
) -> Result<ExitCode> {
    let transport = MpiTransport::new(&w._universe.world());
    let ready = (|| -> Result<(Simulation, Decomposed<MpiTransport>)> {
        match origin {
            Origin::New { balance } => {
                let mut d = Decomposed::from_scene(cfg, transport)?;
                d.set_balance(balance);
                Ok(d)
            }
            Origin::Resumed => {
                let bytes = prepared
                    .as_ref()
                    .and_then(|p| p.dir.resume.as_ref())
                    .map(|p| p.engine.as_slice());
                Decomposed::restore(cfg, bytes, transport)
                    .map_err(|e| anyhow::anyhow!("cannot resume: {e}"))
            }
        }
        .map(|mut d| {
            // Rank 0's view of the run until its first gather; elsewhere unread.
            let view = match d.whole() {
                Some(v) => v,
                None => d.parts().next().expect("a rank holds a domain").clone(),
            };
            (view, d)
        })
    })();
    let (sim, mut d) = agree(&mut w, ready)?;
    let root = w.rank() == 0;
    if let Some(p) = prepared {
        return into_dir(p, out.1, |cfg, opts, ctl, sink| {
            crate::drivers::stream::stream_split(cfg, opts, &mut d, sim, true, ctl, sink)
        });
    }
    let mut ctl = Control {
        stop: Some(stop_flag()?),
        dir: None,
        progress: false,
    };
    if root {
        let end = with_output(out.0, |o| {
            let mut sink = Sink::new(o);
            crate::drivers::stream::stream_split(cfg, opts, &mut d, sim, true, &mut ctl, &mut sink)
        })?;
        return Ok(stream_exit(end, None));
    }
    let mut quiet_out = std::io::sink();
    let mut sink = Sink::new(&mut quiet_out);
    crate::drivers::stream::stream_split(cfg, opts, &mut d, sim, false, &mut ctl, &mut sink)?;
    Ok(ExitCode::SUCCESS)
}

/// `resume DIR` on this rank: rank 0 prepares the directory (checks, truncation,
/// its notice on stderr), the others read its scene and options.
fn resumed(
    w: &mut World,
    dir: &str,
    threads: Option<usize>,
    quiet: bool,
    prepare: &dyn Fn(usize) -> Result<Prepared>,
) -> Result<(Resolved, StreamOptions, Option<Prepared>)> {
    let threads = start_threads(threads)?;
    if w.rank() != 0 {
        let (cfg, opts) = agree(w, read_definition(dir, threads))?;
        return Ok((cfg, opts, None));
    }
    let p = agree(w, prepare(threads))?;
    if let Some(n) = &p.dir.resume_notice {
        if !quiet {
            eprintln!("sphturb: {n}");
        }
    }
    Ok((p.cfg.clone(), p.opts.clone(), Some(p)))
}

/// A run directory's scene and options, as a rank other than 0 reads them.
fn read_definition(dir: &str, threads: usize) -> Result<(Resolved, StreamOptions)> {
    let d = crate::drivers::rundir::RunDir::open(Path::new(dir))?;
    let (cfg, spec, _) = crate::drivers::longrun::resolve(&d)?;
    let mut opts = spec.options;
    opts.threads = threads;
    Ok((cfg, opts))
}

/// K members over R ranks: K must be a multiple of R.
fn check_split(k: usize, ranks: usize) -> Result<()> {
    if !k.is_multiple_of(ranks) {
        anyhow::bail!("invalid value for `--ensemble`: {k}; under mpirun -n {ranks} the members are split evenly over the ranks: give a multiple of {ranks}");
    }
    Ok(())
}

/// `stream SCENE --ensemble K` on this rank. `prepare` creates the run directory
/// (`--out`) and is called on rank 0 only.
pub fn stream(
    mut w: World,
    a: &StreamArgs,
    cfg: &Resolved,
    opts: &StreamOptions,
    k: usize,
    prepare: Option<StartDir>,
) -> Result<ExitCode> {
    check_split(k, w.link.size())?;
    let mut opts = opts.clone();
    opts.threads = start_threads(a.threads)?;
    let prepared = prepare_dir(&mut w, &opts, prepare)?;
    run(w, cfg, &opts, k, prepared, &a.output, a.long_run.quiet)
}

/// `resume DIR` on this rank: rank 0 prepares the directory (checks, truncation),
/// the others read its scene and options; the checkpoint's member states go out
/// from rank 0.
pub fn resume(
    mut w: World,
    dir: &str,
    threads: Option<usize>,
    quiet: bool,
    prepare: &dyn Fn(usize) -> Result<Prepared>,
) -> Result<ExitCode> {
    let (cfg, opts, prepared) = resumed(&mut w, dir, threads, quiet, prepare)?;
    let Some(k) = opts.ensemble else {
        anyhow::bail!("{dir} holds a single run, not an ensemble: resume it without mpirun");
    };
    check_split(k, w.link.size())?;
    run(w, &cfg, &opts, k, prepared, &None, quiet)
}

/// The run directory `prepare` creates on rank 0 (`--out`), the refusal of a
/// non-empty one agreed: every rank has looked at the directory (the command line's
/// check before the pilot) before rank 0 creates it, so that none sees rank 0's files.
fn prepare_dir(
    w: &mut World,
    opts: &StreamOptions,
    prepare: Option<StartDir>,
) -> Result<Option<Prepared>> {
    let Some(f) = prepare else {
        return Ok(None);
    };
    agree::<()>(w, Ok(()))?;
    if w.rank() == 0 {
        Ok(Some(agree(w, f(opts))?))
    } else {
        agree::<()>(w, Ok(()))?;
        Ok(None)
    }
}

/// Every rank learns whether every rank's `r` is Ok; each returns its own error,
/// or says another rank failed.
fn agree<T>(w: &mut World, r: Result<T>) -> Result<T> {
    let bits = w
        .link
        .or_all(r.is_err() as u8)
        .map_err(anyhow::Error::msg)?;
    match r {
        Err(e) => Err(e),
        Ok(_) if bits != 0 => {
            anyhow::bail!("another rank could not start the run (rank 0 says why)")
        }
        Ok(v) => Ok(v),
    }
}

/// This rank's members: rank 0 writes to `output` or into the run directory.
fn run(
    mut w: World,
    cfg: &Resolved,
    opts: &StreamOptions,
    k: usize,
    prepared: Option<Prepared>,
    output: &Option<String>,
    quiet: bool,
) -> Result<ExitCode> {
    let stop = stop_flag()?;
    let root = w.rank() == 0;
    match prepared {
        Some(p) => {
            let Prepared {
                dir, stats, offset, ..
            } = p;
            let dir_root = dir.dir.root.clone();
            let mut ctl = Control {
                stop: Some(stop),
                dir: Some(dir),
                progress: !quiet,
            };
            let mut file = stats.try_clone().context("cannot reopen stats.jsonl")?;
            let mut sink = Sink::for_file(&mut file, offset, stats);
            let end = stream_member(cfg, opts, k, &mut w.link, &mut ctl, &mut sink)?;
            write_dir_report(&end, &dir_root, quiet);
            Ok(stream_exit(end, Some(&dir_root)))
        }
        None => {
            let mut ctl = Control {
                stop: Some(stop),
                dir: None,
                progress: false,
            };
            let end = if root {
                with_output(output, |out| {
                    let mut sink = Sink::new(out);
                    stream_member(cfg, opts, k, &mut w.link, &mut ctl, &mut sink)
                })?
            } else {
                let mut quiet_out = std::io::sink();
                let mut sink = Sink::new(&mut quiet_out);
                stream_member(cfg, opts, k, &mut w.link, &mut ctl, &mut sink)?
            };
            Ok(stream_exit(end, None))
        }
    }
}
