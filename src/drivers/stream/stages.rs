//! The stages a stream runs, built by name from the command line's options, and
//! which frame fields each needs.

use super::options::{history_depth, StreamOptions};
use crate::pipeline::{Needs, Stage};
use crate::scene::Resolved;
use crate::stats::acceleration::AccelerationStats;
use crate::stats::density::DensityStats;
use crate::stats::global::GlobalStats;
use crate::stats::spectrum::Spectrum;
use crate::stats::structure::StructureFunctions;
use crate::stats::structure_time::TimeBinnedStructure;

/// What the stages need to know about the source of the frames.
#[derive(Clone, Debug)]
pub struct StageContext {
    /// Particles per side (default spectrum grid).
    pub n_side: usize,
    pub n_particles: usize,
    pub l: f64,
    pub nu: Option<f64>,
    pub eps0: Option<f64>,
    /// The frames are evenly spaced in time with a fixed Δt.
    pub fixed_dt: bool,
}

impl StageContext {
    pub fn of(cfg: &Resolved) -> StageContext {
        StageContext {
            n_side: cfg.n,
            n_particles: cfg.n_particles,
            l: cfg.l,
            nu: cfg.nu,
            eps0: cfg.forcing.map(|(fc, fr)| fc + fr),
            fixed_dt: cfg.scene.time.fixed_dt.is_some(),
        }
    }
}

/// Builds one requested stage; errors name the offending option.
pub fn build_stage(
    name: &str,
    ctx: &StageContext,
    opts: &StreamOptions,
) -> Result<Box<dyn Stage>, String> {
    let tau_eta = match (ctx.nu, ctx.eps0) {
        (Some(nu), Some(e)) if nu > 0.0 => Some((nu / e).sqrt()),
        _ => None,
    };
    Ok(match name {
        "structure" | "structure-unforced" => {
            let unforced = name == "structure-unforced";
            if let Some(lt) = &opts.lags_time {
                let mut sf = match &lt.first_spacings {
                    Some(m) => {
                        TimeBinnedStructure::at_first_spacings(m.clone(), lt.tolerance, tau_eta)?
                    }
                    None => TimeBinnedStructure::new(lt.taus.clone(), lt.tolerance, tau_eta)?,
                };
                if unforced {
                    sf.set_unforced();
                }
                sf.set_batch(opts.batch);
                return Ok(Box::new(sf));
            }
            if !ctx.fixed_dt {
                return Err(format!("stage `{name}` needs a fixed time step for lags in frames: set time.fixed_dt, or give the lags in time with --lags-time (binned by the frames' actual time differences)"));
            }
            let d = history_depth(&opts.lags, ctx.n_particles, opts.history_depth);
            let mut sf = StructureFunctions::with_depth(opts.lags.clone(), tau_eta, d)?;
            if unforced {
                sf.set_unforced();
            }
            sf.set_batch(opts.batch);
            Box::new(sf)
        }
        "acceleration" => Box::new(AccelerationStats::new(opts.batch)),
        "density" => Box::new(DensityStats::with_batch(opts.batch)),
        "global" => Box::new(GlobalStats::new(ctx.l, ctx.nu, ctx.eps0, opts.batch, 5 * opts.batch)),
        "spectrum" => Box::new(Spectrum::new(
            opts.spectrum_grid.unwrap_or(ctx.n_side),
            ctx.l,
            opts.spectrum_every,
            opts.spectrum_fit.unwrap_or((2.0, (ctx.n_side as f64 / 3.0).max(3.0))),
        )?
        .with_resolved_fit(crate::stats::spectrum::resolved_range(ctx.n_side))?
        .with_interpolation(ctx.n_side)?),
        other => {
            return Err(format!(
                "invalid value for `--stages`: {other}; allowed: global, structure, structure-unforced, acceleration, density, spectrum"
            ))
        }
    })
}

/// Builds the requested stages for a scene.
pub fn build_stages(cfg: &Resolved, opts: &StreamOptions) -> Result<Vec<Box<dyn Stage>>, String> {
    let ctx = StageContext::of(cfg);
    opts.stages
        .iter()
        .map(|s| build_stage(s, &ctx, opts))
        .collect()
}

/// Which frame fields a stage cannot do without.
pub fn required(stage: &str) -> Needs {
    let mut n = Needs::default();
    match stage {
        "structure" => n.velocity = true,
        "structure-unforced" => {
            n.velocity = true;
            n.forcing = true;
        }
        "acceleration" => n.acceleration = true,
        "density" => n.density = true,
        "spectrum" => {
            n.velocity = true;
            n.density = true;
            n.position = true;
        }
        "global" => n.globals = true,
        _ => {}
    }
    n
}
