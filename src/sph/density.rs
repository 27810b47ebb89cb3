//! Summation density, paper eq 6: ρ_i = Σ_j m_j W(r_ij), self term included.
//!
//! The same pass counts the neighbours with non-zero weight (r < h) and records the
//! nearest-neighbour distance, both used by the health diagnostics. Candidates come
//! in contiguous ranges walked in fixed-width blocks (`sph/block.rs`); the particle
//! itself is one of its candidates and contributes W(0).

use super::block::{for_blocks, load, mask, LANES};
use super::kernel::Kernel;
use super::neighbours::{min_image, NeighbourList, CHUNK};
use super::state::Particles;
use rayon::prelude::*;

/// Fills `p.rho`, `p.n_neigh` and `p.min_r2` from the candidate ranges.
pub fn summation_density<K: Kernel>(k: K, nl: &NeighbourList, p: &mut Particles) {
    let l = nl.l;
    let half = 0.5 * l;
    // Neighbours strictly inside h; the 1e-10 margin keeps lattice pairs sitting
    // exactly at r = h (zero weight) out of the count despite rounding.
    let h2 = k.h() * k.h() * (1.0 - 1e-10);
    let m = p.mass;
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
                let xi = [x[0][i], x[1][i], x[2][i]];
                let mut acc = [0.0f64; LANES];
                let mut c = [0u32; LANES];
                let mut rmin2 = [f64::INFINITY; LANES];
                for &(a, b) in list.of(local) {
                    for_blocks(a, b, |s, mb| {
                        let xs = load(&x[0], s);
                        let ys = load(&x[1], s);
                        let zs = load(&x[2], s);
                        let valid = mask(mb);
                        for t in 0..LANES {
                            let dx = min_image(xi[0] - xs[t], l, half);
                            let dy = min_image(xi[1] - ys[t], l, half);
                            let dz = min_image(xi[2] - zs[t], l, half);
                            let r2 = dx * dx + dy * dy + dz * dz;
                            // W(r ≥ h) = 0 exactly: no branch needed.
                            let w = k.w(r2.sqrt());
                            acc[t] += if valid[t] { w } else { 0.0 };
                            c[t] += (valid[t] && r2 < h2) as u32;
                            let other = valid[t] && s + t != i;
                            rmin2[t] = if other && r2 < rmin2[t] { r2 } else { rmin2[t] };
                        }
                    });
                }
                rho[local] = m * acc.iter().sum::<f64>();
                // The particle itself is inside h: do not count it.
                cnt[local] = c.iter().sum::<u32>() - 1;
                minr2[local] = rmin2.iter().fold(f64::INFINITY, |a, &b| a.min(b));
            }
        });
}
