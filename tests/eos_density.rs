//! Tait EOS identities and summation density on the lattice.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;
use sphturb::sph::eos::Tait;

#[test]
fn tait_pressure_sound_speed_and_internal_energy() {
    for (gamma, d) in [(7.0, -1.0), (1.0, 0.0), (1.4, 0.5), (7.0, 0.0)] {
        let eos = Tait {
            cs: 2.0,
            gamma,
            d,
            rho0: 1.3,
        };
        // p(ρ0) = c² ρ0 (1 − d)/γ (eq 5).
        let p0 = eos.pressure(1.3);
        assert!((p0 - 4.0 * 1.3 * (1.0 - d) / gamma).abs() < 1e-12);
        assert_eq!(eos.internal_energy(1.3), 0.0);
        for rho in [0.3, 0.9, 1.3, 2.5] {
            let e = 1e-6;
            let dp = (eos.pressure(rho + e) - eos.pressure(rho - e)) / (2.0 * e);
            let c = eos.sound_speed(rho);
            assert!(
                (c * c - dp).abs() < 1e-6 * dp.abs().max(1.0),
                "c² = dp/dρ, γ={gamma}"
            );
            let du = (eos.internal_energy(rho + e) - eos.internal_energy(rho - e)) / (2.0 * e);
            let pr2 = eos.pressure(rho) / (rho * rho);
            assert!(
                (du - pr2).abs() < 1e-6 * pr2.abs().max(1.0),
                "du/dρ = p/ρ², γ={gamma}"
            );
        }
    }
}

#[test]
fn summation_density_on_the_lattice_is_uniform() {
    for kernel in ["lucy", "wendland-c2", "wendland-c4"] {
        let cfg = common::resolved(
            &common::base(12, 1.0, "lattice"),
            &[&format!("particles.kernel={kernel}")],
        );
        let sim = Simulation::new(&cfg);
        let rho = &sim.p.rho;
        let (lo, hi) = rho
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &r| (a.0.min(r), a.1.max(r)));
        assert!(
            hi - lo < 1e-12,
            "{kernel}: lattice density spread {}",
            hi - lo
        );
        // The lattice sum approximates ∫W = 1; with h = 3Δx the error is well below 1%.
        assert!((lo - 1.0).abs() < 1e-2, "{kernel}: lattice density {lo}");
        // And on the lattice every particle has the same 92 neighbours inside h (κ = 3).
        assert!(
            sim.neighbour_counts().iter().all(|&c| c == 92),
            "{kernel}: neighbour count"
        );
    }
}
