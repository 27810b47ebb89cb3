//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included.
//!
//! The same pass counts the neighbours with non-zero weight (r < h) and records the
//! nearest-neighbour distance, both used by the health diagnostics.

use super::kernel::Kernel;
use super::neighbours::{min_image, NeighbourList, CHUNK};
use super::state::Particles;
use rayon::prelude::*;

/// Fills `p.rho`, `p.n_neigh` and `p.min_r2` from the neighbour list.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    let l = nl.l;
    let half = 0.5 * l;
    // Neighbours strictly inside h; the 1e-10 margin keeps lattice pairs sitting
    // exactly at r = h (zero weight) out of the count despite rounding.
    let h2 = k.h() * k.h() * (1.0 - 1e-10);
    let m = p.mass;
    let w_self = k.w(0.0);
    let x = &p.x;
    p.rho
        .par_chunks_mut(CHUNK)
        .zip(p.n_neigh.par_chunks_mut(CHUNK))
        .zip(p.min_r2.par_chunks_mut(CHUNK))
        .zip(nl.chunks.par_iter())
        .enumerate()
        .for_each(|(ci, (((rho, cnt), minr2), list))| {
            let lo = ci * CHUNK;
            for local in 0..rho.len() {
                let i = lo + local;
                let (xi, yi, zi) = (x[0][i], x[1][i], x[2][i]);
                let mut sum = w_self;
                let mut c = 0u32;
                let mut rmin2 = f64::INFINITY;
                for &j in list.of(local) {
                    let j = j as usize;
                    let dx = min_image(xi - x[0][j], l, half);
                    let dy = min_image(yi - x[1][j], l, half);
                    let dz = min_image(zi - x[2][j], l, half);
                    let r2 = dx * dx + dy * dy + dz * dz;
                    // W(r ≥ h) = 0 exactly: no branch needed for the sum.
                    sum += k.w(r2.sqrt());
                    c += (r2 < h2) as u32;
                    rmin2 = if r2 < rmin2 { r2 } else { rmin2 };
                }
                rho[local] = m * sum;
                cnt[local] = c;
                minr2[local] = rmin2;
            }
        });
}
