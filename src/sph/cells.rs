//! The cell geometry shared by the neighbour list (`neighbours.rs`) and the pass
//! schedule (`schedule.rs`): how many cells a search radius spans across a row, and
//! the particles per work chunk of every parallel pass (`par.rs`).

/// Cells per search radius across a row (y and z): cells of side ≥ r_list/REACH, a
/// stencil of (2·REACH + 1)² rows.
pub const REACH: usize = 2;
/// Cells per search radius along a row (x): thin cells, so the candidate range of a
/// row is clipped to the sphere's chord (measured: a third fewer candidates than
/// cubic cells of side r_list/2, at no extra range count).
pub const REACH_X: usize = 8;
/// Rows of cells a search radius spans across y or z (the stencil side).
pub const SPAN: usize = 2 * REACH + 1;

/// Particles per work chunk for every parallel pass.
pub const CHUNK: usize = 512;
