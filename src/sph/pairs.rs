//! Each pair once: the traversal of the half neighbour list that the density and
//! force passes share, and its parallel schedule.
//!
//! A pair (i, j) is evaluated by its owner i (see `neighbours.rs`), which adds the
//! i-side term to its own per-lane sums and the j-side term (equal, for ρ; opposite,
//! for the antisymmetric pressure and viscous terms of eqs 8–9) straight into j's
//! output. An owner in cell (y, z) writes to cells of z-slab z … z + 2 and y-row
//! y − 2 … y + 2 (cyclically). So the cells are cut into blocks: an even number of
//! z-groups of at least two slabs, times a multiple of three of y-bands of at least
//! two rows (or one band). Two blocks whose z-groups have the same parity and whose
//! y-bands have the same index mod 3 never write to the same particle: the passes
//! run the 2 × 3 such *phases* one after the other, each phase's blocks in parallel.
//! Within a block the owners run in index order, and the phases and blocks come in a
//! fixed order, so every output receives its terms in one order whatever the thread
//! count — the results are bit-identical with 1 or 64 threads.
//!
//! Invariants: outputs are zeroed before the traversal; a particle is never its own
//! partner (self terms are added by the pass); the owners' j-side writes only touch
//! the lanes inside their blocks; the schedule blocks cover every particle exactly once
//! (tested in `tests/neighbours.rs`, with the disjointness of each phase).

use super::neighbours::{Block, NeighbourList, CHUNK, REACH, SPAN};
use rayon::prelude::*;

/// The blocks of the half-list passes, phase by phase. Each block is a list of
/// index runs (one per z-slab of its z-group: the cells of its y-band in that
/// slab, contiguous in the cell-sorted order).
#[derive(Clone, Debug, Default)]
pub struct Schedule {
    /// z-groups (even, or 1) and y-bands (a multiple of 3, or 1).
    zgroups: usize,
    ybands: usize,
    /// `runs[block_off[b] .. block_off[b + 1]]` are block b's runs.
    runs: Vec<(u32, u32)>,
    block_off: Vec<usize>,
    /// `phase_off[p] .. phase_off[p + 1]` are phase p's blocks.
    phase_off: Vec<usize>,
}

impl Schedule {
    /// The block layout for `nc` cells across (y and z); `fill` sets the runs.
    pub fn new(nc: usize) -> Schedule {
        let (zgroups, ybands) = if nc < SPAN {
            // Rows wrap onto themselves: every particle may write anywhere.
            (1, 1)
        } else {
            let z = 2 * (nc / (2 * REACH));
            let y = if nc >= 3 * REACH {
                3 * (nc / (3 * REACH))
            } else {
                1
            };
            (z, y)
        };
        let blocks = zgroups * ybands;
        Schedule {
            zgroups,
            ybands,
            runs: Vec::with_capacity(blocks * nc.div_ceil(zgroups.max(1))),
            block_off: Vec::with_capacity(blocks + 1),
            phase_off: Vec::with_capacity(7),
        }
    }

    /// Sets the runs from the cell starts (`cell_start[c]`, cells numbered
    /// (z · nc + y) · ncx + x).
    pub fn fill(&mut self, nc: usize, ncx: usize, cell_start: &[u32]) {
        self.runs.clear();
        self.block_off.clear();
        self.phase_off.clear();
        if self.zgroups == 1 && self.ybands == 1 {
            self.runs.push((0, cell_start[nc * nc * ncx]));
            self.block_off.extend([0, 1]);
            self.phase_off.extend([0, 1]);
            return;
        }
        let (zg, yb) = (self.zgroups, self.ybands);
        let ycolours = yb.min(3);
        let bound = |k: usize, parts: usize| k * nc / parts;
        self.block_off.push(0);
        self.phase_off.push(0);
        for zc in 0..2 {
            for yc in 0..ycolours {
                for gz in (zc..zg).step_by(2) {
                    for by in (yc..yb).step_by(ycolours) {
                        let (y0, y1) = (bound(by, yb), bound(by + 1, yb));
                        for z in bound(gz, zg)..bound(gz + 1, zg) {
                            let a = cell_start[(z * nc + y0) * ncx];
                            let b = cell_start[(z * nc + y1) * ncx];
                            if b > a {
                                self.runs.push((a, b));
                            }
                        }
                        self.block_off.push(self.runs.len());
                    }
                }
                self.phase_off.push(self.block_off.len() - 1);
            }
        }
    }

    /// Number of phases (run one after the other).
    pub fn phases(&self) -> usize {
        self.phase_off.len().saturating_sub(1)
    }

    /// The blocks of phase `p` (run in parallel).
    pub fn blocks(&self, p: usize) -> std::ops::Range<usize> {
        self.phase_off[p]..self.phase_off[p + 1]
    }

    /// The index runs of block `b`.
    pub fn runs(&self, b: usize) -> &[(u32, u32)] {
        &self.runs[self.block_off[b]..self.block_off[b + 1]]
    }

    /// Total number of blocks.
    pub fn block_count(&self) -> usize {
        self.block_off.len().saturating_sub(1)
    }

    pub fn memory_bytes(&self) -> usize {
        8 * self.runs.capacity() + 8 * (self.block_off.capacity() + self.phase_off.capacity())
    }
}

/// Calls `f(i, blocks)` for every particle i with the candidate blocks of the
/// partners it owns, phase by phase, each phase's blocks in parallel (see the module header).
///
/// A caller may write, during `f(i, …)`, to index i and to the indices inside
/// `blocks` of any per-particle output: that is exactly the access the phases make
/// disjoint between tasks.
pub fn for_each_owner<F>(nl: &NeighbourList, f: F)
where
    F: Fn(usize, &[Block]) + Sync,
{
    let s = &nl.schedule;
    for phase in 0..s.phases() {
        s.blocks(phase).into_par_iter().for_each(|b| {
            for &(a, e) in s.runs(b) {
                for i in a as usize..e as usize {
                    f(i, nl.chunks[i / CHUNK].of(i % CHUNK));
                }
            }
        });
    }
}
