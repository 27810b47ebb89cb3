//! Fixed-width blocks for the pair loops.
//!
//! A particle's candidates are contiguous index ranges, cut at the rebuild into
//! blocks of at most one register's lanes (8 f64 or 16 f32, `neighbours::Block`). A block
//! is read straight from the struct-of-arrays fields as one vector (`simd.rs`: a
//! masked load, so lanes past the block's end read zeros), the arithmetic runs over
//! all lanes with no branch, and the lanes past the end are masked out. A full block
//! (every lane set) takes its own copy of the pass's body, in which the mask is a
//! constant and every load and read-modify-write a plain one: one test per block
//! instead of one per array (on AVX2: the density pass 8–13% faster in the 32³ Ma-10
//! AV scene, the force pass within the host's noise; docs/performance.md). The passes
//! walk one flat sequence of blocks per particle (one loop, whose exit is the only
//! branch the predictor has to learn). Sums are kept per lane and added in a fixed
//! order at the end, independent of the number of threads.
//!
//! A block's partners lie in one periodic image of the box (`neighbours::Image`), so
//! the displacement is a plain difference from the owner's position shifted by that
//! image; only lists whose blocks may mix images (`NeighbourList::mixed_images`:
//! small boxes) take the minimum image pair by pair.

use super::neighbours::{min_image, Block, Image};
use super::simd::Lanes;
pub use super::simd::LANES;

/// The periodic box as the passes see it: its side, and the shift w L of each image
/// code (`Image::ANY`: none), built once per pass.
pub struct Periodic {
    l: f64,
    /// Indexed by the code masked to 5 bits (no bounds check; codes past
    /// `Image::CODES` do not occur and would read a zero shift).
    shifts: [[f64; 3]; 32],
}

impl Periodic {
    pub fn new(l: f64) -> Periodic {
        let shifts = std::array::from_fn(|code| {
            let w = (code < Image::CODES)
                .then(|| Image::from_code(code).wraps())
                .flatten()
                .unwrap_or([0; 3]);
            w.map(|k| k as f64 * l)
        });
        Periodic { l, shifts }
    }
}

/// |d|², with fused multiply–adds where the CPU has them.
#[inline(always)]
pub fn norm2<V: Lanes>(d: [V; 3]) -> V {
    d[2].mul_add(d[2], d[1].mul_add(d[1], d[0] * d[0]))
}

/// Calls `f(r_ij, r², s, valid)` for each block of `blocks` (the candidates
/// [s, s + m), `valid` the mask of their lanes), with the displacements r_i − r_j
/// from the owner at `xi`. `MIXED` selects the per-pair minimum image, which lists
/// whose blocks may mix images need (`NeighbourList::mixed_images`); otherwise each
/// block's recorded image gives the displacement as a plain difference from the
/// shifted owner, (r_i − w L) − r_j. Either way it is the minimum-image
/// displacement of every pair closer than the list radius.
///
/// The loads are not bounds-checked per block: the list's blocks lie inside
/// 0..n (they are cut from the cell ranges at the rebuild), and `x` has length n,
/// asserted here. A pass reading other per-particle arrays with
/// `Lanes::load_masked` asserts their lengths the same way.
#[inline(always)]
pub fn for_each_block<V: Lanes, const MIXED: bool>(
    xi: [f64; 3],
    blocks: &[Block],
    x: [&[V::Elem]; 3],
    n: usize,
    geo: &Periodic,
    mut f: impl FnMut([V; 3], V, usize, V::Mask),
) {
    assert!(x.iter().all(|c| c.len() == n));
    let load = |c: usize, s: usize, valid: V::Mask| {
        // SAFETY: s + t < n = x[c].len() for the lanes of a block (see above).
        unsafe { V::load_masked(x[c], s, valid) }
    };
    // A full block's lanes: its mask then a constant, so every masked load and store
    // of the body compiles to a plain one with no test (the body is inlined twice).
    let full_bits = ((1u32 << V::N) - 1) as u16;
    if MIXED {
        let xs = xi.map(V::splat);
        let (lv, half) = (V::splat(geo.l), V::splat(0.5 * geo.l));
        for b in blocks {
            let s = b.s as usize;
            if b.lanes == full_bits {
                let valid = V::mask(full_bits);
                let d = [0, 1, 2].map(|c| min_image(xs[c] - load(c, s, valid), lv, half));
                f(d, norm2(d), s, valid)
            } else {
                let valid = V::mask(b.lanes);
                let d = [0, 1, 2].map(|c| min_image(xs[c] - load(c, s, valid), lv, half));
                f(d, norm2(d), s, valid)
            }
        }
    } else {
        // The owner shifted into the current block's image, recomputed only when the
        // image changes from one block to the next (rarely: most particles see all
        // their partners in one image). Saves a scalar subtraction, a conversion and
        // a broadcast per coordinate and block; the values are the same.
        let mut code = usize::MAX;
        let mut own = [V::zero(); 3];
        for b in blocks {
            let s = b.s as usize;
            let c = b.image.code() & 31;
            if c != code {
                code = c;
                let w = &geo.shifts[c];
                own = [0, 1, 2].map(|k| V::splat(xi[k] - w[k]));
            }
            if b.lanes == full_bits {
                let valid = V::mask(full_bits);
                let d = [0, 1, 2].map(|k| own[k] - load(k, s, valid));
                f(d, norm2(d), s, valid)
            } else {
                let valid = V::mask(b.lanes);
                let d = [0, 1, 2].map(|k| own[k] - load(k, s, valid));
                f(d, norm2(d), s, valid)
            }
        }
    }
}
