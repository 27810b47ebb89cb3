//! sphturb: smoothed particle hydrodynamics of forced compressible turbulence
//! (Shi, Ellero & Adams, Phys. Rev. E 85, 036708, 2012), with the statistics
//! computed online while the simulation runs.

// Layers, each importing only those listed after it:
// `cli` (commands) → `analysis` (study, reproduce, report) → `drivers` (run, stream,
// pilot, run directories) → `io` (file formats) → `pipeline` (frames, the `Stage`
// trait) → `stats` (the online stages) → `scene` (what to simulate) → `sph` (the
// engine) → `error`, `buildinfo`; `scene` also reads its initial-condition file
// through `io::npy`, and `sph::engine`/`sph::init` read the resolved scene (file by
// file the imports have no cycle: `tests/layout.rs`).

// Index loops over several struct-of-arrays fields at once read better than zips.
#![allow(clippy::needless_range_loop)]

pub mod analysis;
pub mod buildinfo;
pub mod cli;
pub mod drivers;
pub mod error;
pub mod io;
pub mod pipeline;
pub mod scene;
pub mod sph;
pub mod stats;
