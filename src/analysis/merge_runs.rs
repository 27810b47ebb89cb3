//! `sphturb merge DIR DIR …`: the statistics of finished run directories of one
//! scene with different seeds, merged as one ensemble (docs/ensembles.md).
//!
//! Each run's final checkpoint holds its stages' states (an ensemble's, those of
//! every member). They are restored into stages built as the run built them, and their shares (`Stage::share`) are
//! merged, in the order the directories are given, into fresh stages — exactly what
//! `stream --ensemble K` does at its end with members of the same seeds (tested bit
//! for bit). The runs must agree in everything but the seed: the scene (seed
//! aside, with the same calibrated c_s and Δt) and the stream's options.

use crate::drivers::longrun::{self, LongRunError};
use crate::drivers::rundir::RunDir;
use crate::drivers::stream::{build_stages, member_scenes, merged_reports};
use crate::io::checkpoint;
use crate::pipeline::restore_stages;
use serde_json::{json, Value};
use std::path::Path;

/// The merged `stats` records (one per stage, `final`, with `members`, `runs` and
/// `seeds`) of the finished runs in `dirs`.
pub fn merge_runs(dirs: &[&Path]) -> Result<Vec<Value>, LongRunError> {
    if dirs.is_empty() {
        return Err(LongRunError::Refused(
            "merge needs at least one run directory".into(),
        ));
    }
    let mut first = None;
    let mut seeds = Vec::new();
    let mut shares = Vec::new();
    let (mut step, mut t) = (0, 0.0);
    for &root in dirs {
        let dir = RunDir::open(root)?;
        let (cfg, spec, _) = longrun::resolve(&dir)?;
        let (header, payload) = checkpoint::read(&dir.checkpoint())?;
        if !header.finished {
            return Err(LongRunError::Refused(format!(
                "{}: the run has not finished (its last checkpoint is at step {}, t = {}): `sphturb resume {}` first",
                root.display(),
                header.step,
                header.t,
                root.display()
            )));
        }
        // An ensemble's run directory holds every member: each is merged.
        let k = payload.members.len() + 1;
        let scenes = member_scenes(&cfg, k);
        let states =
            std::iter::once(&payload.stages).chain(payload.members.iter().map(|m| &m.stages));
        for (member_cfg, saved) in scenes.iter().zip(states) {
            let mut stages =
                build_stages(member_cfg, &spec.options).map_err(LongRunError::Refused)?;
            restore_stages(&mut stages, saved)
                .map_err(|e| LongRunError::Refused(format!("{}: {e}", root.display())))?;
            let seed = member_cfg.scene.seed;
            if seeds.contains(&seed) {
                return Err(LongRunError::Refused(format!(
                    "{}: seed {seed} is already in the ensemble; runs of the same seed are not independent",
                    root.display()
                )));
            }
            seeds.push(seed);
            shares.push(
                stages
                    .iter()
                    .map(|s| (s.name().to_string(), s.share()))
                    .collect::<Vec<_>>(),
            );
        }
        let mut plain = spec.options.clone();
        plain.ensemble = None;
        let identity = identity(&cfg, &plain);
        match &first {
            None => {
                first = Some((cfg, spec.options, identity, root));
                (step, t) = (header.step, header.t);
            }
            Some((_, _, id0, root0)) => {
                if *id0 != identity {
                    return Err(LongRunError::Refused(format!(
                        "{} and {} differ in more than the seed (scene, calibrated c_s, Δt or stream options): they are not members of one ensemble",
                        root0.display(),
                        root.display()
                    )));
                }
            }
        }
    }
    let (cfg, mut opts, _, _) = first.expect("at least one run");
    opts.ensemble = None;
    let views: Vec<&[(String, Vec<u8>)]> = shares.iter().map(|m| &m[..]).collect();
    let reports = merged_reports(&cfg, &opts, &views).map_err(LongRunError::Refused)?;
    let runs: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    Ok(reports
        .into_iter()
        .map(|(name, r)| {
            json!({"record": "stats", "stage": name, "step": step, "t": t, "final": true,
                   "members": seeds.len(), "runs": runs, "seeds": seeds, "report": r})
        })
        .collect())
}

/// What members of one ensemble share: the resolved scene without its seed, the
/// reference sound speed and fixed Δt, and the stream options that change results.
fn identity(cfg: &crate::scene::Resolved, opts: &crate::drivers::stream::StreamOptions) -> String {
    let mut scene = cfg.scene.clone();
    scene.seed = 0;
    let mut o = opts.clone();
    o.threads = 0;
    o.mode = crate::pipeline::Mode::Inline;
    format!(
        "{}|{}|{}|{:?}",
        serde_json::to_string(&scene).expect("scene serialises"),
        serde_json::to_string(&o).expect("options serialise"),
        cfg.cs.to_bits(),
        cfg.scene.time.fixed_dt.map(f64::to_bits)
    )
}
