//! Drivers: what steps a simulation and where its states go.
//!
//! * `run.rs` — `sphturb run`: steps to the end, JSON lines of diagnostics;
//! * `stream/` — `sphturb stream`: frames to the statistics stages (threaded or
//!   inline), their live reports, checkpoints and the stationarity gate;
//! * `pilot.rs` — the pilot run that calibrates c_s for a target Mach number;
//! * `dt_probe.rs` — the probe that fixes Δt for a stream of an adaptive scene;
//! * `rundir.rs`, `longrun.rs` — the run directory of `stream --out DIR` and `resume`;
//! * `calibrating.rs` — that directory while the pilot, Δt probe and Mach pilot run
//!   (`calibration.json`: what `resume` reuses);
//! * `progress.rs` — the progress bar on stderr;
//! * `domain_mpi.rs` (feature `mpi`) — the decomposed run's transport over MPI ranks.
//!
//! Drivers use the engine (`sph`), the stages (`stats`, `pipeline`), the file
//! formats (`io`) and the scene; the analyses (`analysis`) and the commands (`cli`)
//! use the drivers, never the reverse.

pub mod calibrating;
#[cfg(feature = "mpi")]
pub mod domain_mpi;
pub mod dt_probe;
pub mod longrun;
pub mod pilot;
pub mod progress;
pub mod run;
pub mod rundir;
pub mod stream;
