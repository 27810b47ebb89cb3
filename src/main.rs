use anyhow::{Context, Result};
use clap::Parser;
use sphturb::cli::{Cli, Command, SceneArgs};
use sphturb::pipeline::Mode;
use sphturb::run::{run, RunEnd, RunOptions};
use sphturb::scene::{Resolved, Scene};
use sphturb::stream::{
    build_stages, parse_lags, stream, stream_recorded, StreamEnd, StreamOptions,
};
use std::io::Write;
use std::process::ExitCode;

fn load(args: &SceneArgs) -> Result<Resolved> {
    let scene = Scene::load(args.scene.as_deref(), &args.set)?;
    Ok(scene.resolve()?)
}

/// The scene to run: after its pilot run, if it asks for one.
fn calibrated(cfg: Resolved) -> Result<Resolved> {
    sphturb::pilot::calibrate(&cfg).map_err(|u| anyhow::anyhow!("{u}"))
}

fn pool(threads: Option<usize>) -> Result<(rayon::ThreadPool, usize)> {
    if threads == Some(0) {
        anyhow::bail!("invalid value for `--threads`: 0; must be ≥ 1");
    }
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    Ok((pool, threads))
}

/// Runs `f` on stdout or on a new file.
fn with_output<T>(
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

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { scene } => {
            let cfg = load(&scene)?;
            let text = sphturb::check::report(&cfg);
            let mut out = std::io::stdout().lock();
            // A closed pipe is not an error.
            let _ = out.write_all(text.as_bytes());
            Ok(ExitCode::SUCCESS)
        }
        Command::Run {
            scene,
            threads,
            timing,
            output,
        } => {
            let cfg = load(&scene)?;
            let (pool, threads) = pool(threads)?;
            let cfg = pool.install(|| calibrated(cfg))?;
            let opts = RunOptions { threads, timing };
            let end = pool.install(|| with_output(&output, |w| run(&cfg, &opts, w)))?;
            match end {
                RunEnd::Completed | RunEnd::OutputClosed => Ok(ExitCode::SUCCESS),
                RunEnd::Unstable(u) => {
                    eprintln!("sphturb: {u}");
                    Ok(ExitCode::from(3))
                }
            }
        }
        Command::Stream {
            scene,
            lags,
            stages,
            stride,
            every,
            inline,
            capacity,
            batch,
            start,
            spectrum_every,
            spectrum_grid,
            spectrum_fit,
            history_depth,
            from,
            cs,
            threads,
            output,
        } => {
            let spectrum_fit = match spectrum_fit {
                None => None,
                Some(f) => {
                    let parts: Vec<Option<f64>> = f.split(':').map(|p| p.parse().ok()).collect();
                    match parts.as_slice() {
                        [Some(a), Some(b)] => Some((*a, *b)),
                        _ => anyhow::bail!("invalid value for `--spectrum-fit`: {f}; expected KMIN:KMAX, e.g. 2:10"),
                    }
                }
            };
            if history_depth == 0 {
                anyhow::bail!("invalid value for `--history-depth`: 0; must be ≥ 1");
            }
            if spectrum_every == 0 {
                anyhow::bail!("invalid value for `--spectrum-every`: 0; must be ≥ 1");
            }
            if !start.is_finite() || start < 0.0 {
                anyhow::bail!("invalid value for `--start`: {start}; must be a finite time ≥ 0");
            }
            let lags = parse_lags(&lags).map_err(anyhow::Error::msg)?;
            for (name, v) in [
                ("--stride", stride),
                ("--every", every),
                ("--capacity", capacity as u64),
                ("--batch", batch as u64),
            ] {
                if v == 0 {
                    anyhow::bail!("invalid value for `{name}`: 0; must be ≥ 1");
                }
            }
            let (pool, threads) = pool(threads)?;
            let opts = StreamOptions {
                stages,
                lags,
                stride,
                every,
                mode: if inline {
                    Mode::Inline
                } else {
                    Mode::Threaded { capacity }
                },
                threads,
                batch,
                start,
                spectrum_every,
                spectrum_grid,
                spectrum_fit,
                history_depth,
            };
            let end = if let Some(dir) = from {
                if scene.scene.is_some() || !scene.set.is_empty() {
                    anyhow::bail!("`--from` analyses recorded frames: give no scene and no --set");
                }
                if let Some(c) = cs {
                    if !c.is_finite() || c <= 0.0 {
                        anyhow::bail!("invalid value for `--cs`: {c}; must be a finite number > 0");
                    }
                }
                let mut rec = sphturb::recorded::Recorded::open(std::path::Path::new(&dir))
                    .with_context(|| format!("cannot read recorded frames from {dir}"))?;
                pool.install(|| with_output(&output, |w| stream_recorded(&mut rec, &opts, cs, w)))?
            } else {
                let cfg = load(&scene)?;
                // Reject bad stage options before any output (and before the pilot).
                build_stages(&cfg, &opts).map_err(anyhow::Error::msg)?;
                let cfg = pool.install(|| calibrated(cfg))?;
                pool.install(|| with_output(&output, |w| stream(&cfg, &opts, w)))?
            };
            match end {
                StreamEnd::Completed | StreamEnd::OutputClosed => Ok(ExitCode::SUCCESS),
                StreamEnd::Failed(e) => {
                    eprintln!("sphturb: {e}");
                    Ok(ExitCode::from(3))
                }
            }
        }
    }
}

fn main() -> ExitCode {
    match real_main() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sphturb: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
