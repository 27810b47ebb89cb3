//! What every subcommand's edge shares: the output (stdout or a new file), the
//! stop flag that SIGINT/SIGTERM set, a run's and a stream's exit codes, a stream
//! into a run directory and the report the directory gets when its stream ends.
//! Used by `commands.rs` and `mpi.rs`.

use crate::drivers::longrun::Prepared;
use crate::drivers::run::RunEnd;
use crate::drivers::stream::{Control, Sink, StreamEnd, StreamOptions};
use crate::scene::Resolved;
use crate::sph::domain::Balance;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Runs `f` on stdout or on a new file.
pub fn with_output<T>(
    output: &Option<String>,
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<T>,
) -> Result<T> {
    match output {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("cannot create output file {path}"))?;
            let mut w = std::io::BufWriter::new(file);
            Ok(f(&mut w)?)
        }
        None => {
            let mut w = std::io::stdout().lock();
            Ok(f(&mut w)?)
        }
    }
}
/// A flag that SIGINT and SIGTERM set (a second signal ends the process at once).
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))
            .context("cannot install the signal handlers")?;
        signal_hook::flag::register(sig, Arc::clone(&flag))
            .context("cannot install the signal handlers")?;
    }
    Ok(flag)
}
/// Exit code of a stream: 0 done (or closed pipe), 3 failed, 130 stopped on request.
pub fn stream_exit(end: StreamEnd, dir: Option<&std::path::Path>) -> ExitCode {
    match end {
        StreamEnd::Completed | StreamEnd::OutputClosed => ExitCode::SUCCESS,
        StreamEnd::Failed(e) => {
            eprintln!("sphturb: {e}");
            ExitCode::from(3)
        }
        StreamEnd::BadInput(e) => {
            eprintln!("sphturb: error: {e}");
            ExitCode::from(2)
        }
        StreamEnd::Interrupted { step, t } => {
            match dir {
                Some(d) => eprintln!(
                    "sphturb: stopped at step {step}, t = {t}; checkpoint written: `sphturb resume {}` continues",
                    d.display()
                ),
                None => eprintln!("sphturb: stopped at step {step}, t = {t}"),
            }
            ExitCode::from(130)
        }
    }
}
/// A run directory's report, written when its stream ends (unless its output closed).
pub fn write_dir_report(end: &StreamEnd, root: &Path, quiet: bool) {
    if matches!(end, StreamEnd::OutputClosed) {
        return;
    }
    match crate::analysis::report::write(root) {
        Ok(p) => {
            if !quiet {
                eprintln!("sphturb: report written to {}", p.display());
            }
        }
        Err(e) => eprintln!("sphturb: cannot write the report: {e}"),
    }
}

/// The exit code of a finished `run`.
pub fn run_exit(end: RunEnd) -> ExitCode {
    match end {
        RunEnd::Completed | RunEnd::OutputClosed => ExitCode::SUCCESS,
        RunEnd::Unstable(u) => {
            eprintln!("sphturb: {u}");
            ExitCode::from(3)
        }
    }
}

/// `--balance[=BY]`: off when absent.
pub fn balance_of(arg: &Option<String>) -> Result<Balance> {
    match arg {
        None => Ok(Balance::Off),
        Some(s) => Balance::parse(s).map_err(anyhow::Error::msg),
    }
}

/// Creates a new run directory for the stream's options (`stream --out`).
pub type StartDir<'a> = &'a dyn Fn(&StreamOptions) -> Result<Prepared>;

/// A stream into the run directory `p` (new or resumed): `stream` runs with the
/// directory's scene, options and control, writing into its stats file; the report
/// follows.
pub fn into_dir(
    p: Prepared,
    quiet: bool,
    stream: impl FnOnce(
        &Resolved,
        &StreamOptions,
        &mut Control,
        &mut Sink,
    ) -> std::io::Result<StreamEnd>,
) -> Result<ExitCode> {
    let Prepared {
        cfg,
        opts,
        dir,
        stats,
        offset,
    } = p;
    let root = dir.dir.root.clone();
    let mut ctl = Control {
        stop: Some(stop_flag()?),
        dir: Some(dir),
        progress: !quiet,
    };
    let mut file = stats.try_clone().context("cannot reopen stats.jsonl")?;
    let mut sink = Sink::for_file(&mut file, offset, stats);
    let end = stream(&cfg, &opts, &mut ctl, &mut sink)?;
    write_dir_report(&end, &root, quiet);
    Ok(stream_exit(end, Some(&root)))
}
