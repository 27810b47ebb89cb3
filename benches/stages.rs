//! Per-frame cost of each online stage at 32³ and 64³, and a whole stream step with
//! the default stage set against a bare step (the 85% requirement).
//!
//! Run: `cargo bench --bench stages`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sphturb::pipeline::{Frame, Mode, Needs, Pipeline, Stage};
use sphturb::scene::Scene;
use sphturb::sph::engine::Simulation;
use sphturb::stats::acceleration::AccelerationStats;
use sphturb::stats::density::DensityStats;
use sphturb::stats::global::GlobalStats;
use sphturb::stats::spectrum::Spectrum;
use sphturb::stats::structure::StructureFunctions;
use std::time::Duration;

fn sim(n: usize) -> Simulation {
    let sets: Vec<String> = [
        format!("particles.n={n}"),
        "time.dynamical_times=".into(),
        "time.end=1e9".into(),
        "time.fixed_dt=0.02".into(),
    ]
    .into();
    let cfg = Scene::load(None, &sets).unwrap().resolve().unwrap();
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
        ];
        for (name, st) in stages.iter_mut() {
            g.bench_function(BenchmarkId::new(*name, format!("{n}^3")), |b| {
                b.iter(|| st.consume(&frame).unwrap())
            });
        }
        g.bench_function(BenchmarkId::new("frame_build", format!("{n}^3")), |b| {
            b.iter(|| Frame::from_sim(&s, all_needs()))
        });
    }
    g.finish();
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
        // The CLI's default stage set.
        let stages: Vec<Box<dyn Stage>> = vec![
            Box::new(GlobalStats::new(s.cfg.l, s.cfg.nu, Some(0.01), 20, 100)),
            Box::new(StructureFunctions::new(vec![1, 2, 4, 8, 16, 32], None).unwrap()),
            Box::new(AccelerationStats::new(20)),
            Box::new(DensityStats::default()),
        ];
        let mut pipe = Pipeline::new(stages, mode);
        let needs = pipe.needs();
        g.bench_function(format!("step_with_default_stages_{label}"), |b| {
            b.iter(|| {
                s.step().unwrap();
                pipe.push(Frame::from_sim(&s, needs)).unwrap();
            })
        });
        pipe.finish().unwrap();
    }
    g.finish();
}

criterion_group!(benches, per_stage, with_and_without);
criterion_main!(benches);
