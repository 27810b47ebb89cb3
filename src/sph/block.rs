//! Fixed-width blocks for the pair loops.
//!
//! A particle's candidates are contiguous index ranges (see `neighbours.rs`). Each
//! range is walked in blocks of [`LANES`] consecutive particles: a block is read
//! straight from the struct-of-arrays fields as a fixed-size array (one vector load,
//! no gather), even where it runs past the end of the range; lanes past the end are
//! then masked out with a select, so the arithmetic runs over all lanes with a fixed
//! trip count and no branch, which the compiler vectorises. Only a block that would
//! read past the end of the arrays is copied into a padded buffer instead.
//! Sums are kept per lane (lane t of every block) and added in a fixed order at the
//! end: a fixed summation order, independent of the number of threads.

pub const LANES: usize = 8;

/// `LANES` values of `src` from `s`; past the end of `src`, the last value repeated
/// (those lanes are always masked out).
#[inline(always)]
pub fn load(src: &[f64], s: usize) -> [f64; LANES] {
    if s + LANES <= src.len() {
        src[s..s + LANES].try_into().expect("LANES values")
    } else {
        let mut out = [src[src.len() - 1]; LANES];
        out[..src.len() - s].copy_from_slice(&src[s..]);
        out
    }
}

/// Lane t is inside the range when t < m.
#[inline(always)]
pub fn mask(m: usize) -> [bool; LANES] {
    let mut v = [false; LANES];
    for (t, x) in v.iter_mut().enumerate() {
        *x = t < m;
    }
    v
}

/// Calls `f(s, m)` for consecutive blocks [s, s + m) covering [a, b), m ≤ LANES.
#[inline(always)]
pub fn for_blocks(a: u32, b: u32, mut f: impl FnMut(usize, usize)) {
    let (mut s, b) = (a as usize, b as usize);
    while s < b {
        let m = (b - s).min(LANES);
        f(s, m);
        s += m;
    }
}
