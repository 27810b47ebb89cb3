//! The particle-noise diagnostic: how much of the kinetic energy sits in motion at
//! the particle scale rather than in a field the kernel resolves.
//!
//! * `noise_fraction` = 1 − Σ_i |ṽ_i − v̄|² / Σ_i |v_i − v̄|², with the SPH-smoothed
//!   velocity ṽ_i = Σ_j (m/ρ_j) v_j W_ij (self term included) and v̄ the mean
//!   velocity. A field that varies slowly on the scale h keeps its energy under the
//!   smoothing up to the kernel's own attenuation of its modes, 1 − Ŵ(k)² (for the
//!   Taylor–Green field, |k| = √2: 0.098 at 24³, ≈ 0.056 at 32³, ∝ (kh)²); velocities that are uncorrelated from particle to
//!   particle lose all but Σ_j (m/ρ_j)² W_ij² of it (≈ 0.97 for Lucy, κ = 3); a
//!   mixture with a share f of uncorrelated energy gives ≈ 0.97 f.
//! * `close_pair_ratio` = ⟨|v_i − v_j|²⟩ over the pairs closer than 0.25Δx, divided
//!   by 2⟨|v − v̄|²⟩ (→ 0 for a smooth field, → 1 for independent neighbours; the
//!   measure the REFERENCES quote for Phantom); `None` without such pairs.
//!
//! One traversal of the half list (`pairs.rs`) in f64 on the list positions with the
//! per-pair minimum image, as `neighbour_counts.rs`; run on demand when a `diag`
//! record is written, never inside the step.

use super::kernel::Kernel;
use super::neighbours::{min_image, NeighbourList};
use super::pairs::for_each_owner;
use super::par::{det_sum, disjoint3, DisjointMut};
use super::simd::{F64x8, Lanes, Real, LANES};
use super::state::Particles;

/// Distance below which a pair counts as close, in Δx.
pub const CLOSE_PAIR: f64 = 0.25;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct NoiseMeasures {
    pub noise_fraction: f64,
    pub close_pair_ratio: Option<f64>,
    pub close_pairs: u64,
}

/// The smoothed velocity ṽ_i = Σ_j (m/ρ_j) v_j W_ij (array order), and per owner
/// the number and the Σ |v_ij|² of its pairs closer than `r_close`.
pub fn smoothed_velocity<K: Kernel>(
    k: K,
    nl: &NeighbourList,
    p: &Particles,
    r_close: f64,
) -> ([Vec<f64>; 3], Vec<f64>, Vec<f64>) {
    let n = p.n;
    let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
    let v = [&p.v[0][..], &p.v[1][..], &p.v[2][..]];
    let inv_rho = &p.inv_rho[..];
    assert!(x.iter().chain(v.iter()).all(|c| c.len() == n) && inv_rho.len() == n);
    let mut sm = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut close_n = vec![0.0; n];
    let mut close_dv2 = vec![0.0; n];
    let w0 = k.w(0.0);
    let m = p.mass;
    {
        let out = disjoint3(&mut sm);
        let cn = DisjointMut::new(&mut close_n);
        let cd = DisjointMut::new(&mut close_dv2);
        let rc2 = F64x8::splat(r_close * r_close);
        let (lv, half) = (F64x8::splat(nl.l), F64x8::splat(0.5 * nl.l));
        let (zero, one) = (F64x8::zero(), F64x8::splat(1.0));
        let mk = k.scaled(m);
        for_each_owner(nl, |i, blocks| {
            let xi = [0, 1, 2].map(|c| F64x8::splat(x[c][i]));
            let vi = [0, 1, 2].map(|c| F64x8::splat(v[c][i]));
            let wi = F64x8::splat(inv_rho[i]);
            let mut acc = [zero; 3];
            let (mut nc, mut dc) = (zero, zero);
            for b in blocks {
                for piece in 0..(b.m as usize).div_ceil(LANES) {
                    let s = b.s as usize + piece * LANES;
                    let valid = F64x8::mask(b.lanes >> (piece * LANES));
                    // SAFETY: the block's lanes lie in 0..n (neighbours.rs), the
                    // lengths asserted above.
                    let (d, vj, wj) = unsafe {
                        (
                            [0, 1, 2].map(|c| {
                                min_image(xi[c] - F64x8::load_masked(x[c], s, valid), lv, half)
                            }),
                            [0, 1, 2].map(|c| F64x8::load_masked(v[c], s, valid)),
                            F64x8::load_masked(inv_rho, s, valid),
                        )
                    };
                    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    // m W (zero beyond h), zero in lanes past the block's end.
                    let mw = F64x8::select(valid, mk.w_at(r2.sqrt()), zero);
                    let (fi, fj) = (mw * wj, mw * wi);
                    for c in 0..3 {
                        acc[c] = fi.mul_add(vj[c], acc[c]);
                    }
                    let dv = [0, 1, 2].map(|c| vi[c] - vj[c]);
                    let dv2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
                    let close = valid & r2.lt(rc2);
                    nc = nc + F64x8::select(close, one, zero);
                    dc = dc + F64x8::select(close, dv2, zero);
                    // SAFETY: the partners in `blocks` are this task's (pairs.rs).
                    unsafe {
                        for c in 0..3 {
                            (fj * vi[c]).add_into(&out[c], s, valid);
                        }
                    }
                }
            }
            // SAFETY: particle i is this task's (pairs.rs).
            unsafe {
                let self_w = m * w0 * inv_rho[i];
                for c in 0..3 {
                    out[c].add(i, acc[c].sum() + self_w * v[c][i]);
                }
                cn.set(i, nc.sum());
                cd.set(i, dc.sum());
            }
        });
    }
    (sm, close_n, close_dv2)
}

/// The two measures of the module header.
pub fn particle_noise<K: Kernel>(
    k: K,
    nl: &NeighbourList,
    p: &Particles,
    dx: f64,
) -> NoiseMeasures {
    let n = p.n;
    let (sm, cn, cd) = smoothed_velocity(k, nl, p, CLOSE_PAIR * dx);
    let v = &p.v;
    let mean = det_sum(n, |i| [v[0][i], v[1][i], v[2][i]]).map(|s| s / n as f64);
    let s = det_sum(n, |i| {
        let mut e = 0.0;
        let mut es = 0.0;
        for c in 0..3 {
            e += (v[c][i] - mean[c]).powi(2);
            es += (sm[c][i] - mean[c]).powi(2);
        }
        [e, es, cn[i], cd[i]]
    });
    let noise_fraction = if s[0] > 0.0 { 1.0 - s[1] / s[0] } else { 0.0 };
    let v2 = s[0] / n as f64;
    let close_pair_ratio = (s[2] > 0.0 && v2 > 0.0).then(|| s[3] / s[2] / (2.0 * v2));
    NoiseMeasures {
        noise_fraction,
        close_pair_ratio,
        close_pairs: s[2] as u64,
    }
}
