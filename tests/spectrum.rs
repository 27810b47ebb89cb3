//! Energy spectrum: Parseval for the shell sum, a single Fourier mode in its shell,
//! and the M4′ kernel's partition of unity.

use sphturb::stats::spectrum::{m4prime, Spectrum};
use std::f64::consts::TAU;

#[test]
fn m4prime_is_a_partition_of_unity_and_interpolates() {
    for off in [0.0, 0.13, 0.5, 0.77] {
        let s: f64 = (-3..=3).map(|j| m4prime(off - j as f64)).sum();
        assert!((s - 1.0).abs() < 1e-14, "Σ W = {s} at offset {off}");
        // Reproduces linear functions (second-order moment-preserving kernel).
        let lin: f64 = (-3..=3).map(|j| j as f64 * m4prime(off - j as f64)).sum();
        assert!((lin - off).abs() < 1e-14);
    }
    assert_eq!(m4prime(0.0), 1.0);
    assert_eq!(m4prime(1.0), 0.0);
    assert_eq!(m4prime(2.0), 0.0);
}

/// Particles on the grid nodes (each deposits onto its own node only) with volume Δ³.
fn lattice(
    ng: usize,
    field: impl Fn([f64; 3]) -> [f64; 3],
) -> ([Vec<f64>; 3], [Vec<f64>; 3], Vec<f64>) {
    let d = TAU / ng as f64;
    let mut x = [vec![], vec![], vec![]];
    let mut v = [vec![], vec![], vec![]];
    for k in 0..ng {
        for j in 0..ng {
            for i in 0..ng {
                let p = [i as f64 * d, j as f64 * d, k as f64 * d];
                let u = field(p);
                for c in 0..3 {
                    x[c].push(p[c]);
                    v[c].push(u[c]);
                }
            }
        }
    }
    (x, v, vec![d * d * d; ng * ng * ng])
}

/// One frame's spectrum on an n_g³ grid.
fn analysed(ng: usize, x: &[Vec<f64>; 3], v: &[Vec<f64>; 3], vol: &[f64]) -> Spectrum {
    let mut s = Spectrum::new(ng, TAU, 1, (2.0, 5.0)).unwrap();
    s.deposit(x, v, vol);
    s.analyse_grid();
    s
}

/// The sum over shells of one of the report's spectra.
fn total_of(s: &Spectrum, key: &str) -> f64 {
    let rep = sphturb::pipeline::Stage::report(s);
    rep[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .sum()
}

#[test]
fn a_single_mode_puts_all_energy_in_its_shell() {
    let ng = 16;
    // v_y = A sin(3x): solenoidal, |k| = 3, energy ½⟨v²⟩ = A²/4.
    let a = 0.8;
    let (x, v, vol) = lattice(ng, |p| [0.0, a * (3.0 * p[0]).sin(), 0.0]);
    let s = analysed(ng, &x, &v, &vol);
    let e = s.shell_sum();
    let total: f64 = e.iter().sum();
    assert!((total - a * a / 4.0).abs() < 1e-12, "total {total}");
    assert!(
        (e[3] - total).abs() < 1e-12 * total,
        "shell 3 holds {} of {total}",
        e[3]
    );
    let dil = total_of(&s, "E_dilatational");
    assert!(
        dil < 1e-20,
        "a transverse wave has no dilatational energy: {dil}"
    );
    // A longitudinal wave is all dilatational.
    let (x, v, vol) = lattice(ng, |p| [a * (2.0 * p[0]).cos(), 0.0, 0.0]);
    let s = analysed(ng, &x, &v, &vol);
    let sol = total_of(&s, "E_solenoidal");
    assert!(
        sol.abs() < 1e-14,
        "a longitudinal wave has no solenoidal energy: {sol}"
    );
}

#[test]
fn shell_sum_obeys_parseval_for_random_particles() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = 3000;
    let uni = |r: &mut rand_chacha::ChaCha8Rng| r.next_u64() as f64 / u64::MAX as f64;
    let x = [0, 1, 2].map(|_| {
        (0..n)
            .map(|_| uni(&mut rng) * TAU * 0.999_999)
            .collect::<Vec<_>>()
    });
    let v = [0, 1, 2].map(|_| (0..n).map(|_| uni(&mut rng) - 0.5).collect::<Vec<_>>());
    let vol = vec![TAU.powi(3) / n as f64; n];
    let mut s = Spectrum::new(12, TAU, 1, (2.0, 5.0)).unwrap();
    s.deposit(&x, &v, &vol);
    s.analyse_grid();
    let total: f64 = s.shell_sum().iter().sum();
    assert!(
        (total - s.grid_energy()).abs() < 1e-12 * total,
        "Σ_k E(k) = {total}, ½⟨|u|²⟩ = {}",
        s.grid_energy()
    );
}

#[test]
fn power_law_slope_is_recovered() {
    // Random-phase modes with shell energy ∝ k^−2 give a fitted slope of −2.
    let ng = 32;
    let mut s = Spectrum::new(ng, TAU, 1, (2.0, 8.0)).unwrap();
    let modes: Vec<(f64, f64)> = (1..=12)
        .map(|k| (k as f64, (k as f64).powf(-1.0)))
        .collect();
    let (x, v, vol) = lattice(ng, |p| {
        // Transverse waves v_y(x) with amplitude ∝ k^−1 (energy per shell ∝ k^−2).
        let vy: f64 = modes
            .iter()
            .map(|(k, a)| a * (k * p[0] + 0.3 * k).sin())
            .sum();
        [0.0, vy, 0.0]
    });
    s.deposit(&x, &v, &vol);
    s.analyse_grid();
    let slope = s.slope().unwrap();
    assert!((slope + 2.0).abs() < 1e-6, "slope {slope}");
    // No resolved range asked for: none reported.
    assert!(s.slope_resolved().is_none());
}

/// The second, resolved-range fit (2 ≤ k ≤ n/6 in the streams) sees its own shells:
/// E ∝ k^−3 up to k = 5 and four times E(5) beyond gives −3 there while the wide fit
/// over 2 ≤ k ≤ 10 is flatter; the shell sums fall monotonically up to k = 5 exactly
/// (`E_shell_decreasing_to`); the stream's range is n/6 from n = 18 on.
#[test]
fn resolved_range_slope_and_monotone_range_follow_their_definitions() {
    let ng = 32;
    let amp = |k: f64| {
        if k <= 5.0 {
            k.powf(-1.5)
        } else {
            2.0 * 5f64.powf(-1.5)
        }
    };
    let (x, v, vol) = lattice(ng, |p| {
        let vy: f64 = (1..=12)
            .map(|k| amp(k as f64) * (k as f64 * p[0] + 0.3 * k as f64).sin())
            .sum();
        [0.0, vy, 0.0]
    });
    let mut s = Spectrum::new(ng, TAU, 1, (2.0, 10.0))
        .unwrap()
        .with_resolved_fit(Some((2.0, 5.0)))
        .unwrap();
    s.deposit(&x, &v, &vol);
    s.analyse_grid();
    let resolved = s.slope_resolved().unwrap();
    assert!((resolved + 3.0).abs() < 1e-6, "resolved slope {resolved}");
    let wide = s.slope().unwrap();
    assert!(wide > -2.5, "wide slope {wide}");
    // E(6) = 4 E(5): the fall stops at 5.
    assert_eq!(s.decreasing_to(), 5);
    let rep = sphturb::pipeline::Stage::report(&s);
    assert_eq!(rep["E_shell_decreasing_to"].as_u64(), Some(5));
    assert_eq!(rep["slope_resolved_fit_k"][1].as_f64(), Some(5.0));
    assert!(Spectrum::new(ng, TAU, 1, (2.0, 10.0))
        .unwrap()
        .with_resolved_fit(Some((3.0, 2.0)))
        .is_err());
    use sphturb::stats::spectrum::resolved_range;
    assert_eq!(resolved_range(16), None);
    assert_eq!(resolved_range(18), Some((2.0, 3.0)));
    assert_eq!(resolved_range(64), Some((2.0, 64.0 / 6.0)));
}

#[test]
fn decreasing_range_of_shell_sums() {
    use sphturb::stats::spectrum::decreasing_to;
    assert_eq!(decreasing_to(&[]), 0);
    assert_eq!(decreasing_to(&[0.0, 0.0, 1.0]), 0);
    assert_eq!(decreasing_to(&[0.0, 3.0]), 1);
    assert_eq!(decreasing_to(&[9.0, 3.0, 2.0, 2.0, 1.0]), 2);
    assert_eq!(decreasing_to(&[0.0, 3.0, 2.0, 1.0, 0.5]), 4);
    assert_eq!(decreasing_to(&[0.0, 3.0, 4.0, 1.0]), 1);
}
