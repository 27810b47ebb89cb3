//! The `sphturb` binary: parses the command line and runs it (`cli::commands`).

use clap::Parser;
use sphturb::cli::commands::{dispatch, error_chain};
use sphturb::cli::Cli;
use std::process::ExitCode;

fn main() -> ExitCode {
    match dispatch(Cli::parse()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sphturb: error: {}", error_chain(&e));
            ExitCode::from(2)
        }
    }
}
