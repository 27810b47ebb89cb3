//! Hard cases stay stable: the paper's hardest (Ma = 10, ν = 1e-4, nominal
//! Re_λ ≈ 1000) and its stiffest (Ma = 0.1, smallest Δt), at 16³, forced from rest
//! to t = 24 (three dynamical times of the estimated v′, well past the transient of
//! about one T_D): finite state, positive bounded density, energy bounded by the
//! energy injected, no pair closer than 0.005 Δx.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::diagnostics::Diagnostics;
use sphturb::sph::engine::Simulation;

fn hard_case(mach: f64, nu: f64) {
    let toml = format!(
        r#"
[particles]
n = 16
[eos]
target_mach = {mach}
[viscosity]
model = "espanol-revenga"
nu = {nu}
[forcing]
model = "kida-orszag"
fr = 0.01
[time]
end = 24.0
"#
    );
    let cfg = common::resolved(&toml, &[]);
    let mut sim = Simulation::new(&cfg);
    let mut min_pair = f64::INFINITY;
    let (mut rho_lo, mut rho_hi) = (f64::INFINITY, 0.0f64);
    while sim.t < cfg.t_end {
        sim.step().unwrap_or_else(|e| panic!("Ma = {mach}: {e}"));
        let (_, r2, _) = sim.health();
        min_pair = min_pair.min(r2.sqrt() / cfg.dx);
        let d = Diagnostics::bulk(&sim);
        rho_lo = rho_lo.min(d.rho_min);
        rho_hi = rho_hi.max(d.rho_max);
    }
    let d = Diagnostics::of(&sim);
    eprintln!(
        "Ma target {mach}: reached Ma {:.3}, steps {}, E_k {:.4}, injected {:.4}, ρ ∈ [{rho_lo:.3}, {rho_hi:.3}], min pair {min_pair:.4} Δx",
        d.mach, sim.step, d.e_kin, d.injected
    );
    assert!(d.e_kin.is_finite() && d.e_kin > 0.0);
    assert!(
        rho_lo > 0.1 && rho_hi < 10.0,
        "density out of bounds: [{rho_lo}, {rho_hi}]"
    );
    // Energy can only come from the forcing: E_k + E_int − E(0) ≤ injected.
    let e0 = sim.budget.e0 / (sim.p.mass * sim.p.n as f64);
    let gained = d.e_total - e0;
    assert!(
        gained <= d.injected * 1.001,
        "energy gained {gained} exceeds injected {}",
        d.injected
    );
    assert!(
        d.numerical_dissipated.abs() < 0.01 * d.injected,
        "energy budget residual {}",
        d.numerical_dissipated
    );
    assert!(min_pair > 0.005, "pairing: nearest pair {min_pair} Δx");
    assert!(
        d.mach > 0.3 * mach && d.mach < 3.0 * mach,
        "reached Ma {} for target {mach}",
        d.mach
    );
}

#[test]
fn mach_10_low_viscosity_stays_stable() {
    hard_case(10.0, 1e-4);
}

#[test]
fn mach_0_1_stiff_eos_stays_stable() {
    hard_case(0.1, 1e-4);
}

/// Regression for the health check's isolation test, which reads the density since
/// the step stopped counting neighbours: one particle is moved where no other lies
/// within h (the others packed into the lower octant of the box), and the next step
/// stops with "density collapse", naming one particle; the on-demand count agrees
/// that it has no neighbour.
#[test]
fn an_isolated_particle_stops_the_run_with_density_collapse() {
    let cfg = common::resolved(&common::base(12, 1.0, "lattice"), &[]);
    let mut sim = Simulation::new(&cfg);
    let l = cfg.l;
    // The moved particle is at least L/4 from the octant in every coordinate.
    assert!(cfg.h < 0.25 * l * 3f64.sqrt(), "the gap must exceed h");
    let moved = sim.p.id[0];
    for i in 0..sim.p.n {
        for c in 0..3 {
            let x = if i == 0 {
                0.75 * l
            } else {
                0.5 * sim.p.x[c][i]
            };
            sim.p.x[c][i] = x;
            sim.p.x_list[c][i] = x;
        }
    }
    let e = sim
        .step()
        .expect_err("an isolated particle must stop the run");
    assert!(
        e.what.contains("density collapse: 1 particle(s)"),
        "unexpected error: {}",
        e.what
    );
    let id0 = sim.p.id.iter().position(|&id| id == moved).unwrap();
    let counts = sim.neighbour_counts();
    assert_eq!(counts[id0], 0);
    assert!(counts.iter().enumerate().all(|(i, &c)| i == id0 || c > 0));
}
