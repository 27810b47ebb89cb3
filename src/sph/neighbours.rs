//! Periodic cell lists and a Verlet neighbour list with a skin.
//!
//! The box [0, L)³ is cut into `nc³` cells of side ≥ r_list/2, r_list = h + skin,
//! and a particle looks at the 5³ cells around its own, skipping those whose
//! nearest point is farther than r_list (about half of them). On every
//! rebuild the particles are counting-sorted by cell (struct-of-arrays permuted in
//! place, so neighbours are close in memory) and, for each particle, the particles
//! of its own and the adjacent cells within r_list (minimum image, no ghost copies)
//! are stored. The list is reused until some particle has moved more than skin/2
//! since the rebuild, which guarantees that every pair closer than h is listed.
//!
//! Invariants: r_list < L/2, so a pair has at most one image within reach; when a
//! side has fewer than three cells the stencil is deduplicated, so no pair is listed
//! twice; a particle never lists itself. The list is stored per fixed-size chunk of
//! particles ([`CHUNK`]), so every parallel pass splits the work the same way
//! whatever the thread count (determinism), and rebuilds reuse the chunk buffers
//! (no allocation in the step loop once they have grown).

use super::state::Particles;
use rayon::prelude::*;

/// Particles per work chunk for every parallel pass.
pub const CHUNK: usize = 512;

/// Minimum-image displacement component for |d| < L.
#[inline(always)]
pub fn min_image(d: f64, l: f64, half: f64) -> f64 {
    // Branch-free: two selects the compiler turns into blend instructions.
    let d = if d > half { d - l } else { d };
    if d < -half {
        d + l
    } else {
        d
    }
}

/// Neighbour indices of the particles of one chunk (CSR layout).
#[derive(Clone, Debug, Default)]
pub struct ChunkList {
    /// `offsets[k]..offsets[k+1]` indexes `nbrs` for the k-th particle of the chunk.
    pub offsets: Vec<u32>,
    pub nbrs: Vec<u32>,
}

impl ChunkList {
    #[inline(always)]
    pub fn of(&self, local: usize) -> &[u32] {
        &self.nbrs[self.offsets[local] as usize..self.offsets[local + 1] as usize]
    }
}

#[derive(Clone, Debug)]
pub struct NeighbourList {
    pub l: f64,
    pub radius: f64,
    pub skin: f64,
    nc: usize,
    pub chunks: Vec<ChunkList>,
    cell_start: Vec<u32>,
    cell_of: Vec<u32>,
    order: Vec<u32>,
    scratch: Vec<f64>,
    scratch_u: Vec<u32>,
    /// Number of rebuilds so far.
    pub rebuilds: u64,
}

impl NeighbourList {
    /// A list for `n` particles in a box of side `l`, with search radius h + skin.
    pub fn new(n: usize, l: f64, h: f64, skin: f64) -> Self {
        let radius = h + skin;
        assert!(
            radius < 0.5 * l,
            "neighbour radius must be below L/2 (validated by the scene)"
        );
        let nc = ((2.0 * l / radius).floor() as usize).max(1);
        NeighbourList {
            l,
            radius,
            skin,
            nc,
            chunks: vec![ChunkList::default(); n.div_ceil(CHUNK)],
            cell_start: vec![0; nc * nc * nc + 1],
            cell_of: vec![0; n],
            order: vec![0; n],
            scratch: Vec::with_capacity(n),
            scratch_u: Vec::with_capacity(n),
            rebuilds: 0,
        }
    }

    pub fn cells_per_side(&self) -> usize {
        self.nc
    }

    /// Largest displacement since the last rebuild exceeds skin/2?
    pub fn needs_rebuild(&self, p: &Particles) -> bool {
        let half = 0.5 * self.l;
        let lim2 = (0.5 * self.skin) * (0.5 * self.skin);
        let x = &p.x;
        let r = &p.x_ref;
        (0..p.n).into_par_iter().with_min_len(CHUNK).any(|i| {
            let dx = min_image(x[0][i] - r[0][i], self.l, half);
            let dy = min_image(x[1][i] - r[1][i], self.l, half);
            let dz = min_image(x[2][i] - r[2][i], self.l, half);
            // A NaN position forces a rebuild too (and is caught by the health check).
            let d2 = dx * dx + dy * dy + dz * dz;
            d2.is_nan() || d2 > lim2
        })
    }

    #[inline(always)]
    fn cell_coord(&self, x: f64) -> usize {
        let c = (x * self.nc as f64 / self.l) as usize;
        c.min(self.nc - 1)
    }

    /// Sorts the particles by cell and rebuilds every chunk's list.
    pub fn rebuild(&mut self, p: &mut Particles) {
        let n = p.n;
        let nc = self.nc;
        let ncell = nc * nc * nc;
        // 1. Cell of every particle.
        for i in 0..n {
            let cx = self.cell_coord(p.x[0][i]);
            let cy = self.cell_coord(p.x[1][i]);
            let cz = self.cell_coord(p.x[2][i]);
            self.cell_of[i] = ((cz * nc + cy) * nc + cx) as u32;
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
        }
        // 3. Lists, chunk by chunk in parallel.
        let r2max = self.radius * self.radius;
        let l = self.l;
        let half = 0.5 * l;
        let side = l / nc as f64;
        let cell_start = &self.cell_start;
        let cell_of = &self.cell_of;
        let x = &p.x;
        self.chunks
            .par_iter_mut()
            .enumerate()
            .for_each(|(ci, chunk)| {
                let lo = ci * CHUNK;
                let hi = (lo + CHUNK).min(n);
                chunk.offsets.clear();
                chunk.offsets.push(0);
                let mut len = 0usize;
                let mut stencil = [0usize; 125];
                // Squared distances of one block of candidates: contiguous loads
                // (particles are sorted by cell), so this loop vectorises.
                let mut d2 = [0.0f64; 64];
                for i in lo..hi {
                    let xi = [x[0][i], x[1][i], x[2][i]];
                    let ns = stencil_of(cell_of[i] as usize, nc, xi, side, r2max, &mut stencil);
                    for &s in &stencil[..ns] {
                        let (a, b) = (cell_start[s] as usize, cell_start[s + 1] as usize);
                        let mut start = a;
                        while start < b {
                            let end = (start + d2.len()).min(b);
                            let m = end - start;
                            let (xs, ys, zs) =
                                (&x[0][start..end], &x[1][start..end], &x[2][start..end]);
                            for k in 0..m {
                                let dx = min_image(xi[0] - xs[k], l, half);
                                let dy = min_image(xi[1] - ys[k], l, half);
                                let dz = min_image(xi[2] - zs[k], l, half);
                                d2[k] = dx * dx + dy * dy + dz * dz;
                            }
                            if chunk.nbrs.len() < len + m {
                                chunk.nbrs.resize(len + m + 1024, 0);
                            }
                            // Branch-free compaction of the accepted candidates.
                            for k in 0..m {
                                let j = start + k;
                                chunk.nbrs[len] = j as u32;
                                len += (d2[k] < r2max && j != i) as usize;
                            }
                            start = end;
                        }
                    }
                    chunk.offsets.push(len as u32);
                }
                chunk.nbrs.truncate(len);
            });
        self.rebuilds += 1;
    }

    /// Total number of listed (directed) pairs.
    pub fn pairs(&self) -> usize {
        self.chunks.iter().map(|c| c.nbrs.len()).sum()
    }

    /// Bytes held by the list and its scratch buffers.
    pub fn memory_bytes(&self) -> usize {
        let lists: usize = self
            .chunks
            .iter()
            .map(|c| 4 * (c.offsets.capacity() + c.nbrs.capacity()))
            .sum();
        lists
            + 4 * (self.cell_start.capacity() + self.cell_of.capacity() + self.order.capacity())
            + 8 * self.scratch.capacity()
            + 4 * self.scratch_u.capacity()
    }
}

/// The distinct cells within two cells of `cell` (itself included) that can hold a
/// point closer than √r2max to `xi`, in a fixed order. With fewer than five cells
/// per side the offsets wrap onto each other, so the set is deduplicated instead
/// of pruned.
fn stencil_of(
    cell: usize,
    nc: usize,
    xi: [f64; 3],
    side: f64,
    r2max: f64,
    out: &mut [usize; 125],
) -> usize {
    let cx = cell % nc;
    let cy = (cell / nc) % nc;
    let cz = cell / (nc * nc);
    let c = [cx, cy, cz];
    let mut k = 0;
    // Squared distance from xi to the slab of cell offset d along one axis.
    let gap = |axis: usize, d: i64| -> f64 {
        let lo = (c[axis] as i64 + d) as f64 * side;
        let g = if d < 0 {
            xi[axis] - (lo + side)
        } else if d > 0 {
            lo - xi[axis]
        } else {
            0.0
        };
        let g = g.max(0.0);
        g * g
    };
    let wrap = |a: usize, d: i64| -> usize { ((a as i64 + d).rem_euclid(nc as i64)) as usize };
    let prune = nc >= 5;
    for dz in -2i64..=2 {
        let gz = if prune { gap(2, dz) } else { 0.0 };
        if gz >= r2max {
            continue;
        }
        for dy in -2i64..=2 {
            let gy = if prune { gap(1, dy) } else { 0.0 };
            if gz + gy >= r2max {
                continue;
            }
            for dx in -2i64..=2 {
                let gx = if prune { gap(0, dx) } else { 0.0 };
                if gz + gy + gx >= r2max {
                    continue;
                }
                let cell = (wrap(cz, dz) * nc + wrap(cy, dy)) * nc + wrap(cx, dx);
                if prune || !out[..k].contains(&cell) {
                    out[k] = cell;
                    k += 1;
                }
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
