//! Starting and resuming a run directory: everything between the command line and
//! [`crate::drivers::stream::stream_with`] for `stream --out DIR` and `resume DIR`.
//!
//! Resume, in order: read `scene.toml` and `run.json` and re-resolve the scene (with
//! the pilot's and the Mach pilot's recorded results, never a new pilot); read the
//! checkpoint and refuse it if it is truncated, corrupt, from another program build
//! or from another run (fingerprint); refuse a finished run; check the stats file holds at least the bytes
//! the checkpoint counted, and truncate what lies beyond them (records written after
//! the checkpoint, or a torn last line), saying so; delete snapshots newer than the
//! checkpoint. The continuation then gives the same bytes of statistics as a run that
//! was never stopped.

use crate::drivers::rundir::{scene_text, DirPlan, RunDir, RunDirError, RunSpec};
use crate::drivers::stream::{DirControl, StreamOptions};
use crate::error::SceneError;
use crate::io::checkpoint::{self, CheckpointError, Payload};
use crate::scene::{Resolved, Scene};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LongRunError {
    #[error(transparent)]
    Dir(#[from] RunDirError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("the run directory's scene.toml: {0}")]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Refused(String),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LongRunError + '_ {
    move |source| LongRunError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// A run directory ready to stream into.
pub struct Prepared {
    pub cfg: Resolved,
    pub opts: StreamOptions,
    pub dir: DirControl,
    /// The stats file, positioned at its end, and its length.
    pub stats: File,
    pub offset: u64,
}

/// Creates the directory of a new run and writes its definition.
pub fn start(
    root: &Path,
    force: bool,
    cfg: &Resolved,
    opts: &StreamOptions,
    plan: DirPlan,
    command: &[String],
) -> Result<Prepared, LongRunError> {
    let dir = RunDir::create(root, force)?;
    let spec = RunSpec {
        options: opts.clone(),
        checkpoint: plan.checkpoint,
        snapshot_every: plan.snapshot_every,
        snapshot_formats: plan.snapshot_formats,
        pilot: cfg.pilot.clone(),
        mach_pilot: cfg.mach_pilot.clone(),
        split: plan.split,
    };
    let text = scene_text(&cfg.scene);
    dir.write_definition(&text, &spec, command)?;
    crate::drivers::calibrating::finish(root)?;
    let fingerprint = checkpoint::fingerprint(&text, &spec.identity_text());
    let stats = File::create(dir.stats()).map_err(io(&dir.stats()))?;
    Ok(Prepared {
        cfg: cfg.clone(),
        opts: opts.clone(),
        dir: DirControl {
            dir,
            spec,
            fingerprint,
            resume: None,
            resume_notice: None,
        },
        stats,
        offset: 0,
    })
}

/// Re-resolves a run directory's scene exactly as the run used it.
pub fn resolve(dir: &RunDir) -> Result<(Resolved, RunSpec, String), LongRunError> {
    let (text, spec) = dir.read_definition()?;
    let path = dir.scene();
    let scene = Scene::load(Some(&path.display().to_string()), &[])?;
    let mut cfg = scene.resolve()?;
    if let Some(p) = &spec.pilot {
        cfg = crate::drivers::pilot::apply(&cfg, p);
    }
    if let Some(p) = &spec.mach_pilot {
        cfg = crate::drivers::pilot::apply_mach(&cfg, p);
    }
    Ok((cfg, spec, text))
}

/// Prepares `resume DIR`: checks, truncation and pruning (see the module header).
pub fn resume(
    root: &Path,
    previous: bool,
    allow_build_change: bool,
    threads: usize,
) -> Result<Prepared, LongRunError> {
    let dir = RunDir::open(root)?;
    let (cfg, mut spec, text) = resolve(&dir)?;
    let fingerprint = checkpoint::fingerprint(&text, &spec.identity_text());
    let current = dir.checkpoint();
    let prev = checkpoint::previous_path(&current);
    let path = if previous {
        prev.clone()
    } else {
        current.clone()
    };
    let (header, payload): (checkpoint::Header, Payload) = match checkpoint::read(&path) {
        Ok(x) => x,
        Err(e) => {
            let bad = matches!(
                e,
                CheckpointError::Truncated { .. } | CheckpointError::Corrupt { .. }
            );
            if !previous && bad && checkpoint::read(&prev).is_ok() {
                return Err(LongRunError::Refused(format!(
                    "{e}; the previous checkpoint {} is intact: `sphturb resume {} --previous` continues from it",
                    prev.display(),
                    root.display()
                )));
            }
            if matches!(e, CheckpointError::Missing(_)) && !previous {
                return Err(LongRunError::Refused(format!(
                    "{e}: the run stopped before its first checkpoint; start it again with `sphturb stream ... --out {} --force`",
                    root.display()
                )));
            }
            return Err(e.into());
        }
    };
    checkpoint::check(&path, &header, &fingerprint, allow_build_change)?;
    if header.finished {
        return Err(LongRunError::Refused(format!(
            "the run in {} has finished (step {}, t = {}); nothing to resume — `sphturb report {}` writes its report",
            root.display(),
            header.step,
            header.t,
            root.display()
        )));
    }
    if previous && current.exists() {
        // Keep the abandoned latest checkpoint for inspection, out of the rotation.
        let aside = current.with_extension("abandoned.bin");
        std::fs::rename(&current, &aside).map_err(io(&current))?;
        std::fs::copy(&prev, &current).map_err(io(&current))?;
    }
    // The stats file: at least the checkpoint's bytes; anything beyond is dropped.
    let stats_path = dir.stats();
    let mut stats = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&stats_path)
        .map_err(io(&stats_path))?;
    let len = stats.metadata().map_err(io(&stats_path))?.len();
    let offset = header.stats_offset;
    if len < offset {
        return Err(LongRunError::Refused(format!(
            "{} holds {len} bytes but the checkpoint counted {offset}: records it covers are missing; refusing to resume",
            stats_path.display()
        )));
    }
    let mut notice = None;
    if len > offset {
        let mut tail = Vec::new();
        stats
            .seek(SeekFrom::Start(offset))
            .map_err(io(&stats_path))?;
        stats.read_to_end(&mut tail).map_err(io(&stats_path))?;
        let whole = tail.iter().filter(|&&b| b == b'\n').count();
        let torn = !tail.ends_with(b"\n");
        stats.set_len(offset).map_err(io(&stats_path))?;
        stats.sync_data().map_err(io(&stats_path))?;
        notice = Some(format!(
            "stats.jsonl truncated to the checkpoint's {offset} bytes: dropped {} bytes ({whole} whole record(s){}) written after it",
            len - offset,
            if torn { " and a torn last line" } else { "" }
        ));
    }
    stats.seek(SeekFrom::End(0)).map_err(io(&stats_path))?;
    let pruned = crate::io::snapshot::prune_after(&dir.snapshots(), header.step)
        .map_err(io(&dir.snapshots()))?;
    if pruned > 0 {
        let n = format!("removed {pruned} snapshot(s) newer than the checkpoint");
        notice = Some(match notice {
            Some(s) => format!("{s}; {n}"),
            None => n,
        });
    }
    spec.options.threads = threads;
    let opts = spec.options.clone();
    Ok(Prepared {
        cfg,
        opts,
        dir: DirControl {
            dir,
            spec,
            fingerprint,
            resume: Some(payload),
            resume_notice: notice,
        },
        stats,
        offset,
    })
}
