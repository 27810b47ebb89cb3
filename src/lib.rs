//! sphturb: smoothed particle hydrodynamics of forced compressible turbulence
//! (Shi, Ellero & Adams, Phys. Rev. E 85, 036708, 2012), with the statistics
//! computed online while the simulation runs.

// Index loops over several struct-of-arrays fields at once read better than zips.
#![allow(clippy::needless_range_loop)]

pub mod buildinfo;
pub mod check;
pub mod cli;
pub mod diagnostics;
pub mod error;
pub mod npy;
pub mod pilot;
pub mod pipeline;
pub mod recorded;
pub mod run;
pub mod scene;
pub mod sph;
pub mod stats;
pub mod stream;
