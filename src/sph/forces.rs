//! The pair-force pass: pressure (eq 8) and, when the scene asks for it, viscosity
//! (eq 9) in one traversal of the neighbour list.
//!
//! Each pair is evaluated once, by its owner (`pairs.rs`). The pass is generic over
//! the kernel and over `VISCOUS`, so a scene without
//! viscosity compiles to a loop that never evaluates the viscous term (no
//! multiplication by zero). The pair terms themselves live in `pressure.rs` and
//! `viscosity/espanol_revenga.rs`.

use super::block::{for_each_block, Periodic};
use super::eos::Tait;
use super::kernel::Kernel;
use super::neighbours::{NeighbourList, CHUNK};
use super::pairs::for_each_owner;
use super::par::DisjointMut;
use super::simd::{F64x8, Real};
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
    if nl.mixed_images() {
        force_pass::<K, VISCOUS, true>(k, eta, nl, p)
    } else {
        force_pass::<K, VISCOUS, false>(k, eta, nl, p)
    }
}

fn force_pass<K: Kernel, const VISCOUS: bool, const MIXED: bool>(
    k: K,
    eta: f64,
    nl: &NeighbourList,
    p: &mut Particles,
) {
    let splat = F64x8::splat;
    let m = splat(p.mass);
    let visc_c = 5.0 / 3.0 * eta * p.mass;
    for c in 0..3 {
        p.acc_p[c].par_iter_mut().for_each(|a| *a = 0.0);
        if VISCOUS {
            p.acc_v[c].par_iter_mut().for_each(|a| *a = 0.0);
        }
    }
    let n = p.n;
    let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
    let v = [&p.v[0][..], &p.v[1][..], &p.v[2][..]];
    let (inv_rho, pr) = (&p.inv_rho[..], &p.p_over_rho2[..]);
    // The unchecked block loads below rely on these lengths (block.rs).
    assert!(v.iter().all(|c| c.len() == n) && inv_rho.len() == n && pr.len() == n);
    assert!((0..3).all(|c| p.acc_p[c].len() == n && (!VISCOUS || p.acc_v[c].len() == n)));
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
    let geo = Periodic::new(nl.l);
    for_each_owner(nl, |i, blocks| {
        let xi = [x[0][i], x[1][i], x[2][i]];
        let pri = splat(pr[i]);
        let (vi, ci_v) = if VISCOUS {
            (
                [splat(v[0][i]), splat(v[1][i]), splat(v[2][i])],
                splat(visc_c * inv_rho[i]),
            )
        } else {
            ([F64x8::zero(); 3], F64x8::zero())
        };
        // Per-lane partial sums of i: a = pressure, b = viscous.
        let mut a = [F64x8::zero(); 3];
        let mut b = [F64x8::zero(); 3];
        for_each_block::<MIXED>(xi, blocks, x, n, &geo, |rij, r2, s, valid| {
            // W′(r ≥ h) = 0 exactly, so candidates beyond h add nothing; lanes
            // past the end of the block are zero.
            let f = F64x8::select(valid, k.dw_dr_over_r_at(r2.sqrt()), F64x8::zero());
            // SAFETY (loads): the block's lanes are in 0..n (block.rs), lengths
            // asserted above.
            let prj = unsafe { F64x8::load_masked(pr, s, valid) };
            let ap = pressure::pair(m, pri, prj, f, rij);
            for c in 0..3 {
                a[c] = a[c] + ap[c];
            }
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                for c in 0..3 {
                    // j-side: minus the i-side term (antisymmetric).
                    (-ap[c]).add_into(&ap_out[c], s, valid);
                }
            }
            if VISCOUS {
                // SAFETY: as for p/ρ² above.
                let vij = [0, 1, 2].map(|c| vi[c] - unsafe { F64x8::load_masked(v[c], s, valid) });
                let coef = ci_v * unsafe { F64x8::load_masked(inv_rho, s, valid) };
                let av = espanol_revenga::pair(coef, f, rij, r2, vij);
                for c in 0..3 {
                    b[c] = b[c] + av[c];
                }
                // SAFETY: as above.
                unsafe {
                    for c in 0..3 {
                        (-av[c]).add_into(&av_out[c], s, valid);
                    }
                }
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            for c in 0..3 {
                ap_out[c].add(i, a[c].sum());
                if VISCOUS {
                    av_out[c].add(i, b[c].sum());
                }
            }
        }
    });
}
