use anyhow::{Context, Result};
use clap::Parser;
use sphturb::cli::{Cli, Command, LongRunArgs, SceneArgs};
use sphturb::longrun::Prepared;
use sphturb::pipeline::Mode;
use sphturb::run::{run, RunEnd, RunOptions};
use sphturb::rundir::CheckpointPlan;
use sphturb::scene::{Resolved, Scene};
use sphturb::stream::{
    build_stages, parse_lags, stream_recorded, stream_with, Control, Sink, StreamEnd, StreamOptions,
};
use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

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

/// A flag that SIGINT and SIGTERM set (a second signal ends the process at once).
fn stop_flag() -> Result<Arc<AtomicBool>> {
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
fn stream_exit(end: StreamEnd, dir: Option<&std::path::Path>) -> ExitCode {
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

/// Streams into a prepared run directory, then writes its report.
fn stream_dir(p: Prepared, pool: &rayon::ThreadPool, quiet: bool) -> Result<ExitCode> {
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
    let end = pool.install(|| {
        let mut sink = Sink::for_file(&mut file, offset, stats);
        stream_with(&cfg, &opts, &mut ctl, &mut sink)
    })?;
    if !matches!(end, StreamEnd::OutputClosed) {
        match sphturb::report::write(&root) {
            Ok(p) => {
                if !quiet {
                    eprintln!("sphturb: report written to {}", p.display());
                }
            }
            Err(e) => eprintln!("sphturb: cannot write the report: {e}"),
        }
    }
    Ok(stream_exit(end, Some(&root)))
}

fn checkpoint_plan(a: &LongRunArgs) -> Result<CheckpointPlan> {
    if a.checkpoint_every == Some(0) {
        anyhow::bail!("invalid value for `--checkpoint-every`: 0; must be ≥ 1 step");
    }
    if a.snapshot_every == Some(0) {
        anyhow::bail!("invalid value for `--snapshot-every`: 0; must be ≥ 1 step");
    }
    for (name, v) in [
        ("--checkpoint-every-time", a.checkpoint_every_time),
        ("--checkpoint-every-wall", a.checkpoint_every_wall),
    ] {
        if let Some(v) = v {
            if !v.is_finite() || v <= 0.0 {
                anyhow::bail!("invalid value for `{name}`: {v}; must be a finite number > 0");
            }
        }
    }
    let mut plan = CheckpointPlan {
        every_steps: a.checkpoint_every,
        every_time: a.checkpoint_every_time,
        every_wall_s: a.checkpoint_every_wall,
    };
    if plan == CheckpointPlan::default() {
        plan.every_wall_s = Some(600.0);
    }
    Ok(plan)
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
            long_run,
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
            if let Some(dir) = from {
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
                if long_run.out.is_some() {
                    anyhow::bail!("`--out` runs a scene; `--from` analyses recordings: give one");
                }
                if let Some(c) = cs {
                    if !c.is_finite() || c <= 0.0 {
                        anyhow::bail!("invalid value for `--cs`: {c}; must be a finite number > 0");
                    }
                }
                let mut rec = sphturb::recorded::Recorded::open(std::path::Path::new(&dir))
                    .with_context(|| format!("cannot read recorded frames from {dir}"))?;
                let end = pool.install(|| {
                    with_output(&output, |w| stream_recorded(&mut rec, &opts, cs, w))
                })?;
                return Ok(stream_exit(end, None));
            }
            let cfg = load(&scene)?;
            // An adaptive scene with stages that need fixed lags gets a fixed Δt from a
            // probe (`dt_probe.rs`), after the pilot; until then the stages are checked
            // as if it were set.
            let probe_dt = cfg.scene.time.fixed_dt.is_none()
                && sphturb::dt_probe::stages_need_fixed_dt(&opts.stages);
            {
                let mut check = cfg.clone();
                if probe_dt {
                    check.scene.time.fixed_dt = Some(sphturb::check::dt_estimate(&cfg).0);
                }
                if let Some(list) = &lags_tau_eta {
                    opts.lags = lags_from_tau_eta(&check, list, stride)?;
                }
                // Reject bad stage options before any output (and before the pilot).
                build_stages(&check, &opts).map_err(anyhow::Error::msg)?;
            }
            let plan = match &long_run.out {
                Some(_) => Some(checkpoint_plan(&long_run)?),
                None => None,
            };
            // Refuse a non-empty directory before the pilot runs.
            if let Some(out) = &long_run.out {
                let p = std::path::Path::new(out);
                if !long_run.force
                    && p.read_dir()
                        .map(|mut d| d.next().is_some())
                        .unwrap_or(false)
                {
                    sphturb::rundir::RunDir::create(p, false)?;
                }
            }
            let mut cfg = pool.install(|| calibrated(cfg))?;
            if probe_dt {
                let p = pool
                    .install(|| sphturb::dt_probe::probe(&cfg))
                    .map_err(|u| {
                        anyhow::anyhow!("the probe run that fixes Δt went unstable: {u}")
                    })?;
                cfg.scene.time.fixed_dt = Some(p.fixed_dt);
                cfg.dt_probe = Some(p);
                if let Some(list) = &lags_tau_eta {
                    opts.lags = lags_from_tau_eta(&cfg, list, stride)?;
                }
            }
            match (&long_run.out, plan) {
                (Some(out), Some(plan)) => {
                    let argv: Vec<String> = std::env::args().collect();
                    let prepared = sphturb::longrun::start(
                        std::path::Path::new(out),
                        long_run.force,
                        &cfg,
                        &opts,
                        plan,
                        long_run.snapshot_every,
                        &argv,
                    )?;
                    stream_dir(prepared, &pool, long_run.quiet)
                }
                _ => {
                    let mut ctl = Control {
                        stop: Some(stop_flag()?),
                        dir: None,
                        progress: !long_run.quiet && output.is_some(),
                    };
                    let end = pool.install(|| {
                        with_output(&output, |w| {
                            let mut sink = Sink::new(w);
                            stream_with(&cfg, &opts, &mut ctl, &mut sink)
                        })
                    })?;
                    Ok(stream_exit(end, None))
                }
            }
        }
        Command::Resume {
            dir,
            threads,
            quiet,
            previous,
            allow_build_change,
        } => {
            let (pool, threads) = pool(threads)?;
            let prepared = sphturb::longrun::resume(
                std::path::Path::new(&dir),
                previous,
                allow_build_change,
                threads,
            )?;
            if let Some(n) = &prepared.dir.resume_notice {
                if !quiet {
                    eprintln!("sphturb: {n}");
                }
            }
            stream_dir(prepared, &pool, quiet)
        }
        Command::Study {
            study,
            out,
            force,
            threads,
            quiet,
            dry_run,
        } => {
            let (spec, base) = sphturb::study::load(std::path::Path::new(&study))?;
            if dry_run {
                sphturb::study::validate(&spec, &base)?;
                let mut o = std::io::stdout().lock();
                for (i, s) in sphturb::study::settings(&spec)?.iter().enumerate() {
                    let _ = writeln!(o, "{i}: {}", s.label);
                }
                return Ok(ExitCode::SUCCESS);
            }
            let dir =
                std::path::PathBuf::from(out.unwrap_or_else(|| format!("study-{}", spec.name)));
            if !force
                && dir
                    .read_dir()
                    .map(|mut d| d.next().is_some())
                    .unwrap_or(false)
            {
                anyhow::bail!(
                    "output directory {} is not empty; choose another with --out, or pass --force",
                    dir.display()
                );
            }
            let (pool, threads) = pool(threads)?;
            let result = pool.install(|| {
                sphturb::study::run(&spec, &base, threads, |r| {
                    if !quiet {
                        eprintln!(
                            "sphturb study: {} — {:.2} s, {} steps",
                            r.setting.label, r.wall_s, r.steps
                        );
                    }
                })
            })?;
            sphturb::study::write(&result, &dir)?;
            let mut o = std::io::stdout().lock();
            let _ = o.write_all(sphturb::study::markdown(&result).as_bytes());
            let _ = writeln!(o, "\n(written to {})", dir.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Reproduce {
            tier,
            out,
            threads,
            quiet,
            allow_build_change,
        } => {
            let t = sphturb::reproduce::Tier::parse(&tier).map_err(anyhow::Error::msg)?;
            let dir = std::path::PathBuf::from(out.unwrap_or_else(|| format!("reproduce-{tier}")));
            let (pool, threads) = pool(threads)?;
            let stop = stop_flag()?;
            let wall = std::time::Instant::now();
            let r = pool.install(|| {
                sphturb::reproduce::run(t, &dir, threads, allow_build_change, &stop, |id| {
                    if !quiet {
                        eprintln!(
                            "sphturb reproduce: run {id} (at {:.0} s)",
                            wall.elapsed().as_secs_f64()
                        );
                    }
                })
            });
            match r {
                Ok(p) => {
                    println!("{}", p.display());
                    if !quiet {
                        eprintln!(
                            "sphturb reproduce: done in {:.0} s",
                            wall.elapsed().as_secs_f64()
                        );
                    }
                    Ok(ExitCode::SUCCESS)
                }
                Err(sphturb::reproduce::ReproduceError::Interrupted(id)) => {
                    eprintln!("sphturb: stopped during run {id}; the same command continues");
                    Ok(ExitCode::from(130))
                }
                Err(e) => Err(e.into()),
            }
        }
        Command::Report { dir } => {
            let p = sphturb::report::write(std::path::Path::new(&dir))?;
            println!("{}", p.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The error and its causes, each cause once: the library's error messages already
/// name their source (`cannot read scene file F: <the OS error>`), the CLI's contexts
/// do not, so a cause is appended only where the text so far does not hold it.
fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

fn main() -> ExitCode {
    match real_main() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("sphturb: error: {}", error_chain(&e));
            ExitCode::from(2)
        }
    }
}
