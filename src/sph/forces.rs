//! The pair-force pass: pressure (eq 8) and, when the scene asks for it, viscosity
//! (eq 9) in one traversal of the neighbour list.
//!
//! Each pair is evaluated once, by its owner (`pairs.rs`). The pass is generic over
//! the kernel and over `VISCOUS`, so a scene without
//! viscosity compiles to a loop that never evaluates the viscous term (no
//! multiplication by zero). The pair terms themselves live in `pressure.rs` and
//! `viscosity/espanol_revenga.rs`.

use super::block::{for_blocks, load, mask, LANES};
use super::eos::Tait;
use super::kernel::Kernel;
use super::neighbours::{min_image, NeighbourList, CHUNK};
use super::pairs::for_each_owner;
use super::par::DisjointMut;
use super::state::Particles;
use super::{pressure, viscosity::espanol_revenga};
use rayon::prelude::*;

/// p/ρ² from the EOS, and 1/ρ, for every particle.
pub fn update_pressure(eos: &Tait, p: &mut Particles) {
    p.p_over_rho2
        .par_chunks_mut(CHUNK)
        .zip(p.inv_rho.par_chunks_mut(CHUNK))
        .zip(p.rho.par_chunks(CHUNK))
        .for_each(|((pr, ir), rho)| {
            for ((o, inv), &r) in pr.iter_mut().zip(ir.iter_mut()).zip(rho) {
                *inv = 1.0 / r;
                *o = eos.pressure(r) * *inv * *inv;
            }
        });
}

/// Fills `p.acc_p` (and `p.acc_v` when `VISCOUS`), with η the dynamic viscosity.
/// Each pair is evaluated once, by its owner (`pairs.rs`), and its antisymmetric
/// terms are added to i and subtracted from j: momentum is conserved pair by pair.
pub fn pair_forces<K: Kernel, const VISCOUS: bool>(
    k: K,
    eta: f64,
    nl: &NeighbourList,
    p: &mut Particles,
) {
    let l = nl.l;
    let half = 0.5 * l;
    let m = p.mass;
    let visc_c = 5.0 / 3.0 * eta * m;
    for c in 0..3 {
        p.acc_p[c].par_iter_mut().for_each(|a| *a = 0.0);
        if VISCOUS {
            p.acc_v[c].par_iter_mut().for_each(|a| *a = 0.0);
        }
    }
    let (x, v, inv_rho, pr) = (&p.x, &p.v, &p.inv_rho, &p.p_over_rho2);
    let [apx, apy, apz] = &mut p.acc_p;
    let [avx, avy, avz] = &mut p.acc_v;
    let ap_out = [
        DisjointMut::new(apx),
        DisjointMut::new(apy),
        DisjointMut::new(apz),
    ];
    let av_out = [
        DisjointMut::new(avx),
        DisjointMut::new(avy),
        DisjointMut::new(avz),
    ];
    for_each_owner(nl, |i, ranges| {
        let xi = [x[0][i], x[1][i], x[2][i]];
        let vi = if VISCOUS {
            [v[0][i], v[1][i], v[2][i]]
        } else {
            [0.0; 3]
        };
        let pri = pr[i];
        let ci_v = if VISCOUS { visc_c * inv_rho[i] } else { 0.0 };
        // Per-lane partial sums of i (see block.rs): a = pressure, b = viscous.
        let mut a = [[0.0f64; LANES]; 3];
        let mut b = [[0.0f64; LANES]; 3];
        for &(ra, rb) in ranges {
            for_blocks(ra, rb, |s, m_b| {
                let xs = load(&x[0], s);
                let ys = load(&x[1], s);
                let zs = load(&x[2], s);
                let prs = load(pr, s);
                let valid = mask(m_b);
                let (vxs, vys, vzs, irs) = if VISCOUS {
                    (
                        load(&v[0], s),
                        load(&v[1], s),
                        load(&v[2], s),
                        load(inv_rho, s),
                    )
                } else {
                    ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES])
                };
                // j-side terms: minus the i-side ones (antisymmetric pair terms).
                let mut ja = [[0.0f64; LANES]; 3];
                let mut jb = [[0.0f64; LANES]; 3];
                for t in 0..LANES {
                    let dx = min_image(xi[0] - xs[t], l, half);
                    let dy = min_image(xi[1] - ys[t], l, half);
                    let dz = min_image(xi[2] - zs[t], l, half);
                    let r2 = dx * dx + dy * dy + dz * dz;
                    // W′(r ≥ h) = 0 exactly, so candidates beyond h add nothing.
                    let f = k.dw_dr_over_r(r2.sqrt());
                    // Lanes past the end of the range contribute nothing.
                    let f = if valid[t] { f } else { 0.0 };
                    let rij = [dx, dy, dz];
                    let ap = pressure::pair(m, pri, prs[t], f, rij);
                    for c in 0..3 {
                        a[c][t] += ap[c];
                        ja[c][t] = -ap[c];
                    }
                    if VISCOUS {
                        let vij = [vi[0] - vxs[t], vi[1] - vys[t], vi[2] - vzs[t]];
                        let av = espanol_revenga::pair(ci_v * irs[t], f, rij, r2, vij);
                        for c in 0..3 {
                            b[c][t] += av[c];
                            jb[c][t] = -av[c];
                        }
                    }
                }
                // SAFETY: the partners in `ranges` are this task's (pairs.rs).
                unsafe {
                    for c in 0..3 {
                        ap_out[c].add_block(s, m_b, &ja[c]);
                        if VISCOUS {
                            av_out[c].add_block(s, m_b, &jb[c]);
                        }
                    }
                }
            });
        }
        let sum = |s: &[f64; LANES]| s.iter().sum::<f64>();
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            for c in 0..3 {
                ap_out[c].add(i, sum(&a[c]));
                if VISCOUS {
                    av_out[c].add(i, sum(&b[c]));
                }
            }
        }
    });
}
