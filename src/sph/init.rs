//! Initial conditions (paper Sec. IV): particles on a cubic lattice with spacing
//! Δx = L/n at positions (i + ½)Δx, and a velocity field chosen by the scene:
//! at rest, a 2D Taylor–Green vortex extruded in z, a standing acoustic wave, or two
//! streams colliding along x (the shock test); or a state read from files
//! (`scene/initial_file.rs`), copied as it is.
//! The permanent id of a particle is its lattice index i + n(j + n k) (a file's:
//! its row).

use super::state::Particles;
use crate::scene::{InitCfg, Resolved};

/// Lattice positions and the initial velocity field.
pub fn initialise(cfg: &Resolved, p: &mut Particles) {
    if let Some(s) = &cfg.initial {
        for (k, (x, v)) in s.x.iter().zip(&s.v).enumerate() {
            for c in 0..3 {
                p.x[c][k] = x[c];
                p.v[c][k] = v[c];
            }
            p.id[k] = k as u32;
        }
        return;
    }
    let n = cfg.n;
    let dx = cfg.dx;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let id = i + n * (j + n * k);
                let mut x = [
                    (i as f64 + 0.5) * dx,
                    (j as f64 + 0.5) * dx,
                    (k as f64 + 0.5) * dx,
                ];
                displace(&cfg.scene.init, cfg.cs, &mut x);
                for c in 0..3 {
                    p.x[c][id] = x[c];
                }
                let v = velocity(&cfg.scene.init, cfg.cs, x);
                for c in 0..3 {
                    p.v[c][id] = v[c];
                }
                p.id[id] = id as u32;
            }
        }
    }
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
