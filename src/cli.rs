//! Command-line interface: clap arguments, then a typed, validated configuration.

use clap::{Args, Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "sphturb",
    version,
    about = "SPH simulation of forced compressible turbulence with online Lagrangian statistics"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Args)]
pub struct SceneArgs {
    /// Scene file (TOML); the embedded default scene when omitted.
    pub scene: Option<String>,
    /// Override a scene field: --set section.key=value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scene, printing JSON lines: header, live diagnostics, summary.
    Run {
        #[command(flatten)]
        scene: SceneArgs,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Add the wall time split by phase to the summary.
        #[arg(long)]
        timing: bool,
        /// Write the JSON lines to this file instead of stdout.
        #[arg(long, short)]
        output: Option<String>,
    },
    /// Validate a scene and print what it implies, without running it.
    Check {
        #[command(flatten)]
        scene: SceneArgs,
    },
}
