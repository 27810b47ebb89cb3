//! The particle-noise diagnostic (`sph/particle_noise.rs`) against its expected values:
//! a smooth field keeps its energy under the SPH smoothing (the residual is the
//! kernel's own attenuation 1 − S(k), computed here by direct summation over the
//! lattice), uncorrelated velocities keep only Σ_j w_ij² of theirs, and a mixture
//! gives the energy-weighted sum, within its sampling error.
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;
use sphturb::sph::kernel::{Kernel, Lucy};

/// Standard normal deviates from a 64-bit xorshift and Box–Muller (test-local).
struct Normal(u64);
impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn next(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn lattice(n: usize) -> Simulation {
    Simulation::new(&common::resolved(&common::base(n, 10.0, "lattice"), &[]))
}

/// On the lattice (ρ uniform) the smoothing weights w_j = (m/ρ) W(r_j) are the same
/// around every particle: Σ_j w_j² and the response to the Taylor–Green field of
/// wavevector (1, 1, 0), S = (Σ_j w_j cos(k·r_j))², by direct summation.
fn lattice_weights(sim: &Simulation) -> (f64, f64) {
    let cfg = &sim.cfg;
    let k = Lucy::new(cfg.h);
    let m_over_rho = sim.p.mass / sim.p.rho[0];
    let reach = (cfg.h / cfg.dx).ceil() as i64;
    let (mut s2, mut c) = (0.0, 0.0);
    for a in -reach..=reach {
        for b in -reach..=reach {
            for e in -reach..=reach {
                let r = [a as f64 * cfg.dx, b as f64 * cfg.dx, e as f64 * cfg.dx];
                let w = m_over_rho * k.w((r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt());
                s2 += w * w;
                c += w * (r[0].cos() * r[1].cos());
            }
        }
    }
    (s2, c * c)
}

#[test]
fn noise_fraction_is_the_kernel_attenuation_on_a_smooth_field() {
    let mut sim = lattice(24);
    let (_, s_tg) = lattice_weights(&sim);
    for i in 0..sim.p.n {
        let (px, py) = (sim.p.x[0][i], sim.p.x[1][i]);
        sim.p.v[0][i] = px.sin() * py.cos();
        sim.p.v[1][i] = -px.cos() * py.sin();
        sim.p.v[2][i] = 0.0;
    }
    let m = sim.particle_noise();
    eprintln!(
        "Taylor–Green on 24³: noise {:.5}, 1 − S = {:.5}",
        m.noise_fraction,
        1.0 - s_tg
    );
    assert!((m.noise_fraction - (1.0 - s_tg)).abs() < 1e-10, "{m:?}");
    // Far from the ≈ 0.97 of uncorrelated motion: the kernel attenuation of |k| = √2
    // at h = 3Δx (0.098 at 24³; it scales as (kh)², ≈ 0.056 at 32³).
    assert!(m.noise_fraction < 0.12);
    // The lattice has no pair closer than 0.25Δx.
    assert_eq!((m.close_pairs, m.close_pair_ratio), (0, None));
}

#[test]
fn noise_fraction_of_uncorrelated_and_mixed_velocities() {
    let mut sim = lattice(24);
    let (s2, s_tg) = lattice_weights(&sim);
    let n = sim.p.n;
    let mut g = Normal(0x9e37_79b9_7f4a_7c15);
    let noise: Vec<[f64; 3]> = (0..n).map(|_| [g.next(), g.next(), g.next()]).collect();
    // Uncorrelated: E[noise] = 1 − Σ w² (≈ 0.97); sampling error ~ a few 1/√N.
    for i in 0..n {
        for c in 0..3 {
            sim.p.v[c][i] = noise[i][c];
        }
    }
    let m = sim.particle_noise();
    eprintln!(
        "uncorrelated on 24³: noise {:.4}, expected {:.4}",
        m.noise_fraction,
        1.0 - s2
    );
    assert!((m.noise_fraction - (1.0 - s2)).abs() < 0.01, "{m:?}");
    // Mixture: Taylor–Green (energy share 1 − f) plus noise (share f).
    let f: f64 = 0.3;
    let a = (f / (1.0 - f) * 0.5 / 3.0).sqrt(); // ⟨|TG|²⟩ = ½, ⟨|noise|²⟩ = 3
    for i in 0..n {
        let (px, py) = (sim.p.x[0][i], sim.p.x[1][i]);
        let tg = [px.sin() * py.cos(), -px.cos() * py.sin(), 0.0];
        for c in 0..3 {
            sim.p.v[c][i] = tg[c] + a * noise[i][c];
        }
    }
    let m = sim.particle_noise();
    let expect = f * (1.0 - s2) + (1.0 - f) * (1.0 - s_tg);
    eprintln!(
        "mixture f = 0.3: noise {:.4}, expected {:.4}",
        m.noise_fraction, expect
    );
    assert!((m.noise_fraction - expect).abs() < 0.01, "{m:?}");
}

/// The large-scale-fit measure (`sph/large_scale_fit.rs`, the run summary's
/// `residual_beyond_k3`) on the same fields: Taylor–Green is made of |k| = √2 modes, so
/// the fit explains it fully; of a mixture with a noise share f it leaves
/// f (1 − p/N) (the fit also absorbs p/N of the noise, p = 123 functions).
#[test]
fn residual_beyond_k3_is_zero_for_taylor_green_and_the_noise_share_of_a_mixture() {
    use sphturb::sph::large_scale_fit::residual_share;
    let mut sim = lattice(24);
    let n = sim.p.n;
    let l = sim.cfg.l;
    let mut g = Normal(0x2545_f491_4f6c_dd1d);
    let noise: Vec<[f64; 3]> = (0..n).map(|_| [g.next(), g.next(), g.next()]).collect();
    let f: f64 = 0.3;
    let a = (f / (1.0 - f) * 0.5 / 3.0).sqrt();
    for amp in [0.0, a] {
        for i in 0..n {
            let (px, py) = (sim.p.x[0][i], sim.p.x[1][i]);
            let tg = [px.sin() * py.cos(), -px.cos() * py.sin(), 0.0];
            for c in 0..3 {
                sim.p.v[c][i] = tg[c] + amp * noise[i][c];
            }
        }
        let r = residual_share(&sim.p.x, &sim.p.v, l, 3).unwrap();
        let expect = if amp == 0.0 {
            0.0
        } else {
            f * (1.0 - 123.0 / n as f64)
        };
        eprintln!("amplitude {amp:.3}: residual beyond |k| ≤ 3 {r:.4}, expected {expect:.4}");
        assert!(
            (r - expect).abs() < if amp == 0.0 { 1e-10 } else { 0.01 },
            "{r}"
        );
    }
}
