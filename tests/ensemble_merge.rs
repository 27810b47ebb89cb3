//! Ensemble merges of the stages (`stats/merge.rs`, `Stage::share` / `Stage::merge`):
//! one member merged into a fresh stage reports as that member; two members merged
//! give the pooled estimates of their definitions; the batch-means errors of K
//! independent members shrink as 1/√K.

mod common;

use common::resolved;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde_json::Value;
use sphturb::drivers::stream::{build_stages, StreamOptions};
use sphturb::pipeline::{Frame, Needs, Stage};
use sphturb::sph::engine::Simulation;

fn opts() -> StreamOptions {
    common::every_stage_options()
}

/// The stages of one member (seed `seed`) after `steps` frames of a forced 8³ run.
fn member(seed: u64, steps: usize, o: &StreamOptions) -> Vec<Box<dyn Stage>> {
    let cfg = resolved(&common::forced_fixed_dt(8, 0, seed), &[]);
    let mut sim = Simulation::new(&cfg);
    let mut stages = build_stages(&cfg, o).unwrap();
    let needs = stages
        .iter()
        .fold(Needs::default(), |a, s| a.union(s.needs()));
    for _ in 0..steps {
        sim.step().unwrap();
        let f = Frame::from_sim(&sim, needs);
        for s in stages.iter_mut() {
            s.consume(&f).unwrap();
        }
    }
    stages
}

fn fresh(o: &StreamOptions) -> Vec<Box<dyn Stage>> {
    build_stages(&resolved(&common::forced_fixed_dt(8, 0, 1), &[]), o).unwrap()
}

fn merged(members: &[&[Box<dyn Stage>]], o: &StreamOptions) -> Vec<Box<dyn Stage>> {
    let mut shell = fresh(o);
    for m in members {
        for (s, x) in shell.iter_mut().zip(m.iter()) {
            s.merge(&x.share()).unwrap();
        }
    }
    shell
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = if let Ok(i) = p.parse::<usize>() {
            &x[i]
        } else {
            &x[*p]
        };
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {x}"))
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-12 * a.abs().max(b.abs()),
        "{what}: {a} against {b}"
    );
}

#[test]
fn one_member_merged_into_a_fresh_stage_reports_as_that_member() {
    let o = opts();
    let a = member(3, 40, &o);
    let m = merged(&[&a], &o);
    for (x, y) in a.iter().zip(&m) {
        assert_eq!(x.report(), y.report(), "stage {}", x.name());
    }
}

#[test]
fn two_members_merge_into_the_pooled_estimates() {
    let o = opts();
    let (a, b) = (member(3, 40, &o), member(4, 40, &o));
    let m = merged(&[&a, &b], &o);
    let rep = |s: &[Box<dyn Stage>], name: &str| {
        s.iter()
            .find(|x| x.name() == name)
            .map(|x| x.report())
            .unwrap()
    };
    // Structure functions: S_p = Σ|δv|^p / samples over both members' samples.
    for stage in ["structure", "structure-unforced"] {
        let (ra, rb, rm) = (rep(&a, stage), rep(&b, stage), rep(&m, stage));
        for lag in 0..4 {
            let na = f(&ra, &["lags", &lag.to_string(), "samples"]);
            let nb = f(&rb, &["lags", &lag.to_string(), "samples"]);
            assert_eq!(f(&rm, &["lags", &lag.to_string(), "samples"]), na + nb);
            for p in 0..6 {
                let path = ["lags", &lag.to_string(), "S", &p.to_string()];
                let pooled = (f(&ra, &path) * na + f(&rb, &path) * nb) / (na + nb);
                close(f(&rm, &path), pooled, &format!("{stage} {path:?}"));
            }
            // Twice the batches, so twice the batch values behind the error.
        }
    }
    // Acceleration: raw moments pool; the flatness of the pool per component.
    let (ra, rb, rm) = (
        rep(&a, "acceleration"),
        rep(&b, "acceleration"),
        rep(&m, "acceleration"),
    );
    for c in 0..3 {
        let s = |r: &Value| f(r, &["rms_components", &c.to_string()]);
        let fl = |r: &Value| f(r, &["flatness_components", &c.to_string()]);
        let m2 = (s(&ra).powi(2) + s(&rb).powi(2)) / 2.0;
        let m4 = (fl(&ra) * s(&ra).powi(4) + fl(&rb) * s(&rb).powi(4)) / 2.0;
        close(fl(&rm), m4 / (m2 * m2), "acceleration flatness");
    }
    assert_eq!(f(&rm, &["frames"]), 80.0);
    // Density: per-mass mean of ln ρ over both (equal particle counts).
    let (ra, rb, rm) = (rep(&a, "density"), rep(&b, "density"), rep(&m, "density"));
    let path = ["ln_rho_per_mass", "mean"];
    close(
        f(&rm, &path),
        (f(&ra, &path) + f(&rb, &path)) / 2.0,
        "density mean",
    );
    let path = ["mach_rms_mean"];
    close(
        f(&rm, &path),
        (f(&ra, &path) + f(&rb, &path)) / 2.0,
        "density Ma",
    );
    // Spectrum: the time average over both members' analysed frames.
    let (ra, rb, rm) = (
        rep(&a, "spectrum"),
        rep(&b, "spectrum"),
        rep(&m, "spectrum"),
    );
    for k in 1..5 {
        let path = ["E_shell", &k.to_string()];
        close(
            f(&rm, &path),
            (f(&ra, &path) + f(&rb, &path)) / 2.0,
            "spectrum",
        );
    }
    // The interpolated estimator's shells with a transfer ≥ 0.1 (k ≤ 2 at 8³).
    for k in 1..=2 {
        let path = ["interpolated", "E_shell", &k.to_string()];
        close(
            f(&rm, &path),
            (f(&ra, &path) + f(&rb, &path)) / 2.0,
            "interpolated spectrum",
        );
    }
    // Global: means over both, the budgets per member, two members.
    let (ra, rb, rm) = (rep(&a, "global"), rep(&b, "global"), rep(&m, "global"));
    assert_eq!(f(&rm, &["members"]), 2.0);
    for q in ["e_kin", "mach", "v_rms"] {
        close(
            f(&rm, &[q, "mean"]),
            (f(&ra, &[q, "mean"]) + f(&rb, &[q, "mean"])) / 2.0,
            q,
        );
        assert_eq!(
            f(&rm, &[q, "batches"]),
            f(&ra, &[q, "batches"]) + f(&rb, &[q, "batches"])
        );
    }
    let path = ["energy_balance", "injected"];
    close(
        f(&rm, &path),
        (f(&ra, &path) + f(&rb, &path)) / 2.0,
        "injected per member",
    );
}

#[test]
fn members_built_differently_are_refused() {
    let o = opts();
    let a = member(3, 12, &o);
    let mut other = o.clone();
    other.lags = vec![1, 2, 3];
    let mut shell = fresh(&other);
    let s = shell.iter_mut().find(|s| s.name() == "structure").unwrap();
    let share = a.iter().find(|s| s.name() == "structure").unwrap().share();
    let e = s.merge(&share).unwrap_err();
    assert!(e.contains("lags"), "{e}");
}

/// Synthetic frames: Gaussian accelerations, independent between frames and members.
fn gaussian_member(
    seed: u64,
    frames: usize,
    batch: usize,
) -> sphturb::stats::acceleration::AccelerationStats {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut s = sphturb::stats::acceleration::AccelerationStats::new(batch);
    let n = 200;
    for k in 0..frames {
        let mut fr = Frame {
            step: k as u64,
            t: k as f64,
            dt: 1.0,
            ..Frame::default()
        };
        for c in 0..3 {
            fr.a[c] = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
            fr.force[c] = vec![0.0; n];
        }
        s.consume(&fr).unwrap();
    }
    s
}

#[test]
fn batch_errors_of_k_independent_members_shrink_as_one_over_root_k() {
    // 8 members of 200 frames (40 batches of 5); the flatness error of one member
    // (averaged over the eight) against the error of their merge: ratio √8.
    let k = 8;
    let members: Vec<_> = (0..k).map(|r| gaussian_member(100 + r, 200, 5)).collect();
    let se = |s: &dyn Stage| s.report()["flatness_se"].as_f64().unwrap();
    let single: f64 = members.iter().map(|m| se(m)).sum::<f64>() / k as f64;
    let mut shell = sphturb::stats::acceleration::AccelerationStats::new(5);
    for m in &members {
        shell.merge(&m.share()).unwrap();
    }
    let ratio = single / se(&shell);
    // The batch-means SE of 40 (320) batches carries a relative sampling error of
    // about 1/√(2·39) = 11% (4%): 2σ around √8 = 2.83.
    assert!(
        (ratio - (k as f64).sqrt()).abs() < 0.25 * (k as f64).sqrt(),
        "ratio {ratio}"
    );
    // And the merged flatness is the Gaussian's 3 within its error.
    let fl = shell.report()["flatness"].as_f64().unwrap();
    assert!((fl - 3.0).abs() < 3.0 * se(&shell), "flatness {fl}");
}
