//! Conservation without forcing: momentum to round-off (viscosity on), and
//! E_k + Σ m u(ρ) to second order in Δt (viscosity off).
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;

/// Largest momentum drift per unit mass over 60 steps of a drifting, viscous
/// Taylor–Green flow.
fn momentum_drift(precision: &str) -> f64 {
    let cfg = common::resolved(
        &common::base(12, 2.0, "taylor-green"),
        &[
            "viscosity.model=espanol-revenga",
            "viscosity.nu=0.05",
            &format!("particles.precision={precision}"),
        ],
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
    (0..3).fold(0.0f64, |e, c| e.max((p1[c] - p0[c]).abs() / scale))
}

#[test]
fn momentum_conserved_to_round_off_with_viscosity() {
    let err = momentum_drift("f64");
    assert!(err < 1e-12, "momentum drifted by {err:e} (per unit mass)");
}

fn energy_drift(dt: f64, precision: &str) -> f64 {
    // Inviscid, unforced Taylor–Green flow at Ma ≈ 0.5, fixed Δt, t ∈ [0, 1].
    let cfg = common::resolved(
        &common::base(12, 2.0, "taylor-green"),
        &[
            &format!("time.fixed_dt={dt}"),
            &format!("particles.precision={precision}"),
        ],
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
    let d1 = energy_drift(0.02, "f64");
    let d2 = energy_drift(0.01, "f64");
    let ratio = d1 / d2;
    assert!(d1 < 1e-3, "energy error {d1:e} at Δt = 0.02");
    assert!(
        (3.0..5.5).contains(&ratio),
        "halving Δt cut the energy error by {ratio} (expected ≈ 4)"
    );
}

/// Mixed precision (f32 pair arithmetic): the energy error stays the integrator's
/// (second order; the f32 round-off adds less than 1e-6 of E to it, measured
/// 3e-7), and momentum is conserved to f32 round-off (the pair terms stay exactly
/// antisymmetric; their f32 sums do not cancel exactly: measured 4e-9 per unit mass).
#[test]
fn mixed_precision_keeps_second_order_energy_and_momentum_to_f32_roundoff() {
    let (m1, m2) = (energy_drift(0.02, "mixed"), energy_drift(0.01, "mixed"));
    let (f1, f2) = (energy_drift(0.02, "f64"), energy_drift(0.01, "f64"));
    let mom = momentum_drift("mixed");
    if std::env::var_os("SPHTURB_PRINT_ERRORS").is_some() {
        println!("energy: mixed {m1:e} {m2:e}, f64 {f1:e} {f2:e}; momentum mixed {mom:e}");
    }
    assert!((3.0..5.5).contains(&(m1 / m2)), "ratio {}", m1 / m2);
    assert!((m1 - f1).abs() < 1e-6 && (m2 - f2).abs() < 1e-6);
    assert!(mom < 1e-7, "momentum drifted by {mom:e} (per unit mass)");
}
