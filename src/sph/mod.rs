//! The SPH engine of Shi, Ellero & Adams (2012), Sec. II–IV.

pub mod artificial_viscosity;
pub mod block;
pub mod density;
pub mod engine;
pub mod eos;
pub mod forces;
pub mod forcing;
pub mod init;
pub mod integrator;
pub mod kernel;
pub mod mach_control;
pub mod neighbour_counts;
pub mod neighbours;
pub mod pairs;
pub mod par;
pub mod particle_noise;
pub mod pressure;
pub mod simd;
pub mod simd32;
pub mod state;
pub mod trig;
pub mod viscosity;
