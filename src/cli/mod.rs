//! The command line: argument types (`args.rs`, clap) and one function per
//! subcommand (`commands.rs`), what they share (`support.rs`: output, stop flag,
//! exit codes) and the MPI edge (`mpi.rs`, feature `mpi`); errors with context
//! (anyhow) at this edge only.
//! The binary (`main.rs`) parses the arguments and calls [`commands::dispatch`].

pub mod args;
pub mod commands;
#[cfg(feature = "mpi")]
pub mod mpi;
mod support;

pub use args::{Cli, Command, LongRunArgs, SceneArgs};
