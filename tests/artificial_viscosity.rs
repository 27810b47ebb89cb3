//! The artificial viscosity (`sph/artificial_viscosity/`): its pair term from the
//! definition (zero for receding pairs and uniform motion, antisymmetric,
//! dissipative for every configuration), the fused force pass against all pairs by
//! brute force (a^AV, ∇·v, ∇×v, the pair power), the energy budget, and the two
//! switches (α rising at a shock, decaying in smooth flow on τ = h/(C c)).
#![allow(clippy::needless_range_loop)]

mod common;
use proptest::prelude::*;
use sphturb::sph::artificial_viscosity::{cullen_dehnen2010, monaghan1997, morris_monaghan1997};
use sphturb::sph::artificial_viscosity::{AvParams, Switch};
use sphturb::sph::density::{summation_density_with, Gradients};
use sphturb::sph::engine::Simulation;
use sphturb::sph::forces::{pair_forces, pair_forces_with, update_pressure};
use sphturb::sph::kernel::{Kernel, KernelKind, Lucy};
use sphturb::sph::neighbours::min_image;
use sphturb::sph::pressure;

fn av_pair(rij: [f64; 3], vij: [f64; 3], c: [f64; 2], a: [f64; 2], rho: [f64; 2]) -> [f64; 3] {
    let k = Lucy::new(1.0);
    let r = (rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2]).sqrt();
    monaghan1997::pair(0.01, k.dw_dr_over_r(r), rij, vij, 2.0, c, a, rho)
}

#[test]
fn av_pair_is_zero_for_receding_pairs_and_uniform_motion() {
    let rij = [0.3, -0.2, 0.1];
    // Receding: v_ij parallel to r_ij.
    let recede = av_pair(rij, [0.6, -0.4, 0.2], [1.0, 1.2], [1.0, 0.5], [1.0, 1.1]);
    assert_eq!(recede, [0.0; 3]);
    // Sliding past each other (v_ij ⟂ r_ij): w = 0.
    let slide = av_pair(rij, [0.2, 0.3, 0.0], [1.0, 1.2], [1.0, 0.5], [1.0, 1.1]);
    assert!(slide.iter().all(|x| x.abs() < 1e-18), "{slide:?}");
    // Uniform motion: v_ij = 0.
    assert_eq!(
        av_pair(rij, [0.0; 3], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]),
        [0.0; 3]
    );
    // Approaching: repulsive (along +r_ij for i), with the value of the definition
    // Π = −¼ v_sig w (α_i/ρ_i + α_j/ρ_j), a_i = −m Π W′/r r_ij.
    let vij = [-0.6, 0.4, -0.2];
    let a = av_pair(rij, vij, [1.0, 1.2], [1.0, 0.5], [1.0, 1.1]);
    let r = (0.14f64).sqrt();
    let w = (rij[0] * vij[0] + rij[1] * vij[1] + rij[2] * vij[2]) / r;
    let vsig = 1.0 + 1.2 - 2.0 * w;
    let pi = -0.25 * vsig * w * (1.0 / 1.0 + 0.5 / 1.1);
    let f = Lucy::new(1.0).dw_dr_over_r(r);
    for c in 0..3 {
        let expect = -0.01 * pi * f * rij[c];
        assert!(
            (a[c] - expect).abs() < 1e-15 * expect.abs().max(1e-300),
            "{a:?}"
        );
        assert!(a[c] * rij[c] > 0.0, "repulsive");
    }
}

proptest! {
    /// Antisymmetric (momentum to round-off) and dissipative: the pair power
    /// m v_i·a_i + m v_j·a_j = m (v_i − v_j)·a_i ≤ 0, for every configuration.
    #[test]
    fn av_pair_is_antisymmetric_and_dissipates(
        r in prop::array::uniform3(-0.57f64..0.57),
        vi in prop::array::uniform3(-5.0f64..5.0),
        vj in prop::array::uniform3(-5.0f64..5.0),
        c in prop::array::uniform2(0.01f64..10.0),
        a in prop::array::uniform2(0.0f64..2.0),
        rho in prop::array::uniform2(0.1f64..10.0),
    ) {
        let vij = [0, 1, 2].map(|k| vi[k] - vj[k]);
        let ai = av_pair(r, vij, c, a, rho);
        let rji = r.map(|x| -x);
        let vji = vij.map(|x| -x);
        let aj = av_pair(rji, vji, [c[1], c[0]], [a[1], a[0]], [rho[1], rho[0]]);
        for k in 0..3 {
            prop_assert!((ai[k] + aj[k]).abs() <= 1e-12 * ai[k].abs().max(1e-300));
        }
        let power = (0..3).map(|k| vi[k] * ai[k] + vj[k] * aj[k]).sum::<f64>();
        prop_assert!(power <= 1e-12 * ai.iter().map(|x| x.abs()).sum::<f64>().max(1e-300));
    }

    /// Morris–Monaghan's implicit update keeps α in [α_min, α_max].
    #[test]
    fn morris_monaghan_alpha_stays_in_its_bounds(
        a0 in 0.1f64..1.5, div in -100.0f64..100.0, c in 0.01f64..10.0, dt in 1e-4f64..10.0,
    ) {
        let p = params(Switch::MorrisMonaghan, 0.1, 1.5);
        let a = morris_monaghan1997::step(&p, a0, div, c, dt);
        prop_assert!((0.1 - 1e-12..=1.5 + 1e-12).contains(&a), "{}", a);
    }
}

fn params(switch: Switch, alpha_min: f64, alpha_max: f64) -> AvParams {
    AvParams {
        switch,
        alpha: 1.0,
        alpha_min,
        alpha_max,
        beta: 2.0,
        decay: 0.2,
        limiter_every: 1,
        h: 0.5,
    }
}

/// Cullen–Dehnen's inputs of one particle: α, ∇·v, d(∇·v)/dt, |∇×v|², c.
fn cd(alpha: f64, div_v: f64, ddiv_dt: f64, curl2: f64, c: f64) -> cullen_dehnen2010::Inputs {
    cullen_dehnen2010::Inputs {
        alpha,
        div_v,
        ddiv_dt,
        curl2,
        c,
    }
}

#[test]
fn cullen_dehnen_jumps_to_alpha_loc_in_compression_and_decays_on_tau() {
    let p = params(Switch::CullenDehnen, 0.0, 1.0);
    // Pure compression with d(∇·v)/dt ≪ 0: ξ = 1, α_loc → α_max h²A/(c² + h²A).
    let a = cullen_dehnen2010::step(&p, cd(0.0, -1.0, -400.0, 0.0, 1.0), 1e-3);
    let h2a = 0.25 * 400.0;
    assert!((a - h2a / (1.0 + h2a)).abs() < 1e-14, "{a}");
    // Pure shear (∇·v = 0): the limiter closes the detector.
    assert_eq!(cullen_dehnen2010::limiter(0.0, 4.0), 0.0);
    assert_eq!(
        cullen_dehnen2010::step(&p, cd(0.0, 0.0, -400.0, 4.0, 1.0), 1e-3),
        0.0
    );
    // Decay without a source: α e^{−Δt/τ}, τ = h/(C c) = 2.5.
    let a = cullen_dehnen2010::step(&p, cd(0.8, 0.0, 0.0, 0.0, 1.0), 2.5);
    assert!((a - 0.8 / std::f64::consts::E).abs() < 1e-14, "{a}");
}

/// A scene with the artificial viscosity on a forced, viscous 12³ box.
fn av_scene(n: usize, switch: &str) -> sphturb::scene::Resolved {
    let s = format!("artificial_viscosity.switch={switch}");
    common::resolved(&common::forced(n), &[&s])
}

struct AvReference {
    acc: [Vec<f64>; 3],
    div: Vec<f64>,
    curl2: Vec<f64>,
    power: f64,
}

fn brute_force(sim: &Simulation, av: &AvParams) -> AvReference {
    let p = &sim.p;
    let k = Lucy::new(sim.cfg.h);
    let (n, l, m) = (p.n, sim.cfg.l, p.mass);
    let d = |i: usize, j: usize| [0, 1, 2].map(|c| min_image(p.x[c][i] - p.x[c][j], l, 0.5 * l));
    let pr: Vec<f64> = (0..n)
        .map(|i| sim.eos.pressure(p.rho[i]) / (p.rho[i] * p.rho[i]))
        .collect();
    let mut acc = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut div = vec![0.0; n];
    let mut curl = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut power = 0.0;
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            let rij = d(i, j);
            let r = (rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2]).sqrt();
            let f = k.dw_dr_over_r(r);
            let vij = [0, 1, 2].map(|c| p.v[c][i] - p.v[c][j]);
            let c = [sim.eos.sound_speed(p.rho[i]), sim.eos.sound_speed(p.rho[j])];
            let a = [p.alpha[i], p.alpha[j]];
            let av_ij = monaghan1997::pair(m, f, rij, vij, av.beta, c, a, [p.rho[i], p.rho[j]]);
            let ap = pressure::pair(m, pr[i], pr[j], f, rij);
            for c in 0..3 {
                acc[c][i] += ap[c] + av_ij[c];
                power += m * p.v[c][i] * av_ij[c];
            }
            // ∇·v_i = −(1/ρ_i) Σ m v_ij·∇_iW, ∇×v_i = −(1/ρ_i) Σ m v_ij × ∇_iW.
            let g = [0, 1, 2].map(|c| m * f * rij[c] / p.rho[i]);
            div[i] -= vij[0] * g[0] + vij[1] * g[1] + vij[2] * g[2];
            curl[0][i] -= vij[1] * g[2] - vij[2] * g[1];
            curl[1][i] -= vij[2] * g[0] - vij[0] * g[2];
            curl[2][i] -= vij[0] * g[1] - vij[1] * g[0];
        }
    }
    let curl2 = (0..n)
        .map(|i| curl[0][i].powi(2) + curl[1][i].powi(2) + curl[2][i].powi(2))
        .collect();
    AvReference {
        acc,
        div,
        curl2,
        power,
    }
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |e, (x, y)| e.max((x - y).abs() / scale))
}

/// The fused pass (pressure + AV) and the density pass's velocity gradients against
/// all pairs, on a disordered
/// state with spread α, at 12³ (2 × 3 schedule blocks) and 16³ (4 × 3), with ∇×v
/// (Cullen–Dehnen) and without gradient sums (Morris–Monaghan); both switches read ∇·v
/// from the change of ρ (tests below), and the summed ∇·v they are compared with is
/// checked here too.
/// The per-particle inputs of the pair passes, each against its definition to the last
/// bit: p/ρ² = p(ρ)/ρ² (eq 5), 1/ρ, and with the AV the Tait sound speed and
/// q = α/(4ρ) — on a developed, clustered state with α spread over [0, 2], for the
/// paper's γ = 7 (its integer-power paths) and a non-integer γ.
#[test]
fn update_pressure_gives_every_particle_its_definitions() {
    for gamma in ["7", "5.5"] {
        let g = format!("eos.gamma={gamma}");
        let cfg = common::resolved(
            &common::forced(12),
            &["artificial_viscosity.switch=cullen-dehnen", &g],
        );
        let mut sim = Simulation::new(&cfg);
        for _ in 0..20 {
            sim.step().unwrap();
        }
        for i in 0..sim.p.n {
            sim.p.alpha[i] = ((sim.p.id[i] * 7919) % 201) as f64 / 100.0;
        }
        update_pressure(&sim.eos, &mut sim.p);
        let (p, eos) = (&sim.p, &sim.eos);
        let rho_spread = p.rho.iter().cloned().fold(f64::INFINITY, f64::min)
            / p.rho.iter().cloned().fold(0.0, f64::max);
        assert!(rho_spread < 0.9, "ρ varies: min/max {rho_spread}");
        for i in 0..p.n {
            let r = p.rho[i];
            assert_eq!(p.inv_rho[i], 1.0 / r, "1/ρ of {i}");
            assert_eq!(
                p.p_over_rho2[i],
                eos.pressure(r) * (1.0 / r) * (1.0 / r),
                "p/ρ² of {i}"
            );
            assert_eq!(p.sound[i], eos.sound_speed(r), "c of {i}");
            assert_eq!(p.av_q[i], 0.25 * p.alpha[i] / r, "q of {i}");
        }
    }
}

#[test]
fn force_pass_with_av_matches_brute_force() {
    for (n, switch) in [
        (12, "cullen-dehnen"),
        (16, "cullen-dehnen"),
        (12, "morris-monaghan"),
    ] {
        let cfg = av_scene(n, switch);
        let av = cfg.av.unwrap();
        let mut sim = Simulation::new(&cfg);
        for _ in 0..30 {
            sim.step().unwrap();
        }
        // α spread over [0, 1] so that ᾱ_ij matters.
        for i in 0..sim.p.n {
            sim.p.alpha[i] = ((sim.p.id[i] * 7919) % 101) as f64 / 100.0;
        }
        let k = Lucy::new(cfg.h);
        summation_density_with(k, &sim.nl, &mut sim.p, av.switch.gradients());
        update_pressure(&sim.eos, &mut sim.p);
        let power =
            pair_forces_with::<_, true>(k, 0.0, Some(&av), &sim.nl, &mut sim.p, &mut Vec::new());
        let r = brute_force(&sim, &av);
        for c in 0..3 {
            let e = max_rel(&sim.p.acc_p[c], &r.acc[c]);
            assert!(e < 1e-11, "{n}³ a^p + a^AV [{c}]: {e:e}");
        }
        assert!(sim.p.div_v.is_empty(), "no switch sums ∇·v");
        assert_eq!(sim.p.rho_prev.len(), sim.p.n);
        if switch == "cullen-dehnen" {
            let e = max_rel(&sim.p.curl2, &r.curl2);
            assert!(e < 1e-11, "{n}³ |∇×v|²: {e:e}");
        } else {
            assert!(
                sim.p.curl2.is_empty(),
                "Morris–Monaghan sums no velocity gradient"
            );
        }
        // The summed ∇·v, with its array allocated as the switches do not.
        let mut summed = sim.p.clone();
        summed.div_v = vec![0.0; summed.n];
        summation_density_with(k, &sim.nl, &mut summed, Gradients::Divergence);
        let e = max_rel(&summed.div_v, &r.div);
        assert!(e < 1e-11, "{n}³ ∇·v: {e:e}");
        assert_eq!(
            summed.rho, sim.p.rho,
            "ρ does not depend on the gradients summed"
        );
        assert!(power < 0.0, "the AV dissipates: {power}");
        assert!(
            (power - r.power).abs() < 1e-10 * r.power.abs(),
            "{power} vs {}",
            r.power
        );
        // The AV adds to the pressure pass exactly its own term: pass without it.
        let mut plain = sim.p.clone();
        pair_forces::<_, true>(k, 0.0, &sim.nl, &mut plain);
        assert!(plain.acc_p[0] != sim.p.acc_p[0]);
    }
}

/// Momentum is conserved to round-off with the AV on, and the energy budget closes:
/// E(0) + injected − viscous − AV − E(t) is second order in Δt, small beside the
/// AV's own dissipation.
/// Brute-force ρ_i and the SPH ∇·v_i = −(1/ρ_i) Σ_j m v_ij·∇_i W_ij at positions `x`.
fn density_and_divergence(
    x: &[[f64; 3]],
    v: &[[f64; 3]],
    h: f64,
    m: f64,
    l: f64,
) -> (Vec<f64>, Vec<f64>) {
    let k = Lucy::new(h);
    let n = x.len();
    let mut rho = vec![0.0; n];
    let mut s = vec![0.0; n];
    for i in 0..n {
        for j in 0..n {
            let rij = [0, 1, 2].map(|c| min_image(x[i][c] - x[j][c], l, 0.5 * l));
            let r = (rij[0] * rij[0] + rij[1] * rij[1] + rij[2] * rij[2]).sqrt();
            rho[i] += m * k.w(r);
            if i != j {
                let f = k.dw_dr_over_r(r);
                s[i] += m * f * (0..3).map(|c| (v[i][c] - v[j][c]) * rij[c]).sum::<f64>();
            }
        }
    }
    let div = (0..n).map(|i| -s[i] / rho[i]).collect();
    (rho, div)
}

/// Morris–Monaghan's ∇·v from the continuity equation: over a drift x → x + vΔt,
/// −ln(ρ(x + vΔt)/ρ(x))/Δt is the SPH pair-sum ∇·v averaged along the drift, so it
/// equals the pair sum at the drift's midpoint to O(Δt²) (the error falls 4× when Δt
/// halves) and the one at its end to O(Δt) (2×). A compressive and shearing field on a
/// jittered 10³ lattice, all pairs.
#[test]
fn divergence_from_the_density_change_is_the_pair_sum_along_the_drift() {
    use rand::{Rng, SeedableRng};
    let (n, l) = (10usize, 2.0 * std::f64::consts::PI);
    let jitter =
        |rng: &mut rand_chacha::ChaCha8Rng| 0.4 * (rng.next_u64() as f64 / u64::MAX as f64) - 0.2;
    let dx = l / n as f64;
    let (h, m) = (3.0 * dx, dx * dx * dx);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut x = Vec::new();
    for a in 0..n {
        for b in 0..n {
            for c in 0..n {
                x.push([a, b, c].map(|q| (q as f64 + 0.5 + jitter(&mut rng)) * dx));
            }
        }
    }
    let v: Vec<[f64; 3]> = x
        .iter()
        .map(|p| {
            [
                p[0].sin() * p[1].cos(),
                p[1].sin() * p[2].cos(),
                0.5 * p[2].sin(),
            ]
        })
        .collect();
    let (rho0, _) = density_and_divergence(&x, &v, h, m, l);
    let moved = |t: f64| -> Vec<[f64; 3]> {
        x.iter()
            .zip(&v)
            .map(|(p, u)| [0, 1, 2].map(|c| (p[c] + u[c] * t).rem_euclid(l)))
            .collect()
    };
    let rms = |a: &[f64]| (a.iter().map(|d| d * d).sum::<f64>() / a.len() as f64).sqrt();
    let mut errs = Vec::new();
    for dt in [0.02, 0.01] {
        let (rho1, div_end) = density_and_divergence(&moved(dt), &v, h, m, l);
        let (_, div_mid) = density_and_divergence(&moved(0.5 * dt), &v, h, m, l);
        let cont: Vec<f64> = (0..x.len())
            .map(|i| morris_monaghan1997::divergence_from_density(rho1[i], rho0[i], dt))
            .collect();
        let diff = |a: &[f64]| rms(&cont.iter().zip(a).map(|(c, d)| c - d).collect::<Vec<_>>());
        errs.push((diff(&div_mid), diff(&div_end), rms(&div_mid)));
    }
    let ((mid1, end1, scale), (mid2, end2, _)) = (errs[0], errs[1]);
    assert!(scale > 0.3, "the field compresses: rms ∇·v {scale}");
    assert!(mid1 < 1e-3 * scale, "midpoint: {mid1:e} against {scale}");
    assert!(
        (3.5..4.5).contains(&(mid1 / mid2)),
        "O(Δt²): {mid1:e} → {mid2:e}"
    );
    assert!(
        end1 < 0.05 * scale && (1.8..2.2).contains(&(end1 / end2)),
        "O(Δt): {end1:e} → {end2:e}"
    );
}

/// A per-particle array in permanent-id order (a list rebuild may reorder the
/// particles).
fn by_id(sim: &Simulation, f: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; sim.p.n];
    sim.by_id(f, &mut out);
    out
}

/// The 12³ AV scene with `switch` after 20 steps, its ρ_prev checked to hold the last ρ.
fn after_20_steps(switch: &str) -> (AvParams, Simulation) {
    let cfg = av_scene(12, switch);
    let mut sim = Simulation::new(&cfg);
    for _ in 0..20 {
        sim.step().unwrap();
    }
    assert_eq!(
        by_id(&sim, &sim.p.rho_prev),
        by_id(&sim, &sim.p.rho),
        "{switch}: ρ_prev holds the last ρ"
    );
    (cfg.av.unwrap(), sim)
}

/// ∇·v = −ln(ρ_new/ρ_old)/Δt as the engine forms it, eight particles at a time
/// (`divergences_from_density`; within a few ulp of the logarithm of
/// `divergence_from_density`, tests/logexp.rs).
fn engine_divergence(rho1: f64, rho0: f64, dt: f64) -> f64 {
    let mut d = [0.0];
    morris_monaghan1997::divergences_from_density(&[rho1], &[rho0], dt, &mut d);
    d[0]
}

/// `cullen_dehnen2010::step` as the engine evaluates it: its decay factor e^{−Δt/τ}
/// eight particles at a time (`decays`, within a few ulp of `exp`, tests/logexp.rs).
fn engine_cd_step(av: &AvParams, s: cullen_dehnen2010::Inputs, dt: f64) -> f64 {
    let mut decay = [0.0];
    cullen_dehnen2010::decays(av, &[s.c], dt, &mut decay);
    cullen_dehnen2010::step_with_decay(av, s, decay[0])
}

/// The engine's Morris–Monaghan step reads exactly that estimate: α after a step is
/// the switch's update with ∇·v = −ln(ρ_new/ρ_old)/Δt from the densities of the two
/// force evaluations (by permanent id: a list rebuild may reorder the particles).
#[test]
fn morris_monaghan_step_reads_the_density_change() {
    let (av, mut sim) = after_20_steps("morris-monaghan");
    let n = sim.p.n;
    let (rho0, alpha0) = (by_id(&sim, &sim.p.rho), by_id(&sim, &sim.p.alpha));
    sim.step().unwrap();
    let dt = sim.last_dt;
    let (rho1, alpha1, c1) = (
        by_id(&sim, &sim.p.rho),
        by_id(&sim, &sim.p.alpha),
        by_id(&sim, &sim.p.sound),
    );
    let mut raised = 0;
    for i in 0..n {
        let d = engine_divergence(rho1[i], rho0[i], dt);
        let expect = morris_monaghan1997::step(&av, alpha0[i], d, c1[i], dt);
        assert_eq!(alpha1[i], expect, "particle {i}");
        raised += (alpha1[i] > alpha0[i]) as usize;
    }
    assert!(
        raised > 0 && raised < n,
        "compression raises some α: {raised} of {n}"
    );
}

/// The engine's Cullen–Dehnen step reads the same estimate: α after a step is the
/// switch's update with ∇·v = −ln(ρ_new/ρ_old)/Δt, d(∇·v)/dt its change from the
/// step before's estimate over Δt, and the summed |∇×v|² of the step's density pass.
#[test]
fn cullen_dehnen_step_reads_the_density_change() {
    let (av, mut sim) = after_20_steps("cullen-dehnen");
    let n = sim.p.n;
    let (rho0, alpha0, prev0) = (
        by_id(&sim, &sim.p.rho),
        by_id(&sim, &sim.p.alpha),
        by_id(&sim, &sim.p.div_v_prev),
    );
    sim.step().unwrap();
    let dt = sim.last_dt;
    let (rho1, alpha1, c1, w2, prev1) = (
        by_id(&sim, &sim.p.rho),
        by_id(&sim, &sim.p.alpha),
        by_id(&sim, &sim.p.sound),
        by_id(&sim, &sim.p.curl2),
        by_id(&sim, &sim.p.div_v_prev),
    );
    let mut raised = 0;
    for i in 0..n {
        let d = engine_divergence(rho1[i], rho0[i], dt);
        assert_eq!(prev1[i], d, "div_v_prev holds this step's ∇·v");
        let inputs = cd(alpha0[i], d, (d - prev0[i]) / dt, w2[i], c1[i]);
        let expect = engine_cd_step(&av, inputs, dt);
        assert_eq!(alpha1[i], expect, "particle {i}");
        raised += (alpha1[i] > alpha0[i]) as usize;
    }
    assert!(
        raised > 0 && raised < n,
        "a growing compression raises some α: {raised} of {n}"
    );
}

/// The first step has no step before: d(∇·v)/dt is taken as zero, so α is not
/// raised on it even where the start already compresses (a converging velocity
/// field on the lattice, as an initial-condition file may hold): against a
/// "previous" ∇·v of zero the same step would have raised α wherever ∇·v < 0.
#[test]
fn cullen_dehnen_first_step_has_no_source() {
    let cfg = av_scene(12, "cullen-dehnen");
    let av = cfg.av.unwrap();
    let mut sim = Simulation::new(&cfg);
    for i in 0..sim.p.n {
        sim.p.v[0][i] = 0.5 * sim.p.x[0][i].sin();
    }
    let before = sim.p.alpha.clone();
    sim.step().unwrap();
    let dt = sim.last_dt;
    let mut compressing = 0;
    for i in 0..sim.p.n {
        let d = sim.p.div_v_prev[i];
        let (w2, c) = (sim.p.curl2[i], sim.p.sound[i]);
        let without_rule = cullen_dehnen2010::step(&av, cd(before[i], d, d / dt, w2, c), dt);
        compressing += (without_rule > before[i]) as usize;
        let expect = engine_cd_step(&av, cd(before[i], d, 0.0, w2, c), dt);
        assert_eq!(sim.p.alpha[i], expect, "particle {i}");
        assert!(
            sim.p.alpha[i] <= before[i],
            "particle {i}: α rose on the first step"
        );
    }
    assert!(
        compressing > sim.p.n / 4,
        "the start compresses: {compressing}"
    );
}

#[test]
fn momentum_and_energy_budget_with_av() {
    let cfg = av_scene(12, "none");
    let mut sim = Simulation::new(&cfg);
    for _ in 0..60 {
        sim.step().unwrap();
    }
    let mom = sim.momentum();
    let m = sim.p.mass * sim.p.n as f64;
    assert!(mom.iter().all(|x| (x / m).abs() < 1e-12), "{mom:?}");
    let b = sim.budget;
    let e = sim.kinetic_energy() + sim.internal_energy();
    let residual = b.e0 + b.injected + b.viscous_work - b.av_dissipated - e;
    assert!(b.av_dissipated > 0.0);
    assert!(
        residual.abs() < 0.05 * b.av_dissipated,
        "residual {residual:e} against AV {:e}",
        b.av_dissipated
    );
}

/// Off means absent: no AV arrays, and the same trajectory bit for bit as before the
/// effect existed (the pass without it is the same code path).
#[test]
fn no_av_section_allocates_nothing() {
    let cfg = common::resolved(&common::forced(10), &[]);
    let sim = Simulation::new(&cfg);
    assert!(!sim.p.av() && sim.p.alpha.is_empty() && sim.p.div_v.is_empty());
    let cfg = av_scene(10, "none");
    let sim = Simulation::new(&cfg);
    assert!(
        sim.p.av() && !sim.p.av_gradients(),
        "constant α needs no gradients"
    );
}

/// Morris–Monaghan in a smooth shear flow (Taylor–Green, ∇·v ≈ 0): α starts at
/// α_max and decays to α_min on τ = h/(C c_s): after 2τ, (α − α_min) within 25% of
/// e^{−2}(α_max − α_min) (the residual source of the flow's small ∇·v included).
#[test]
fn morris_monaghan_alpha_decays_in_taylor_green_on_tau() {
    let toml = common::base(16, 10.0, "taylor-green");
    let cfg = common::resolved(
        &toml,
        &[
            "artificial_viscosity.switch=morris-monaghan",
            "artificial_viscosity.alpha_min=0.1",
        ],
    );
    let mut sim = Simulation::new(&cfg);
    sim.p.alpha.iter_mut().for_each(|a| *a = 1.0);
    let tau = cfg.h / (0.2 * cfg.cs);
    common::run_until(&mut sim, 2.0 * tau);
    let mean = sim.p.alpha.iter().sum::<f64>() / sim.p.n as f64;
    let expect = 0.1 + 0.9 * (-sim.t / tau).exp();
    assert!(
        (mean - expect).abs() < 0.25 * (expect - 0.1),
        "α {mean} vs {expect}"
    );
    // Cullen–Dehnen on the same flow: α_loc stays at α_min, α decays likewise.
    let cfg = common::resolved(
        &toml,
        &[
            "artificial_viscosity.switch=cullen-dehnen",
            "artificial_viscosity.alpha_min=0.1",
        ],
    );
    let mut sim = Simulation::new(&cfg);
    sim.p.alpha.iter_mut().for_each(|a| *a = 1.0);
    common::run_until(&mut sim, 2.0 * tau);
    let mean = sim.p.alpha.iter().sum::<f64>() / sim.p.n as f64;
    assert!(
        (mean - expect).abs() < 0.25 * (expect - 0.1),
        "CD α {mean} vs {expect}"
    );
}

#[test]
fn av_scene_errors_name_the_field() {
    let bad = [
        (
            "artificial_viscosity.alpha=-1",
            "artificial_viscosity.alpha",
        ),
        (
            "artificial_viscosity.alpha_max=0",
            "artificial_viscosity.alpha_max",
        ),
        ("artificial_viscosity.beta=nan", "artificial_viscosity.beta"),
        ("artificial_viscosity.switch=balsara", "switch"),
        ("particles.precision=mixed", "particles.precision"),
    ];
    for (set, field) in bad {
        let sets = vec![
            "artificial_viscosity.switch=none".to_string(),
            set.to_string(),
        ];
        let r = sphturb::scene::Scene::from_toml(&common::forced(10), "<t>", &sets)
            .and_then(|s| s.resolve());
        let e = r.expect_err(set).to_string();
        assert!(e.contains(field), "{set}: {e}");
    }
    let sets = vec![
        "artificial_viscosity.switch=cullen-dehnen".to_string(),
        "artificial_viscosity.alpha_min=2".to_string(),
    ];
    let e = sphturb::scene::Scene::from_toml(&common::forced(10), "<t>", &sets)
        .and_then(|s| s.resolve())
        .expect_err("alpha_min > alpha_max")
        .to_string();
    assert!(e.contains("alpha_min"), "{e}");
    for (switch, every, allowed) in [
        ("cullen-dehnen", "0", "≥ 1"),
        ("cullen-dehnen", "-3", "≥ 1"),
        ("morris-monaghan", "4", "only the cullen-dehnen switch"),
        ("none", "2", "only the cullen-dehnen switch"),
    ] {
        let sets = vec![
            format!("artificial_viscosity.switch={switch}"),
            format!("artificial_viscosity.limiter_every={every}"),
        ];
        let e = sphturb::scene::Scene::from_toml(&common::forced(10), "<t>", &sets)
            .and_then(|s| s.resolve())
            .expect_err("refused")
            .to_string();
        assert!(
            e.contains("artificial_viscosity.limiter_every")
                && e.contains(every)
                && e.contains(allowed),
            "{switch}, {every}: {e}"
        );
    }
}

/// `limiter_every = K`: the density pass sums ∇×v on the steps that are multiples
/// of K only, and between them the switch reads the last sum's |∇×v|², carried with
/// the particles through every rebuild (by id: the same values). On a sum's step
/// |∇×v|² is the fresh one, as with K = 1 from the same state; K = 1 sums every step.
#[test]
fn shear_limiter_every_k_steps_reads_the_last_sum_between_them() {
    let cfg = common::resolved(
        &common::forced(12),
        &[
            "artificial_viscosity.switch=cullen-dehnen",
            "artificial_viscosity.limiter_every=3",
        ],
    );
    let av = cfg.av.unwrap();
    assert_eq!(av.limiter_every, 3);
    let mut sim = Simulation::new(&cfg);
    for _ in 0..20 {
        sim.step().unwrap();
    }
    let mut last_sum = by_id(&sim, &sim.p.curl2);
    let mut rebuilt_between = false;
    for _ in 0..9 {
        let (step, rebuilds) = (sim.step, sim.nl.rebuilds);
        let fresh = {
            // What a sum at this step's evaluation would give: the same step on a
            // copy that sums every step.
            let mut every = Simulation::restore(
                &common::resolved(
                    &common::forced(12),
                    &["artificial_viscosity.switch=cullen-dehnen"],
                ),
                &sim.save(),
            )
            .unwrap();
            every.step().unwrap();
            by_id(&every, &every.p.curl2)
        };
        sim.step().unwrap();
        let w2 = by_id(&sim, &sim.p.curl2);
        if step % 3 == 0 {
            assert_eq!(w2, fresh, "step {step}: summed");
            assert!(w2 != last_sum, "step {step}: a new sum");
            last_sum = w2;
        } else {
            assert_eq!(w2, last_sum, "step {step}: the last sum's |∇×v|²");
            assert!(w2 != fresh, "step {step}: not summed");
            rebuilt_between |= sim.nl.rebuilds > rebuilds;
        }
    }
    assert!(
        rebuilt_between,
        "a rebuild between sums permuted the carried |∇×v|²"
    );
}

/// Mach control (`sph/mach_control.rs`) on a quick forced scene with the AV: c_s is
/// adjusted during the spin-up and frozen at `mach_control_until`; the mean Ma over
/// the window after it is within 5% of the target (the run docs/artificial-viscosity.md quotes,
/// `paper-32-ma10-av`, likewise). Here 12³, target Ma 2, frozen at 3 T_D, window
/// 3–8 T_D.
#[test]
fn mach_control_reaches_the_target_within_5_percent() {
    let toml = common::forced(12);
    let cfg = common::resolved(
        &toml,
        &[
            "eos.target_mach=2",
            "eos.mach_control_until=3",
            "artificial_viscosity.switch=cullen-dehnen",
            "time.end=",
            "time.dynamical_times=8",
            "stability.max_isolated_fraction=0.01",
        ],
    );
    let mut sim = Simulation::new(&cfg);
    let mc = sim.mach.clone().expect("control on");
    let (mut sum, mut dur) = (0.0, 0.0);
    while sim.t < cfg.t_end {
        sim.step().unwrap();
        if !sim.mach_control_active() {
            let d = sphturb::sph::diagnostics::Diagnostics::bulk(&sim);
            sum += d.mach * sim.last_dt;
            dur += sim.last_dt;
        }
    }
    let m = sim.mach.as_ref().unwrap();
    assert!(!m.active && !m.schedule.is_empty());
    assert!(
        sim.t - mc.until > 0.5 * (cfg.t_end - mc.until),
        "a window after the freeze"
    );
    let mean = sum / dur;
    assert!((mean / 2.0 - 1.0).abs() < 0.05, "window-mean Ma {mean}");
    // Frozen: the final c_s is the last adjustment's.
    assert_eq!(sim.eos.cs, m.schedule.last().unwrap().cs);
}

/// The amplitude decay rate of a small shear wave v_x = A sin(z) at `n`³ (no physical
/// viscosity, no forcing), with the AV at constant α = 1 or without it: the
/// least-squares slope of −ln A(t) over `steps` steps, A the projection of v_x on
/// sin z; and h.
fn shear_wave_decay(n: usize, steps: usize, av: bool) -> (f64, f64) {
    let section = "[artificial_viscosity]\nswitch = \"none\"\nalpha = 1.0\nbeta = 2.0\n";
    let scene = format!(
        "{}{}",
        common::base(n, 1.0, "lattice"),
        if av { section } else { "" }
    );
    let cfg = common::resolved(&scene, &[]);
    let mut sim = Simulation::new(&cfg);
    let amp = 1e-3;
    for i in 0..sim.p.n {
        sim.p.v[0][i] = amp * sim.p.x[2][i].sin();
    }
    let project = |sim: &Simulation| common::sin_mode_amplitude(sim, 0, 2);
    let mut pts = vec![(sim.t, project(&sim).ln())];
    for _ in 0..steps {
        sim.step().unwrap();
        pts.push((sim.t, project(&sim).ln()));
    }
    let nf = pts.len() as f64;
    let (mt, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / nf,
        pts.iter().map(|p| p.1).sum::<f64>() / nf,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    (-sxy / sxx, cfg.h)
}

#[test]
fn the_av_decays_a_shear_wave_at_its_continuum_viscosity() {
    // ν_AV = α v_sig ⟨r⟩_W/30 with v_sig = 2c and ⟨r⟩ = 15h/32 (Lucy): h/32 here, and
    // the wave (k = 1) decays as e^{−ν_AV k² t}. The inviscid lattice moves the mode by
    // itself (its amplitude grows at 0.03–0.05 per unit time: layers sliding past each
    // other), the same with and without the AV at this amplitude, so the AV's rate is
    // the difference of the two runs. The continuum limit holds for kh → 0: measured
    // 0.87, 0.94, 0.96 of it at kh = 1.18, 0.79, 0.59.
    use sphturb::sph::artificial_viscosity::continuum_limit::{
        mean_radius_over_h, shear_viscosity,
    };
    let mut last_gap = f64::INFINITY;
    for n in [16, 24, 32] {
        let (with, h) = shear_wave_decay(n, 60, true);
        let (without, _) = shear_wave_decay(n, 60, false);
        let nu = shear_viscosity(1.0, 2.0, mean_radius_over_h(KernelKind::Lucy) * h);
        let ratio = (with - without) / nu;
        let gap = (1.0 - ratio).abs();
        assert!(gap < last_gap, "n {n}: ratio {ratio} does not approach 1");
        last_gap = gap;
        if n == 32 {
            assert!(gap < 0.08, "kh {:.2}: measured/continuum {ratio}", h);
        }
    }
}

#[test]
fn the_global_stage_reports_the_effective_scales_by_their_definitions() {
    // The embedded default (16³, the AV): τ_η,eff = (ν_eff/ε)^½ and Re_λ,eff from
    // ν_eff = ν + ⟨ν_AV⟩ and ε = ⟨ε_visc⟩ + ⟨ε_AV⟩, the means the stage reports.
    let (code, lines, err) = common::sphturb_json(&[
        "stream",
        "--set",
        "time.dynamical_times=2",
        "--stages",
        "global",
        "--every",
        "100000",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let g = &lines
        .iter()
        .find(|l| l["record"] == "stats" && l["final"] == true)
        .unwrap()["report"];
    let f = |k: &str| g[k].as_f64().unwrap_or_else(|| panic!("{k}: {}", g[k]));
    let mean = |k: &str| g[k]["mean"].as_f64().unwrap();
    let nu_eff = 2e-3 + mean("nu_av"); // configs/default.toml: ν = 2e-3
    assert!((f("nu_effective") / nu_eff - 1.0).abs() < 1e-12);
    let eps = mean("eps_visc") + mean("eps_av");
    let u = mean("v_rms") / 3f64.sqrt();
    assert!((f("tau_eta_effective") / (nu_eff / eps).sqrt() - 1.0).abs() < 1e-12);
    let lambda = (15.0 * nu_eff * u * u / eps).sqrt();
    assert!((f("re_lambda_effective") / (u * lambda / nu_eff) - 1.0).abs() < 1e-12);
    assert!(mean("nu_av") > 0.0 && f("re_lambda_effective") > 0.0);
}
