//! The parallel schedule of the half-list passes (`pairs.rs`): the cells cut into
//! blocks of z-groups × y-bands, numbered in 2 × 3 phases whose blocks never write
//! to the same particle, with the dependencies between conflicting blocks that let
//! the traversal run without barriers and in a fixed order per particle (the
//! argument is in `pairs.rs`'s header). Built from the cell starts alone; the
//! neighbour list holds one and rebuilds it with the cells.

use super::cells::{REACH, SPAN};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};

/// The blocks of the half-list passes, phase by phase. Each block is a list of
/// index runs (one per z-slab of its z-group: the cells of its y-band in that
/// slab, contiguous in the cell-sorted order), and the dependencies between
/// conflicting blocks (see the module header).
#[derive(Debug, Default)]
pub struct Schedule {
    /// z-groups (even, or 1) and y-bands (a multiple of 3, or 1).
    pub(super) zgroups: usize,
    pub(super) ybands: usize,
    /// `runs[block_off[b] .. block_off[b + 1]]` are block b's runs.
    pub(super) runs: Vec<(u32, u32)>,
    pub(super) block_off: Vec<usize>,
    /// `phase_off[p] .. phase_off[p + 1]` are phase p's blocks.
    pub(super) phase_off: Vec<usize>,
    /// `succ[succ_off[b] .. succ_off[b + 1]]`: the later blocks that conflict with b.
    pub(super) succ: Vec<u32>,
    pub(super) succ_off: Vec<usize>,
    /// Per block, the number of earlier blocks it conflicts with.
    pub(super) preds: Vec<u32>,
    /// Traversal state: earlier conflicting blocks not yet done, and the next block
    /// to claim (reset by each traversal).
    pub(super) pending: Vec<AtomicU32>,
    pub(super) cursor: AtomicUsize,
    /// Held by the traversal that owns `pending` and `cursor`; a concurrent
    /// traversal of the same list runs its blocks one after the other instead.
    pub(super) busy: AtomicBool,
    /// Set when a block's task panicked: the workers waiting on it stop waiting,
    /// so that the panic reaches the caller instead of a hang.
    pub(super) poisoned: AtomicBool,
}

/// Sets the flag if dropped while unwinding (a block's task panicked).
pub(super) struct PoisonOnPanic<'a>(pub(super) &'a AtomicBool);

impl Drop for PoisonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

impl Clone for Schedule {
    fn clone(&self) -> Schedule {
        Schedule {
            zgroups: self.zgroups,
            ybands: self.ybands,
            runs: self.runs.clone(),
            block_off: self.block_off.clone(),
            phase_off: self.phase_off.clone(),
            succ: self.succ.clone(),
            succ_off: self.succ_off.clone(),
            preds: self.preds.clone(),
            pending: self.preds.iter().map(|_| AtomicU32::new(0)).collect(),
            cursor: AtomicUsize::new(0),
            busy: AtomicBool::new(false),
            poisoned: AtomicBool::new(false),
        }
    }
}

/// The blocks' (z-group, y-band) coordinates in block-number order: phase by
/// phase (z-group parity, then y-band index mod 3), then z-group, then y-band.
fn block_coords(zg: usize, yb: usize) -> Vec<(usize, usize)> {
    let ycolours = yb.min(3);
    let mut out = Vec::with_capacity(zg * yb);
    for zc in 0..2.min(zg) {
        for yc in 0..ycolours {
            for gz in (zc..zg).step_by(2) {
                for by in (yc..yb).step_by(ycolours) {
                    out.push((gz, by));
                }
            }
        }
    }
    out
}

/// Cyclic distance between indices a and b of a ring of `n`.
fn ring_distance(a: usize, b: usize, n: usize) -> usize {
    let d = a.abs_diff(b);
    d.min(n - d)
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
        // Blocks conflict when their z-groups are within one and their y-bands
        // within two of each other (cyclically): group g's owners write to its slabs
        // and the next two, and group g + 2 starts at least two slabs past g's end;
        // band b's owners write two rows either side, and bands b ± 3 lie at least
        // two rows further (bands and groups of at least two rows or slabs).
        let coords = block_coords(zgroups, ybands);
        let conflict = |a: (usize, usize), b: (usize, usize)| {
            ring_distance(a.0, b.0, zgroups) <= 1 && ring_distance(a.1, b.1, ybands) <= 2
        };
        let mut succ = Vec::new();
        let mut succ_off = vec![0];
        let mut preds = vec![0u32; blocks];
        for (a, &ca) in coords.iter().enumerate() {
            for (b, &cb) in coords.iter().enumerate().skip(a + 1) {
                if conflict(ca, cb) {
                    succ.push(b as u32);
                    preds[b] += 1;
                }
            }
            succ_off.push(succ.len());
        }
        Schedule {
            zgroups,
            ybands,
            runs: Vec::with_capacity(blocks * nc.div_ceil(zgroups.max(1))),
            block_off: Vec::with_capacity(blocks + 1),
            phase_off: Vec::with_capacity(7),
            succ,
            succ_off,
            pending: preds.iter().map(|_| AtomicU32::new(0)).collect(),
            preds,
            cursor: AtomicUsize::new(0),
            busy: AtomicBool::new(false),
            poisoned: AtomicBool::new(false),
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
                // The same order as `block_coords`, which the dependencies follow.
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
        debug_assert_eq!(self.block_count(), self.preds.len());
    }

    /// The later blocks that conflict with block `b` (they wait for it).
    pub fn successors(&self, b: usize) -> &[u32] {
        &self.succ[self.succ_off[b]..self.succ_off[b + 1]]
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
        8 * self.runs.capacity()
            + 8 * (self.block_off.capacity() + self.phase_off.capacity())
            + 4 * (self.succ.capacity() + self.preds.capacity() + self.pending.capacity())
            + 8 * self.succ_off.capacity()
    }
}
