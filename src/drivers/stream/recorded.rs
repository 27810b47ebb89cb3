//! `stream --from DIR`: recorded frames through the same stages; stages whose inputs
//! the recording lacks are skipped with a notice.

use super::options::StreamOptions;
use super::records::{close, emit, feed, stage_cost_json, waits_json};
use super::schedule::Reporter;
use super::stages::{build_stage, required, StageContext};
use super::StreamEnd;
use crate::buildinfo::build_info;
use crate::io::recorded::Recorded;
use crate::pipeline::Pipeline;
use serde_json::json;
use std::io::{self, Write};
use std::time::Instant;

/// Streams recorded frames (`--from DIR`) through the stages. Stages whose inputs
/// the recording lacks are skipped with a `notice` record (and a line on stderr).
pub fn stream_recorded(
    rec: &mut Recorded,
    opts: &StreamOptions,
    cs: Option<f64>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    match stream_recorded_inner(rec, opts, cs, out) {
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(StreamEnd::OutputClosed),
        r => r,
    }
}

fn stream_recorded_inner(
    rec: &mut Recorded,
    opts: &StreamOptions,
    cs: Option<f64>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let have = rec.provides();
    let ctx = StageContext {
        n_side: (rec.n as f64).cbrt().round() as usize,
        n_particles: rec.n,
        l: crate::scene::BOX,
        nu: None,
        eps0: None,
        fixed_dt: rec.evenly_spaced(),
    };
    if !ctx.fixed_dt
        && opts.lags_time.is_none()
        && opts.stages.iter().any(|s| s.starts_with("structure"))
    {
        let (k, dev) = rec.spacing_deviation().unwrap_or((0, 0.0));
        return Ok(StreamEnd::BadInput(format!(
            "t.npy: the times are not evenly spaced (frame {k}: its step differs from the first step by {:.3e} relative); stage `structure` needs evenly spaced frames for lags in frames (within 1e-9 relative); give the lags in time with --lags-time (binned by the actual time differences), drop the stage with --stages, or resample the recording",
            dev
        )));
    }
    let mut stages = Vec::new();
    let mut used = Vec::new();
    let mut notices = Vec::new();
    for name in &opts.stages {
        let r = required(name);
        let missing = (r.acceleration && !have.acceleration)
            || (r.forcing && !have.forcing)
            || (r.density && !have.density)
            || (r.position && !have.position)
            || (r.globals && !have.globals);
        if missing {
            let what = match name.as_str() {
                "structure-unforced" => "forcing (not in recordings)",
                "acceleration" => "a.npy",
                "density" => "rho.npy",
                "spectrum" => "x.npy and rho.npy",
                "global" => "the engine's global diagnostics (not in recordings)",
                _ => "its inputs",
            };
            notices.push(format!("stage {name} skipped: the recording has no {what}"));
            continue;
        }
        match build_stage(name, &ctx, opts) {
            Ok(s) => {
                stages.push(s);
                used.push(name.clone());
            }
            Err(e) => return Ok(StreamEnd::Failed(e)),
        }
    }
    emit(
        out,
        &json!({
            "record": "header",
            "source": "recorded",
            "n_particles": rec.n,
            "frames_recorded": rec.t.len(),
            "stages": used,
            "lags_frames": opts.lags_time.is_none().then_some(&opts.lags),
            "lags_time": opts.lags_time,
            "stride_frames": opts.stride,
            "start_time": opts.start,
            "build": build_info(),
        }),
    )?;
    for n in &notices {
        eprintln!("sphturb: {n}");
        emit(out, &json!({"record": "notice", "message": n}))?;
    }
    let mut pipe = Pipeline::new(stages, opts.mode);
    let needs = pipe.needs();
    let mut failure = None;
    let mut bad_input = None;
    let mut rep = Reporter::new(opts);
    let (mut step, mut t) = (0, 0.0);
    for k in 0..rec.t.len() {
        if rec.t[k] < opts.start || !(k as u64).is_multiple_of(opts.stride) {
            continue;
        }
        let frame = match rec.frame(k, needs, cs.unwrap_or(0.0)) {
            Ok(f) => f,
            Err(e) => {
                bad_input = Some(e.to_string());
                failure = Some(e.to_string());
                break;
            }
        };
        (step, t) = (frame.step, frame.t);
        if let Some(e) = feed(&mut pipe, frame, opts, &mut rep, out)? {
            failure = Some(e);
            break;
        }
    }
    let c = close(pipe, step, t, &mut failure, out)?;
    emit(
        out,
        &json!({
            "record": "summary",
            "status": if failure.is_some() { "failed" } else { "completed" },
            "frames": c.frames,
            "wall_s": wall.elapsed().as_secs_f64(),
            "stage_wait_s": waits_json(c.waits),
            "stage_cost": stage_cost_json(&c.busy, c.frames, rec.n),
        }),
    )?;
    Ok(match (bad_input, failure) {
        (Some(e), _) => StreamEnd::BadInput(e),
        (None, Some(e)) => StreamEnd::Failed(e),
        (None, None) => StreamEnd::Completed,
    })
}
