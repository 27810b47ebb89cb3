//! The isothermal shock test of the artificial viscosity (docs/artificial-viscosity.md,
//! *Tests*): two streams at ±v0 collide at x = L/2 in the periodic box, with the
//! Tait EOS at γ = 1, d = 0 (p = c²ρ, isothermal). The post-shock gas is at rest;
//! the shock moves out at u_s = (√(v0² + 4c²) − v0)/2 and the jump is
//! ρ2/ρ1 = (v0 + u_s)/u_s = M1², M1 = (v0 + u_s)/c (REFERENCES.md).
//!
//! At Mach 5 (v0 = 5c: ρ2/ρ1 = 26.96) the shocked slab holds at most L/27 = 0.23 of
//! the box, thinner than the fixed kernel support h = 3Δx at any n this suite can
//! afford (n ≳ 160), so its density is not resolved; there the test asserts what
//! the method must do at any resolution (the streams stop each other without
//! interpenetrating, the shocked gas comes to rest, α rises to α_max within a few
//! steps, the run stays stable) and the paper's method is shown to interpenetrate.
//! The jump itself is asserted at M1 = 2 (v0 = 1.5c, ρ2/ρ1 = 4) at 48³: the
//! rarefaction from the separating face (x = 0) reaches the shock at t = π/3 ≈ 1.05
//! at any resolution, and at t = 0.95 the shocked slab (0.95 wide, 2.4h) holds a
//! plateau of ρ = 3.82–3.86 within 0.2 of the contact (−4%, the kernel reaching into
//! the shock front; 4.055 at 64³, where the same test takes four times as long).
#![allow(clippy::needless_range_loop)]
mod common;
use sphturb::sph::engine::Simulation;

fn scene(n: usize, av: bool, t_end: f64, v0: f64) -> sphturb::scene::Resolved {
    let mut toml = format!(
        r#"
name = "colliding-flows"
[particles]
n = {n}
[eos]
cs = 1.0
gamma = 1.0
d = 0.0
[init]
kind = "colliding"
mach = {v0}
[time]
end = {t_end}
[stability]
# The separating face at x = 0 opens a void wider than h: allowed.
max_isolated_fraction = 0.5
"#
    );
    if av {
        toml.push_str("[artificial_viscosity]\nswitch = \"cullen-dehnen\"\n");
    }
    common::resolved(&toml, &[])
}

struct Outcome {
    /// The deepest a particle of one stream has gone past the contact, in h.
    penetration: f64,
    /// Mean ρ and mean v_x of the particles within `core` of x = L/2.
    rho_core: f64,
    vx_core: f64,
    alpha_max_after_5: f64,
}

fn run(n: usize, av: bool, t_end: f64, v0: f64, core: f64) -> Outcome {
    let cfg = scene(n, av, t_end, v0);
    let mut sim = Simulation::new(&cfg);
    let mut alpha_max_after_5 = 0.0;
    while sim.t < cfg.t_end {
        sim.step()
            .unwrap_or_else(|e| panic!("av {av}, v0 {v0}: {e}"));
        if sim.step == 5 && av {
            alpha_max_after_5 = sim.p.alpha.iter().fold(0.0f64, |a, &b| a.max(b));
        }
    }
    let (x, v) = sim.state_by_id();
    let mut rho = vec![0.0; sim.p.n];
    sim.by_id(&sim.p.rho, &mut rho);
    // Ids are lattice indices i + n(j + n k); i < n/2 is the left stream. By
    // symmetry the contact stays at x = L/2: the penetration is how far a particle
    // of the inner half of one stream (n/4 ≤ i < 3n/4, clear of x = 0, where the
    // edge gas expands into the void and may wrap) has gone past it.
    let mid = cfg.l / 2.0;
    let mut penetration = 0.0f64;
    for id in 0..sim.p.n {
        let i = id % n;
        if (n / 4..n / 2).contains(&i) {
            penetration = penetration.max(x[0][id] - mid);
        } else if (n / 2..3 * n / 4).contains(&i) {
            penetration = penetration.max(mid - x[0][id]);
        }
    }
    let (mut sr, mut sv, mut c) = (0.0, 0.0, 0.0);
    for i in 0..sim.p.n {
        if (x[0][i] - mid).abs() < core {
            sr += rho[i];
            sv += v[0][i];
            c += 1.0;
        }
    }
    Outcome {
        penetration: penetration / cfg.h,
        rho_core: sr / c,
        vx_core: sv / c,
        alpha_max_after_5,
    }
}

#[test]
fn mach5_colliding_flows_stop_without_interpenetration() {
    let v0 = 5.0;
    let av = run(48, true, 0.3, v0, 0.1);
    eprintln!(
        "Mach 5, 48³, t = 0.3, AV (Cullen–Dehnen): penetration {:.3} h, core ρ {:.2} (isothermal jump 26.96, unresolved), core v_x {:.3}, α_max after 5 steps {:.3}",
        av.penetration, av.rho_core, av.vx_core, av.alpha_max_after_5
    );
    assert!(
        av.penetration < 0.5,
        "the streams interpenetrate with the AV: {}",
        av.penetration
    );
    assert!(
        av.vx_core.abs() < 0.02 * v0,
        "shocked gas at rest: {}",
        av.vx_core
    );
    assert!(
        av.alpha_max_after_5 > 0.9,
        "α rises to α_max: {}",
        av.alpha_max_after_5
    );
    let paper = run(48, false, 0.3, v0, 0.1);
    eprintln!(
        "Mach 5, 48³, t = 0.3, paper's method: penetration {:.2} h, core ρ {:.2}",
        paper.penetration, paper.rho_core
    );
    // v0 t = 1.5 = 3.8h: the streams pass through each other.
    assert!(
        paper.penetration > 2.0,
        "without a particle-scale sink the streams pass through each other: {} h",
        paper.penetration
    );
}

#[test]
fn mach2_post_shock_density_matches_the_isothermal_jump() {
    // v0 = 1.5c: u_s = 0.5c, ρ2/ρ1 = 4 (M1 = 2). At t = 0.95 the slab is 0.95 wide
    // (2.4h at 48³); the core is its inner 0.2 (the plateau, clear of both fronts).
    let r = run(48, true, 0.95, 1.5, 0.1);
    eprintln!(
        "Mach 2, 48³, t = 0.95, AV: core ρ {:.3} (jump 4), penetration {:.3} h",
        r.rho_core, r.penetration
    );
    assert!((r.rho_core / 4.0 - 1.0).abs() < 0.05, "ρ2 = {}", r.rho_core);
    // The penetration (1.0h at 48³, 1.3h at 64³) is the rearrangement of the
    // 4×-compressed lattice in the shocked slab once α has decayed, not the streams
    // passing.
}
