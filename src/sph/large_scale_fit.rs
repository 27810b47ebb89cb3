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
//! The normal equations G β_c = A^T v_c, G_ab = Σ_i φ_a(x_i) φ_b(x_i). Every product of
//! two basis functions is a sum of two Fourier modes (cos a cos b = ½[cos(a − b) +
//! cos(a + b)], and so on), so G is assembled from the particles' structure factor
//! S(q) = Σ_i e^{iq·x_i} over |q| ≤ 2k_f: per particle one product per q of the
//! half-ball (3 615 for k_f = 6) instead of a rank-1 update of p² entries (p = 925 for
//! k_f = 6: 428 000), ten times less work at k_f = 6. The direct Gram sum stays as the
//! tests' reference. The right-hand sides need the p basis values per particle.
//! Deterministic: fixed chunks reduced in chunk order, whatever the thread count. The
//! p × p system is solved by a Cholesky factorisation written here, once for the three
//! components (symmetric positive definite whenever N ≫ p particles spread over the
//! box).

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
    Some(Cholesky::factor(g, p)?.solve(rhs))
}

/// The Cholesky factor L (G = L Lᵀ) of a symmetric positive definite matrix, to solve
/// for several right-hand sides.
pub struct Cholesky {
    p: usize,
    l: Vec<f64>,
}

impl Cholesky {
    /// Factors row-major p × p `g` (lower triangle read); None when it is not
    /// positive definite.
    pub fn factor(g: &[f64], p: usize) -> Option<Cholesky> {
        let mut l = vec![0.0; p * p];
        for i in 0..p {
            for j in 0..=i {
                let (li, lj) = (&l[i * p..i * p + j], &l[j * p..j * p + j]);
                let s = g[i * p + j] - li.iter().zip(lj).map(|(a, b)| a * b).sum::<f64>();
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
        Some(Cholesky { p, l })
    }

    /// β with G β = `rhs`.
    pub fn solve(&self, rhs: &[f64]) -> Vec<f64> {
        let (p, l) = (self.p, &self.l);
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
        b
    }
}

/// The structure factor S(q) = Σ_i e^{iq·x_i} (k in units of 2π/L) for |q|² ≤ k_max²,
/// stored for q_x ≥ 0 over the cube q_x ∈ [0, k_max], q_y, q_z ∈ [−k_max, k_max] (zero
/// outside the ball); S(−q) is the conjugate of S(q).
struct StructureFactor {
    kmax: i32,
    re: Vec<f64>,
    im: Vec<f64>,
}

impl StructureFactor {
    fn new(kmax: i32) -> Self {
        let len = (kmax as usize + 1) * (2 * kmax as usize + 1).pow(2);
        StructureFactor {
            kmax,
            re: vec![0.0; len],
            im: vec![0.0; len],
        }
    }

    fn index(&self, q: [i32; 3]) -> usize {
        let (k, side) = (self.kmax, 2 * self.kmax as usize + 1);
        (q[0] as usize * side + (q[1] + k) as usize) * side + (q[2] + k) as usize
    }

    /// Adds e^{iq·x} of one particle for every stored q: per (q_x, q_y) one product,
    /// then a contiguous run over q_z. `pw`: scratch for the powers e^{imw x_d}.
    fn add(&mut self, x: [f64; 3], l: f64, pw: &mut [Vec<(f64, f64)>; 3]) {
        let k = self.kmax;
        let side = 2 * k as usize + 1;
        let w = 2.0 * std::f64::consts::PI / l;
        // e^{i m w x_d}, m = −k..=k (x: 0..=k).
        let powers = |xd: f64, out: &mut [(f64, f64)], from: i32| {
            let (s, c) = (w * xd).sin_cos();
            let mut up = (1.0, 0.0);
            for m in 0..=k {
                if m >= from {
                    out[(m - from) as usize] = up;
                }
                if -m >= from && m > 0 {
                    out[(-m - from) as usize] = (up.0, -up.1);
                }
                up = (up.0 * c - up.1 * s, up.0 * s + up.1 * c);
            }
        };
        let [ex, ey, ez] = pw;
        ex.resize(k as usize + 1, (0.0, 0.0));
        ey.resize(side, (0.0, 0.0));
        ez.resize(side, (0.0, 0.0));
        powers(x[0], ex, 0);
        powers(x[1], ey, -k);
        powers(x[2], ez, -k);
        for qx in 0..=k {
            for qy in -k..=k {
                let r2 = k * k - qx * qx - qy * qy;
                if r2 < 0 {
                    continue;
                }
                let zmax = (r2 as f64).sqrt().floor() as i32;
                let (a, b) = (ex[qx as usize], ey[(qy + k) as usize]);
                let (pr, pi) = (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
                let base = self.index([qx, qy, -zmax]);
                let len = (2 * zmax + 1) as usize;
                let zs = &ez[(k - zmax) as usize..(k - zmax) as usize + len];
                let re = &mut self.re[base..base + len];
                let im = &mut self.im[base..base + len];
                for ((r, i), z) in re.iter_mut().zip(im.iter_mut()).zip(zs) {
                    *r += pr * z.0 - pi * z.1;
                    *i += pr * z.1 + pi * z.0;
                }
            }
        }
    }

    /// (Re, Im) of S(q), |q|² ≤ k_max².
    fn at(&self, q: [i32; 3]) -> (f64, f64) {
        // Every q_x ≥ 0 is stored (both halves of the q_x = 0 plane).
        if q[0] >= 0 {
            let i = self.index(q);
            (self.re[i], self.im[i])
        } else {
            let i = self.index([-q[0], -q[1], -q[2]]);
            (self.re[i], -self.im[i])
        }
    }

    fn merge(&mut self, o: &StructureFactor) {
        self.re.iter_mut().zip(&o.re).for_each(|(a, b)| *a += b);
        self.im.iter_mut().zip(&o.im).for_each(|(a, b)| *a += b);
    }
}

/// G (row-major p × p, full) of the basis 1, cos(k_j·x), sin(k_j·x) from the structure
/// factor over |q| ≤ 2k_f (module header).
fn gram_from_structure_factor(s: &StructureFactor, modes: &[[i32; 3]]) -> Vec<f64> {
    let p = 1 + 2 * modes.len();
    let mut g = vec![0.0; p * p];
    let add = |a: [i32; 3], b: [i32; 3], sign: i32| {
        [a[0] + sign * b[0], a[1] + sign * b[1], a[2] + sign * b[2]]
    };
    g[0] = s.at([0, 0, 0]).0;
    for (j, &kj) in modes.iter().enumerate() {
        let (re, im) = s.at(kj);
        let (cj, sj) = (1 + 2 * j, 2 + 2 * j);
        g[cj * p] = re;
        g[sj * p] = im;
        g[cj] = re;
        g[sj] = im;
        for (jj, &kk) in modes.iter().enumerate().take(j + 1) {
            let (dr, di) = s.at(add(kj, kk, -1));
            let (sr, si) = s.at(add(kj, kk, 1));
            let (ck, sk) = (1 + 2 * jj, 2 + 2 * jj);
            // cos a cos b, sin a sin b, cos a sin b, sin a cos b (a = k_j·x, b = k_jj·x).
            let cc = 0.5 * (dr + sr);
            let ss = 0.5 * (dr - sr);
            let cs = 0.5 * (si - di);
            let sc = 0.5 * (si + di);
            for (r, c, v) in [(cj, ck, cc), (sj, sk, ss), (cj, sk, cs), (sj, ck, sc)] {
                g[r * p + c] = v;
                g[c * p + r] = v;
            }
        }
    }
    g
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
    // Per chunk: S(q) over |q| ≤ 2k_f, Aᵀv per component, Σ|v|².
    let partial: Vec<(StructureFactor, Vec<f64>, f64)> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut sf = StructureFactor::new(2 * kf);
            let mut r = vec![0.0; 3 * p];
            let mut v2 = 0.0;
            let mut row = vec![0.0; p];
            let mut pw = [vec![], vec![], vec![]];
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let xi = [x[0][i], x[1][i], x[2][i]];
                sf.add(xi, l, &mut pw);
                basis_row(xi, l, kf, &modes, &mut row);
                for d in 0..3 {
                    let vd = v[d][i];
                    v2 += vd * vd;
                    for (ra, rr) in row.iter().zip(&mut r[d * p..(d + 1) * p]) {
                        *rr += ra * vd;
                    }
                }
            }
            (sf, r, v2)
        })
        .collect();
    let mut sf = StructureFactor::new(2 * kf);
    let mut r = vec![0.0; 3 * p];
    let mut v2 = 0.0;
    for (ps, pr, pv) in &partial {
        sf.merge(ps);
        r.iter_mut().zip(pr).for_each(|(a, b)| *a += b);
        v2 += pv;
    }
    if v2 <= 0.0 {
        return None;
    }
    let g = gram_from_structure_factor(&sf, &modes);
    let chol = Cholesky::factor(&g, p)?;
    let mut explained = 0.0;
    for d in 0..3 {
        let rhs = &r[d * p..(d + 1) * p];
        let beta = chol.solve(rhs);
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

    /// `n` uniform positions in [0, l)³, then `n` velocity components uniform in
    /// [−½, ½), from one seeded generator.
    fn white_noise(n: usize, seed: u64, l: f64) -> ([Vec<f64>; 3], [Vec<f64>; 3]) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut uni = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let x: [Vec<f64>; 3] = std::array::from_fn(|_| (0..n).map(|_| uni() * l).collect());
        let v: [Vec<f64>; 3] = std::array::from_fn(|_| (0..n).map(|_| uni() - 0.5).collect());
        (x, v)
    }

    /// E[explained share of white noise] = p/N: 123/4096 = 0.030 for |k| ≤ 3 at 16³
    /// (sampling spread ≈ √(2p/3)/N ≈ 0.002), 925/8000 = 0.116 for |k| ≤ 6 at 20³
    /// (≈ 0.003); the tolerances are four spreads or more.
    #[test]
    fn uncorrelated_velocities_leave_all_but_p_over_n() {
        let l = 2.0 * std::f64::consts::PI;
        for (kf, n, seed, p, tol) in [(3, 4096, 7, 123.0, 0.006), (6, 8000, 11, 925.0, 0.012)] {
            let (x, v) = white_noise(n, seed, l);
            let r = residual_share(&x, &v, l, kf).unwrap();
            let expect = 1.0 - p / n as f64;
            assert!((r - expect).abs() < tol, "k_f {kf}: {r} vs {expect}");
        }
    }

    /// The direct Gram sum Σ_i φ_a(x_i) φ_b(x_i) (p² products per particle): the
    /// reference of the structure-factor assembly.
    fn gram_direct(x: &[Vec<f64>; 3], l: f64, kf: i32) -> Vec<f64> {
        let modes = half_space_modes(kf);
        let p = 1 + 2 * modes.len();
        let mut g = vec![0.0; p * p];
        let mut row = vec![0.0; p];
        for i in 0..x[0].len() {
            basis_row([x[0][i], x[1][i], x[2][i]], l, kf, &modes, &mut row);
            for a in 0..p {
                for b in 0..p {
                    g[a * p + b] += row[a] * row[b];
                }
            }
        }
        g
    }

    #[test]
    fn gram_from_the_structure_factor_equals_the_direct_sum() {
        let l = 2.0 * std::f64::consts::PI;
        let n = 500;
        let (x, _) = white_noise(n, 3, l);
        for kf in [1, 3, 6] {
            let modes = half_space_modes(kf);
            let mut sf = StructureFactor::new(2 * kf);
            let mut pw = [vec![], vec![], vec![]];
            for i in 0..n {
                sf.add([x[0][i], x[1][i], x[2][i]], l, &mut pw);
            }
            let g = gram_from_structure_factor(&sf, &modes);
            let d = gram_direct(&x, l, kf);
            let worst = g
                .iter()
                .zip(&d)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            // Entries are sums of n terms of size ≤ 1: round-off ~1e-13 of n.
            assert!(worst < 1e-10 * n as f64, "k_f {kf}: worst {worst}");
            // And S(q) itself at a few q against its definition.
            for q in [
                [0, 0, 0],
                [3, -2, 5],
                [0, 4, -1],
                [-2, 1, 7],
                [0, -2 * kf, 0],
            ] {
                if q.iter().map(|c| c * c).sum::<i32>() > 4 * kf * kf {
                    continue;
                }
                let (re, im) = sf.at(q);
                let (mut er, mut ei) = (0.0, 0.0);
                for i in 0..n {
                    let ph =
                        (q[0] as f64 * x[0][i] + q[1] as f64 * x[1][i] + q[2] as f64 * x[2][i])
                            * 2.0
                            * std::f64::consts::PI
                            / l;
                    er += ph.cos();
                    ei += ph.sin();
                }
                assert!((re - er).abs() < 1e-9 && (im - ei).abs() < 1e-9, "S{q:?}");
            }
        }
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
