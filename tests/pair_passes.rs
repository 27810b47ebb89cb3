//! The half-list density and force passes against all pairs by brute force, from
//! the definitions (eqs 6, 8, 9 with the pure pair functions), on disordered states
//! of boxes with one block (8³), 2 × 3 (12³) and 4 × 3 (16³), for every kernel.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::density::summation_density;
use sphturb::sph::engine::Simulation;
use sphturb::sph::forces::{pair_forces, update_pressure};
use sphturb::sph::integrator::drift;
use sphturb::sph::kernel::{Kernel, Lucy, WendlandC2, WendlandC4};
use sphturb::sph::neighbours::min_image;
use sphturb::sph::{pressure, viscosity::espanol_revenga};

struct Reference {
    rho: Vec<f64>,
    n_neigh: Vec<u32>,
    min_r2: f64,
    acc_p: [Vec<f64>; 3],
    acc_v: [Vec<f64>; 3],
}

fn brute_force<K: Kernel>(k: K, sim: &Simulation) -> Reference {
    let p = &sim.p;
    let (n, l, m) = (p.n, sim.cfg.l, p.mass);
    let half = 0.5 * l;
    let eta = sim.cfg.rho0 * sim.cfg.nu.unwrap();
    let d = |i: usize, j: usize| [0, 1, 2].map(|c| min_image(p.x[c][i] - p.x[c][j], l, half));
    let mut rho = vec![0.0; n];
    let mut n_neigh = vec![0u32; n];
    let mut min_r2 = f64::INFINITY;
    for i in 0..n {
        for j in 0..n {
            let r = d(i, j);
            let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            rho[i] += m * k.w(r2.sqrt());
            if j != i {
                n_neigh[i] += (r2 < k.h() * k.h() * (1.0 - 1e-10)) as u32;
                min_r2 = min_r2.min(r2);
            }
        }
    }
    // Pressure and viscous terms from the engine's ρ (the same state).
    let pr: Vec<f64> = (0..n)
        .map(|i| sim.eos.pressure(p.rho[i]) / (p.rho[i] * p.rho[i]))
        .collect();
    let mut acc_p = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut acc_v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    for i in 0..n {
        for j in 0..n {
            if j == i {
                continue;
            }
            let rij = d(i, j);
            let r2 = rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2];
            let f = k.dw_dr_over_r(r2.sqrt());
            let ap = pressure::pair(m, pr[i], pr[j], f, rij);
            let vij = [0, 1, 2].map(|c| p.v[c][i] - p.v[c][j]);
            let coef = 5.0 / 3.0 * eta * m / (p.rho[i] * p.rho[j]);
            let av = espanol_revenga::pair(coef, f, rij, r2, vij);
            for c in 0..3 {
                acc_p[c][i] += ap[c];
                acc_v[c][i] += av[c];
            }
        }
    }
    Reference {
        rho,
        n_neigh,
        min_r2,
        acc_p,
        acc_v,
    }
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |e, (x, y)| e.max((x - y).abs() / scale))
}

/// A disordered state: forced from rest for 30 steps (rebuilds included).
fn developed(n: usize, kernel: &str, precision: &str) -> Simulation {
    let sets = [
        format!("particles.kernel={kernel}"),
        format!("particles.precision={precision}"),
    ];
    let cfg = common::resolved(&common::forced(n), &[&sets[0], &sets[1]]);
    let mut sim = Simulation::new(&cfg);
    for _ in 0..30 {
        sim.step().unwrap();
    }
    sim
}

/// How far the engine's passes may lie from the f64 brute force: relative to the
/// largest value of each field.
struct Tolerance {
    rho: f64,
    acc: f64,
    min_r2: f64,
}

/// f64 passes: round-off of sums in another order.
const F64: Tolerance = Tolerance {
    rho: 1e-13,
    acc: 1e-11,
    min_r2: 1e-13,
};

fn check(n: usize, kernel: &str) {
    compare(&mut developed(n, kernel, "f64"), kernel, &F64);
}

/// The step evaluated the forces at the half-kicked velocities: evaluate them again
/// at the current state, through the engine's passes, then by brute force.
fn compare(sim: &mut Simulation, kernel: &str, tol: &Tolerance) {
    let cfg = sim.cfg.clone();
    let n = cfg.n;
    let eta = cfg.rho0 * cfg.nu.unwrap();
    fn passes<K: Kernel>(k: K, eta: f64, sim: &mut Simulation) -> Reference {
        summation_density(k, &sim.nl, &mut sim.p);
        update_pressure(&sim.eos, &mut sim.p);
        pair_forces::<_, true>(k, eta, &sim.nl, &mut sim.p);
        brute_force(k, sim)
    }
    let r = match kernel {
        "lucy" => passes(Lucy::new(cfg.h), eta, sim),
        "wendland-c2" => passes(WendlandC2::new(cfg.h), eta, sim),
        _ => passes(WendlandC4::new(cfg.h), eta, sim),
    };
    let p = &sim.p;
    let what = format!("{n}³ {kernel}, {} blocks", sim.nl.schedule.block_count());
    let er = max_rel(&p.rho, &r.rho);
    assert!(er < tol.rho, "{what}: density {er:e}");
    // Counted on demand, from the same list (`neighbour_counts.rs`).
    let counts = sim.neighbour_counts();
    let dc: usize = counts
        .iter()
        .zip(&r.n_neigh)
        .map(|(&a, &b)| a.abs_diff(b) as usize)
        .sum();
    // In f64 on the list positions in either precision: exactly the brute force's.
    assert!(dc == 0, "{what}: neighbour counts differ by {dc}");
    let engine_min = p.min_r2.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    // (The passes shift the owner once per block; brute force takes the minimum
    // image per pair: the two roundings may differ in the last bits.)
    assert!(
        (engine_min - r.min_r2).abs() <= tol.min_r2 * r.min_r2,
        "{what}: nearest pair {engine_min} vs {}",
        r.min_r2
    );
    for c in 0..3 {
        let ep = max_rel(&p.acc_p[c], &r.acc_p[c]);
        let ev = max_rel(&p.acc_v[c], &r.acc_v[c]);
        if std::env::var_os("SPHTURB_PRINT_ERRORS").is_some() {
            println!("{what}: density {er:e}, accelerations {c}: {ep:e} {ev:e}");
        }
        assert!(ep < tol.acc, "{what}: pressure acceleration {c}: {ep:e}");
        assert!(ev < tol.acc, "{what}: viscous acceleration {c}: {ev:e}");
    }
}

/// The mixed-precision passes (f32 pair arithmetic, 16 lanes) against the same f64
/// brute force: errors at the level of f32 round-off of positions and terms.
#[test]
fn mixed_precision_passes_match_all_pairs_to_f32_roundoff() {
    let tol = Tolerance {
        rho: 2e-6,
        acc: 1e-5,
        min_r2: 1e-5,
    };
    for (n, kernel) in [(8, "lucy"), (12, "lucy"), (12, "wendland-c4")] {
        let mut sim = developed(n, kernel, "mixed");
        assert_eq!(sim.nl.width(), 16);
        compare(&mut sim, kernel, &tol);
    }
}

#[test]
fn half_list_passes_equal_all_pairs() {
    for (n, kernel) in [
        (8, "lucy"),
        (12, "lucy"),
        (16, "lucy"),
        (12, "wendland-c2"),
        (12, "wendland-c4"),
    ] {
        check(n, kernel);
    }
}

/// Regression: the candidate ranges record the periodic image of their partners at
/// the rebuild; a particle that crosses a face of the box between rebuilds is
/// wrapped in `x` but not in the list positions the passes read, so its pairs keep
/// their image (a pass reading the wrapped positions lost them: "no neighbour
/// within h" at the next step).
#[test]
fn passes_stay_exact_when_particles_cross_the_box_between_rebuilds() {
    let mut sim = developed(12, "lucy", "f64");
    sim.nl.rebuild(&mut sim.p);
    // A uniform drift by 0.45 of the half skin along a diagonal: the pairs are
    // unchanged, every particle that close to a face crosses it, no rebuild is due.
    let d = 0.45 * 0.5 * sim.nl.skin / 3f64.sqrt();
    let v = sim.p.v.clone();
    for c in 0..3 {
        sim.p.v[c]
            .iter_mut()
            .for_each(|x| *x = if c == 1 { -d } else { d });
    }
    drift(&mut sim.p, 1.0, sim.cfg.l);
    sim.p.v = v;
    assert!(!sim.nl.needs_rebuild(&sim.p));
    let crossed = (0..sim.p.n)
        .filter(|&i| (0..3).any(|c| sim.p.x[c][i] != sim.p.x_list[c][i]))
        .count();
    assert!(crossed >= 10, "only {crossed} particles crossed a face");
    compare(&mut sim, "lucy", &F64);
}
