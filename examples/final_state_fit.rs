//! The large-scale measures of a run directory's latest checkpoint (its final state
//! once the run has ended): the share of Σ|v|² beyond least-squares fits of the Fourier
//! modes |k| ≤ 3 and |k| ≤ 6 (`sph/large_scale_fit.rs`, the measures issue 13 quotes
//! for Phantom: 0.17 and 0.04 at 32³) and the particle-noise measures
//! (`sph/particle_noise.rs`), as one JSON line. For runs streamed before the global
//! stage sampled the |k| ≤ 6 fit, or to read any checkpoint's state:
//!
//! ```sh
//! cargo run --release --example final_state_fit -- DIR
//! ```

use anyhow::{Context, Result};
use sphturb::drivers::{longrun, rundir::RunDir};
use sphturb::sph::engine::Simulation;
use sphturb::sph::large_scale_fit::residual_share;
use std::path::Path;

fn main() -> Result<()> {
    let dir = std::env::args()
        .nth(1)
        .context("usage: final_state_fit RUN_DIRECTORY")?;
    let rd = RunDir::open(Path::new(&dir))?;
    let (cfg, _, _) = longrun::resolve(&rd)?;
    let (header, payload) = sphturb::io::checkpoint::read(&rd.checkpoint())?;
    let sim = Simulation::restore(&cfg, &payload.engine).map_err(anyhow::Error::msg)?;
    let noise = sim.particle_noise();
    let line = serde_json::json!({
        "dir": dir,
        "step": header.step,
        "t": header.t,
        "finished": header.finished,
        "n": cfg.n,
        "residual_beyond_k3": residual_share(&sim.p.x, &sim.p.v, cfg.l, 3),
        "residual_beyond_k6": residual_share(&sim.p.x, &sim.p.v, cfg.l, 6),
        "noise_fraction": noise.noise_fraction,
        "close_pair_ratio": noise.close_pair_ratio,
    });
    println!("{line}");
    Ok(())
}
