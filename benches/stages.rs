//! Per-frame cost of each online stage at 32³ and 64³, and a whole stream step with
//! the default stage set against a bare step (the 85% requirement).
//!
//! Run: `cargo bench --bench stages` (the statistics' share of the step, measured
//! in lock step against a bare run: `cargo bench --bench stages -- paired`).

mod common;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sphturb::pipeline::{Frame, Mode, Needs, Pipeline, Stage};
use sphturb::scene::Scene;
use sphturb::sph::engine::Simulation;
use sphturb::stats::acceleration::AccelerationStats;
use sphturb::stats::density::DensityStats;
use sphturb::stats::global::GlobalStats;
use sphturb::stats::spectrum::Spectrum;
use sphturb::stats::structure::StructureFunctions;
use std::time::{Duration, Instant};

/// The benches' scene: the paper's method on the default set-up
/// (configs/default-paper.toml, the embedded default until 2026-12-23), so that the
/// figures compare with earlier runs; the AV variants add their sections by `--set`.
const BENCH_SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/default-paper.toml");

fn sim(n: usize) -> Simulation {
    let sets: Vec<String> = [
        format!("particles.n={n}"),
        "time.dynamical_times=".into(),
        "time.end=1e9".into(),
        "time.fixed_dt=0.02".into(),
    ]
    .into();
    let cfg = Scene::load(Some(BENCH_SCENE), &sets)
        .unwrap()
        .resolve()
        .unwrap();
    let mut s = Simulation::new(&cfg);
    for _ in 0..20 {
        s.step().unwrap();
    }
    s
}

fn all_needs() -> Needs {
    Needs {
        velocity: true,
        acceleration: true,
        forcing: true,
        density: true,
        position: true,
        globals: false,
    }
}

fn per_stage(c: &mut Criterion) {
    let mut g = c.benchmark_group("stage");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    for n in [32usize, 64] {
        let s = sim(n);
        let frame = Frame::from_sim(&s, all_needs());
        g.throughput(Throughput::Elements(s.p.n as u64));
        let l = s.cfg.l;
        let mut stages: Vec<(&str, Box<dyn Stage>)> = vec![
            (
                "structure_8lags",
                Box::new(StructureFunctions::new(vec![1, 2, 4, 8, 16, 32, 64, 128], None).unwrap()),
            ),
            ("acceleration", Box::new(AccelerationStats::new(20))),
            ("density", Box::new(DensityStats::default())),
            (
                "spectrum",
                Box::new(Spectrum::new(n, l, 1, (2.0, 10.0)).unwrap()),
            ),
            // The stream's spectrum: the deposit and the normalised interpolation.
            (
                "spectrum_with_interpolation",
                Box::new(
                    Spectrum::new(n, l, 1, (2.0, 10.0))
                        .unwrap()
                        .with_interpolation(n)
                        .unwrap(),
                ),
            ),
        ];
        for (name, st) in stages.iter_mut() {
            g.bench_function(BenchmarkId::new(*name, format!("{n}^3")), |b| {
                b.iter(|| st.consume(&frame).unwrap())
            });
        }
        g.bench_function(BenchmarkId::new("frame_build", format!("{n}^3")), |b| {
            b.iter(|| Frame::from_sim(&s, all_needs()))
        });
        // What the stream does: refill a frame the stages are done with.
        let mut reused = Frame::from_sim(&s, all_needs());
        g.bench_function(BenchmarkId::new("frame_refill", format!("{n}^3")), |b| {
            b.iter(|| reused.fill_from_sim(&s, all_needs()))
        });
        // The global diagnostics a frame carries for the `global` stage: every frame
        // without the particle-noise pair pass, every NOISE_EVERY-th with it.
        for kf in [3, 6] {
            let label = if kf == 3 {
                "large_scale_residual".to_string()
            } else {
                format!("large_scale_residual_k{kf}")
            };
            g.bench_function(BenchmarkId::new(label, format!("{n}^3")), |b| {
                b.iter(|| sphturb::sph::large_scale_fit::residual_share(&s.p.x, &s.p.v, l, kf))
            });
        }
        for (label, noise) in [("frame_globals", false), ("frame_globals_noise", true)] {
            g.bench_function(BenchmarkId::new(label, format!("{n}^3")), |b| {
                b.iter(|| {
                    sphturb::sph::diagnostics::Diagnostics::with(
                        &s,
                        false,
                        noise,
                        sphturb::sph::diagnostics::LargeScaleFit::None,
                    )
                })
            });
        }
    }
    g.finish();
}

/// The CLI's default stage set (global, structure with lags 1–32, acceleration,
/// density).
fn default_stages(s: &Simulation) -> Vec<Box<dyn Stage>> {
    vec![
        Box::new(GlobalStats::new(s.cfg.l, s.cfg.nu, Some(0.01), 20, 100)),
        Box::new(StructureFunctions::new(vec![1, 2, 4, 8, 16, 32], None).unwrap()),
        Box::new(AccelerationStats::new(20)),
        Box::new(DensityStats::default()),
    ]
}

/// One step, its frame refilled from the pipeline's pool and pushed.
fn stream_step(s: &mut Simulation, pipe: &mut Pipeline, needs: Needs) {
    s.step().unwrap();
    let mut f = pipe.take_frame();
    f.fill_from_sim(s, needs);
    pipe.push(f).unwrap();
}

/// A step plus the default stream (global, structure, acceleration, density),
/// against a bare step, at 32³.
fn with_and_without(c: &mut Criterion) {
    let mut g = c.benchmark_group("stream32");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let mut bare = sim(32);
    g.throughput(Throughput::Elements(bare.p.n as u64));
    g.bench_function("step_only", |b| b.iter(|| bare.step().unwrap()));
    for (label, mode) in [
        ("threaded", Mode::Threaded { capacity: 4 }),
        ("inline", Mode::Inline),
    ] {
        let mut s = sim(32);
        let mut pipe = Pipeline::new(default_stages(&s), mode);
        let needs = pipe.needs();
        g.bench_function(format!("step_with_default_stages_{label}"), |b| {
            b.iter(|| stream_step(&mut s, &mut pipe, needs))
        });
        pipe.finish().unwrap();
    }
    g.finish();
}

/// The statistics' cost as a share of the step, measured so that the noise of a
/// shared machine cancels: two simulations of one scene in lock step (the same flow
/// state, step for step), one bare and one feeding the default stages, timed in
/// alternating blocks of `BLOCK` steps, which block goes first alternating too (a
/// threaded block ends when its stages have consumed its frames, `Pipeline::drain`,
/// so its cost is counted whole). Prints, per size and mode, the median and quartiles
/// of (stream block − bare block) / bare block over the block pairs: the extra cost of
/// the statistics relative to the step (issue 14: ≤ 10%). Criterion times the 32³
/// stream step alone too (`paired/stream_step_…`); the ratio is the quantity.
fn paired(c: &mut Criterion) {
    const BLOCK: usize = 2;
    let mut g = c.benchmark_group("paired");
    g.sample_size(10).measurement_time(Duration::from_secs(1));
    for (n, pairs) in [(32usize, 40usize), (64, 16)] {
        for (label, mode) in [
            ("threaded", Mode::Threaded { capacity: 4 }),
            ("inline", Mode::Inline),
        ] {
            let mut bare = sim(n);
            let mut s = sim(n);
            let mut pipe = Pipeline::new(default_stages(&s), mode);
            let needs = pipe.needs();
            // Fill the structure history first (its full cost is per frame once
            // every lag has a past frame).
            for _ in 0..33 {
                bare.step().unwrap();
                stream_step(&mut s, &mut pipe, needs);
            }
            pipe.drain().unwrap();
            let mut ratios = Vec::new();
            for pair in 0..pairs {
                // Alternate which block goes first, so a drift of the machine's speed
                // does not favour either.
                let mut tb = 0.0;
                let mut ts = 0.0;
                for first in [pair % 2 == 0, pair % 2 == 1] {
                    let t = Instant::now();
                    if first {
                        for _ in 0..BLOCK {
                            bare.step().unwrap();
                        }
                        tb = t.elapsed().as_secs_f64();
                    } else {
                        for _ in 0..BLOCK {
                            stream_step(&mut s, &mut pipe, needs);
                        }
                        pipe.drain().unwrap();
                        ts = t.elapsed().as_secs_f64();
                    }
                }
                ratios.push(ts / tb - 1.0);
            }
            assert_eq!(bare.t, s.t, "the two simulations stay in lock step");
            let [lo, median, hi] = common::quartiles_percent(ratios);
            println!(
                "paired {n}^3 {label}: statistics cost {median:+.1}% of the step (median of {pairs} block pairs of {BLOCK} steps; quartiles {lo:+.1}% / {hi:+.1}%)"
            );
            if n == 32 {
                g.bench_function(
                    BenchmarkId::new(format!("stream_step_{label}"), format!("{n}^3")),
                    |b| {
                        b.iter(|| {
                            stream_step(&mut s, &mut pipe, needs);
                            pipe.drain().unwrap();
                        })
                    },
                );
            }
            pipe.finish().unwrap();
        }
    }
    g.finish();
}

criterion_group!(benches, per_stage, with_and_without, paired);
criterion_main!(benches);
