//! Initial conditions (paper Sec. IV): particles on a cubic lattice with spacing
//! Δx = L/n at positions (i + ½)Δx, and a velocity field chosen by the scene:
//! at rest, a 2D Taylor–Green vortex extruded in z, a standing acoustic wave, or two
//! streams colliding along x (the shock test); or a state read from files
//! (`scene/initial_file.rs`), copied as it is.
//! The permanent id of a particle is its lattice index i + n(j + n k) (a file's:
//! its row).

use super::state::Particles;
use crate::scene::{InitCfg, Resolved};

/// Lattice positions and the initial velocity field, every particle in id order.
pub fn initialise(cfg: &Resolved, p: &mut Particles) {
    for id in 0..p.n {
        set_initial(cfg, p, id, id as u32);
    }
}

/// The particles `ids` of the initial state into `p`'s slots 0, 1, … in that order
/// (a domain of a decomposed run builds only its own and its ghosts).
pub fn initialise_ids(cfg: &Resolved, p: &mut Particles, ids: &[u32]) {
    for (slot, &id) in ids.iter().enumerate() {
        set_initial(cfg, p, slot, id);
    }
}

fn set_initial(cfg: &Resolved, p: &mut Particles, slot: usize, id: u32) {
    let (x, v) = initial_of(cfg, id as usize);
    for c in 0..3 {
        p.x[c][slot] = x[c];
        p.v[c][slot] = v[c];
    }
    p.id[slot] = id;
}

/// The initial position and velocity of particle `id`: lattice site
/// i + n(j + n k), displaced and set moving as the scene says, or a file's row.
pub fn initial_of(cfg: &Resolved, id: usize) -> ([f64; 3], [f64; 3]) {
    if let Some(s) = &cfg.initial {
        return (s.x[id], s.v[id]);
    }
    let mut x = lattice_site(cfg.n, cfg.dx, id);
    displace(&cfg.scene.init, cfg.cs, &mut x);
    (x, velocity(&cfg.scene.init, cfg.cs, x))
}

/// Site `id` = i + n(j + n k) of the n³ lattice of spacing dx: ((i + ½)dx, (j + ½)dx,
/// (k + ½)dx).
pub fn lattice_site(n: usize, dx: f64, id: usize) -> [f64; 3] {
    let (i, j, k) = (id % n, (id / n) % n, id / (n * n));
    [i, j, k].map(|c| (c as f64 + 0.5) * dx)
}

/// Lattice displacement that gives the Taylor–Green vortex its pressure field to
/// first order: p = −(ρ0U²/4)(cos 2x + cos 2y) needs δρ/ρ0 = p/(ρ0 c_s²), obtained
/// by ξ = ∇φ with ∇²φ = −δρ/ρ0, i.e. ξ = (U²/(8c_s²)) (sin 2x, sin 2y, 0).
/// Without it the vortex starts out of balance and sheds sound.
pub fn displace(init: &InitCfg, cs: f64, x: &mut [f64; 3]) {
    if let InitCfg::TaylorGreen { amplitude } = *init {
        let a = amplitude * amplitude / (8.0 * cs * cs);
        x[0] += a * (2.0 * x[0]).sin();
        x[1] += a * (2.0 * x[1]).sin();
    }
}

/// The initial velocity at x (a file's velocities are per particle, set by
/// [`initialise`]; zero here).
pub fn velocity(init: &InitCfg, cs: f64, x: [f64; 3]) -> [f64; 3] {
    match *init {
        InitCfg::Lattice | InitCfg::File { .. } => [0.0; 3],
        InitCfg::TaylorGreen { amplitude } => [
            amplitude * x[0].sin() * x[1].cos(),
            -amplitude * x[0].cos() * x[1].sin(),
            0.0,
        ],
        InitCfg::Acoustic { amplitude } => [amplitude * cs * x[0].sin(), 0.0, 0.0],
        InitCfg::Colliding { mach } => {
            let v0 = mach * cs;
            [
                if x[0] < crate::scene::BOX / 2.0 {
                    v0
                } else {
                    -v0
                },
                0.0,
                0.0,
            ]
        }
    }
}
