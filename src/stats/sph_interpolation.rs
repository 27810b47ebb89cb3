//! Normalised SPH interpolation of particle velocities onto a grid: the spectrum stage's
//! second estimator (Shepard 1968, Proc. 23rd ACM National Conference, 517; in SPH the
//! normalised interpolation of SPLASH, Price 2007, PASA 24, 159, Sec. 3).
//!
//! u(X) = Σ_j V_j v_j W(|X − x_j|, h_j) / Σ_j V_j W(|X − x_j|, h_j),
//! V_j = m/ρ_j, h_j = η V_j^{1/3}, W the Lucy kernel of the paper's eq (4) with support
//! h_j (≈ 4π/3 η³ ≈ 34 particles inside it for η = 2, wherever the particles are).
//!
//! Why a second estimator: the M4′ deposit Σ_j V_j v_j W_Δ(X − x_j)/Δ³ is a quadrature of
//! the field over the particles. On the clustered positions of a supersonic flow its error
//! is white, a floor in the shell sums rising ≈ k² at the level of uncorrelated velocities
//! on the same positions (≈ E_k 4πk²/N per shell), and it is there for a perfectly smooth
//! field as much as for noise (docs/artificial-viscosity.md, *The spectrum's floor*). The
//! normalisation divides out the quadrature error of the zeroth moment: a uniform field
//! is reproduced exactly at every grid point a particle reaches, a smooth one to O(h²),
//! while uncorrelated particle velocities still show as a spectrum that rises with k.
//!
//! The price is the kernel's smoothing. On the lattice (spacing Δx = L/n, V = Δx³,
//! h = ηΔx) the interpolation is a discrete convolution, u(X) = Σ_q c(X − q) v(q), so a
//! Fourier mode k is multiplied by ĉ(k) = Σ_r c(r) cos(k·r) ([`lattice_transfer`] gives its
//! shell mean of ĉ²); the stage divides by it. On the positions of a Ma-10 flow a smooth
//! k⁻² field's shells come back within 11% for k ≤ n/4 (scripts/spectrum-floor.py), on
//! Poisson positions within 5% (tests/spectrum_interpolated.rs); where h_j varies
//! strongly (a smooth map's 190× density contrast) up to 26% low at n/4.
//!
//! Invariants: grid points that no particle's support reaches are left at zero and
//! counted; the result does not depend on the particles' order beyond round-off (one
//! thread, one fixed order: deterministic).

use rustfft::num_complex::Complex64;

/// The Lucy kernel's shape (1 + 3q)(1 − q)³ for q = r/h < 1 (paper eq 4 without its
/// normalisation, which the ratio divides out except for the 1/h³ kept per particle).
#[inline]
pub fn lucy_shape(q: f64) -> f64 {
    if q < 1.0 {
        let a = 1.0 - q;
        (1.0 + 3.0 * q) * a * a * a
    } else {
        0.0
    }
}

/// The signed wavevector (units 2π/L) of FFT index `i` along an axis of n_g points, and
/// the shell floor(|k| + ½) of a wavevector: the spectrum's conventions, shared with the
/// transfer.
#[inline]
pub fn wavenumber(i: usize, ng: usize) -> f64 {
    if i <= ng / 2 {
        i as f64
    } else {
        i as f64 - ng as f64
    }
}

/// See [`wavenumber`].
#[inline]
pub fn shell_of(k: [f64; 3]) -> usize {
    ((k[0] * k[0] + k[1] * k[1] + k[2] * k[2]).sqrt() + 0.5).floor() as usize
}

/// The estimator's one parameter: h_j = η (m/ρ_j)^{1/3}.
pub const ETA: f64 = 2.0;

/// Interpolates the velocities onto the n_g³ grid of a periodic box of side `l`:
/// `u[c]` receives u_c(X) in the real parts (imaginary parts zeroed), `den` is work
/// space. Returns the number of grid points no particle reaches (left at zero), or an
/// error naming the particle whose support would exceed half the box.
pub fn normalised_interpolation(
    x: &[Vec<f64>; 3],
    v: &[Vec<f64>; 3],
    vol: &[f64],
    l: f64,
    eta: f64,
    u: &mut [Vec<Complex64>; 3],
    den: &mut Vec<f64>,
) -> Result<usize, String> {
    let ng = (u[0].len() as f64).cbrt().round() as usize;
    let n3 = ng * ng * ng;
    debug_assert_eq!(u[0].len(), n3);
    let d = l / ng as f64;
    den.clear();
    den.resize(n3, 0.0);
    for g in u.iter_mut() {
        g.iter_mut().for_each(|c| *c = Complex64::new(0.0, 0.0));
    }
    let wrap = |i: i64| i.rem_euclid(ng as i64) as usize;
    for j in 0..vol.len() {
        let h = eta * vol[j].cbrt();
        if !(h.is_finite() && h > 0.0 && h < 0.5 * l) {
            return Err(format!(
                "spectrum interpolation: particle {j} has volume m/ρ = {:e}, so h = η (m/ρ)^(1/3) = {h:e}; \
                 allowed 0 < h < L/2 = {}",
                vol[j],
                0.5 * l
            ));
        }
        let (h2, inv_h) = (h * h, 1.0 / h);
        let q = vol[j] * inv_h * inv_h * inv_h;
        let p = [x[0][j], x[1][j], x[2][j]];
        let lo = p.map(|c| ((c - h) / d).ceil() as i64);
        let hi = p.map(|c| ((c + h) / d).floor() as i64);
        let vj = [v[0][j], v[1][j], v[2][j]];
        for iz in lo[2]..=hi[2] {
            let dz = iz as f64 * d - p[2];
            let rz = dz * dz;
            let zrow = wrap(iz) * ng;
            for iy in lo[1]..=hi[1] {
                let dy = iy as f64 * d - p[1];
                let ryz = rz + dy * dy;
                if ryz >= h2 {
                    continue;
                }
                let row = (zrow + wrap(iy)) * ng;
                for ix in lo[0]..=hi[0] {
                    let dx = ix as f64 * d - p[0];
                    let r2 = ryz + dx * dx;
                    if r2 >= h2 {
                        continue;
                    }
                    let w = q * lucy_shape(r2.sqrt() * inv_h);
                    let cell = row + wrap(ix);
                    den[cell] += w;
                    for c in 0..3 {
                        u[c][cell].re += w * vj[c];
                    }
                }
            }
        }
    }
    let mut empty = 0;
    for (cell, &dn) in den.iter().enumerate() {
        if dn > 0.0 {
            for g in u.iter_mut() {
                g[cell].re /= dn;
            }
        } else {
            empty += 1;
        }
    }
    Ok(empty)
}

/// The shell means of ĉ(k)² for the interpolation from an n³ lattice (points at
/// (i + ½)Δx, Δx = L/n, V = Δx³, h = ηΔx) onto the n_g³ grid, shells
/// floor(|k| + ½) as the spectrum's, `shells` of them; k in units of 2π/L.
pub fn lattice_transfer(ng: usize, n_side: usize, l: f64, eta: f64, shells: usize) -> Vec<f64> {
    let dx = l / n_side as f64;
    let h = eta * dx;
    let m = (eta.ceil() as i64) + 1;
    // Lattice offsets from the grid point X = 0 inside the support, and their weights.
    let mut offs: Vec<([f64; 3], f64)> = Vec::new();
    for a in -m..m {
        for b in -m..m {
            for c in -m..m {
                let r = [a, b, c].map(|i| (i as f64 + 0.5) * dx);
                let w = lucy_shape((r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / h);
                if w > 0.0 {
                    offs.push((r, w));
                }
            }
        }
    }
    let total: f64 = offs.iter().map(|o| o.1).sum();
    let kunit = std::f64::consts::TAU / l;
    let mut sum = vec![0.0; shells];
    let mut count = vec![0u64; shells];
    for iz in 0..ng {
        for iy in 0..ng {
            for ix in 0..ng {
                let k = [ix, iy, iz].map(|i| wavenumber(i, ng));
                let shell = shell_of(k);
                if shell >= shells {
                    continue;
                }
                let c: f64 = offs
                    .iter()
                    .map(|(r, w)| w * (kunit * (k[0] * r[0] + k[1] * r[1] + k[2] * r[2])).cos())
                    .sum::<f64>()
                    / total;
                sum[shell] += c * c;
                count[shell] += 1;
            }
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &n)| if n > 0 { s / n as f64 } else { 0.0 })
        .collect()
}
