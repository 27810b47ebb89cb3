//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included.
//!
//! The same pass counts the neighbours with non-zero weight (r < h) and records, per
//! particle, the nearest of the partners it owns (the minimum over all particles is
//! the nearest pair), both used by the health diagnostics. Each pair is evaluated
//! once by its owner (`pairs.rs`), which adds m W to both particles; the candidates
//! come in contiguous ranges walked in fixed-width blocks (`block.rs`), and the self
//! term m W(0) is added once per particle.

use super::block::{for_each_block, Periodic};
use super::kernel::Kernel;
use super::neighbours::NeighbourList;
use super::pairs::for_each_owner;
use super::par::DisjointMut;
use super::simd::{F64x8, Real};
use super::state::Particles;
use rayon::prelude::*;

/// Fills `p.rho`, `p.n_neigh` and `p.min_r2` from the half neighbour list.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    if nl.mixed_images() {
        density_pass::<K, true>(k, nl, p)
    } else {
        density_pass::<K, false>(k, nl, p)
    }
}

fn density_pass<K: Kernel, const MIXED: bool>(k: K, nl: &NeighbourList, p: &mut Particles) {
    let splat = F64x8::splat;
    // Neighbours strictly inside h; the 1e-10 margin keeps lattice pairs sitting
    // exactly at r = h (zero weight) out of the count despite rounding.
    let h2 = splat(k.h() * k.h() * (1.0 - 1e-10));
    let m = splat(p.mass);
    let self_term = p.mass * k.w(0.0);
    // (The work buffer is not checkpointed: sized here once after a restore.)
    p.count_work.resize(p.n, 0.0);
    p.rho.par_iter_mut().for_each(|r| *r = 0.0);
    p.count_work.par_iter_mut().for_each(|c| *c = 0.0);
    let n = p.n;
    let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
    assert!(p.rho.len() == n && p.count_work.len() == n && p.min_r2.len() == n);
    let rho = DisjointMut::new(&mut p.rho);
    let cnt = DisjointMut::new(&mut p.count_work);
    let minr2 = DisjointMut::new(&mut p.min_r2);
    let (zero, one) = (F64x8::zero(), splat(1.0));
    let geo = Periodic::new(nl.l);
    for_each_owner(nl, |i, blocks| {
        let xi = [x[0][i], x[1][i], x[2][i]];
        let mut acc = F64x8::zero();
        let mut c = F64x8::zero();
        let mut rmin2 = splat(f64::INFINITY);
        for_each_block::<MIXED>(xi, blocks, x, n, &geo, |_, r2, s, valid| {
            // W(r ≥ h) = 0 exactly: no branch needed.
            let mw = F64x8::select(valid, m * k.w_at(r2.sqrt()), zero);
            let inside = F64x8::select(valid & r2.lt(h2), one, zero);
            acc = acc + mw;
            c = c + inside;
            rmin2 = F64x8::select(valid & r2.lt(rmin2), r2, rmin2);
            // SAFETY: the partners in `blocks` are this task's (pairs.rs).
            unsafe {
                mw.add_into(&rho, s, valid);
                inside.add_into(&cnt, s, valid);
            }
        });
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            rho.add(i, self_term + acc.sum());
            cnt.add(i, c.sum());
            minr2.set(i, rmin2.min_lane());
        }
    });
    // Counts are sums of ones, exact in f64.
    p.n_neigh
        .par_iter_mut()
        .zip(p.count_work.par_iter())
        .for_each(|(n, &c)| *n = c as u32);
}
