//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included.
//!
//! The same pass counts the neighbours with non-zero weight (r < h) and records, per
//! particle, the nearest of the partners it owns (the minimum over all particles is
//! the nearest pair), both used by the health diagnostics. Each pair is evaluated
//! once by its owner (`pairs.rs`), which adds m W to both particles; the candidates
//! come in contiguous ranges walked in fixed-width blocks (`block.rs`), and the self
//! term m W(0) is added once per particle.

use super::block::{for_blocks, load, mask, LANES};
use super::kernel::Kernel;
use super::neighbours::{min_image, NeighbourList};
use super::pairs::for_each_owner;
use super::par::DisjointMut;
use super::state::Particles;
use rayon::prelude::*;

/// Fills `p.rho`, `p.n_neigh` and `p.min_r2` from the half neighbour list.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    let l = nl.l;
    let half = 0.5 * l;
    // Neighbours strictly inside h; the 1e-10 margin keeps lattice pairs sitting
    // exactly at r = h (zero weight) out of the count despite rounding.
    let h2 = k.h() * k.h() * (1.0 - 1e-10);
    let m = p.mass;
    let self_term = m * k.w(0.0);
    p.rho.par_iter_mut().for_each(|r| *r = 0.0);
    p.n_neigh.par_iter_mut().for_each(|c| *c = 0);
    let x = &p.x;
    let rho = DisjointMut::new(&mut p.rho);
    let cnt = DisjointMut::new(&mut p.n_neigh);
    let minr2 = DisjointMut::new(&mut p.min_r2);
    for_each_owner(nl, |i, ranges| {
        let xi = [x[0][i], x[1][i], x[2][i]];
        let mut acc = [0.0f64; LANES];
        let mut c = [0u32; LANES];
        let mut rmin2 = [f64::INFINITY; LANES];
        for &(a, b) in ranges {
            for_blocks(a, b, |s, mb| {
                let xs = load(&x[0], s);
                let ys = load(&x[1], s);
                let zs = load(&x[2], s);
                let valid = mask(mb);
                let mut mw = [0.0f64; LANES];
                let mut inside = [0u32; LANES];
                for t in 0..LANES {
                    let dx = min_image(xi[0] - xs[t], l, half);
                    let dy = min_image(xi[1] - ys[t], l, half);
                    let dz = min_image(xi[2] - zs[t], l, half);
                    let r2 = dx * dx + dy * dy + dz * dz;
                    // W(r ≥ h) = 0 exactly: no branch needed.
                    let w = m * k.w(r2.sqrt());
                    mw[t] = if valid[t] { w } else { 0.0 };
                    inside[t] = (valid[t] && r2 < h2) as u32;
                    acc[t] += mw[t];
                    c[t] += inside[t];
                    rmin2[t] = if valid[t] && r2 < rmin2[t] {
                        r2
                    } else {
                        rmin2[t]
                    };
                }
                // SAFETY: the partners in `ranges` are this task's (pairs.rs).
                unsafe {
                    rho.add_block(s, mb, &mw);
                    cnt.add_block(s, mb, &inside);
                }
            });
        }
        // SAFETY: particle i is this task's (pairs.rs).
        unsafe {
            rho.add(i, self_term + acc.iter().sum::<f64>());
            cnt.add(i, c.iter().sum::<u32>());
            minr2.set(i, rmin2.iter().fold(f64::INFINITY, |a, &b| a.min(b)));
        }
    });
}
