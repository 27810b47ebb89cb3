//! sphturb: smoothed particle hydrodynamics of forced compressible turbulence
//! (Shi, Ellero & Adams, Phys. Rev. E 85, 036708, 2012), with the statistics
//! computed online while the simulation runs.

// Index loops over several struct-of-arrays fields at once read better than zips.
#![allow(clippy::needless_range_loop)]

pub mod buildinfo;
pub mod check;
pub mod checkpoint;
pub mod cli;
pub mod diagnostics;
pub mod dt_probe;
pub mod error;
pub mod longrun;
pub mod npy;
pub mod pilot;
pub mod pipeline;
pub mod plots;
pub mod progress;
pub mod recorded;
pub mod report;
pub mod reproduce;
pub mod run;
pub mod rundir;
pub mod scene;
pub mod snapshot;
pub mod sph;
pub mod stats;
pub mod stream;
pub mod study;
