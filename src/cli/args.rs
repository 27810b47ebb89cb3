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

// Parsed once per process: the size of the `Stream` variant does not matter.
#[allow(clippy::large_enum_variant)]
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
        /// Split the box into this many slabs stepped in one process with ghost
        /// exchanges (the algorithm of `mpirun -n R sphturb run`, which splits
        /// over its ranks without this option; docs/ensembles.md).
        #[arg(long, value_name = "R")]
        domains: Option<usize>,
        /// With the run split (`--domains` or mpirun): move the slabs' cuts at every
        /// migration so that they hold equal particle counts (`--balance`, or
        /// `--balance=count`) or equal pair-pass cost (`--balance=cost`: particles
        /// weighted by ρ/ρ0; docs/ensembles.md).
        #[arg(long, value_name = "BY", num_args = 0..=1, require_equals = true, default_missing_value = "count")]
        balance: Option<String>,
    },
    /// Run a scene and compute online statistics from its frames (JSON lines).
    Stream(StreamArgs),
    /// Continue a run directory from its latest checkpoint, bit for bit.
    Resume {
        /// The run directory (`stream --out DIR`).
        dir: String,
        /// Worker threads (default: all cores; results do not depend on it).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Continue from the previous checkpoint (checkpoint.prev.bin), e.g. when
        /// the latest is corrupt.
        #[arg(long)]
        previous: bool,
        /// Resume even though this binary's git revision, compiler or flags differ
        /// from the checkpoint's (same program version required); the continuation
        /// is then not guaranteed to be bit-identical.
        #[arg(long)]
        allow_build_change: bool,
    },
    /// Run a study: a matrix of settings, each timed, with its accuracy measures.
    Study {
        /// The study file (see configs/study-*.toml).
        study: String,
        /// Output directory (default: study-NAME).
        #[arg(long, value_name = "DIR")]
        out: Option<String>,
        /// Replace the files of an earlier study in DIR.
        #[arg(long)]
        force: bool,
        /// Worker threads of every run (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// No line per finished setting on stderr.
        #[arg(long, short)]
        quiet: bool,
        /// Validate every setting and list them, without running.
        #[arg(long)]
        dry_run: bool,
    },
    /// Run the scene set behind the paper's Figs. 2–8 and compare with its numbers.
    Reproduce {
        /// quick (16³–32³, minutes), paper (32³ and 64³, hours) or tiny (tests).
        #[arg(long, default_value = "quick")]
        tier: String,
        /// Output directory (default: reproduce-TIER); running again continues it.
        #[arg(long, value_name = "DIR")]
        out: Option<String>,
        /// Worker threads of every run (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// No line per run on stderr.
        #[arg(long, short)]
        quiet: bool,
        /// Resume interrupted runs even when this binary is another build of the same
        /// version (see `resume --allow-build-change`).
        #[arg(long)]
        allow_build_change: bool,
    },
    /// Merge the statistics of finished run directories of one scene with different
    /// seeds into one ensemble's (JSON lines: one final stats record per stage).
    Merge {
        /// The run directories (`stream --out DIR`), in member order.
        #[arg(required = true)]
        dirs: Vec<String>,
        /// Do not pool the runs' frames: report each run's own headline values side
        /// by side (mean, sd, sd/√K, min, max). For runs that calibrated c_s or Δt
        /// themselves, e.g. each with its own Mach pilot.
        #[arg(long)]
        scatter: bool,
        /// Write the JSON lines to this file instead of stdout.
        #[arg(long, short)]
        output: Option<String>,
    },
    /// Write the report (markdown + SVG figures) of a run directory.
    Report {
        /// The run directory (`stream --out DIR`).
        dir: String,
    },
    /// Validate a scene and print what it implies, without running it.
    Check {
        #[command(flatten)]
        scene: SceneArgs,
    },
}

/// Options of long unattended runs (`stream --out DIR`).
#[derive(Debug, Args)]
pub struct LongRunArgs {
    /// Run directory: resolved scene, run description, stats, checkpoints,
    /// snapshots, report (see docs/long-runs.md).
    #[arg(long, value_name = "DIR")]
    pub out: Option<String>,
    /// Replace an earlier run directory at DIR.
    #[arg(long, requires = "out")]
    pub force: bool,
    /// Checkpoint every this many steps.
    #[arg(long, requires = "out", value_name = "STEPS")]
    pub checkpoint_every: Option<u64>,
    /// Checkpoint every this much simulated time.
    #[arg(long, requires = "out", value_name = "T")]
    pub checkpoint_every_time: Option<f64>,
    /// Checkpoint every this many wall-clock seconds (default 600 when no other
    /// interval is given).
    #[arg(long, requires = "out", value_name = "SECONDS")]
    pub checkpoint_every_wall: Option<f64>,
    /// Write a particle snapshot every this many steps.
    #[arg(long, requires = "out", value_name = "STEPS")]
    pub snapshot_every: Option<u64>,
    /// Snapshot formats, a comma list of npy (a folder of .npy arrays), vtk (legacy VTK
    /// for ParaView), hdf5 (Gadget/SWIFT layout for yt and h5py); default npy,vtk.
    #[arg(
        long,
        requires = "snapshot_every",
        value_name = "LIST",
        value_delimiter = ','
    )]
    pub snapshot_format: Option<Vec<String>>,
    /// No progress bar (it is drawn only when stderr is a terminal anyway).
    #[arg(long, short)]
    pub quiet: bool,
}

/// The arguments of `sphturb stream`.
#[derive(Debug, Args)]
pub struct StreamArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Lags in frames: a list (1,2,4,8) or log:MIN:MAX:COUNT (default 1,2,4,8,16,32).
    #[arg(long)]
    pub lags: Option<String>,
    /// Stages to run (comma list): global, structure, acceleration, density, spectrum.
    #[arg(
        long,
        default_value = "global,structure,acceleration,density",
        value_delimiter = ','
    )]
    pub stages: Vec<String>,
    /// Publish a frame every this many steps.
    #[arg(long, default_value_t = 1)]
    pub stride: u64,
    /// Write the stages' reports every this many frames.
    #[arg(long, default_value_t = 100)]
    pub every: u64,
    /// Write the reports every this much simulated time instead.
    #[arg(long, conflicts_with = "every_wall")]
    pub every_time: Option<f64>,
    /// Write the reports every this many wall-clock seconds instead.
    #[arg(long)]
    pub every_wall: Option<f64>,
    /// Lags in units of the nominal τ_η = (ν/ε0)^½ (comma list), instead of --lags;
    /// converted to whole frames with the fixed Δt and the stride.
    #[arg(long, conflicts_with = "lags")]
    pub lags_tau_eta: Option<String>,
    /// Lags in simulated time, binned by the frames' actual time differences, so the
    /// Δt may stay adaptive (no probe): a list (0.05,0.1,0.2), log:MIN:MAX:COUNT, or
    /// either after `tau_eta:` in units of the nominal τ_η (tau_eta:0.5,1,2).
    #[arg(long, conflicts_with_all = ["lags", "lags_tau_eta"], value_name = "LIST")]
    pub lags_time: Option<String>,
    /// With --lags-time: a frame pair joins bin τ when its time difference lies in
    /// τ(1 ± TOL).
    #[arg(long, requires = "lags_time", value_name = "TOL")]
    pub lag_tolerance: Option<f64>,
    /// Run the stages between steps on the engine's thread pool (side by side, each in
    /// frame order) instead of one thread each.
    #[arg(long)]
    pub inline: bool,
    /// Frames a threaded stage may queue before the simulation waits.
    #[arg(long, default_value_t = 4)]
    pub capacity: usize,
    /// Analyse recorded frames from DIR (t.npy, v.npy, optional a.npy, rho.npy,
    /// x.npy) instead of running a scene.
    #[arg(long, value_name = "DIR")]
    pub from: Option<String>,
    /// Recorded frames: the sound speed for Mach numbers (density stage).
    #[arg(long)]
    pub cs: Option<f64>,
    /// Structure functions: frames kept per history layer; lags beyond it are served
    /// by coarser layers (fewer time origins, lags rounded by at most 1/D). Default:
    /// the largest of 64, 32, 16, … whose history fits 1 GiB.
    #[arg(long)]
    pub history_depth: Option<usize>,
    /// Spectrum stage: transform every this many frames.
    #[arg(long, default_value_t = 10)]
    pub spectrum_every: u64,
    /// Spectrum stage: grid points per side (default: particles per side).
    #[arg(long)]
    pub spectrum_grid: Option<usize>,
    /// Spectrum stage: slope fit range KMIN:KMAX (default 2:n/3).
    #[arg(long)]
    pub spectrum_fit: Option<String>,
    /// Feed frames to the stages from this simulated time on (stationary window),
    /// or `auto`: from when the E_k detector finds the flow stationary.
    #[arg(long, default_value = "0")]
    pub start: String,
    /// Frames per batch for batch-means standard errors.
    #[arg(long, default_value_t = 20)]
    pub batch: usize,
    /// Run K independent realisations (member r with its own seed, recorded in the
    /// header) in lock step and report their merged statistics
    /// (docs/ensembles.md). In this process: K member threads.
    #[arg(long, value_name = "K")]
    pub ensemble: Option<usize>,
    /// Split the run's box into this many slabs stepped in one process with ghost
    /// exchanges, the stages on frames gathered by id (the algorithm of `mpirun -n
    /// R sphturb stream SCENE`, which splits over its ranks without this option;
    /// docs/ensembles.md). With `--out`, each checkpoint holds every domain and
    /// `resume` continues with the same R.
    #[arg(long, value_name = "R")]
    pub domains: Option<usize>,
    /// With the run split (`--domains` or mpirun): move the slabs' cuts at every
    /// migration so that they hold equal particle counts (`--balance`, or
    /// `--balance=count`) or equal pair-pass cost (`--balance=cost`: particles
    /// weighted by ρ/ρ0; docs/ensembles.md).
    #[arg(long, value_name = "BY", num_args = 0..=1, require_equals = true, default_missing_value = "count")]
    pub balance: Option<String>,
    /// Worker threads of the simulation (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the JSON lines to this file instead of stdout.
    #[arg(long, short, conflicts_with = "out")]
    pub output: Option<String>,
    #[command(flatten)]
    pub long_run: LongRunArgs,
}
