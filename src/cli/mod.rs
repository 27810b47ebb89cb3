//! The command line: argument types (`args.rs`, clap) and one function per
//! subcommand (`commands.rs`), errors with context (anyhow) at this edge only.
//! The binary (`main.rs`) parses the arguments and calls [`commands::dispatch`].

pub mod args;
pub mod commands;
#[cfg(feature = "mpi")]
pub mod mpi;

pub use args::{Cli, Command, LongRunArgs, SceneArgs};
