//! A band-limited synthetic velocity field with known shell sums, sampled at arbitrary
//! particle positions: the reference against which the spectrum's estimators
//! (`spectrum.rs`: the M4′ deposit, eq 15; `sph_interpolation.rs`) are checked on
//! clustered positions, in the tests and on a run's own positions
//! (`examples/spectrum_bias.rs`).
//!
//! v(x) = Σ_k a_s ê_k cos(κ k·x + φ_k) over every integer wavevector k of the shells
//! 1 ≤ s ≤ s_max (shell s: floor(|k| + ½) = s, one k of each ± pair), κ = 2π/L, with
//! random unit polarisations ê_k (not solenoidal: isotropic random vectors) and phases
//! φ_k from a seeded ChaCha8 stream. Each ± pair holds ½|V(k)|² + ½|V(−k)|² = a_s²/4
//! of energy per unit mass, so shell s holds E_s = a_s² M_s / 4 over its M_s pairs;
//! a_s is chosen to give the asked-for E_s exactly.
//!
//! e^{iκk·x} is built per particle from per-axis powers of e^{iκx}, so a field of M
//! modes at N positions costs ≈ 4 M N multiply–adds. Each particle's sum runs over the
//! modes in one fixed order, so the values do not depend on the thread count.

use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use std::f64::consts::TAU;

/// Integer wavevectors of shell s (floor(|k| + ½) = s), one of each ± pair (the first
/// nonzero component positive), in a fixed order.
pub fn half_shell(s: usize) -> Vec<[i64; 3]> {
    let m = s as i64 + 1;
    let mut out = vec![];
    for a in -m..=m {
        for b in -m..=m {
            for c in -m..=m {
                let k2 = (a * a + b * b + c * c) as f64;
                let first = a > 0 || (a == 0 && (b > 0 || (b == 0 && c > 0)));
                if first && (k2.sqrt() + 0.5).floor() as usize == s {
                    out.push([a, b, c]);
                }
            }
        }
    }
    out
}

/// One mode: wavevector (integers), polarisation times amplitude, phase.
struct Mode {
    k: [i64; 3],
    e: [f64; 3],
    phase: (f64, f64),
}

/// The velocities at the positions `x` of the field whose shell sums are `shells[s]`
/// for 1 ≤ s < shells.len() (`shells[0]` is ignored: no mean flow; a shell of 0 has no
/// modes), in a periodic box of side `l`.
pub fn sample(x: &[Vec<f64>; 3], shells: &[f64], l: f64, seed: u64) -> [Vec<f64>; 3] {
    let modes = modes(shells, seed);
    let s_max = shells.iter().rposition(|&e| e != 0.0).unwrap_or(0) as i64;
    let kappa = TAU / l;
    let n = x[0].len();
    let width = (2 * s_max + 3) as usize;
    let off = s_max + 1;
    let parts: Vec<[Vec<f64>; 3]> = (0..n)
        .into_par_iter()
        .chunks(4096)
        .map(|idx| {
            let mut out = [
                vec![0.0; idx.len()],
                vec![0.0; idx.len()],
                vec![0.0; idx.len()],
            ];
            // Per axis e^{ijκx} for j = −(s_max + 1)..(s_max + 1).
            let mut pw = vec![[(0.0, 0.0); 3]; width];
            for (o, &i) in idx.iter().enumerate() {
                for (c, xc) in x.iter().enumerate() {
                    for j in -off..=off {
                        let ph = j as f64 * kappa * xc[i];
                        pw[(j + off) as usize][c] = (ph.cos(), ph.sin());
                    }
                }
                for m in &modes {
                    let (ax, ay) = pw[(m.k[0] + off) as usize][0];
                    let (bx, by) = pw[(m.k[1] + off) as usize][1];
                    let (cx, cy) = pw[(m.k[2] + off) as usize][2];
                    let (abr, abi) = (ax * bx - ay * by, ax * by + ay * bx);
                    let (re, im) = (abr * cx - abi * cy, abr * cy + abi * cx);
                    // cos(κk·x + φ) = Re e^{iκk·x} cos φ − Im e^{iκk·x} sin φ.
                    let c = re * m.phase.0 - im * m.phase.1;
                    for (a, oa) in out.iter_mut().enumerate() {
                        oa[o] += m.e[a] * c;
                    }
                }
            }
            out
        })
        .collect();
    let mut v = [
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    ];
    for p in parts {
        for (vc, pc) in v.iter_mut().zip(p) {
            vc.extend_from_slice(&pc);
        }
    }
    v
}

/// Every mode of the shells with its amplitude, polarisation and phase.
fn modes(shells: &[f64], seed: u64) -> Vec<Mode> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut uni = || rng.next_u64() as f64 / u64::MAX as f64;
    let mut modes = vec![];
    for (s, &e_s) in shells.iter().enumerate().skip(1) {
        if e_s == 0.0 {
            continue;
        }
        let ks = half_shell(s);
        let a = (4.0 * e_s / ks.len() as f64).sqrt();
        for k in ks {
            let e = [uni() - 0.5, uni() - 0.5, uni() - 0.5];
            let norm = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            let phi = TAU * uni();
            modes.push(Mode {
                k,
                e: e.map(|c| a * c / norm),
                phase: (phi.cos(), phi.sin()),
            });
        }
    }
    modes
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The n³ lattice sites in a box of side l.
    fn lattice(n: usize, l: f64) -> [Vec<f64>; 3] {
        let sites: Vec<[f64; 3]> = (0..n * n * n)
            .map(|id| crate::sph::init::lattice_site(n, l / n as f64, id))
            .collect();
        [0, 1, 2].map(|c| sites.iter().map(|s| s[c]).collect())
    }

    #[test]
    fn shells_count_their_wavevectors_once_per_pair() {
        // Shell 1 (½ ≤ |k| < 3/2): |k| = 1 (6 vectors) and √2 (12), halved; the
        // others against brute force over the cube.
        assert_eq!(half_shell(1).len(), 9);
        for s in 1..6 {
            let m = s as i64 + 1;
            let mut all = 0;
            for a in -m..=m {
                for b in -m..=m {
                    for c in -m..=m {
                        let r = ((a * a + b * b + c * c) as f64).sqrt();
                        if (r + 0.5).floor() as usize == s {
                            all += 1;
                        }
                    }
                }
            }
            assert_eq!(2 * half_shell(s).len(), all, "shell {s}");
        }
    }

    /// On a lattice of n³ points the modes with |components| < n/2 are orthogonal, so
    /// the mean of ½|v|² is the sum of the shell sums (Parseval), and each shell's
    /// energy is what its discrete Fourier sums give.
    #[test]
    fn the_field_holds_the_asked_shell_sums() {
        let (n, l) = (12, 3.0);
        let x = lattice(n, l);
        let shells = [0.0, 0.04, 0.01, 0.003, 0.002];
        let v = sample(&x, &shells, l, 5);
        let mean = (0..x[0].len())
            .map(|i| 0.5 * (v[0][i].powi(2) + v[1][i].powi(2) + v[2][i].powi(2)))
            .sum::<f64>()
            / x[0].len() as f64;
        let total: f64 = shells[1..].iter().sum();
        assert!((mean - total).abs() < 1e-12 * total, "{mean} vs {total}");
        // Shell 3 alone from the discrete transform V(k) = N⁻¹ Σ v e^{−iκk·x}.
        let kappa = TAU / l;
        let mut e3 = 0.0;
        for k in half_shell(3) {
            for sign in [1.0, -1.0] {
                for vc in &v {
                    let (mut re, mut im) = (0.0, 0.0);
                    for i in 0..x[0].len() {
                        let ph = -sign
                            * kappa
                            * (k[0] as f64 * x[0][i]
                                + k[1] as f64 * x[1][i]
                                + k[2] as f64 * x[2][i]);
                        re += vc[i] * ph.cos();
                        im += vc[i] * ph.sin();
                    }
                    let nn = x[0].len() as f64;
                    e3 += 0.5 * (re * re + im * im) / (nn * nn);
                }
            }
        }
        assert!((e3 - shells[3]).abs() < 1e-12, "{e3} vs {}", shells[3]);
    }

    #[test]
    fn the_field_is_the_same_on_any_thread_count() {
        let x = lattice(10, TAU);
        let shells = [0.0, 0.02, 0.01];
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| sample(&x, &shells, TAU, 9));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| sample(&x, &shells, TAU, 9));
        assert_eq!(one, two);
    }
}
