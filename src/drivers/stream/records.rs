//! The stream's JSON lines: the sink that counts what was written (the offset a
//! checkpoint records), the `stats` records of the stages, and the close of the
//! pipeline that writes their final reports.

use super::options::{history_depth, StreamOptions};
use super::schedule::Reporter;
use crate::pipeline::{Frame, Mode, Pipeline};
use crate::scene::Resolved;
use crate::stats::structure::StructureFunctions;
use serde_json::{json, Value};
use std::io::{self, Write};

pub(super) fn emit(out: &mut dyn Write, v: &Value) -> io::Result<()> {
    let mut line = serde_json::to_vec(v).expect("JSON values serialise");
    line.push(b'\n');
    out.write_all(&line)?;
    out.flush()
}

/// The stats output: counts the bytes written (the offset a checkpoint records) and,
/// for a run directory's file, can make them durable before a checkpoint.
pub struct Sink<'a> {
    w: &'a mut dyn Write,
    written: u64,
    file: Option<std::fs::File>,
}

impl<'a> Sink<'a> {
    pub fn new(w: &'a mut dyn Write) -> Self {
        Sink {
            w,
            written: 0,
            file: None,
        }
    }

    /// A sink over a file already `written` bytes long; `file` is a handle to it
    /// for fsync.
    pub fn for_file(w: &'a mut dyn Write, written: u64, file: std::fs::File) -> Self {
        Sink {
            w,
            written,
            file: Some(file),
        }
    }

    pub fn written(&self) -> u64 {
        self.written
    }

    /// Flushes and (for a file) fsyncs what was written.
    pub fn sync(&mut self) -> io::Result<()> {
        self.w.flush()?;
        match &self.file {
            Some(f) => f.sync_data(),
            None => Ok(()),
        }
    }
}

impl Write for Sink<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let k = self.w.write(buf)?;
        self.written += k as u64;
        Ok(k)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

pub(super) fn stats_records(
    step: u64,
    t: f64,
    is_final: bool,
    reports: Vec<(&'static str, Value)>,
) -> Vec<Value> {
    reports
        .into_iter()
        .map(|(name, r)| json!({"record": "stats", "stage": name, "step": step, "t": t, "final": is_final, "report": r}))
        .collect()
}

/// Pushes one frame; writes the stages' reports when due (every `every` frames, or
/// `every_time` of simulated time, or `every_wall` seconds). Returns the failure, if
/// a stage failed.
pub(super) fn feed(
    pipe: &mut Pipeline,
    frame: Frame,
    opts: &StreamOptions,
    rep: &mut Reporter,
    out: &mut dyn Write,
) -> io::Result<Option<String>> {
    let (step, t) = (frame.step, frame.t);
    if let Err(e) = pipe.push(frame) {
        return Ok(Some(e));
    }
    if rep.due(pipe.frames(), t, opts) {
        match pipe.reports() {
            Ok(r) => {
                for rec in stats_records(step, t, false, r) {
                    emit(out, &rec)?;
                }
            }
            Err(e) => return Ok(Some(e)),
        }
    }
    Ok(None)
}

/// What the stream's summary says of the stages: the frames, each stage's wait and
/// its own time.
pub(super) struct Closed {
    pub frames: u64,
    pub waits: Vec<(&'static str, f64)>,
    pub busy: Vec<(&'static str, f64)>,
}

/// Final reports (whatever stopped the stream), then the error record if any.
pub(super) fn close(
    pipe: Pipeline,
    step: u64,
    t: f64,
    failure: &mut Option<String>,
    out: &mut dyn Write,
) -> io::Result<Closed> {
    close_as(pipe, step, t, true, failure, out)
}

/// Each stage's cost: seconds in `consume` and µs per particle per frame.
pub(super) fn stage_cost_json(busy: &[(&'static str, f64)], frames: u64, n: usize) -> Vec<Value> {
    busy.iter()
        .map(|&(name, s)| {
            json!({
                "stage": name,
                "busy_s": s,
                "us_per_particle_frame": (frames > 0).then(|| s * 1e6 / (frames as f64 * n as f64)),
            })
        })
        .collect()
}

/// As [`close`]; `is_final` false marks the reports of an interrupted run (which a
/// resume replaces).
pub(super) fn close_as(
    pipe: Pipeline,
    step: u64,
    t: f64,
    is_final: bool,
    failure: &mut Option<String>,
    out: &mut dyn Write,
) -> io::Result<Closed> {
    let waits = pipe.waits();
    let busy = pipe.busy();
    let frames = pipe.frames();
    let finals = match pipe.finish() {
        Ok(r) => r,
        Err(e) => {
            failure.get_or_insert(e);
            Vec::new()
        }
    };
    for rec in stats_records(step, t, is_final, finals) {
        emit(out, &rec)?;
    }
    if let Some(e) = failure.as_ref() {
        emit(
            out,
            &json!({"record": "error", "step": step, "t": t, "message": e}),
        )?;
    }
    Ok(Closed {
        frames,
        waits,
        busy,
    })
}

pub(super) fn waits_json(waits: Vec<(&'static str, f64)>) -> Vec<Value> {
    waits
        .into_iter()
        .map(|(n, w)| json!({"stage": n, "wait_s": w}))
        .collect()
}

/// The scene stream's header: the run header extended with the stream's options.
pub(super) fn stream_header(cfg: &Resolved, opts: &StreamOptions) -> Value {
    let history: usize = opts
        .stages
        .iter()
        .filter(|s| s.starts_with("structure"))
        .filter_map(|_| {
            let d = history_depth(&opts.lags, cfg.n_particles, opts.history_depth);
            StructureFunctions::with_depth(opts.lags.clone(), None, d).ok()
        })
        .map(|sf| sf.history_bytes(cfg.n_particles))
        .sum();
    let mut head = crate::drivers::run::header(
        cfg,
        &crate::drivers::run::RunOptions {
            threads: opts.threads,
            ..Default::default()
        },
    );
    let extra = json!({
        "stages": opts.stages,
        "lags_frames": opts.lags_time.is_none().then_some(&opts.lags),
        "lags_time": opts.lags_time,
        "stride_steps": opts.stride,
        "start_time": opts.start,
        "start_auto": opts.start_auto,
        "mode": match opts.mode { Mode::Inline => "inline".to_string(), Mode::Threaded { capacity } => format!("threaded (channel capacity {capacity})") },
        "structure_history_bytes": opts.lags_time.is_none().then_some(history),
        "structure_history_depth": opts.lags_time.is_none().then(|| history_depth(&opts.lags, cfg.n_particles, opts.history_depth)),
    });
    if let (Some(h), Value::Object(e)) = (head.as_object_mut(), extra) {
        h.extend(e);
    }
    head
}
