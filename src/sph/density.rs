//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included.
//!
//! The same pass records, per particle, the nearest of the partners it owns (the
//! minimum over all particles is the nearest pair), which the health check reads
//! after every step. Each pair is evaluated once by its owner (`pairs.rs`), which
//! adds m W to both particles; the candidates come in fixed-width blocks
//! (`block.rs`), and the self term m W(0) is added once per particle. The
//! neighbour counts the diagnostics print are counted on demand
//! (`neighbour_counts.rs`), not here.
//!
//! The pass is generic over the block type: eight f64 lanes straight on the
//! particle arrays (default), or sixteen f32 lanes on f32 copies of the list
//! positions (`particles.precision = "mixed"`, `simd32.rs`), whose ρ is widened
//! back to f64 for the EOS.

use super::block::{for_each_block, Periodic};
use super::kernel::Kernel;
use super::neighbours::NeighbourList;
use super::pairs::for_each_owner;
use super::par::{disjoint3, for_each_chunk, DisjointMut};
use super::simd::{F64x8, Lanes};
use super::simd32::F32x16;
use super::state::{narrow, widen, Particles};

/// Fills `p.rho` and `p.min_r2` from the half neighbour list, in the precision the
/// list's block width selects.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    let n = p.n;
    if nl.width() == F64x8::N {
        {
            // Output zeroed (the pass adds into it).
            let rho = DisjointMut::new(&mut p.rho);
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe { rho.slice_mut(r).fill(0.0) });
        }
        let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
        let out = Out {
            rho: &mut p.rho,
            min_r2: &mut p.min_r2,
        };
        dispatch::<K, F64x8>(k, nl, p.mass, x, out);
    } else {
        let w = &mut p.mirror;
        w.size_for_density(n);
        {
            // One loop: the list positions rounded to f32, the output zeroed.
            let xo = disjoint3(&mut w.x);
            let rho = DisjointMut::new(&mut w.rho);
            let xl = &p.x_list;
            // SAFETY: each chunk writes its own indices.
            for_each_chunk(n, |r| unsafe {
                for c in 0..3 {
                    narrow(xo[c].slice_mut(r.clone()), &xl[c][r.clone()]);
                }
                rho.slice_mut(r).fill(0.0);
            });
        }
        let x = [&w.x[0][..], &w.x[1][..], &w.x[2][..]];
        let out = Out {
            rho: &mut w.rho,
            min_r2: &mut p.min_r2,
        };
        dispatch::<K, F32x16>(k, nl, p.mass, x, out);
        // ρ widened to f64.
        let rho = DisjointMut::new(&mut p.rho);
        let r32 = &w.rho;
        // SAFETY: each chunk writes its own indices.
        for_each_chunk(n, |r| unsafe { widen(rho.slice_mut(r.clone()), &r32[r]) });
    }
}

/// The pass's outputs, in the block type's element.
struct Out<'a, E> {
    rho: &'a mut [E],
    min_r2: &'a mut [f64],
}

fn dispatch<K: Kernel, V: Lanes>(
    k: K,
    nl: &NeighbourList,
    mass: f64,
    x: [&[V::Elem]; 3],
    out: Out<'_, V::Elem>,
) {
    if nl.mixed_images() {
        density_pass::<K, V, true>(k, nl, mass, x, out)
    } else {
        density_pass::<K, V, false>(k, nl, mass, x, out)
    }
}

fn density_pass<K: Kernel, V: Lanes, const MIXED: bool>(
    k: K,
    nl: &NeighbourList,
    mass: f64,
    x: [&[V::Elem]; 3],
    out: Out<'_, V::Elem>,
) {
    let splat = V::splat;
    let self_term = mass * k.w(0.0);
    // m W as one kernel: no multiplication by m per block.
    let k = k.scaled(mass);
    let n = x[0].len();
    // The outputs come zeroed (`summation_density`, fused with its other
    // per-particle preparation).
    assert!(out.rho.len() == n && out.min_r2.len() == n);
    let rho = DisjointMut::new(out.rho);
    let minr2 = DisjointMut::new(out.min_r2);
    let zero = V::zero();
    let geo = Periodic::new(nl.l);
    let to64 = V::to_f64;
    for_each_owner(nl, |i, blocks| {
        // Local copies: the kernel's parameters (m folded in) and zero then stay in
        // registers through the block loop (the compiler cannot tell that the j-side
        // stores leave the captured values alone, and would reload them per block).
        let (kern, zero) = (k, zero);
        let xi = [to64(x[0][i]), to64(x[1][i]), to64(x[2][i])];
        let mut acc = V::zero();
        let mut rmin2 = splat(f64::INFINITY);
        for_each_block::<V, MIXED>(xi, blocks, x, n, &geo, |_, r2, s, valid| {
            // W(r ≥ h) = 0 exactly: no branch needed.
            let mw = V::select(valid, kern.w_at(r2.sqrt()), zero);
            acc = acc + mw;
            rmin2 = rmin2.min_where(valid, r2);
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                mw.add_into(&rho, s, valid);
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            rho.add(i, V::elem(self_term + acc.sum()));
            minr2.set(i, rmin2.min_lane());
        }
    });
}
