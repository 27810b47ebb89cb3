//! The SPH engine of Shi, Ellero & Adams (2012), Sec. II–IV: the particle state,
//! the kernels, the neighbour list and the pair passes (density, pressure, viscous
//! and artificial viscous forces), the EOS, the forcing, the integrator and the
//! engine that composes them (`engine.rs`), and the global diagnostics of a state
//! (`diagnostics.rs`); the slab decomposition of one run into domains stepped with
//! ghost exchanges through a transport (`domain.rs`, `decomposed.rs`,
//! `transport.rs`; the MPI transport lives at the crate's MPI edge). It imports nothing of the crate but `scene` (what to
//! simulate) and `error`; the drivers above it decide who reads its states.

pub mod artificial_viscosity;
pub mod block;
pub mod cells;
pub mod decomposed;
pub mod density;
pub mod diagnostics;
pub mod domain;
pub mod engine;
pub mod eos;
pub mod forces;
pub mod forcing;
pub mod init;
pub mod integrator;
pub mod kernel;
pub mod large_scale_fit;
pub mod logexp;
pub mod mach_control;
pub mod neighbour_counts;
pub mod neighbours;
pub mod pairs;
pub mod par;
pub mod particle_noise;
pub mod pressure;
pub mod schedule;
pub mod simd;
pub mod simd32;
pub mod state;
pub mod transport;
pub mod trig;
pub mod viscosity;
