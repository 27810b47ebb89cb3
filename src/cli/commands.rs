//! One function per subcommand: arguments checked (each bad value refused with its
//! name, the value and what is allowed), the scene loaded, the driver or analysis
//! called, and the exit code chosen: 0 done, 2 bad input, 3 the run failed (or went
//! unstable), 130 stopped on request. [`dispatch`] picks the function.

use super::args::{Cli, Command, LongRunArgs, SceneArgs, StreamArgs};
use super::support::{
    balance_of, into_dir, run_exit, stop_flag, stream_exit, with_output, StartDir,
};
use crate::drivers::longrun::Prepared;
use crate::drivers::run::{run_with, RunEnd, RunOptions};
use crate::drivers::rundir::{CheckpointPlan, DirPlan, SplitSpec};
use crate::drivers::stream::{
    build_stages, parse_lag_times, parse_lags, stream_recorded, stream_split, stream_with, Control,
    LagTimes, LagUnit, Sink, StreamOptions,
};
use crate::pipeline::Mode;
use crate::scene::{Resolved, Scene};
use crate::sph::decomposed::Decomposed;
use crate::sph::domain::Balance;
use crate::sph::engine::Simulation;
use crate::sph::transport::InProcess;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

/// Runs the parsed command line.
pub fn dispatch(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Check { scene } => check(&scene),
        Command::Run {
            scene,
            threads,
            timing,
            output,
            domains,
            balance,
        } => run_scene(
            &scene,
            threads,
            timing,
            &output,
            domains,
            balance_of(&balance)?,
        ),
        Command::Stream(a) => stream(a),
        Command::Resume {
            dir,
            threads,
            quiet,
            previous,
            allow_build_change,
        } => resume(&dir, threads, quiet, previous, allow_build_change),
        Command::Study {
            study,
            out,
            force,
            threads,
            quiet,
            dry_run,
        } => run_study(&study, out, force, threads, quiet, dry_run),
        Command::Reproduce {
            tier,
            out,
            threads,
            quiet,
            allow_build_change,
        } => reproduce(&tier, out, threads, quiet, allow_build_change),
        Command::Report { dir } => report(&dir),
        Command::Merge {
            dirs,
            output,
            scatter,
        } => merge(&dirs, &output, scatter),
    }
}

/// `sphturb check`: what a scene implies, without running it.
pub fn check(scene: &SceneArgs) -> Result<ExitCode> {
    let cfg = load(scene)?;
    let text = crate::scene::check::report(&cfg);
    let mut out = std::io::stdout().lock();
    // A closed pipe is not an error.
    let _ = out.write_all(text.as_bytes());
    Ok(ExitCode::SUCCESS)
}

/// `sphturb run`: steps a scene to its end, JSON lines of diagnostics.
pub fn run_scene(
    scene: &SceneArgs,
    threads: Option<usize>,
    timing: bool,
    output: &Option<String>,
    domains: Option<usize>,
    balance: Balance,
) -> Result<ExitCode> {
    let cfg = load(scene)?;
    #[cfg(feature = "mpi")]
    {
        if let Some(world) = super::mpi::world()? {
            if domains.is_some() {
                anyhow::bail!("invalid option `--domains` under mpirun: the run is split over the {} ranks; leave it out", world.size());
            }
            return super::mpi::run_split(
                world,
                cfg,
                threads,
                timing,
                output,
                balance,
                &calibrated,
            );
        }
    }
    if domains == Some(0) {
        anyhow::bail!("invalid value for `--domains`: 0; must be ≥ 1");
    }
    if balance.is_on() && domains.unwrap_or(1) < 2 {
        anyhow::bail!("invalid option `--balance`: it balances the slabs of a split run; give `--domains R` (R ≥ 2) or run under mpirun");
    }
    let (pool, threads) = pool(threads)?;
    let cfg = pool.install(|| calibrated(cfg))?;
    let domains = domains.unwrap_or(1);
    let opts = RunOptions {
        threads,
        timing,
        domains,
    };
    let end = pool.install(|| -> Result<RunEnd> {
        if domains == 1 {
            let sim = Simulation::new(&cfg);
            return with_output(output, |w| run_with(&cfg, &opts, sim, w));
        }
        let mut d = Decomposed::from_scene(&cfg, InProcess { ranks: domains })?;
        d.set_balance(balance);
        with_output(output, |w| run_with(&cfg, &opts, d, w))
    })?;
    Ok(run_exit(end))
}

/// `sphturb stream`: the options checked, then recorded frames (`--from DIR`) or a
/// scene (into a run directory with `--out DIR`).
pub fn stream(a: StreamArgs) -> Result<ExitCode> {
    let (pool, threads) = pool(a.threads)?;
    let opts = stream_options(&a, threads)?;
    if a.from.is_some() && a.domains.is_some() {
        anyhow::bail!(
            "invalid option `--domains` with `--from`: recorded frames are not simulated"
        );
    }
    match &a.from {
        Some(dir) => stream_recording(&a, dir, &pool, &opts),
        None => stream_scene(&a, &pool, opts, false),
    }
}

/// A stream of a run split into `spec.domains` domains in this process, to `output`
/// or into the run directory `prepared` (new, or resumed from its checkpoint's
/// domain states).
fn stream_domains(
    pool: &rayon::ThreadPool,
    cfg: &Resolved,
    opts: &StreamOptions,
    spec: SplitSpec,
    output: &Option<String>,
    quiet: bool,
    prepared: Option<Prepared>,
) -> Result<ExitCode> {
    let start = |resume: Option<&[u8]>| -> Result<(Decomposed, Simulation)> {
        match resume {
            Some(bytes) => {
                let ranks = InProcess {
                    ranks: spec.domains,
                };
                let mut d = Decomposed::restore(cfg, Some(bytes), ranks)
                    .map_err(|e| anyhow::anyhow!("cannot resume: {e}"))?;
                let view = d.whole().expect("one process holds every domain");
                Ok((d, view))
            }
            None => {
                let ranks = InProcess {
                    ranks: spec.domains,
                };
                let mut d = Decomposed::from_scene(cfg, ranks)?;
                d.set_balance(spec.balance);
                let view = d.whole().expect("one process holds every domain");
                Ok((d, view))
            }
        }
    };
    pool.install(|| match prepared {
        Some(p) => {
            let resume = p.dir.resume.as_ref().map(|r| r.engine.as_slice());
            let (mut d, view) = start(resume)?;
            into_dir(p, quiet, |cfg, opts, ctl, sink| {
                stream_split(cfg, opts, &mut d, view, true, ctl, sink)
            })
        }
        None => {
            let (mut d, view) = start(None)?;
            let mut ctl = Control {
                stop: Some(stop_flag()?),
                dir: None,
                progress: !quiet && output.is_some(),
            };
            let end = with_output(output, |w| {
                let mut sink = Sink::new(w);
                stream_split(cfg, opts, &mut d, view, true, &mut ctl, &mut sink)
            })?;
            Ok(stream_exit(end, None))
        }
    })
}

/// `--spectrum-fit KMIN:KMAX`.
fn spectrum_fit(f: &str) -> Result<(f64, f64)> {
    let parts: Vec<Option<f64>> = f.split(':').map(|p| p.parse().ok()).collect();
    match parts.as_slice() {
        [Some(a), Some(b)] => Ok((*a, *b)),
        _ => {
            anyhow::bail!("invalid value for `--spectrum-fit`: {f}; expected KMIN:KMAX, e.g. 2:10")
        }
    }
}

/// `--start T|auto`: (T, whether automatic).
fn start_time(start: &str) -> Result<(f64, bool)> {
    if start == "auto" {
        return Ok((0.0, true));
    }
    match start.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok((v, false)),
        _ => anyhow::bail!(
            "invalid value for `--start`: {start}; allowed: a finite time ≥ 0 or `auto`"
        ),
    }
}

/// The stream's options from its arguments and the pool's thread count; every bad
/// value refused by name.
fn stream_options(a: &StreamArgs, threads: usize) -> Result<StreamOptions> {
    let spectrum_fit = a.spectrum_fit.as_deref().map(spectrum_fit).transpose()?;
    if a.history_depth == Some(0) {
        anyhow::bail!("invalid value for `--history-depth`: 0; must be ≥ 1");
    }
    if a.spectrum_every == 0 {
        anyhow::bail!("invalid value for `--spectrum-every`: 0; must be ≥ 1");
    }
    let lags =
        parse_lags(a.lags.as_deref().unwrap_or("1,2,4,8,16,32")).map_err(anyhow::Error::msg)?;
    for (name, v) in [
        ("--every-time", a.every_time),
        ("--every-wall", a.every_wall),
    ] {
        if let Some(v) = v {
            if !v.is_finite() || v <= 0.0 {
                anyhow::bail!("invalid value for `{name}`: {v}; must be a finite number > 0");
            }
        }
    }
    let (start, start_auto) = start_time(&a.start)?;
    let lags_time = match &a.lags_time {
        Some(list) => {
            let (_, taus) = parse_lag_times(list).map_err(anyhow::Error::msg)?;
            let tolerance = a
                .lag_tolerance
                .unwrap_or(crate::stats::structure_time::DEFAULT_TOLERANCE);
            if !tolerance.is_finite() || tolerance <= 0.0 || tolerance >= 1.0 {
                anyhow::bail!(
                    "invalid value for `--lag-tolerance`: {tolerance}; allowed: 0 < TOL < 1"
                );
            }
            Some(LagTimes {
                taus,
                tolerance,
                rule: None,
                first_spacings: None,
            })
        }
        None => None,
    };
    for (name, v) in [
        ("--stride", a.stride),
        ("--every", a.every),
        ("--capacity", a.capacity as u64),
        ("--batch", a.batch as u64),
    ] {
        if v == 0 {
            anyhow::bail!("invalid value for `{name}`: 0; must be ≥ 1");
        }
    }
    Ok(StreamOptions {
        stages: a.stages.clone(),
        lags,
        stride: a.stride,
        every: a.every,
        every_time: a.every_time,
        every_wall: a.every_wall,
        start_auto,
        mode: if a.inline {
            Mode::Inline
        } else {
            Mode::Threaded {
                capacity: a.capacity,
            }
        },
        threads,
        batch: a.batch,
        start,
        spectrum_every: a.spectrum_every,
        spectrum_grid: a.spectrum_grid,
        spectrum_fit,
        history_depth: a.history_depth,
        lags_time,
        ensemble: a.ensemble,
    })
}

/// `stream --from DIR`: recorded frames through the stages.
fn stream_recording(
    a: &StreamArgs,
    dir: &str,
    pool: &rayon::ThreadPool,
    opts: &StreamOptions,
) -> Result<ExitCode> {
    if a.lags_tau_eta.is_some() {
        anyhow::bail!(
            "`--lags-tau-eta` needs a scene (τ_η comes from ν and ε0); give --lags in frames"
        );
    }
    if opts.start_auto {
        anyhow::bail!("`--start auto` needs a scene (the detector reads the engine's E_k)");
    }
    if let Some(list) = &a.lags_time {
        if parse_lag_times(list).map_err(anyhow::Error::msg)?.0 == LagUnit::TauEta {
            anyhow::bail!("`--lags-time tau_eta:…` needs a scene (τ_η comes from ν and ε0); give the lags in simulated time");
        }
    }
    if a.scene.scene.is_some() || !a.scene.set.is_empty() {
        anyhow::bail!("`--from` analyses recorded frames: give no scene and no --set");
    }
    if a.long_run.out.is_some() {
        anyhow::bail!("`--out` runs a scene; `--from` analyses recordings: give one");
    }
    if a.ensemble.is_some() {
        anyhow::bail!(
            "`--ensemble` runs realisations of a scene; `--from` analyses one recording: give one"
        );
    }
    if let Some(c) = a.cs {
        if !c.is_finite() || c <= 0.0 {
            anyhow::bail!("invalid value for `--cs`: {c}; must be a finite number > 0");
        }
    }
    let mut rec = crate::io::recorded::Recorded::open(Path::new(dir))
        .with_context(|| format!("cannot read recorded frames from {dir}"))?;
    let end =
        pool.install(|| with_output(&a.output, |w| stream_recorded(&mut rec, opts, a.cs, w)))?;
    Ok(stream_exit(end, None))
}

/// `stream SCENE`: stage options checked before any output, the pilot and the Δt
/// probe when the scene needs them, then the stream (to stdout, a file, or a run
/// directory).
fn stream_scene(
    a: &StreamArgs,
    pool: &rayon::ThreadPool,
    mut opts: StreamOptions,
    resumed: bool,
) -> Result<ExitCode> {
    let long_run = &a.long_run;
    let cfg = load(&a.scene)?;
    let ensemble = ensemble_size(a)?;
    // Under mpirun, a stream without --ensemble splits the run over the ranks.
    #[cfg(feature = "mpi")]
    let split_world = match ensemble {
        None => super::mpi::world()?,
        Some(_) => None,
    };
    #[cfg(feature = "mpi")]
    if let (Some(w), Some(_)) = (&split_world, a.domains) {
        anyhow::bail!("invalid option `--domains` under mpirun: the run is split over the {} ranks; leave it out", w.size());
    }
    #[cfg(feature = "mpi")]
    let over_ranks = split_world.is_some();
    #[cfg(not(feature = "mpi"))]
    let over_ranks = false;
    if a.domains == Some(0) {
        anyhow::bail!("invalid value for `--domains`: 0; must be ≥ 1");
    }
    let split = over_ranks || a.domains.is_some_and(|r| r > 1);
    let balance = balance_of(&a.balance)?;
    if balance.is_on() && !split {
        anyhow::bail!("invalid option `--balance`: it balances the slabs of a split run; give `--domains R` (R ≥ 2) or run under mpirun");
    }
    if split && ensemble.is_some() {
        anyhow::bail!("invalid option `--domains` with `--ensemble`: an ensemble's members are not split into domains");
    }
    #[cfg(feature = "mpi")]
    let domains = split_world.as_ref().map(|w| w.size()).or(a.domains);
    #[cfg(not(feature = "mpi"))]
    let domains = a.domains;
    let split_spec = split.then(|| SplitSpec {
        domains: domains.expect("a split run has domains"),
        balance,
    });
    lags_in_time_by_default(a, &cfg, ensemble, &mut opts);
    // An adaptive scene with stages that need fixed lags gets a fixed Δt from a
    // probe (`dt_probe.rs`), after the pilot; until then the stages are checked
    // as if it were set.
    // An ensemble's members step in lock step: one fixed Δt for all; the Mach pilot
    // shares the run's steps.
    let probe_dt = cfg.scene.time.fixed_dt.is_none()
        && (ensemble.is_some()
            || cfg.scene.eos.mach_pilot
            || (opts.lags_time.is_none()
                && crate::drivers::dt_probe::stages_need_fixed_dt(&opts.stages)));
    if let Some(list) = &a.lags_time {
        if parse_lag_times(list).map_err(anyhow::Error::msg)?.0 == LagUnit::TauEta {
            let tau_eta = nominal_tau_eta(&cfg, "--lags-time tau_eta:…")?;
            let which = format!(
                "tau_eta: the lags are in units of the nominal τ_η = (ν/ε0)^½ = {tau_eta:.4e}; the effective τ_η (ν + ν_AV against the measured ε_visc + ε_AV) is known only once the run has measured it: the global stage's tau_eta_effective, the report's τ/τ_η,eff column"
            );
            if cfg.av.is_some() && !long_run.quiet {
                eprintln!("sphturb: {which}");
            }
            if let Some(lt) = &mut opts.lags_time {
                lt.taus.iter_mut().for_each(|t| *t *= tau_eta);
                lt.rule = Some(which);
            }
        }
    }
    {
        let mut check = cfg.clone();
        if probe_dt {
            check.scene.time.fixed_dt = Some(crate::scene::check::dt_estimate(&cfg).0);
        }
        if let Some(list) = &a.lags_tau_eta {
            opts.lags = lags_from_tau_eta(&check, list, a.stride)?;
        }
        // Reject bad stage options before any output (and before the pilot).
        build_stages(&check, &opts).map_err(anyhow::Error::msg)?;
    }
    let plan = match &long_run.out {
        Some(_) => Some(DirPlan {
            checkpoint: checkpoint_plan(long_run)?,
            snapshot_every: long_run.snapshot_every,
            snapshot_formats: snapshot_formats(long_run)?,
            split: split_spec,
        }),
        None => None,
    };
    let argv: Vec<String> = std::env::args().collect();
    let mut calibrating = calibrating_dir(long_run, &cfg, &argv, over_ranks, resumed)?;
    let plan_cal = crate::drivers::calibrating::Plan {
        probe: probe_dt,
        from: if opts.start_auto { 0.0 } else { opts.start },
        members: ensemble.unwrap_or(1),
        // The Mach pilot's bar where the run's own would be drawn.
        progress: !long_run.quiet && (a.output.is_some() || long_run.out.is_some()),
    };
    let cfg = pool
        .install(|| crate::drivers::calibrating::calibrate(cfg, calibrating.as_mut(), &plan_cal))?;
    if let Some(p) = &cfg.dt_probe {
        if !long_run.quiet {
            eprintln!("sphturb: {}", probe_cost_note(p, &cfg, ensemble.is_some()));
        }
        if let Some(list) = &a.lags_tau_eta {
            opts.lags = lags_from_tau_eta(&cfg, list, a.stride)?;
        }
    }
    // The run directory (`--out`), created on the process that writes.
    let start = |opts: &StreamOptions| -> Result<Prepared> {
        let (Some(out), Some(plan)) = (&long_run.out, &plan) else {
            unreachable!("called with --out only")
        };
        Ok(crate::drivers::longrun::start(
            Path::new(out),
            long_run.force,
            &cfg,
            opts,
            plan.clone(),
            &argv,
        )?)
    };
    let prepare: Option<StartDir> = long_run.out.as_ref().map(|_| &start as _);
    #[cfg(feature = "mpi")]
    if let Some(world) = split_world {
        return super::mpi::stream_split(world, a, &cfg, &opts, prepare);
    }
    if let Some(spec) = split_spec {
        let prepared = prepare.map(|f| f(&opts)).transpose()?;
        return stream_domains(pool, &cfg, &opts, spec, &a.output, long_run.quiet, prepared);
    }
    #[cfg(feature = "mpi")]
    if let Some(k) = ensemble {
        if let Some(world) = super::mpi::world()? {
            return super::mpi::stream(world, a, &cfg, &opts, k, prepare);
        }
    }
    match prepare {
        Some(f) => stream_dir(f(&opts)?, pool, long_run.quiet),
        None => {
            let mut ctl = Control {
                stop: Some(stop_flag()?),
                dir: None,
                progress: !long_run.quiet && a.output.is_some(),
            };
            let end = pool.install(|| {
                with_output(&a.output, |w| {
                    let mut sink = Sink::new(w);
                    stream_with(&cfg, &opts, &mut ctl, &mut sink)
                })
            })?;
            Ok(stream_exit(end, None))
        }
    }
}

/// The run directory of `--out`, made before the first calibration, which records
/// each result as it finishes (`calibrating.rs`); None without `--out`, and under
/// mpirun, where ranks would race on it: there a non-empty directory is refused
/// here, before the pilot, and the directory appears at the first step.
fn calibrating_dir(
    long_run: &super::args::LongRunArgs,
    cfg: &Resolved,
    argv: &[String],
    over_ranks: bool,
    resumed: bool,
) -> Result<Option<crate::drivers::calibrating::CalibratingDir>> {
    let Some(out) = &long_run.out else {
        return Ok(None);
    };
    let p = Path::new(out);
    if !over_ranks && !launched_by_mpirun() {
        return Ok(Some(crate::drivers::calibrating::CalibratingDir::begin(
            p,
            long_run.force,
            resumed,
            argv,
            &crate::drivers::rundir::scene_text(&cfg.scene),
        )?));
    }
    if !long_run.force
        && p.read_dir()
            .map(|mut d| d.next().is_some())
            .unwrap_or(false)
    {
        crate::drivers::rundir::RunDir::create(p, false)?;
    }
    Ok(None)
}

/// What the probed fixed Δt costs, and why it is fixed (said at a stream's start).
fn probe_cost_note(
    p: &crate::drivers::dt_probe::DtProbe,
    cfg: &Resolved,
    ensemble: bool,
) -> String {
    let (why, hint) = if ensemble {
        ("the ensemble's lock step", "")
    } else if cfg.scene.eos.mach_pilot {
        ("the Mach pilot's shared steps", "")
    } else {
        (
            "the frame lags of --lags",
            "; --lags-time bins the lags in time and keeps Δt adaptive",
        )
    };
    crate::drivers::dt_probe::cost_note(p, why, hint, cfg.t_end)
}

/// A stream of an adaptive scene whose structure stages were given no lags gets
/// them in simulated time (`default_lag_times`), so that Δt stays adaptive: not for
/// an ensemble (lock step) or a Mach pilot (shared steps), which fix Δt anyway and
/// keep the frame lags' default.
fn lags_in_time_by_default(
    a: &StreamArgs,
    cfg: &Resolved,
    ensemble: Option<usize>,
    opts: &mut StreamOptions,
) {
    let named = a.lags.is_some() || a.lags_tau_eta.is_some() || a.lags_time.is_some();
    if named
        || cfg.scene.time.fixed_dt.is_some()
        || ensemble.is_some()
        || cfg.scene.eos.mach_pilot
        || !crate::drivers::dt_probe::stages_need_fixed_dt(&opts.stages)
    {
        return;
    }
    opts.lags_time = Some(crate::drivers::stream::default_lag_times());
}

/// `--ensemble K`: K ≥ 1 members (no snapshots).
fn ensemble_size(a: &StreamArgs) -> Result<Option<usize>> {
    let Some(k) = a.ensemble else {
        return Ok(None);
    };
    if k == 0 {
        anyhow::bail!("invalid value for `--ensemble`: 0; must be ≥ 1 (members)");
    }
    if a.long_run.snapshot_every.is_some() {
        anyhow::bail!("`--snapshot-every` writes one run's particles; an ensemble's members are not snapshotted: run a member alone (`--set seed=S`, S from the header's ensemble.seeds) for its snapshots");
    }
    Ok(Some(k))
}

/// `sphturb merge [--scatter] DIR…`: the combined final stats records.
fn merge(dirs: &[String], output: &Option<String>, scatter: bool) -> Result<ExitCode> {
    use crate::analysis::merge_runs::{merge_runs, MergeMode};
    let paths: Vec<&Path> = dirs.iter().map(Path::new).collect();
    let mode = if scatter {
        MergeMode::SideBySide
    } else {
        MergeMode::Pooled
    };
    let records = merge_runs(&paths, mode)?;
    with_output(output, |w| {
        for r in &records {
            serde_json::to_writer(&mut *w, r)?;
            w.write_all(b"\n")?;
        }
        w.flush()
    })?;
    Ok(ExitCode::SUCCESS)
}

/// `sphturb resume DIR`.
pub fn resume(
    dir: &str,
    threads: Option<usize>,
    quiet: bool,
    previous: bool,
    allow_build_change: bool,
) -> Result<ExitCode> {
    #[cfg(feature = "mpi")]
    if let Some(spec) = spec_of(dir).filter(|s| s.options.ensemble.is_some() || s.split.is_some()) {
        if let Some(world) = super::mpi::world()? {
            let prepare = |t: usize| -> Result<Prepared> {
                Ok(crate::drivers::longrun::resume(
                    Path::new(dir),
                    previous,
                    allow_build_change,
                    t,
                )?)
            };
            return match spec.split {
                Some(split) => {
                    super::mpi::resume_split(world, dir, split, threads, quiet, &prepare)
                }
                None => super::mpi::resume(world, dir, threads, quiet, &prepare),
            };
        }
    }
    if crate::drivers::calibrating::is_calibrating(Path::new(dir)) {
        return resume_calibration(dir, threads, quiet);
    }
    let (pool, threads) = pool(threads)?;
    let prepared =
        crate::drivers::longrun::resume(Path::new(dir), previous, allow_build_change, threads)?;
    if let Some(n) = &prepared.dir.resume_notice {
        if !quiet {
            eprintln!("sphturb: {n}");
        }
    }
    if let Some(spec) = prepared.dir.spec.split {
        let (cfg, opts) = (prepared.cfg.clone(), prepared.opts.clone());
        return stream_domains(&pool, &cfg, &opts, spec, &None, quiet, Some(prepared));
    }
    stream_dir(prepared, &pool, quiet)
}

/// `resume DIR` of a run stopped during its calibration: its recorded `stream`
/// command again, over the same directory, with the calibrations that finished
/// reused (`calibrating.rs`); `--threads` and `--quiet` as given to `resume`.
fn resume_calibration(dir: &str, threads: Option<usize>, quiet: bool) -> Result<ExitCode> {
    use clap::Parser;
    let record = crate::drivers::calibrating::read(Path::new(dir))?;
    let cli = super::args::Cli::try_parse_from(&record.command).map_err(|e| {
        anyhow::anyhow!("{dir}/calibration.json: its command no longer parses: {e}")
    })?;
    let super::args::Command::Stream(mut a) = cli.command else {
        anyhow::bail!("{dir}/calibration.json: its command is not a `stream`");
    };
    let same_dir = a
        .long_run
        .out
        .as_ref()
        .is_some_and(|o| std::fs::canonicalize(o).ok() == std::fs::canonicalize(dir).ok());
    if !same_dir {
        anyhow::bail!(
            "{dir}/calibration.json: its command writes to {:?}, not this directory; run it from the directory it was started in",
            a.long_run.out
        );
    }
    if threads.is_some() {
        a.threads = threads;
    }
    a.long_run.quiet |= quiet;
    a.long_run.force = false;
    if !a.long_run.quiet {
        eprintln!("sphturb: {dir} was stopped during its calibration; continuing its command, reusing what finished");
    }
    let (pool, threads) = pool(a.threads)?;
    let opts = stream_options(&a, threads)?;
    stream_scene(&a, &pool, opts, true)
}

/// Whether this process is one of several that mpirun started (a run without the
/// `mpi` feature never is: it would not join them).
fn launched_by_mpirun() -> bool {
    cfg!(feature = "mpi")
        && ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"]
            .iter()
            .any(|v| {
                std::env::var(v)
                    .ok()
                    .and_then(|s| s.parse::<u32>().ok())
                    .is_some_and(|n| n > 1)
            })
}

/// The run directory's definition (None when it is unreadable: the resume itself
/// then says why).
#[cfg(feature = "mpi")]
fn spec_of(dir: &str) -> Option<crate::drivers::rundir::RunSpec> {
    crate::drivers::rundir::RunDir::open(Path::new(dir))
        .and_then(|d| d.read_definition())
        .ok()
        .map(|(_, spec)| spec)
}

/// `sphturb study FILE`.
pub fn run_study(
    study: &str,
    out: Option<String>,
    force: bool,
    threads: Option<usize>,
    quiet: bool,
    dry_run: bool,
) -> Result<ExitCode> {
    use crate::analysis::study;
    let (spec, base) = study::load(Path::new(study))?;
    if dry_run {
        study::validate(&spec, &base)?;
        let mut o = std::io::stdout().lock();
        for (i, s) in study::settings(&spec)?.iter().enumerate() {
            let _ = writeln!(o, "{i}: {}", s.label);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let dir = std::path::PathBuf::from(out.unwrap_or_else(|| format!("study-{}", spec.name)));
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
        study::run(&spec, &base, threads, |r| {
            if !quiet {
                eprintln!(
                    "sphturb study: {} — {:.2} s, {} steps",
                    r.setting.label, r.wall_s, r.steps
                );
            }
        })
    })?;
    study::write(&result, &dir)?;
    let mut o = std::io::stdout().lock();
    let _ = o.write_all(study::markdown(&result).as_bytes());
    let _ = writeln!(o, "\n(written to {})", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// `sphturb reproduce --tier T`.
pub fn reproduce(
    tier: &str,
    out: Option<String>,
    threads: Option<usize>,
    quiet: bool,
    allow_build_change: bool,
) -> Result<ExitCode> {
    use crate::analysis::reproduce::{self as rp, ReproduceError, Tier};
    let t = Tier::parse(tier).map_err(anyhow::Error::msg)?;
    let dir = std::path::PathBuf::from(out.unwrap_or_else(|| format!("reproduce-{tier}")));
    let (pool, threads) = pool(threads)?;
    let stop = stop_flag()?;
    let wall = std::time::Instant::now();
    let r = pool.install(|| {
        rp::run(t, &dir, threads, allow_build_change, &stop, |id| {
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
        Err(ReproduceError::Interrupted(id)) => {
            eprintln!("sphturb: stopped during run {id}; the same command continues");
            Ok(ExitCode::from(130))
        }
        Err(e) => Err(e.into()),
    }
}

/// `sphturb report DIR`.
pub fn report(dir: &str) -> Result<ExitCode> {
    let p = crate::analysis::report::write(Path::new(dir))?;
    println!("{}", p.display());
    Ok(ExitCode::SUCCESS)
}

// The parts the commands share.

fn load(args: &SceneArgs) -> Result<Resolved> {
    let scene = Scene::load(args.scene.as_deref(), &args.set)?;
    Ok(scene.resolve()?)
}

/// The scene to run: after its pilot run and its Mach pilot, if it asks for them
/// (a run's window: from the Mach control's freeze).
pub(super) fn calibrated(cfg: Resolved) -> Result<Resolved> {
    aimed(piloted(cfg)?, 0.0, 1, false)
}

/// After the pilot run that sets c_s (`eos.pilot_dynamical_times`), if any.
fn piloted(cfg: Resolved) -> Result<Resolved> {
    crate::drivers::pilot::calibrate(&cfg).map_err(|u| anyhow::anyhow!("{u}"))
}

/// After the Mach pilot that aims the Mach control (`eos.mach_pilot`), if any, over
/// the window from the freeze or from `from` when later: it needs the run's fixed
/// Δt, so a stream runs it after its probe; an ensemble's (`members` > 1) runs the
/// members' pilots with one shared control. `bar`: its progress on a terminal.
fn aimed(cfg: Resolved, from: f64, members: usize, bar: bool) -> Result<Resolved> {
    use crate::drivers::{pilot, progress::Progress};
    let progress = match (bar, cfg.scene.eos.mach_pilot) {
        (true, true) => Progress::new(true, cfg.t_end, 0.0, None)
            .labelled(&format!("Mach pilot ({}³ × {members})", cfg.mach_pilot_n())),
        _ => Progress::silent(),
    };
    Ok(pilot::mach_pilot_with_progress(
        &cfg, from, members, &progress,
    )?)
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

/// The scene's nominal Kolmogorov time τ_η = (ν/ε0)^½; `what` names the option that
/// needs it.
fn nominal_tau_eta(cfg: &Resolved, what: &str) -> Result<f64> {
    match (cfg.nu, cfg.forcing) {
        (Some(nu), Some((fc, fr))) if nu > 0.0 => Ok((nu / (fc + fr)).sqrt()),
        _ => anyhow::bail!("`{what}` needs viscosity and forcing (τ_η = (ν/ε0)^½)"),
    }
}

/// Lags given in units of the nominal τ_η, as whole frames of the fixed Δt × stride.
fn lags_from_tau_eta(cfg: &Resolved, list: &str, stride: u64) -> Result<Vec<usize>> {
    let tau_eta = nominal_tau_eta(cfg, "--lags-tau-eta")?;
    let Some(dt) = cfg.scene.time.fixed_dt else {
        anyhow::bail!("`--lags-tau-eta` needs time.fixed_dt (lags are whole frames)");
    };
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

/// Streams into a prepared run directory, then writes its report.
fn stream_dir(p: Prepared, pool: &rayon::ThreadPool, quiet: bool) -> Result<ExitCode> {
    pool.install(|| into_dir(p, quiet, stream_with))
}

/// The `--snapshot-format` list (None: the default npy,vtk).
fn snapshot_formats(a: &LongRunArgs) -> Result<Option<Vec<crate::io::snapshot::Format>>> {
    let Some(list) = &a.snapshot_format else {
        return Ok(None);
    };
    let mut out = Vec::new();
    for s in list {
        let f = crate::io::snapshot::Format::parse(s)
            .map_err(|e| anyhow::anyhow!("invalid value for `--snapshot-format`: {e}"))?;
        if !out.contains(&f) {
            out.push(f);
        }
    }
    Ok(Some(out))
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

/// The error and its causes, each cause once: the library's error messages already
/// name their source (`cannot read scene file F: <the OS error>`), the CLI's contexts
/// do not, so a cause is appended only where the text so far does not hold it.
pub fn error_chain(e: &anyhow::Error) -> String {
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
