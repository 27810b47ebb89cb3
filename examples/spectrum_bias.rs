//! The spectrum estimators' bias on a run's own particle positions. A synthetic,
//! band-limited velocity field with known shell sums (every integer wavevector of the
//! shells 1 ≤ k ≤ k_max, random phases and polarisations) is sampled at the positions
//! and volumes (m/ρ) of a run directory's latest checkpoint, and both estimators of
//! the spectrum stage (the M4′ deposit and the normalised SPH interpolation divided by
//! its lattice transfer, stats/spectrum.rs) are compared with the exact shell sums.
//!
//! The field's shell sums are the run's own: its final interpolated E_shell for
//! 1 ≤ k ≤ k_r (the resolved range's end, n/6), continued beyond at the run's resolved
//! slope — the flow as measured, had its spectrum kept falling. What the estimators
//! then show beyond k_r is their own floor on these positions: where it reaches the
//! measured spectrum, the measured shells are the estimator's, not the flow's; the
//! measured shells less that floor are printed as `measured_minus_floor` (a model: the
//! synthetic field is independent of the positions, the flow's velocities are not).
//! `SLOPE` instead gives a plain E(k) = 0.02 k^(−SLOPE). One JSON line:
//!
//! ```sh
//! cargo run --release --example spectrum_bias -- DIR [SLOPE] [K_MAX] [SEED]
//! ```

use anyhow::{Context, Result};
use sphturb::drivers::{longrun, rundir::RunDir};
use sphturb::sph::engine::Simulation;
use sphturb::stats::spectrum::{resolved_range, Spectrum};
use std::path::Path;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .context("usage: spectrum_bias RUN_DIRECTORY [SLOPE] [K_MAX] [SEED]")?;
    let slope: Option<f64> = match args.next().as_deref() {
        None | Some("own") => None,
        Some(s) => Some(s.parse().context("SLOPE: a number or `own`")?),
    };
    let rd = RunDir::open(Path::new(&dir))?;
    let (cfg, _, _) = longrun::resolve(&rd)?;
    let k_max: usize = args
        .next()
        .map_or(Ok(cfg.n * 3 / 8), |s| s.parse())
        .context("K_MAX")?;
    if k_max < 1 || k_max > cfg.n / 2 {
        anyhow::bail!(
            "invalid K_MAX: {k_max}; allowed 1 ≤ K_MAX ≤ n/2 = {} (the grid's Nyquist shell)",
            cfg.n / 2
        );
    }
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse()).context("SEED")?;
    let (header, payload) = sphturb::io::checkpoint::read(&rd.checkpoint())?;
    let sim = Simulation::restore(&cfg, &payload.engine).map_err(anyhow::Error::msg)?;
    let x = &sim.p.x;
    let vol: Vec<f64> = sim.p.rho.iter().map(|r| sim.p.mass / r).collect();
    let (shells, source) = match slope {
        Some(sl) => (
            (0..=k_max)
                .map(|k| {
                    if k == 0 {
                        0.0
                    } else {
                        0.02 * (k as f64).powf(-sl)
                    }
                })
                .collect(),
            serde_json::json!({"slope": sl}),
        ),
        None => own_shells(&rd, cfg.n, k_max)?,
    };
    let v = sphturb::stats::synthetic_field::sample(x, &shells, cfg.l, seed);
    let exact = &shells;
    let mut s = Spectrum::new(cfg.n, cfg.l, 1, (2.0, cfg.n as f64 / 3.0))
        .map_err(anyhow::Error::msg)?
        .with_resolved_fit(resolved_range(cfg.n))
        .map_err(anyhow::Error::msg)?
        .with_interpolation(cfg.n)
        .map_err(anyhow::Error::msg)?;
    s.deposit(x, &v, &vol);
    s.analyse_grid();
    s.analyse_interpolated(x, &v, &vol)
        .map_err(anyhow::Error::msg)?;
    let interp = s.interpolated_shell_sum().expect("with interpolation");
    let deposit = s.shell_sum();
    let ratio = |e: &[f64]| -> Vec<Option<f64>> {
        (0..=k_max)
            .map(|k| {
                let r = e.get(k).copied().unwrap_or(f64::NAN) / exact[k];
                (k >= 1 && r.is_finite()).then_some(r)
            })
            .collect()
    };
    // The floor (interpolated − exact) taken off the run's own measured shells, when
    // the field is the run's (`own`): the measured spectrum less the estimator's floor.
    let measured_minus_floor: Option<Vec<Option<f64>>> = source["measured"].as_array().map(|m| {
        (0..=k_max)
            .map(|k| {
                let mk = m.get(k).and_then(|e| e.as_f64())?;
                let floor = interp.get(k).copied().filter(|e| e.is_finite())? - exact[k];
                (k >= 1).then_some(mk - floor)
            })
            .collect()
    });
    let line = serde_json::json!({
        "dir": dir,
        "t": header.t,
        "n": cfg.n,
        "field": {"shells": source, "k_max": k_max, "seed": seed},
        "volume_sum_over_box": vol.iter().sum::<f64>() / cfg.l.powi(3),
        "exact": &exact[..=k_max],
        "interpolated_over_exact": ratio(&interp),
        "deposit_over_exact": ratio(&deposit),
        "interpolated": &interp[..=k_max],
        "measured_minus_floor": measured_minus_floor,
    });
    println!("{line}");
    Ok(())
}

/// The run's final interpolated E_shell for 1 ≤ k ≤ k_r (the end of its resolved fit
/// range), continued as E(k_r) (k/k_r)^slope_resolved to k_max; and what they were.
fn own_shells(rd: &RunDir, n: usize, k_max: usize) -> Result<(Vec<f64>, serde_json::Value)> {
    let text = std::fs::read_to_string(rd.stats())?;
    let report = text
        .lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["record"] == "stats" && v["stage"] == "spectrum" && v["final"] == true)
        .context("no final spectrum report in stats.jsonl (stream with --stages spectrum)")?;
    let it = &report["report"]["interpolated"];
    let measured: Vec<f64> = it["E_shell"]
        .as_array()
        .context("interpolated.E_shell")?
        .iter()
        .map(|e| e.as_f64().unwrap_or(f64::NAN))
        .collect();
    let slope = it["slope_resolved"]
        .as_f64()
        .context("interpolated.slope_resolved")?;
    let k_r = resolved_range(n)
        .context("no resolved range below 18³")?
        .1
        .floor() as usize;
    let shells = (0..=k_max)
        .map(|k| match k {
            0 => 0.0,
            k if k <= k_r => measured[k],
            k => measured[k_r] * (k as f64 / k_r as f64).powf(slope),
        })
        .collect();
    Ok((
        shells,
        serde_json::json!({"measured_to": k_r, "slope_beyond": slope, "measured": &measured[..=k_max.min(measured.len() - 1)]}),
    ))
}
