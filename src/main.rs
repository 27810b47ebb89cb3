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

/// Lags given in units of the nominal τ_η, as whole frames of the fixed Δt × stride.
fn lags_from_tau_eta(cfg: &Resolved, list: &str, stride: u64) -> Result<Vec<usize>> {
    let (Some(nu), Some((fc, fr))) = (cfg.nu, cfg.forcing) else {
        anyhow::bail!("`--lags-tau-eta` needs viscosity and forcing (τ_η = (ν/ε0)^½)");
    };
    let Some(dt) = cfg.scene.time.fixed_dt else {
        anyhow::bail!("`--lags-tau-eta` needs time.fixed_dt (lags are whole frames)");
    };
    let tau_eta = (nu / (fc + fr)).sqrt();
    let frame = dt * stride as f64;
    let mut out = Vec::new();
    for p in list.split(',') {
        let x: f64 = p.trim().parse().ok().filter(|x: &f64| x.is_finite() && *x > 0.0).ok_or_else(|| {
            anyhow::anyhow!("invalid value for `--lags-tau-eta`: {p}; expected positive numbers like 0.5,1,2,5")
        })?;
        out.push(((x * tau_eta / frame).round() as usize).max(1));
    }
    Ok(out)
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
            every_time,
            every_wall,
            lags_tau_eta,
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
            if history_depth == Some(0) {
                anyhow::bail!("invalid value for `--history-depth`: 0; must be ≥ 1");
            }
            if spectrum_every == 0 {
                anyhow::bail!("invalid value for `--spectrum-every`: 0; must be ≥ 1");
            }

            let lags_frames = parse_lags(lags.as_deref().unwrap_or("1,2,4,8,16,32"))
                .map_err(anyhow::Error::msg)?;
            for (name, v) in [("--every-time", every_time), ("--every-wall", every_wall)] {
                if let Some(v) = v {
                    if !v.is_finite() || v <= 0.0 {
                        anyhow::bail!(
                            "invalid value for `{name}`: {v}; must be a finite number > 0"
                        );
                    }
                }
            }
            let (start, start_auto) = if start == "auto" {
                (0.0, true)
            } else {
                match start.parse::<f64>() {
                    Ok(v) if v.is_finite() && v >= 0.0 => (v, false),
                    _ => anyhow::bail!("invalid value for `--start`: {start}; allowed: a finite time ≥ 0 or `auto`"),
                }
            };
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
            let mut opts = StreamOptions {
                stages,
                lags: lags_frames,
                stride,
                every,
                every_time,
                every_wall,
                start_auto,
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
                if lags_tau_eta.is_some() {
                    anyhow::bail!("`--lags-tau-eta` needs a scene (τ_η comes from ν and ε0); give --lags in frames");
                }
                if start_auto {
                    anyhow::bail!(
                        "`--start auto` needs a scene (the detector reads the engine's E_k)"
                    );
                }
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
                if let Some(list) = &lags_tau_eta {
                    opts.lags = lags_from_tau_eta(&cfg, list, stride)?;
                }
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
