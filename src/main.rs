use anyhow::{Context, Result};
use clap::Parser;
use sphturb::cli::{Cli, Command, SceneArgs};
use sphturb::run::{run, RunEnd, RunOptions};
use sphturb::scene::{Resolved, Scene};
use std::io::Write;
use std::process::ExitCode;

fn load(args: &SceneArgs) -> Result<Resolved> {
    let scene = Scene::load(args.scene.as_deref(), &args.set)?;
    Ok(scene.resolve()?)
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
            let opts = RunOptions { threads, timing };
            let end = pool.install(|| -> Result<RunEnd> {
                match &output {
                    Some(path) => {
                        let f = std::fs::File::create(path)
                            .with_context(|| format!("cannot create output file {path}"))?;
                        let mut w = std::io::BufWriter::new(f);
                        Ok(run(&cfg, &opts, &mut w)?)
                    }
                    None => {
                        let mut w = std::io::stdout().lock();
                        Ok(run(&cfg, &opts, &mut w)?)
                    }
                }
            })?;
            match end {
                RunEnd::Completed | RunEnd::OutputClosed => Ok(ExitCode::SUCCESS),
                RunEnd::Unstable(u) => {
                    eprintln!("sphturb: {u}");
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
