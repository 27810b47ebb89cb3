//! `sphturb merge DIR DIR …`: the statistics of finished run directories of one
//! scene with different seeds, combined in one of two ways (docs/ensembles.md).
//!
//! * **Pooled** (the default): one ensemble. Each run's final checkpoint holds its
//!   stages' states (an ensemble's, those of every member). They are restored into
//!   stages built as the run built them, and their shares (`Stage::share`) are merged,
//!   in the order the directories are given, into fresh stages — exactly what
//!   `stream --ensemble K` does at its end with members of the same seeds (tested bit
//!   for bit). The runs must agree in everything but the seed: the scene (seed aside,
//!   with the same calibrated c_s and Δt) and the stream's options.
//! * **Side by side** (`--scatter`): runs that calibrated themselves — each its own
//!   Mach pilot, so its own c_s and Δt — are separate experiments at one target:
//!   pooling their frames would mix flows of different sound speeds, but each run's
//!   headline values (`Stage::headlines`) are that run's own. The output is the
//!   `member_scatter` block alone (each run's value, their mean, sd, sd/√K, min and
//!   max; `stats/member_scatter.rs`) with every run's c_s and Δt beside it. The runs
//!   must agree in the scene but for the seed, c_s and the fixed Δt, and in the
//!   stream's options.

use crate::drivers::longrun::{self, LongRunError};
use crate::drivers::rundir::RunDir;
use crate::drivers::stream::{build_stages, member_scenes, merged_reports, StreamOptions};
use crate::io::checkpoint;
use crate::pipeline::{restore_stages, Stage};
use crate::scene::Resolved;
use crate::stats::member_scatter::member_scatter;
use serde_json::{json, Value};
use std::path::Path;

/// How `sphturb merge` combines the runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MergeMode {
    /// One ensemble: the runs' accumulators merged (same scene, c_s and Δt).
    Pooled,
    /// Each run's own headline values side by side (c_s and Δt may differ).
    SideBySide,
}

/// One member of the combination: its seed, scene and restored stages.
struct Member {
    seed: u64,
    cfg: Resolved,
    stages: Vec<Box<dyn Stage>>,
}

/// The first run's scene, options, identity and directory, against which the others
/// are checked.
struct Reference<'a> {
    cfg: Resolved,
    opts: StreamOptions,
    identity: String,
    root: &'a Path,
}

/// The combined `stats` records (one per stage, `final`, with `members`, `runs`,
/// `seeds` and `mode`) of the finished runs in `dirs`.
pub fn merge_runs(dirs: &[&Path], mode: MergeMode) -> Result<Vec<Value>, LongRunError> {
    if dirs.is_empty() {
        return Err(LongRunError::Refused(
            "merge needs at least one run directory".into(),
        ));
    }
    let mut first: Option<Reference> = None;
    let mut members: Vec<Member> = Vec::new();
    let (mut step, mut t) = (0, 0.0);
    for &root in dirs {
        let (cfg, opts, (s, tt)) = read_run(root, &mut members)?;
        let identity = identity(&cfg, &opts, mode);
        match &first {
            None => {
                (step, t) = (s, tt);
                first = Some(Reference {
                    cfg,
                    opts,
                    identity,
                    root,
                });
            }
            Some(r) if r.identity != identity => {
                let what = match mode {
                    MergeMode::Pooled => "differ in more than the seed (scene, calibrated c_s, Δt or stream options): they are not members of one ensemble (`--scatter` compares runs whose c_s or Δt differ)",
                    MergeMode::SideBySide => "differ in more than the seed, c_s and Δt (scene or stream options): they are not runs of one experiment",
                };
                return Err(LongRunError::Refused(format!(
                    "{} and {} {what}",
                    r.root.display(),
                    root.display()
                )));
            }
            Some(_) => {}
        }
    }
    let Reference { cfg, opts, .. } = first.expect("at least one run");
    let runs: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    let seeds: Vec<u64> = members.iter().map(|m| m.seed).collect();
    let reports = match mode {
        MergeMode::Pooled => pooled(&cfg, &opts, &members)?,
        MergeMode::SideBySide => side_by_side(&members),
    };
    let mode_name = match mode {
        MergeMode::Pooled => "pooled",
        MergeMode::SideBySide => "side-by-side",
    };
    Ok(reports
        .into_iter()
        .map(|(name, r)| {
            json!({"record": "stats", "stage": name, "step": step, "t": t, "final": true,
                   "mode": mode_name, "members": seeds.len(), "runs": runs, "seeds": seeds,
                   "report": r})
        })
        .collect())
}

/// Opens one finished run directory, appends its members (an ensemble's directory
/// holds several) with their stages restored, and returns its scene, its options
/// (without the ensemble size) and its last (step, t).
fn read_run(
    root: &Path,
    members: &mut Vec<Member>,
) -> Result<(Resolved, StreamOptions, (u64, f64)), LongRunError> {
    let refused = |e: String| LongRunError::Refused(format!("{}: {e}", root.display()));
    let dir = RunDir::open(root)?;
    let (cfg, spec, _) = longrun::resolve(&dir)?;
    let (header, payload) = checkpoint::read(&dir.checkpoint())?;
    if !header.finished {
        return Err(refused(format!(
            "the run has not finished (its last checkpoint is at step {}, t = {}): `sphturb resume {}` first",
            header.step,
            header.t,
            root.display()
        )));
    }
    let k = payload.members.len() + 1;
    let states = std::iter::once(&payload.stages).chain(payload.members.iter().map(|m| &m.stages));
    for (member_cfg, saved) in member_scenes(&cfg, k).into_iter().zip(states) {
        let mut stages = build_stages(&member_cfg, &spec.options).map_err(refused)?;
        restore_stages(&mut stages, saved).map_err(refused)?;
        let seed = member_cfg.scene.seed;
        if members.iter().any(|m| m.seed == seed) {
            return Err(refused(format!(
                "seed {seed} is already in the ensemble; runs of the same seed are not independent"
            )));
        }
        members.push(Member {
            seed,
            cfg: member_cfg,
            stages,
        });
    }
    let mut opts = spec.options.clone();
    opts.ensemble = None;
    Ok((cfg, opts, (header.step, header.t)))
}

/// The members' accumulators merged into fresh stages (with `member_scatter`).
fn pooled(
    cfg: &Resolved,
    opts: &StreamOptions,
    members: &[Member],
) -> Result<Vec<(&'static str, Value)>, LongRunError> {
    let shares: Vec<Vec<(String, Vec<u8>)>> = members
        .iter()
        .map(|m| {
            m.stages
                .iter()
                .map(|s| (s.name().to_string(), s.share()))
                .collect()
        })
        .collect();
    let views: Vec<&[(String, Vec<u8>)]> = shares.iter().map(|m| &m[..]).collect();
    merged_reports(cfg, opts, &views).map_err(LongRunError::Refused)
}

/// For every stage with headlines, the members' own values side by side (no pooled
/// value), and each member's c_s and Δt.
fn side_by_side(members: &[Member]) -> Vec<(&'static str, Value)> {
    let calibration: Vec<Value> = members
        .iter()
        .map(|m| json!({"seed": m.seed, "cs": m.cfg.cs, "fixed_dt": m.cfg.scene.time.fixed_dt}))
        .collect();
    let Some(first) = members.first() else {
        return Vec::new();
    };
    first
        .stages
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.headlines().is_empty())
        .map(|(i, s)| {
            let own: Vec<Value> = members.iter().map(|m| m.stages[i].report()).collect();
            let block = member_scatter(s.headlines(), &Value::Null, &own);
            (
                s.name(),
                json!({"member_scatter": block, "calibration": calibration}),
            )
        })
        .collect()
}

/// What the runs must share: the resolved scene without its seed, and the stream
/// options that change results; pooled members also the reference sound speed and
/// the fixed Δt.
fn identity(cfg: &Resolved, opts: &StreamOptions, mode: MergeMode) -> String {
    let mut scene = cfg.scene.clone();
    scene.seed = 0;
    let calibration = match mode {
        MergeMode::Pooled => format!(
            "{}|{:?}",
            cfg.cs.to_bits(),
            scene.time.fixed_dt.map(f64::to_bits)
        ),
        MergeMode::SideBySide => {
            scene.time.fixed_dt = None;
            String::new()
        }
    };
    let mut o = opts.clone();
    o.threads = 0;
    o.mode = crate::pipeline::Mode::Inline;
    format!(
        "{}|{}|{calibration}",
        serde_json::to_string(&scene).expect("scene serialises"),
        serde_json::to_string(&o).expect("options serialise"),
    )
}
