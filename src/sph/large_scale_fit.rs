//! The share of the kinetic energy beyond a least-squares fit of the large-scale Fourier
//! modes: the noise measure issue 13 quotes for Phantom (0.17 for |k| ≤ 3 at 32³, Mach
//! 6.8, driven at |k| = 1–3).
//!
//! For each velocity component c, the particle velocities are fitted in the least-squares
//! sense by a real Fourier series of the box with every integer wavevector |k| ≤ k_f
//! (k in units of 2π/L), the mean included:
//!   v_c(x_i) ≈ β₀ + Σ_k [β_k cos(k·x_i) + γ_k sin(k·x_i)],
//! k over one half of the integer lattice (k and −k give the same pair of functions).
//! The residual share is
//!   r = 1 − Σ_c Σ_i |fit_c(x_i)|² / Σ_c Σ_i v_c(x_i)²
//! (with least squares, Σ fit² = Σ v·fit): 0 for a field made of those modes, close to
//! 1 − p/N for velocities uncorrelated between particles (p basis functions fit p/N of
//! pure noise), and between for a mixture. It is an upper bound on the particle noise
//! when the flow itself has energy beyond k_f.
//!
//! Cost: the normal equations, one rank-1 update of the p × p Gram matrix per particle
//! (p = 123 for k_f = 3): about 0.2 s at 32³ on one core; run once at the end of a run,
//! never inside the step. Deterministic: fixed chunks reduced in chunk order, whatever
//! the thread count. The p × p system is solved by a Cholesky factorisation written
//! here (symmetric positive definite whenever N ≫ p particles spread over the box).

use rayon::prelude::*;

/// Particles per chunk of the deterministic reduction.
const CHUNK: usize = 2048;

/// The wavevectors of one half-space with 0 < |k|² ≤ k_f²: k_x > 0, or k_x = 0 and
/// k_y > 0, or k_x = k_y = 0 and k_z > 0.
pub fn half_space_modes(kf: i32) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    for a in 0..=kf {
        for b in -kf..=kf {
            for c in -kf..=kf {
                let k2 = a * a + b * b + c * c;
                let upper = a > 0 || (a == 0 && (b > 0 || (b == 0 && c > 0)));
                if upper && k2 <= kf * kf {
                    out.push([a, b, c]);
                }
            }
        }
    }
    out
}

/// The basis functions at position x: 1, then cos(k·x), sin(k·x) per mode.
fn basis_row(x: [f64; 3], l: f64, kf: i32, modes: &[[i32; 3]], row: &mut [f64]) {
    let w = 2.0 * std::f64::consts::PI / l;
    let nk = kf as usize;
    // e^{i m w x_d} for m = 0..=k_f, per dimension.
    let mut pw = [[(1.0, 0.0); 8]; 3];
    for d in 0..3 {
        let (s, c) = (w * x[d]).sin_cos();
        for m in 1..=nk {
            let (pr, pi) = pw[d][m - 1];
            pw[d][m] = (pr * c - pi * s, pr * s + pi * c);
        }
    }
    let e = |d: usize, m: i32| -> (f64, f64) {
        let (re, im) = pw[d][m.unsigned_abs() as usize];
        if m < 0 {
            (re, -im)
        } else {
            (re, im)
        }
    };
    row[0] = 1.0;
    for (j, k) in modes.iter().enumerate() {
        let (ar, ai) = e(0, k[0]);
        let (br, bi) = e(1, k[1]);
        let (cr, ci) = e(2, k[2]);
        let (abr, abi) = (ar * br - ai * bi, ar * bi + ai * br);
        row[1 + 2 * j] = abr * cr - abi * ci;
        row[2 + 2 * j] = abr * ci + abi * cr;
    }
}

/// Solves G β = r for symmetric positive definite G (row-major p × p, lower triangle
/// used) by Cholesky; None when G is not positive definite.
pub fn cholesky_solve(g: &[f64], p: usize, rhs: &[f64]) -> Option<Vec<f64>> {
    let mut l = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..=i {
            let mut s = g[i * p + j];
            for k in 0..j {
                s -= l[i * p + k] * l[j * p + k];
            }
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return None;
                }
                l[i * p + i] = s.sqrt();
            } else {
                l[i * p + j] = s / l[j * p + j];
            }
        }
    }
    let mut y = vec![0.0; p];
    for i in 0..p {
        let s: f64 = (0..i).map(|k| l[i * p + k] * y[k]).sum();
        y[i] = (rhs[i] - s) / l[i * p + i];
    }
    let mut b = vec![0.0; p];
    for i in (0..p).rev() {
        let s: f64 = (i + 1..p).map(|k| l[k * p + i] * b[k]).sum();
        b[i] = (y[i] - s) / l[i * p + i];
    }
    Some(b)
}

/// The share of Σ|v|² not explained by the least-squares fit of the modes |k| ≤ `kf`
/// (module header). `x` in [0, l)³, one entry per particle in any order (the same for
/// x and v). None for fewer particles than basis functions or a singular system.
pub fn residual_share(x: &[Vec<f64>; 3], v: &[Vec<f64>; 3], l: f64, kf: i32) -> Option<f64> {
    assert!((1..=7).contains(&kf), "k_f must be 1…7");
    let n = x[0].len();
    let modes = half_space_modes(kf);
    let p = 1 + 2 * modes.len();
    if n < 2 * p {
        return None;
    }
    // Per chunk: the lower triangle of G, Aᵀv per component, Σ|v|².
    let partial: Vec<(Vec<f64>, Vec<f64>, f64)> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut g = vec![0.0; p * p];
            let mut r = vec![0.0; 3 * p];
            let mut v2 = 0.0;
            let mut row = vec![0.0; p];
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                basis_row([x[0][i], x[1][i], x[2][i]], l, kf, &modes, &mut row);
                for a in 0..p {
                    let ra = row[a];
                    let ga = &mut g[a * p..a * p + a + 1];
                    for (gb, rb) in ga.iter_mut().zip(&row[..=a]) {
                        *gb += ra * rb;
                    }
                }
                for d in 0..3 {
                    let vd = v[d][i];
                    v2 += vd * vd;
                    for (ra, rr) in row.iter().zip(&mut r[d * p..(d + 1) * p]) {
                        *rr += ra * vd;
                    }
                }
            }
            (g, r, v2)
        })
        .collect();
    let mut g = vec![0.0; p * p];
    let mut r = vec![0.0; 3 * p];
    let mut v2 = 0.0;
    for (pg, pr, pv) in &partial {
        g.iter_mut().zip(pg).for_each(|(a, b)| *a += b);
        r.iter_mut().zip(pr).for_each(|(a, b)| *a += b);
        v2 += pv;
    }
    if v2 <= 0.0 {
        return None;
    }
    let mut explained = 0.0;
    for d in 0..3 {
        let rhs = &r[d * p..(d + 1) * p];
        let beta = cholesky_solve(&g, p, rhs)?;
        explained += beta.iter().zip(rhs).map(|(b, r)| b * r).sum::<f64>();
    }
    Some(1.0 - explained / v2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn lattice(n: usize, l: f64) -> [Vec<f64>; 3] {
        let dx = l / n as f64;
        let mut x = [Vec::new(), Vec::new(), Vec::new()];
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    x[0].push((i as f64 + 0.5) * dx);
                    x[1].push((j as f64 + 0.5) * dx);
                    x[2].push((k as f64 + 0.5) * dx);
                }
            }
        }
        x
    }

    #[test]
    fn there_are_61_half_space_modes_up_to_three() {
        // 123 integer vectors with |k|² ≤ 9, the origin and 61 ± pairs.
        assert_eq!(half_space_modes(3).len(), 61);
        assert_eq!(half_space_modes(1).len(), 3);
    }

    #[test]
    fn a_field_of_large_scale_modes_is_explained_fully() {
        let l = 2.0 * std::f64::consts::PI;
        let x = lattice(12, l);
        let n = x[0].len();
        let f = |x: f64, y: f64, z: f64| {
            [
                0.3 + (x).sin() * (y).cos() + 0.2 * (2.0 * x + z).cos(),
                -(x).cos() * (y).sin() + 0.1 * (3.0 * z).sin(),
                0.5 * (x + y + z).cos(),
            ]
        };
        let mut v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for i in 0..n {
            let u = f(x[0][i], x[1][i], x[2][i]);
            for d in 0..3 {
                v[d][i] = u[d];
            }
        }
        let r = residual_share(&x, &v, l, 3).unwrap();
        assert!(r.abs() < 1e-10, "{r}");
        // A mode beyond k_f = 1 is not: (2x + z) and 3z, x + y + z have |k|² > 1.
        let r1 = residual_share(&x, &v, l, 1).unwrap();
        assert!(r1 > 0.05, "{r1}");
    }

    #[test]
    fn uncorrelated_velocities_leave_all_but_p_over_n() {
        let l = 2.0 * std::f64::consts::PI;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let uni =
            |r: &mut rand_chacha::ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let n = 16 * 16 * 16;
        let x: [Vec<f64>; 3] = std::array::from_fn(|_| (0..n).map(|_| uni(&mut rng) * l).collect());
        let v: [Vec<f64>; 3] =
            std::array::from_fn(|_| (0..n).map(|_| uni(&mut rng) - 0.5).collect());
        let r = residual_share(&x, &v, l, 3).unwrap();
        // E[explained share of white noise] = p/N = 123/4096 = 0.030; its sampling
        // spread ≈ √(2p)/N·… ≲ 0.005 here.
        let expect = 1.0 - 123.0 / n as f64;
        assert!((r - expect).abs() < 0.006, "{r} vs {expect}");
    }

    #[test]
    fn cholesky_solves_a_known_system() {
        let g = [4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let x = [1.0, -2.0, 0.5];
        let rhs: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| g[i * 3 + j] * x[j]).sum())
            .collect();
        let b = cholesky_solve(&g, 3, &rhs).unwrap();
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14, "{b:?}");
        }
        assert!(cholesky_solve(&[1.0, 2.0, 2.0, 1.0], 2, &[1.0, 1.0]).is_none());
    }
}
