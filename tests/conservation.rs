//! Conservation without forcing: momentum to round-off (viscosity on), and
//! E_k + Σ m u(ρ) to second order in Δt (viscosity off).
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;

#[test]
fn momentum_conserved_to_round_off_with_viscosity() {
    let cfg = common::resolved(
        &common::base(12, 2.0, "taylor-green"),
        &["viscosity.model=espanol-revenga", "viscosity.nu=0.05"],
    );
    let mut sim = Simulation::new(&cfg);
    // Give the box a net drift so that the test is not about zero staying zero.
    for i in 0..sim.p.n {
        sim.p.v[0][i] += 0.3;
        sim.p.v[2][i] -= 0.1;
    }
    let p0 = sim.momentum();
    let scale: f64 = sim.p.mass * sim.p.n as f64;
    for _ in 0..60 {
        sim.step().unwrap();
    }
    let p1 = sim.momentum();
    for c in 0..3 {
        let err = (p1[c] - p0[c]).abs() / scale;
        assert!(
            err < 1e-12,
            "momentum component {c} drifted by {err:e} (per unit mass)"
        );
    }
}

fn energy_drift(dt: f64) -> f64 {
    // Inviscid, unforced Taylor–Green flow at Ma ≈ 0.5, fixed Δt, t ∈ [0, 1].
    let cfg = common::resolved(
        &common::base(12, 2.0, "taylor-green"),
        &[&format!("time.fixed_dt={dt}")],
    );
    let mut sim = Simulation::new(&cfg);
    let e0 = sim.kinetic_energy() + sim.internal_energy();
    let mut worst: f64 = 0.0;
    while sim.t < 1.0 - 1e-12 {
        sim.step().unwrap();
        let e = sim.kinetic_energy() + sim.internal_energy();
        worst = worst.max((e - e0).abs());
    }
    worst / e0
}

#[test]
fn energy_error_is_second_order_in_dt() {
    let d1 = energy_drift(0.02);
    let d2 = energy_drift(0.01);
    let ratio = d1 / d2;
    assert!(d1 < 1e-3, "energy error {d1:e} at Δt = 0.02");
    assert!(
        (3.0..5.5).contains(&ratio),
        "halving Δt cut the energy error by {ratio} (expected ≈ 4)"
    );
}
