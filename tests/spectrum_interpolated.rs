//! The spectrum's second estimator, normalised SPH interpolation divided by its lattice
//! transfer (src/stats/sph_interpolation.rs): exact on the lattice, a uniform flow
//! exact on clustered particles, a smooth field's spectrum recovered on clustered
//! particles where the M4′ deposit shows a white floor, and noise that does not fall.

use rand::{Rng, SeedableRng};
use sphturb::pipeline::Stage;
use sphturb::stats::spectrum::Spectrum;
use sphturb::stats::synthetic_field::{self, half_shell};
use std::f64::consts::TAU;

type Particles = ([Vec<f64>; 3], Vec<f64>);

/// n³ particles at (i + ½)Δx with volumes Δx³.
fn lattice(n: usize) -> Particles {
    let d = TAU / n as f64;
    let sites: Vec<[f64; 3]> = (0..n * n * n)
        .map(|id| sphturb::sph::init::lattice_site(n, d, id))
        .collect();
    let x = [0, 1, 2].map(|c| sites.iter().map(|s| s[c]).collect());
    (x, vec![d * d * d; n * n * n])
}

/// A clustered set: the lattice mapped per axis by q ↦ q + A sin q (A = 0.7: 5.7×
/// denser than the mean at q = π, 1.7× thinner at q = 0, per axis; up to 190× over
/// the box) and jittered by up to ±0.15Δx; volumes from the map's Jacobian.
fn clustered(n: usize, seed: u64) -> Particles {
    let (q, _) = lattice(n);
    let d = TAU / n as f64;
    let a = 0.7;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut x = [vec![], vec![], vec![]];
    let mut vol = Vec::new();
    for i in 0..q[0].len() {
        let mut jac = 1.0;
        for (c, qc) in q.iter().enumerate() {
            let jit = (rng.next_u64() as f64 / u64::MAX as f64 - 0.5) * 0.3 * d;
            let p = qc[i] + a * qc[i].sin() + jit;
            x[c].push(p.rem_euclid(TAU));
            jac *= 1.0 + a * qc[i].cos();
        }
        vol.push(d * d * d * jac);
    }
    (x, vol)
}

/// n³ particles at uniformly random positions (Poisson), volumes L³/N: the deposit's
/// quadrature error is the shot noise of uncorrelated positions, about the level the
/// clustered positions of a Ma-10 flow give (docs/artificial-viscosity.md).
fn poisson(n: usize, seed: u64) -> Particles {
    let m = n * n * n;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let x = [0, 1, 2].map(|_| {
        (0..m)
            .map(|_| (rng.next_u64() as f64 / u64::MAX as f64 * TAU).min(TAU * (1.0 - 1e-15)))
            .collect::<Vec<_>>()
    });
    (x, vec![TAU.powi(3) / m as f64; m])
}

/// Every mode of the shells asked for at amplitude a_s (`stats/synthetic_field.rs`):
/// the velocities at `x` and the exact shell sums (a² / 4 per ± pair).
fn waves(x: &[Vec<f64>; 3], shells: &[(usize, f64)], seed: u64) -> ([Vec<f64>; 3], Vec<f64>) {
    let mut sums = vec![0.0; 40];
    for &(s, a) in shells {
        sums[s] = a * a * half_shell(s).len() as f64 / 4.0;
    }
    (synthetic_field::sample(x, &sums, TAU, seed), sums)
}

fn spectrum(ng: usize, n: usize) -> Spectrum {
    Spectrum::new(ng, TAU, 1, (2.0, 8.0))
        .unwrap()
        .with_resolved_fit(sphturb::stats::spectrum::resolved_range(n))
        .unwrap()
        .with_interpolation(n)
        .unwrap()
}

fn analyse(s: &mut Spectrum, x: &[Vec<f64>; 3], v: &[Vec<f64>; 3], vol: &[f64]) {
    s.deposit(x, v, vol);
    s.analyse_grid();
    s.analyse_interpolated(x, v, vol).unwrap();
}

/// On the lattice the interpolation is a convolution: every mode of a shell at one
/// amplitude comes out multiplied by the shell mean of ĉ², which the stage divides out.
#[test]
fn interpolation_from_the_lattice_is_divided_by_its_own_transfer() {
    let n = 16;
    let (x, vol) = lattice(n);
    for shell in [1, 3, 5] {
        let (v, exact) = waves(&x, &[(shell, 0.3)], 7);
        let mut s = spectrum(n, n);
        analyse(&mut s, &x, &v, &vol);
        let e = s.interpolated_shell_sum().unwrap();
        let rel = (e[shell] - exact[shell]).abs() / exact[shell];
        assert!(
            rel < 1e-10,
            "shell {shell}: {} against {}",
            e[shell],
            exact[shell]
        );
        for (k, ek) in e.iter().enumerate().take(8) {
            if k != shell {
                // NaN: a shell whose transfer is below 0.1 (k = 7 at 16³), not divided.
                assert!(
                    ek.is_nan() || *ek < 1e-20 * exact[shell],
                    "shell {k} holds {ek}"
                );
            }
        }
    }
}

/// Normalised interpolation reproduces a uniform velocity exactly wherever a particle
/// reaches, so on clustered particles all of its energy is at k = 0; the M4′ deposit of
/// the same flow puts power at k ≥ 1 (its quadrature error).
#[test]
fn a_uniform_flow_on_clustered_particles_has_no_power_at_k_above_zero() {
    let n = 24;
    let (x, vol) = clustered(n, 1);
    let m = x[0].len();
    let v = [vec![0.3; m], vec![-0.2; m], vec![0.1; m]];
    let mut s = spectrum(n, n);
    analyse(&mut s, &x, &v, &vol);
    let rep = s.report();
    let interp = &rep["interpolated"];
    assert_eq!(interp["empty_cells_fraction"].as_f64(), Some(0.0));
    let e = interp["E_shell_smoothed"].as_array().unwrap();
    let e0 = 0.5 * (0.09 + 0.04 + 0.01);
    assert!((e[0].as_f64().unwrap() - e0).abs() < 1e-12);
    let beyond: f64 = e[1..].iter().map(|x| x.as_f64().unwrap()).sum();
    assert!(beyond < 1e-26, "interpolated: {beyond} at k ≥ 1");
    let raw: f64 = s.shell_sum()[1..].iter().sum();
    assert!(raw > 1e-4 * e0, "the deposit's quadrature error: {raw}");
}

/// A band-limited smooth field, shell sums 0.02 k⁻² for 1 ≤ k ≤ 8, at `x`.
fn smooth_field(x: &[Vec<f64>; 3]) -> ([Vec<f64>; 3], Vec<f64>) {
    let shells: Vec<(usize, f64)> = (1..=8)
        .map(|s| {
            let modes = half_shell(s).len() as f64;
            // Shell sum a² modes / 4 = 0.02 k⁻².
            (s, (4.0 * 0.02 * (s as f64).powi(-2) / modes).sqrt())
        })
        .collect();
    waves(x, &shells, 3)
}

/// The smooth field of E ∝ k⁻² over 1 ≤ k ≤ n/4 on uncorrelated (Poisson) positions:
/// the interpolated spectrum, divided by the lattice transfer, recovers every shell
/// within 5% and its floor beyond the field's last shell stays below a fifth of E(8),
/// while the deposit's shell sums carry the positions' white floor (20× the
/// interpolation's at k = 10), which stops their fall short of n/4.
#[test]
fn interpolated_spectrum_recovers_a_smooth_field_on_poisson_particles() {
    let n = 32;
    let (x, vol) = poisson(n, 2);
    let (v, exact) = smooth_field(&x);
    let mut s = spectrum(n, n);
    analyse(&mut s, &x, &v, &vol);
    let e = s.interpolated_shell_sum().unwrap();
    let raw = s.shell_sum();
    for k in 1..=8 {
        let rel = e[k] / exact[k] - 1.0;
        assert!(
            rel.abs() < 0.05,
            "shell {k}: {} against {} ({rel:+.3})",
            e[k],
            exact[k]
        );
    }
    let rep = s.report();
    assert!(
        rep["interpolated"]["E_shell_decreasing_to"]
            .as_u64()
            .unwrap()
            >= 8
    );
    let (floor_i, floor_d) = (e[10], raw[10]);
    assert!(floor_i < 0.2 * exact[8], "interpolated floor {floor_i}");
    assert!(
        floor_d > 10.0 * floor_i,
        "deposit floor {floor_d}, interpolated {floor_i}"
    );
    assert!(
        s.decreasing_to() < 8,
        "deposit falls to {}",
        s.decreasing_to()
    );
    // The resolved slope of 0.02 k⁻² (2 ≤ k ≤ n/6): −2 within 0.05.
    let sl = rep["interpolated"]["slope_resolved"].as_f64().unwrap();
    assert!((sl + 2.0).abs() < 0.05, "resolved slope {sl}");
}

/// The same field on particles clustered by a smooth map (190× density contrast): the
/// smoothing lengths h_j = η (m/ρ_j)^{1/3} vary with the density, the lattice transfer
/// does not, and the division leaves the shells low by up to 26% at n/4 (measured:
/// −1%, −4%, −7%, −8%, −16%, −17%, −21%, −26% for k = 1 … 8), monotone throughout. The
/// bound is that measurement's; on the positions of a Ma-10 flow a smooth k⁻² field's
/// shells come back within 11% to n/4 (scripts/spectrum-floor.py;
/// docs/artificial-viscosity.md, *The spectrum's floor*).
#[test]
fn interpolated_spectrum_on_strongly_clustered_particles_is_low_by_its_smoothing() {
    let n = 32;
    let (x, vol) = clustered(n, 2);
    let (v, exact) = smooth_field(&x);
    let mut s = spectrum(n, n);
    analyse(&mut s, &x, &v, &vol);
    let e = s.interpolated_shell_sum().unwrap();
    for k in 1..=8 {
        let rel = e[k] / exact[k] - 1.0;
        assert!(
            rel < 0.0 && rel > -0.30,
            "shell {k}: {} against {} ({rel:+.3})",
            e[k],
            exact[k]
        );
    }
    assert!(
        s.report()["interpolated"]["E_shell_decreasing_to"]
            .as_u64()
            .unwrap()
            >= 8
    );
}

/// Uncorrelated velocities are white: their interpolated spectrum rises with the shells'
/// mode counts and does not fall from k = 1 (noise stays visible).
#[test]
fn uncorrelated_velocities_give_an_interpolated_spectrum_that_rises() {
    let n = 24;
    let (x, vol) = clustered(n, 4);
    let m = x[0].len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let v = [0, 1, 2].map(|_| {
        (0..m)
            .map(|_| rng.next_u64() as f64 / u64::MAX as f64 - 0.5)
            .collect::<Vec<_>>()
    });
    let mut s = spectrum(n, n);
    analyse(&mut s, &x, &v, &vol);
    let rep = s.report();
    let e = s.interpolated_shell_sum().unwrap();
    assert!(
        rep["interpolated"]["E_shell_decreasing_to"]
            .as_u64()
            .unwrap()
            <= 1
    );
    assert!(e[4] > 4.0 * e[1], "E(4) = {}, E(1) = {}", e[4], e[1]);
}

/// The interpolated shells' errors and the first rise against their definitions: per
/// shell the frames' own deconvolved E(k) (each frame alone through a fresh stage),
/// SE = sd/√frames; the first rise past `E_shell_decreasing_to` = K is E(K+1)/E(K) − 1
/// with the error of the frames' E(K+1) − E(K) over E(K).
#[test]
fn interpolated_shell_errors_and_first_rise_follow_the_frames_spectra() {
    let n = 16;
    let (x, vol) = poisson(n, 8);
    let frames = 5;
    let mut all = spectrum(n, n);
    let mut each = vec![];
    for f in 0..frames {
        // A falling spectrum (shells 1–3) over a white floor: it stops falling.
        let (mut v, _) = waves(&x, &[(1, 1.0), (2, 0.35), (3, 0.15)], 30 + f);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(50 + f);
        for c in v.iter_mut() {
            for u in c.iter_mut() {
                *u += 0.2 * (rng.next_u64() as f64 / u64::MAX as f64 - 0.5);
            }
        }
        analyse(&mut all, &x, &v, &vol);
        let mut one = spectrum(n, n);
        analyse(&mut one, &x, &v, &vol);
        each.push(one.interpolated_shell_sum().unwrap());
    }
    let m = frames as f64;
    let se = |xs: &[f64]| {
        let mean = xs.iter().sum::<f64>() / m;
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1.0) / m).sqrt()
    };
    let rep = all.report();
    let it = &rep["interpolated"];
    let e = all.interpolated_shell_sum().unwrap();
    let mut checked = 0;
    for (k, got) in it["E_shell_se"].as_array().unwrap().iter().enumerate() {
        let col: Vec<f64> = each.iter().map(|f| f[k]).collect();
        if col[0].is_finite() {
            let want = se(&col);
            assert!(
                (got.as_f64().unwrap() - want).abs() <= 1e-9 * want,
                "shell {k}"
            );
            checked += 1;
        } else {
            assert!(got.is_null(), "shell {k} has no transfer: no error");
        }
    }
    assert!(checked >= 6, "{checked} shells");
    let k = it["E_shell_decreasing_to"].as_u64().unwrap() as usize;
    assert!((3..8).contains(&k), "falls to {k}");
    let rise = &it["first_rise"];
    assert_eq!(rise["k"].as_u64().unwrap() as usize, k + 1);
    let want = e[k + 1] / e[k] - 1.0;
    assert!(want >= 0.0);
    assert!((rise["rise"].as_f64().unwrap() - want).abs() < 1e-12);
    let steps: Vec<f64> = each.iter().map(|f| f[k + 1] - f[k]).collect();
    let want_se = se(&steps) / e[k];
    assert!((rise["rise_se"].as_f64().unwrap() - want_se).abs() <= 1e-9 * want_se);
    let z = rise["z"].as_f64().unwrap();
    assert!((z - want / want_se).abs() <= 1e-9 * z.abs());
}

/// Frames whose particle volumes would need a support beyond half the box are refused
/// with the particle and the allowed range named.
#[test]
fn interpolation_refuses_a_support_beyond_half_the_box() {
    let n = 8;
    let (x, mut vol) = lattice(n);
    vol[5] = 40.0; // h = 2 · 40^(1/3) ≈ 6.8 > π
    let v = [vec![0.0; 512], vec![0.0; 512], vec![0.0; 512]];
    let mut s = spectrum(n, n);
    let err = s.analyse_interpolated(&x, &v, &vol).unwrap_err();
    assert!(err.contains("particle 5") && err.contains("L/2"), "{err}");
}

use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// The normalisation's invariant: for any positions and volumes, every grid point a
    /// support reaches holds the uniform velocity exactly (to round-off), and the others
    /// are zero and counted as empty.
    #[test]
    fn normalised_interpolation_reproduces_a_uniform_velocity_anywhere(
        pts in prop::collection::vec((0.0..TAU, 0.0..TAU, 0.0..TAU, 0.2f64..3.0), 60..200),
        vel in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
    ) {
        use rustfft::num_complex::Complex64;
        use sphturb::stats::sph_interpolation::normalised_interpolation;
        let n = pts.len();
        let x = [
            pts.iter().map(|p| p.0).collect::<Vec<_>>(),
            pts.iter().map(|p| p.1).collect::<Vec<_>>(),
            pts.iter().map(|p| p.2).collect::<Vec<_>>(),
        ];
        // Volumes L³/8N scaled by 0.2–3 (supports below L/2, some grid points out of
        // every support).
        let vol: Vec<f64> = pts.iter().map(|p| p.3 * TAU.powi(3) / n as f64 / 8.0).collect();
        let v = [vec![vel.0; n], vec![vel.1; n], vec![vel.2; n]];
        let ng = 8;
        let mut u = [0, 1, 2].map(|_| vec![Complex64::new(0.0, 0.0); ng * ng * ng]);
        let mut den = Vec::new();
        let empty = normalised_interpolation(&x, &v, &vol, TAU, 2.0, &mut u, &mut den).unwrap();
        let mut zero = 0;
        for cell in 0..ng * ng * ng {
            if den[cell] > 0.0 {
                for (c, want) in [vel.0, vel.1, vel.2].iter().enumerate() {
                    prop_assert!((u[c][cell].re - want).abs() <= 1e-12, "cell {cell}: {} for {want}", u[c][cell].re);
                }
            } else {
                zero += 1;
                prop_assert!(u.iter().all(|g| g[cell].re == 0.0));
            }
        }
        prop_assert_eq!(zero, empty);
    }
}
