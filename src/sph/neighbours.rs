//! Periodic cell lists sorted by cell, with per-particle candidate blocks over a
//! half neighbour list, and a skin.
//!
//! The box [0, L)³ is cut into cells of side ≥ r_list/2 across (y, z) and
//! r_list/8 along x, r_list = h + skin. On every rebuild the particles are
//! counting-sorted by cell (struct-of-arrays permuted in place, so neighbours are
//! close in memory) and, for each particle, the rows of cells within two cells of
//! its own in y and z that can hold a point closer than r_list are found, and in
//! each row the thin x-cells that meet the sphere's chord. Because the particles are
//! sorted by cell, those cells are one contiguous index range, reached in one
//! periodic image of the box ([`Image`]). Each particle stores its ranges, cut into
//! [`Block`]s of at most LANES candidates, instead of a list of neighbour indices.
//! The pair passes then read contiguous slices (vectorised loads, no gather), the
//! displacement of a block is a plain difference from the owner shifted into the
//! block's image, and the kernels, which vanish for r ≥ h, discard the candidates
//! outside the support without a branch. The blocks stay valid until some particle
//! has moved more than skin/2 since the rebuild, which guarantees that every pair
//! closer than h is covered; the passes read the list positions
//! (`Particles::x_list`, not wrapped between rebuilds), so a particle crossing a
//! face keeps the image its blocks recorded.
//!
//! **Half list.** Every pair is listed once, by its *owner*: the particle whose
//! z-slab of cells is behind the other's (cyclically: slab offsets +1 and +2, the
//! last slabs owning pairs with the first), or, in the same slab, the lower index.
//! The passes evaluate each pair once and add its contribution to both particles
//! (`pairs.rs`); an owner's partners lie in its own z-slab or the next two, within
//! two rows in y, so the passes can run blocks of cells far enough apart in
//! parallel (the [`Schedule`] of `pairs.rs`).
//!
//! Measured at 32³ (see docs/performance.md): contiguous ranges replaced a Verlet list of
//! neighbour indices, whose gathers and compaction cost more than the arithmetic
//! they fed; the half list halves the pair evaluations.
//!
//! Invariants: r_list < L/2, so a pair has at most one image within reach (minimum
//! image, no ghost copies); each pair closer than r_list at the rebuild is listed
//! exactly once (ranges of one particle are disjoint, with fewer than 2·REACH + 1
//! cells across all particles form one range, clipped to the higher indices), and a
//! particle never lists itself; blocks lie in 0..n. Blocks are stored per fixed-size
//! chunk of particles
//! ([`CHUNK`]) and the schedule depends only on the cells, so every pass splits the work
//! the same way whatever the thread count (determinism), and rebuilds reuse the
//! buffers.

pub use super::cells::{CHUNK, REACH};
use super::cells::{REACH_X, SPAN};
use super::schedule::Schedule;
use super::simd::Real;
use super::state::Particles;
use rayon::prelude::*;

/// Rows a half list scans: the owner's slab and the REACH slabs ahead.
const ROWS: usize = (REACH + 1) * SPAN;
/// Ranges per particle: at most two per row (a chord that wraps around the box).
const MAX_RANGES: usize = 2 * ROWS;
const EMPTY: Span = Span {
    a: 0,
    b: 0,
    image: Image::ANY,
};

/// Minimum-image displacement component for |d| < L (a scalar or a block).
#[inline(always)]
pub fn min_image<R: Real>(d: R, l: R, half: R) -> R {
    // Branch-free: two selects (blend instructions).
    let d = R::select(d.gt(half), d - l, d);
    R::select(d.lt(-half), d + l, d)
}

/// The periodic image in which the partners of one candidate range are seen from
/// their owner: the range's row and x-cells were reached by wrapping around the box
/// w = (w_x, w_y, w_z) ∈ {−1, 0, 1}³ times, so r_i − r_j = (r_i − w L) − r_j for
/// every candidate, without a per-pair minimum image. [`Image::ANY`] marks the
/// ranges that can hold more than one image (a row the chord spans entirely, or
/// boxes of fewer than 2·REACH + 1 cells across): their pairs take the minimum
/// image one by one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Image(u8);

impl Image {
    /// Per-pair minimum image.
    pub const ANY: Image = Image(27);
    /// Number of codes (the 27 wraps and `ANY`).
    pub const CODES: usize = 28;

    /// The code, in 0..CODES.
    #[inline(always)]
    pub fn code(self) -> usize {
        self.0 as usize
    }

    /// The image of a code in 0..CODES.
    pub fn from_code(code: usize) -> Image {
        assert!(code < Self::CODES);
        Image(code as u8)
    }

    /// The image of wrap counts `w` (each −1, 0 or 1).
    pub fn wrapped(w: [i8; 3]) -> Image {
        debug_assert!(w.iter().all(|c| (-1..=1).contains(c)));
        Image(((w[0] + 1) + 3 * (w[1] + 1) + 9 * (w[2] + 1)) as u8)
    }

    /// The wrap counts, or None for [`Image::ANY`].
    #[inline(always)]
    pub fn wraps(self) -> Option<[i8; 3]> {
        (self.0 < 27).then(|| {
            let c = self.0 as i8;
            [c % 3 - 1, (c / 3) % 3 - 1, c / 9 - 1]
        })
    }

    /// The owner's position as the range's partners see it, r_i − w L, or None when
    /// the pairs need the per-pair minimum image.
    #[inline(always)]
    pub fn shifted(self, xi: [f64; 3], l: f64) -> Option<[f64; 3]> {
        self.wraps().map(|w| {
            std::array::from_fn(|c| match w[c] {
                0 => xi[c],
                k => xi[c] - k as f64 * l,
            })
        })
    }
}

/// A half-open range [a, b) of candidate partners, contiguous in the cell-sorted
/// order, and the periodic image they lie in (the rebuild's working form).
#[derive(Clone, Copy, Debug)]
struct Span {
    a: u32,
    b: u32,
    image: Image,
}

/// Up to [`LANES`] consecutive candidate partners [s, s + m), m ≥ 1, in one periodic
/// image: the unit of work of the pair passes (`block.rs`). A particle's ranges are
/// cut into blocks at the rebuild, so the passes walk one flat sequence of blocks
/// per particle, without a loop per range whose varying trip count the branch
/// predictor misses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Block {
    /// First candidate.
    pub s: u32,
    /// The lane mask of the candidates, (1 << m) − 1, m = 1 ..= 16.
    pub lanes: u16,
    /// Number of candidates m.
    pub m: u8,
    pub image: Image,
}

impl Block {
    pub fn new(s: u32, m: usize, image: Image) -> Block {
        assert!((1..=16).contains(&m));
        Block::maybe_empty(s, m as u32, image)
    }
    /// A block of m ≤ 16 candidates, m = 0 allowed (a placeholder the rebuild drops).
    #[inline(always)]
    fn maybe_empty(s: u32, m: u32, image: Image) -> Block {
        debug_assert!(m <= 16);
        Block {
            s,
            lanes: ((1u32 << m) - 1) as u16,
            m: m as u8,
            image,
        }
    }
    pub fn indices(&self) -> std::ops::Range<usize> {
        self.s as usize..self.s as usize + self.m as usize
    }
}

/// Candidate blocks of the particles of one chunk (CSR layout).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct ChunkList {
    /// `offsets[k]..offsets[k+1]` indexes `blocks` for the k-th particle of the chunk.
    pub offsets: Vec<u32>,
    /// The candidate blocks of the partners the particle owns.
    pub blocks: Vec<Block>,
}

impl ChunkList {
    #[inline(always)]
    pub fn of(&self, local: usize) -> &[Block] {
        &self.blocks[self.offsets[local] as usize..self.offsets[local + 1] as usize]
    }
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct NeighbourList {
    pub l: f64,
    pub radius: f64,
    pub skin: f64,
    nc: usize,
    ncx: usize,
    pub chunks: Vec<ChunkList>,
    cell_start: Vec<u32>,
    cell_of: Vec<u32>,
    order: Vec<u32>,
    /// The parallel schedule of the half-list passes (derived from `cell_start`;
    /// not checkpointed).
    #[serde(skip)]
    pub schedule: Schedule,
    /// Work buffers of the rebuild (not part of the state; not checkpointed).
    #[serde(skip)]
    scratch: Vec<f64>,
    #[serde(skip)]
    scratch_u: Vec<u32>,
    /// Number of rebuilds so far.
    pub rebuilds: u64,
    /// Candidates per block.
    width: u8,
}

impl NeighbourList {
    /// A list for `n` particles in a box of side `l`, with search radius h + skin,
    /// cut into blocks of `width` candidates (the lanes of the passes' block type:
    /// 8 for f64, 16 for f32).
    pub fn with_width(n: usize, l: f64, h: f64, skin: f64, width: usize) -> Self {
        assert!(width == 8 || width == 16, "block width 8 or 16");
        let mut nl = Self::new(n, l, h, skin);
        nl.width = width as u8;
        nl
    }

    /// Candidates per block (8: f64 passes; 16: f32 passes).
    pub fn width(&self) -> usize {
        self.width as usize
    }

    /// A list in blocks of 8 (the f64 passes).
    pub fn new(n: usize, l: f64, h: f64, skin: f64) -> Self {
        let radius = h + skin;
        assert!(
            radius < 0.5 * l,
            "neighbour radius must be below L/2 (validated by the scene)"
        );
        let nc = ((REACH as f64 * l / radius).floor() as usize).max(1);
        let ncx = ((REACH_X as f64 * l / radius).floor() as usize).max(1);
        NeighbourList {
            l,
            radius,
            skin,
            nc,
            ncx,
            chunks: vec![ChunkList::default(); n.div_ceil(CHUNK)],
            cell_start: vec![0; nc * nc * ncx + 1],
            cell_of: vec![0; n],
            order: vec![0; n],
            schedule: Schedule::new(nc),
            scratch: Vec::with_capacity(n),
            scratch_u: Vec::with_capacity(n),
            rebuilds: 0,
            width: 8,
        }
    }

    /// Rebuilds what a checkpoint does not carry (the rebuild's work buffers and the
    /// slab groups), so the step loop stays allocation-free after a restore.
    pub fn after_restore(&mut self) {
        let n = self.cell_of.len();
        self.scratch = Vec::with_capacity(n);
        self.scratch_u = Vec::with_capacity(n);
        self.schedule = Schedule::new(self.nc);
        self.schedule.fill(self.nc, self.ncx, &self.cell_start);
    }

    pub fn cells_per_side(&self) -> usize {
        self.nc
    }

    /// Largest displacement since the last rebuild exceeds skin/2?
    pub fn needs_rebuild(&self, p: &Particles) -> bool {
        let lim2 = (0.5 * self.skin) * (0.5 * self.skin);
        let x = &p.x_list;
        let r = &p.x_ref;
        (0..p.n).into_par_iter().with_min_len(CHUNK).any(|i| {
            // The list positions are not wrapped: no minimum image needed.
            let dx = x[0][i] - r[0][i];
            let dy = x[1][i] - r[1][i];
            let dz = x[2][i] - r[2][i];
            // A NaN position forces a rebuild too (and is caught by the health check).
            let d2 = dx * dx + dy * dy + dz * dz;
            d2.is_nan() || d2 > lim2
        })
    }

    #[inline(always)]
    fn cell_coord(&self, x: f64, cells: usize) -> usize {
        let c = (x * cells as f64 / self.l) as usize;
        c.min(cells - 1)
    }

    /// Sorts the particles by cell and rebuilds every chunk's list. Only positions,
    /// velocities and ids move with the sort ([`Particles::permute`]): the fields
    /// derived from them must be recomputed before they are read again.
    pub fn rebuild(&mut self, p: &mut Particles) {
        let n = p.n;
        let (nc, ncx) = (self.nc, self.ncx);
        let ncell = nc * nc * ncx;
        // 1. Cell of every particle.
        for i in 0..n {
            let cx = self.cell_coord(p.x[0][i], ncx);
            let cy = self.cell_coord(p.x[1][i], nc);
            let cz = self.cell_coord(p.x[2][i], nc);
            self.cell_of[i] = ((cz * nc + cy) * ncx + cx) as u32;
        }
        // 2. Counting sort (stable: ties keep their previous order).
        self.cell_start.iter_mut().for_each(|c| *c = 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        {
            // Use `scratch_u` as the running insertion cursor per cell.
            self.scratch_u.clear();
            self.scratch_u.extend_from_slice(&self.cell_start[..ncell]);
            for i in 0..n {
                let c = self.cell_of[i] as usize;
                let k = self.scratch_u[c] as usize;
                self.order[k] = i as u32;
                self.scratch_u[c] += 1;
            }
        }
        p.permute(&self.order, &mut self.scratch, &mut self.scratch_u);
        // Sorted cell index of every particle.
        for c in 0..ncell {
            for k in self.cell_start[c]..self.cell_start[c + 1] {
                self.cell_of[k as usize] = c as u32;
            }
        }
        for c in 0..3 {
            p.x_ref[c].copy_from_slice(&p.x[c]);
            p.x_list[c].copy_from_slice(&p.x[c]);
        }
        // 3. Candidate ranges, chunk by chunk in parallel.
        let r2max = self.radius * self.radius;
        let grid = Grid { nc, ncx, l: self.l };
        let cell_start = &self.cell_start;
        let cell_of = &self.cell_of;
        let width = self.width();
        let x = &p.x;
        self.chunks
            .par_iter_mut()
            .enumerate()
            .for_each(|(ci, chunk)| {
                let lo = ci * CHUNK;
                let hi = (lo + CHUNK).min(n);
                chunk.offsets.clear();
                chunk.blocks.clear();
                chunk.offsets.push(0);
                let mut ranges = [EMPTY; MAX_RANGES];
                for i in lo..hi {
                    let xi = [x[0][i], x[1][i], x[2][i]];
                    let k = owned_ranges(
                        i,
                        cell_of[i] as usize,
                        &grid,
                        xi,
                        r2max,
                        cell_start,
                        &mut ranges,
                    );
                    let w = width as u32;
                    for r in &ranges[..k] {
                        let len = r.b.saturating_sub(r.a);
                        if len <= 2 * w {
                            // The common case, without a branch on the span's length
                            // (which the predictor misses): both blocks written, the
                            // empty ones dropped by the length.
                            let m0 = len.min(w);
                            let m1 = len - m0;
                            let base = chunk.blocks.len();
                            chunk.blocks.push(Block::maybe_empty(r.a, m0, r.image));
                            chunk.blocks.push(Block::maybe_empty(r.a + m0, m1, r.image));
                            chunk
                                .blocks
                                .truncate(base + (m0 > 0) as usize + (m1 > 0) as usize);
                        } else {
                            let mut s = r.a;
                            while s < r.b {
                                let m = (r.b - s).min(w);
                                chunk.blocks.push(Block::new(s, m as usize, r.image));
                                s += m;
                            }
                        }
                    }
                    chunk.offsets.push(chunk.blocks.len() as u32);
                }
            });
        self.schedule.fill(nc, ncx, &self.cell_start);
        self.rebuilds += 1;
    }

    /// Can a block hold partners in more than one periodic image ([`Image::ANY`]:
    /// boxes of fewer than 2·REACH + 1 cells across, or chords that may span a
    /// whole row)? Then the passes take the minimum image pair by pair. Decided by
    /// the geometry alone (conservatively), not by the particles.
    pub fn mixed_images(&self) -> bool {
        let chord_cells = 2.0 * self.radius * 1.001 * self.ncx as f64 / self.l;
        self.nc < SPAN || chord_cells + 2.0 >= self.ncx as f64
    }

    /// Total number of candidate pairs the passes evaluate (each pair once).
    pub fn candidates(&self) -> usize {
        self.chunks
            .iter()
            .flat_map(|c| c.blocks.iter())
            .map(|b| b.m as usize)
            .sum()
    }

    /// The partners particle `i` (array position) owns closer than `r`: what the
    /// passes see inside a radius (for tests and diagnostics).
    pub fn owned_within(&self, p: &Particles, i: usize, r: f64) -> Vec<u32> {
        let chunk = &self.chunks[i / CHUNK];
        let half = 0.5 * self.l;
        let mut out = Vec::new();
        for blk in chunk.of(i % CHUNK) {
            for j in blk.indices() {
                let dx = min_image(p.x[0][i] - p.x[0][j], self.l, half);
                let dy = min_image(p.x[1][i] - p.x[1][j], self.l, half);
                let dz = min_image(p.x[2][i] - p.x[2][j], self.l, half);
                if dx * dx + dy * dy + dz * dz < r * r {
                    out.push(j as u32);
                }
            }
        }
        out
    }

    /// Bytes held by the list and its scratch buffers.
    pub fn memory_bytes(&self) -> usize {
        let lists: usize = self
            .chunks
            .iter()
            .map(|c| 4 * c.offsets.capacity() + std::mem::size_of::<Block>() * c.blocks.capacity())
            .sum();
        lists
            + 4 * (self.cell_start.capacity() + self.cell_of.capacity() + self.order.capacity())
            + 8 * self.scratch.capacity()
            + 4 * self.scratch_u.capacity()
            + self.schedule.memory_bytes()
    }
}

/// Cells per side across rows (`nc`, y and z) and along rows (`ncx`, x).
struct Grid {
    nc: usize,
    ncx: usize,
    l: f64,
}

/// The index ranges of the candidate partners that particle `i`, at `xi` in
/// `cell`, owns: for its own row of z-slab offset 0 and the REACH slabs ahead (the
/// rows of offset −1, −2 belong to the particles behind), each row of cells within
/// REACH across whose nearest point in y and z is closer than √r2max, and in it the
/// x-cells that meet the sphere's chord. Particles are sorted by cell, so these
/// cells form one contiguous range (two when the row wraps around the box, one full
/// row when the chord spans the box); ranges in the particle's own slab are clipped
/// to indices above `i`. Each range records the periodic image its cells were
/// reached in (the wraps of the row in y and z, and of the chord in x). With fewer
/// than 2·REACH + 1 cells across, the rows would wrap onto each other, so the
/// particle owns all higher indices instead, in any image. Returns the number of
/// ranges (some may be empty).
fn owned_ranges(
    i: usize,
    cell: usize,
    g: &Grid,
    xi: [f64; 3],
    r2max: f64,
    cell_start: &[u32],
    out: &mut [Span; MAX_RANGES],
) -> usize {
    let (nc, ncx) = (g.nc, g.ncx);
    let above = i as u32 + 1;
    if nc < SPAN {
        out[0] = Span {
            a: above,
            b: cell_start[nc * nc * ncx],
            image: Image::ANY,
        };
        return 1;
    }
    let c = [cell % ncx, (cell / ncx) % nc, cell / (ncx * nc)];
    // The cell offset d (|d| ≤ REACH < nc) from a, wrapped into 0..nc, and the times
    // it wrapped around the box (−1, 0 or 1): compares, not integer divisions
    // (three per row before; measured: a rebuild 8.3 → 7.2 ms, one thread).
    let wrap = |a: usize, d: i64| -> (usize, i8) {
        let t = a as i64 + d;
        if t < 0 {
            ((t + nc as i64) as usize, -1)
        } else if t >= nc as i64 {
            ((t - nc as i64) as usize, 1)
        } else {
            (t as usize, 0)
        }
    };
    let side = g.l / nc as f64;
    // Squared distance from xi to the slab of cell offset d along y (1) or z (2).
    let gap = |axis: usize, d: i64| -> f64 {
        let lo = (c[axis] as i64 + d) as f64 * side;
        let gp = if d < 0 {
            xi[axis] - (lo + side)
        } else if d > 0 {
            lo - xi[axis]
        } else {
            0.0
        };
        let gp = gp.max(0.0);
        gp * gp
    };
    // The rows' y offsets, the same in every slab.
    let rows_y: [(f64, usize, i8); SPAN] = std::array::from_fn(|k| {
        let dy = k as i64 - REACH as i64;
        let (y, wy) = wrap(c[1], dy);
        (gap(1, dy), y, wy)
    });
    let reach = REACH as i64;
    let scale = ncx as f64 / g.l;
    let gz: [f64; REACH + 1] = std::array::from_fn(|dz| gap(2, dz as i64));
    // The chord's x-cell bounds of every row first, in one loop over arrays that
    // the compiler vectorises (square roots and floors; rows out of reach get a
    // bound they never use). Every particle of a row within r_list of xi has
    // |dx| < chord; a relative margin of 1e-12 covers the rounding of the cell
    // coordinate.
    let mut x0s = [0.0f64; ROWS];
    let mut x1s = [0.0f64; ROWS];
    for r in 0..ROWS {
        let gyz = gz[r / SPAN] + rows_y[r % SPAN].0;
        let chord = (r2max - gyz).max(0.0).sqrt() * (1.0 + 1e-12) + 1e-12 * g.l;
        x0s[r] = ((xi[0] - chord) * scale).floor();
        x1s[r] = ((xi[0] + chord) * scale).floor();
    }
    let mut k = 0;
    for dz in 0..=reach {
        let gz = gz[dz as usize];
        if gz >= r2max {
            continue;
        }
        let (z, wz) = wrap(c[2], dz);
        for (ky, &(gy, y, wy)) in rows_y.iter().enumerate() {
            let gyz = gz + gy;
            if gyz >= r2max {
                continue;
            }
            let r = dz as usize * SPAN + ky;
            let (x0, x1) = (x0s[r] as i64, x1s[r] as i64);
            let row = (z * nc + y) * ncx;
            // Cells [xa, xb) of the row, reached after wx wraps in x; in the own
            // slab only the higher indices are owned.
            let mut push = |xa: usize, xb: usize, image: Image| {
                let a = cell_start[row + xa];
                out[k] = Span {
                    a: if dz == 0 { a.max(above) } else { a },
                    b: cell_start[row + xb],
                    image,
                };
                k += 1;
            };
            let n = ncx as i64;
            let img = |wx: i8| Image::wrapped([wx, wy, wz]);
            if x1 - x0 + 1 >= n {
                push(0, ncx, Image::ANY);
            } else if x0 >= 0 && x1 < n {
                push(x0 as usize, x1 as usize + 1, img(0));
            } else if x0 < 0 {
                push((x0 + n) as usize, ncx, img(-1));
                push(0, x1 as usize + 1, img(0));
            } else {
                push(x0 as usize, ncx, img(0));
                push(0, (x1 - n) as usize + 1, img(1));
            }
        }
    }
    k
}

/// All pairs (i, j ≠ i) closer than `r` by minimum image, by brute force: the
/// reference the cell list is tested against.
pub fn brute_force_neighbours(x: &[Vec<f64>; 3], l: f64, r: f64) -> Vec<Vec<u32>> {
    let n = x[0].len();
    let half = 0.5 * l;
    (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| {
                    if j == i {
                        return false;
                    }
                    let dx = min_image(x[0][i] - x[0][j], l, half);
                    let dy = min_image(x[1][i] - x[1][j], l, half);
                    let dz = min_image(x[2][i] - x[2][j], l, half);
                    dx * dx + dy * dy + dz * dz < r * r
                })
                .map(|j| j as u32)
                .collect()
        })
        .collect()
}
