//! Neighbours with non-zero weight per particle, counted on demand.
//!
//! N_i = #{j ≠ i : |r_ij| < h} (minimum image), the count the diagnostics print
//! (`neighbours_min/max/mean`: 92 on the initial lattice for κ = 3, about 113 once
//! disordered). It is not part of the step: the density pass used to count in every
//! step (a compare, a select and a masked read-modify-write per block, 16% of the
//! pass, measured in docs/performance.md) for a number printed only at output
//! times. A diagnostic that the run does not print costs nothing in between.
//!
//! One traversal of the half list (`pairs.rs`), each pair counted once by its owner
//! for both particles, in f64 on the list positions whatever the pass precision,
//! with the per-pair minimum image (valid for every pair of the list, which lies
//! within r_list < L/2). A block of 16 candidates (mixed-precision lists) is read
//! as two blocks of eight. The 1e-10 relative margin on h² keeps lattice pairs at
//! exactly r = h (zero weight) out of the count despite rounding.

use super::neighbours::{min_image, NeighbourList};
use super::pairs::for_each_owner;
use super::par::{for_each_chunk, DisjointMut};
use super::simd::{F64x8, Lanes, Real, LANES};
use super::state::Particles;

/// N_i for every particle (array order), using `work` (length n after the call) as
/// the pass's f64 accumulator.
pub fn neighbour_counts(
    nl: &NeighbourList,
    p: &Particles,
    h: f64,
    work: &mut Vec<f64>,
) -> Vec<u32> {
    let n = p.n;
    let x = [&p.x_list[0][..], &p.x_list[1][..], &p.x_list[2][..]];
    assert!(x.iter().all(|c| c.len() == n));
    work.clear();
    work.resize(n, 0.0);
    {
        let cnt = DisjointMut::new(work);
        let h2 = F64x8::splat(h * h * (1.0 - 1e-10));
        let (lv, half) = (F64x8::splat(nl.l), F64x8::splat(0.5 * nl.l));
        let (zero, one) = (F64x8::zero(), F64x8::splat(1.0));
        for_each_owner(nl, |i, blocks| {
            let xi = [0, 1, 2].map(|c| F64x8::splat(x[c][i]));
            let mut c = zero;
            for b in blocks {
                for piece in 0..(b.m as usize).div_ceil(LANES) {
                    let s = b.s as usize + piece * LANES;
                    let valid = F64x8::mask(b.lanes >> (piece * LANES));
                    // SAFETY: the block's lanes lie in 0..n (neighbours.rs), the
                    // lengths asserted above.
                    let d = [0, 1, 2].map(|k| {
                        min_image(
                            xi[k] - unsafe { F64x8::load_masked(x[k], s, valid) },
                            lv,
                            half,
                        )
                    });
                    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    let inside = F64x8::select(valid & r2.lt(h2), one, zero);
                    c = c + inside;
                    // SAFETY: the partners in `blocks` are this task's (pairs.rs).
                    unsafe { inside.add_into(&cnt, s, valid) };
                }
            }
            // SAFETY: particle i is this task's (pairs.rs).
            unsafe { cnt.add(i, c.sum()) };
        });
    }
    // Sums of ones: exact in f64.
    let mut out = vec![0u32; n];
    let o = DisjointMut::new(&mut out);
    let w = &*work;
    // SAFETY: each chunk writes its own indices.
    for_each_chunk(n, |r| unsafe {
        for (d, &c) in o.slice_mut(r.clone()).iter_mut().zip(&w[r]) {
            *d = c as u32;
        }
    });
    out
}
