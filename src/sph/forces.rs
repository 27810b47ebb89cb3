//! The pair-force pass: pressure (eq 8) and, when the scene asks for it, viscosity
//! (eq 9) in one traversal of the neighbour list.
//!
//! Each pair is evaluated once, by its owner (`pairs.rs`). The pass is generic over
//! the kernel and over `VISCOUS`, so a scene without
//! viscosity compiles to a loop that never evaluates the viscous term (no
//! multiplication by zero). The pair terms themselves live in `pressure.rs` and
//! `viscosity/espanol_revenga.rs`. It is generic over the block type too: eight
//! f64 lanes on the particle arrays, or sixteen f32 lanes on f32 copies
//! (`particles.precision = "mixed"`), whose accelerations are widened back to f64.

use super::block::{for_each_block, Periodic};
use super::eos::Tait;
use super::kernel::Kernel;
use super::neighbours::{NeighbourList, CHUNK};
use super::pairs::for_each_owner;
use super::par::{for_each_chunk, DisjointMut};
use super::simd::{F64x8, Lanes};
use super::simd32::F32x16;
use super::state::{narrow, widen, Particles};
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

/// Fills `p.acc_p` (and `p.acc_v` when `VISCOUS`), with η the dynamic viscosity,
/// in the precision the list's block width selects. Each pair is evaluated once,
/// by its owner (`pairs.rs`), and its antisymmetric terms are added to i and
/// subtracted from j: momentum is conserved pair by pair.
pub fn pair_forces<K: Kernel, const VISCOUS: bool>(
    k: K,
    eta: f64,
    nl: &NeighbourList,
    p: &mut Particles,
) {
    let n = p.n;
    assert!((0..3).all(|c| p.acc_p[c].len() == n && (!VISCOUS || p.acc_v[c].len() == n)));
    let c = Consts {
        mass: p.mass,
        visc_c: 5.0 / 3.0 * eta,
    };
    if nl.width() == F64x8::N {
        {
            // Outputs zeroed (the pass adds into them), in one loop.
            let [a0, a1, a2] = &mut p.acc_p;
            let ap = [a0, a1, a2].map(|a| DisjointMut::new(a));
            let [b0, b1, b2] = &mut p.acc_v;
            let av = [b0, b1, b2].map(|a| DisjointMut::new(a));
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    ap[c].slice_mut(r.clone()).fill(0.0);
                    if VISCOUS {
                        av[c].slice_mut(r.clone()).fill(0.0);
                    }
                }
            });
        }
        let io = Io {
            x: [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]],
            v: [&p.v[0][..], &p.v[1][..], &p.v[2][..]],
            pr: &p.p_over_rho2,
            inv_rho: &p.inv_rho,
            acc_p: p.acc_p.each_mut().map(|a| &mut a[..]),
            acc_v: p.acc_v.each_mut().map(|a| &mut a[..]),
        };
        dispatch::<K, F64x8, VISCOUS>(k, c, nl, io);
    } else {
        let w = &mut p.mirror;
        w.size_for_forces(n, VISCOUS);
        {
            // One loop: the inputs rounded to f32, the outputs zeroed.
            let [x0, x1, x2] = &mut w.x;
            let xo = [x0, x1, x2].map(|a| DisjointMut::new(a));
            let [v0, v1, v2] = &mut w.v;
            let vo = [v0, v1, v2].map(|a| DisjointMut::new(a));
            let [a0, a1, a2] = &mut w.acc_p;
            let ap = [a0, a1, a2].map(|a| DisjointMut::new(a));
            let [b0, b1, b2] = &mut w.acc_v;
            let av = [b0, b1, b2].map(|a| DisjointMut::new(a));
            let pr = DisjointMut::new(&mut w.p_over_rho2);
            let ir = DisjointMut::new(&mut w.inv_rho);
            let (xl, v, pr64, ir64) = (&p.x_list, &p.v, &p.p_over_rho2, &p.inv_rho);
            // SAFETY: each chunk writes its own indices (all sized n above).
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    narrow(xo[c].slice_mut(r.clone()), &xl[c][r.clone()]);
                    ap[c].slice_mut(r.clone()).fill(0.0);
                    if VISCOUS {
                        narrow(vo[c].slice_mut(r.clone()), &v[c][r.clone()]);
                        av[c].slice_mut(r.clone()).fill(0.0);
                    }
                }
                narrow(pr.slice_mut(r.clone()), &pr64[r.clone()]);
                if VISCOUS {
                    narrow(ir.slice_mut(r.clone()), &ir64[r]);
                }
            });
        }
        let io = Io {
            x: [&w.x[0][..], &w.x[1][..], &w.x[2][..]],
            v: [&w.v[0][..], &w.v[1][..], &w.v[2][..]],
            pr: &w.p_over_rho2,
            inv_rho: &w.inv_rho,
            acc_p: w.acc_p.each_mut().map(|a| &mut a[..]),
            acc_v: w.acc_v.each_mut().map(|a| &mut a[..]),
        };
        dispatch::<K, F32x16, VISCOUS>(k, c, nl, io);
        // One loop: the accelerations widened back to f64.
        let [a0, a1, a2] = &mut p.acc_p;
        let ap = [a0, a1, a2].map(|a| DisjointMut::new(a));
        let [b0, b1, b2] = &mut p.acc_v;
        let av = [b0, b1, b2].map(|a| DisjointMut::new(a));
        let (ap32, av32) = (&w.acc_p, &w.acc_v);
        // SAFETY: each chunk writes its own indices.
        for_each_chunk(n, |r| unsafe {
            for c in 0..3 {
                widen(ap[c].slice_mut(r.clone()), &ap32[c][r.clone()]);
                if VISCOUS {
                    widen(av[c].slice_mut(r.clone()), &av32[c][r.clone()]);
                }
            }
        });
    }
}

#[derive(Clone, Copy)]
struct Consts {
    mass: f64,
    /// (5/3) η, the viscous prefactor of eq 9 (its m_j is folded into the kernel).
    visc_c: f64,
}

/// The pass's inputs and outputs, in the block type's element.
struct Io<'a, E> {
    x: [&'a [E]; 3],
    v: [&'a [E]; 3],
    pr: &'a [E],
    inv_rho: &'a [E],
    acc_p: [&'a mut [E]; 3],
    acc_v: [&'a mut [E]; 3],
}

fn dispatch<K: Kernel, V: Lanes, const VISCOUS: bool>(
    k: K,
    c: Consts,
    nl: &NeighbourList,
    io: Io<'_, V::Elem>,
) {
    if nl.mixed_images() {
        force_pass::<K, V, VISCOUS, true>(k, c, nl, io)
    } else {
        force_pass::<K, V, VISCOUS, false>(k, c, nl, io)
    }
}

fn force_pass<K: Kernel, V: Lanes, const VISCOUS: bool, const MIXED: bool>(
    k: K,
    consts: Consts,
    nl: &NeighbourList,
    io: Io<'_, V::Elem>,
) {
    let splat = V::splat;
    // m W′/r as one kernel (all masses equal): the mass of eqs 8 and 9 costs no
    // multiplication per block.
    let k = k.scaled(consts.mass);
    let Io {
        x,
        v,
        pr,
        inv_rho,
        acc_p,
        acc_v,
    } = io;
    let n = x[0].len();
    // The unchecked block loads below rely on these lengths (block.rs).
    assert!(pr.len() == n && acc_p.iter().all(|a| a.len() == n));
    if VISCOUS {
        assert!(v.iter().all(|c| c.len() == n) && inv_rho.len() == n);
        assert!(acc_v.iter().all(|a| a.len() == n));
    }
    // The outputs come zeroed (`pair_forces`, fused with its other per-particle
    // preparation).
    let [apx, apy, apz] = acc_p;
    let [avx, avy, avz] = acc_v;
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
    let to64 = V::to_f64;
    for_each_owner(nl, |i, blocks| {
        // A local copy, kept in registers through the block loop (see density.rs).
        let kern = k;
        let xi = [to64(x[0][i]), to64(x[1][i]), to64(x[2][i])];
        let pri = splat(to64(pr[i]));
        let (vi, ci_v) = if VISCOUS {
            (
                [0, 1, 2].map(|c| splat(to64(v[c][i]))),
                splat(consts.visc_c * to64(inv_rho[i])),
            )
        } else {
            ([V::zero(); 3], V::zero())
        };
        // Per-lane partial sums of i: a = minus the pressure term, b = viscous.
        let mut a = [V::zero(); 3];
        let mut b = [V::zero(); 3];
        for_each_block::<V, MIXED>(xi, blocks, x, n, &geo, |rij, r2, s, valid| {
            // W′(r ≥ h) = 0 exactly, so candidates beyond h add nothing; lanes
            // past the end of the block are zero.
            let f = V::select(valid, kern.dw_dr_over_r_at(r2.sqrt()), V::zero());
            // f = m W′/r.
            // SAFETY (loads): the block's lanes are in 0..n (block.rs), lengths
            // asserted above.
            let prj = unsafe { V::load_masked(pr, s, valid) };
            // The pair term is −sp r_ij (`pressure::factor`): sp r_ij summed for i
            // (subtracted once below) and added to j (antisymmetric), by fused
            // multiply–adds.
            let sp = pressure::factor(pri, prj, f);
            for c in 0..3 {
                a[c] = sp.mul_add(rij[c], a[c]);
            }
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                for c in 0..3 {
                    sp.add_product_into(rij[c], &ap_out[c], s, valid);
                }
            }
            if VISCOUS {
                // SAFETY: as for p/ρ² above.
                let vij = [0, 1, 2].map(|c| vi[c] - unsafe { V::load_masked(v[c], s, valid) });
                let coef = ci_v * unsafe { V::load_masked(inv_rho, s, valid) };
                let av = espanol_revenga::pair(coef, f, rij, r2, vij);
                for c in 0..3 {
                    b[c] = b[c] + av[c];
                }
                // SAFETY: as above.
                unsafe {
                    for c in 0..3 {
                        av[c].sub_into(&av_out[c], s, valid);
                    }
                }
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            for c in 0..3 {
                ap_out[c].add(i, V::elem(-a[c].sum()));
                if VISCOUS {
                    av_out[c].add(i, V::elem(b[c].sum()));
                }
            }
        }
    });
}
