//! File formats, one file each: what is written, how it is read back, and how a bad
//! file is refused (the file, the field and what is allowed).
//!
//! * `npy.rs` — NumPy `.npy` arrays (the reader of recordings, the writer of snapshots);
//! * `snapshot.rs` — particle snapshots (.npy per field, legacy VTK, HDF5);
//! * `gadget_hdf5.rs` — HDF5 in the Gadget/SWIFT layout (snapshots, initial conditions);
//! * `checkpoint.rs` — the checkpoint file: engine, stages and driver state;
//! * `recorded.rs` — recorded frames for `stream --from DIR`.
//!
//! Imports point down only: `io` reads and writes the engine's (`sph`), the scene's
//! and the stages' (`stats`, `pipeline`) data and knows no driver.

pub mod checkpoint;
pub mod gadget_hdf5;
pub mod npy;
pub mod recorded;
pub mod snapshot;
