//! Ensembles: K independent realisations of one scene, one set of statistics
//! (`stream SCENE --ensemble K`, docs/ensembles.md).
//!
//! Member r runs the scene with its own seed ([`member_seed`]: member 0 keeps the
//! scene's, the others a SplitMix64 hash of (seed, r)), its own engine and its own
//! stages. The members step in lock step (a fixed Δt: the scene's, or one probe's
//! for all), and after every step they agree on three bits — a member failed, a
//! stop was asked for, member 0's report schedule says a report is due — by a
//! bitwise OR over the members ([`Link::or_all`]). At a report every member sends its
//! stages' [`Stage::share`](crate::pipeline::Stage::share) to member 0
//! ([`Link::gather`]), which folds them, in member order, into freshly built stages
//! ([`merged_reports`]) and writes one `stats` record per stage — the ensemble's.
//! Only member 0 writes. The merge is `stats/merge.rs`'s: sums add, batch values
//! concatenate (the members are independent, so the errors shrink as 1/√K).
//!
//! Two drivers compose the same [`Member`]: in one process all members step in
//! turn on the caller's thread pool ([`stream_ensemble`]: no member waits on
//! another's threads, and K members cost K times one), or one member per process
//! over a [`Link`] ([`stream_member`]: MPI ranks, feature `mpi`).

use super::control::{write_payload, Control};
use super::gate::Gate;
use super::options::StreamOptions;
use super::records::stream_header;
use super::records::Sink;
use super::records::{emit, stage_cost_json, stats_records, waits_json};
use super::schedule::CheckpointClock;
use super::schedule::Reporter;
use super::stages::build_stages;
use super::StreamEnd;
use crate::drivers::progress::Progress;
use crate::io::checkpoint::{DriverState, MemberState, Payload};
use crate::pipeline::restore_stages;
use crate::pipeline::Pipeline;
use crate::scene::Resolved;
use crate::sph::diagnostics::Diagnostics;
use crate::sph::engine::Simulation;
use serde_json::{json, Value};
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// A member's step failed (instability, a stage's error).
pub const FAILED: u8 = 1;
/// A stop was asked for (SIGINT/SIGTERM).
pub const STOP: u8 = 2;
/// Member 0's schedule: a report is due after this step.
pub const DUE: u8 = 4;

/// How the members of an ensemble talk: collective calls that every member makes
/// in the same order.
pub trait Link {
    /// This member's index, 0 ≤ rank < size; member 0 writes.
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    /// The bitwise OR of every member's `bits`, on every member.
    fn or_all(&mut self, bits: u8) -> Result<u8, String>;
    /// Every member's bytes, in member order, on member 0 (None on the others).
    fn gather(&mut self, mine: Vec<u8>) -> Result<Option<Vec<Vec<u8>>>, String>;
}

/// Member r's seed: the scene's for r = 0, else SplitMix64 of seed + r·γ (γ the
/// golden-ratio increment), so that ensembles of neighbouring seeds do not share
/// members.
pub fn member_seed(seed: u64, r: usize) -> u64 {
    if r == 0 {
        return seed;
    }
    let mut z = seed.wrapping_add((r as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seeds of a K-member ensemble of a scene with seed `seed`.
pub fn member_seeds(seed: u64, k: usize) -> Vec<u64> {
    (0..k).map(|r| member_seed(seed, r)).collect()
}

/// What a member sends member 0 at a report (its stages' shares) and at the end
/// (also its failure and its final diagnostics).
#[derive(serde::Serialize, serde::Deserialize)]
struct MemberMsg {
    shares: Vec<(String, Vec<u8>)>,
    failure: Option<String>,
    /// `Diagnostics` as JSON text (at the end).
    diag: Option<String>,
}

/// The reports of stages built for `cfg` and `opts` into which every member's
/// shares are merged, in member order: the ensemble's reports.
pub fn merged_reports(
    cfg: &Resolved,
    opts: &StreamOptions,
    members: &[Vec<(String, Vec<u8>)>],
) -> Result<Vec<(&'static str, Value)>, String> {
    let mut shells = build_stages(cfg, opts)?;
    for (r, m) in members.iter().enumerate() {
        let names: Vec<&str> = m.iter().map(|(n, _)| n.as_str()).collect();
        let ours: Vec<&str> = shells.iter().map(|s| s.name()).collect();
        if names != ours {
            return Err(format!(
                "member {r} runs stages {names:?}, the ensemble {ours:?}"
            ));
        }
        for (s, (name, bytes)) in shells.iter_mut().zip(m) {
            s.merge(bytes)
                .map_err(|e| format!("stage {name}, member {r}: {e}"))?;
        }
    }
    Ok(shells.iter().map(|s| (s.name(), s.report())).collect())
}

fn encode(m: &MemberMsg) -> Vec<u8> {
    postcard::to_stdvec(m).expect("a member's message serialises")
}

fn decode(all: Vec<Vec<u8>>) -> Result<Vec<MemberMsg>, String> {
    all.iter()
        .enumerate()
        .map(|(r, b)| {
            postcard::from_bytes(b)
                .map_err(|e| format!("member {r}'s message does not decode: {e}"))
        })
        .collect()
}

fn owned(shares: Vec<(&'static str, Vec<u8>)>) -> Vec<(String, Vec<u8>)> {
    shares
        .into_iter()
        .map(|(n, b)| (n.to_string(), b))
        .collect()
}

/// One realisation in an ensemble: its engine, its stages, its gate; member 0
/// also keeps the report schedule.
pub struct Member<'a> {
    cfg: &'a Resolved,
    opts: &'a StreamOptions,
    root: bool,
    sim: Simulation,
    pipe: Pipeline,
    needs: crate::pipeline::Needs,
    rep: Reporter,
    gate: Gate,
    failure: Option<String>,
    max_steps: u64,
}

impl<'a> Member<'a> {
    /// A member running `cfg` (the scene with the member's seed), new or from its
    /// state in a checkpoint.
    pub fn new(
        cfg: &'a Resolved,
        opts: &'a StreamOptions,
        root: bool,
        state: Option<MemberState>,
    ) -> Result<Self, String> {
        let mut stages = build_stages(cfg, opts)?;
        let (sim, driver) = match state {
            Some(st) => {
                let sim = Simulation::restore(cfg, &st.engine)?;
                restore_stages(&mut stages, &st.stages)?;
                (sim, st.driver)
            }
            None => (Simulation::new(cfg), DriverState::default()),
        };
        let mut pipe = Pipeline::new(stages, opts.mode);
        pipe.set_frames(driver.frames);
        let mut rep = Reporter::new(opts);
        rep.next_t = driver.next_report_t;
        Ok(Member {
            cfg,
            opts,
            root,
            sim,
            needs: pipe.needs(),
            pipe,
            rep,
            gate: Gate::new(opts, &driver),
            failure: None,
            max_steps: cfg.scene.time.max_steps.unwrap_or(u64::MAX),
        })
    }

    /// This member's whole state, for a checkpoint (its stages drained).
    fn save(&mut self, next_checkpoint_t: Option<f64>, wall_s: f64) -> Result<MemberState, String> {
        let stages = self.pipe.save()?;
        Ok(MemberState {
            engine: self.sim.save(),
            stages: owned(stages),
            driver: DriverState {
                frames: self.pipe.frames(),
                next_report_t: self.rep.next_t,
                detector: self.gate.detector.state(),
                started: self.gate.started,
                next_checkpoint_t,
                wall_s,
                snapshots: 0,
            },
        })
    }

    /// Whether the run has steps left (the same for every member: one fixed Δt).
    pub fn running(&self) -> bool {
        self.sim.t < self.cfg.t_end && self.sim.step < self.max_steps
    }

    /// One step and its frame; the bits this member contributes. Member 0's gate
    /// notices go to `out`; the others' are dropped.
    fn advance(&mut self, stop: Option<&AtomicBool>, out: &mut dyn Write) -> io::Result<u8> {
        let mut bits = 0;
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            bits |= STOP;
        }
        if let Err(u) = self.sim.step() {
            self.failure = Some(u.to_string());
            return Ok(bits | FAILED);
        }
        let mut quiet = io::sink();
        let w: &mut dyn Write = if self.root { out } else { &mut quiet };
        if self.sim.step.is_multiple_of(self.opts.stride)
            && self.gate.admit(&self.sim, self.cfg, w)?
        {
            if self.root && self.rep.due(self.pipe.frames() + 1, self.sim.t, self.opts) {
                bits |= DUE;
            }
            let mut frame = self.pipe.take_frame();
            frame.fill_from_sim(&self.sim, self.needs);
            if let Err(e) = self.pipe.push(frame) {
                self.failure = Some(e);
                bits |= FAILED;
            }
        }
        Ok(bits)
    }

    /// What this member sends member 0: its shares; at the end also its failure
    /// and final diagnostics.
    fn message(&mut self, end: bool) -> MemberMsg {
        let shares = match self.pipe.shares() {
            Ok(s) => owned(s),
            Err(e) => {
                self.failure.get_or_insert(e);
                Vec::new()
            }
        };
        MemberMsg {
            shares,
            failure: if end { self.failure.clone() } else { None },
            diag: end
                .then(|| serde_json::to_string(&Diagnostics::of(&self.sim)).expect("serialise")),
        }
    }
}

/// Member 0's merged report: its own diagnostics, then one stats record per stage
/// over every member (`members` in member order).
fn write_report(
    base: &Resolved,
    opts: &StreamOptions,
    root: &Member,
    members: &[MemberMsg],
    is_final: bool,
    out: &mut dyn Write,
) -> io::Result<()> {
    let (step, t) = (root.sim.step, root.sim.t);
    if !is_final {
        let mut d = serde_json::to_value(Diagnostics::of(&root.sim)).expect("serialise");
        d["member"] = json!(0);
        emit(out, &d)?;
    }
    if members.iter().any(|m| m.shares.is_empty()) {
        return Ok(());
    }
    let shares: Vec<Vec<(String, Vec<u8>)>> = members.iter().map(|m| m.shares.clone()).collect();
    match merged_reports(base, opts, &shares) {
        Ok(r) => {
            for mut rec in stats_records(step, t, is_final, r) {
                rec["members"] = json!(members.len());
                emit(out, &rec)?;
            }
            Ok(())
        }
        Err(e) => emit(
            out,
            &json!({"record": "error", "step": step, "t": t, "message": format!("the ensemble's statistics do not merge: {e}")}),
        ),
    }
}

fn header(base: &Resolved, opts: &StreamOptions, k: usize) -> Value {
    let mut head = stream_header(base, opts);
    head["ensemble"] = json!({
        "members": k,
        "seeds": member_seeds(base.scene.seed, k),
        "seed_rule": "member 0: the scene's seed; member r: SplitMix64(seed + r·0x9E3779B97F4A7C15)",
        "merge": "sums over every member's frames; batch values concatenated (independent members: errors shrink as 1/√K)",
    });
    head
}

/// How an ensemble's stream ends: stopped on request or not, when it started, the
/// step it resumed from.
struct Ending {
    interrupted: bool,
    wall: Instant,
    resumed_at: Option<u64>,
}

/// The final merged reports, each member's failure and the summary (member 0);
/// how the ensemble ended.
fn write_close(
    base: &Resolved,
    opts: &StreamOptions,
    root: Member,
    members: &[MemberMsg],
    how: Ending,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let Ending {
        interrupted,
        wall,
        resumed_at,
    } = how;
    write_report(base, opts, &root, members, !interrupted, out)?;
    let Member { sim, pipe, .. } = root;
    let (waits, busy, frames) = (pipe.waits(), pipe.busy(), pipe.frames());
    let _ = pipe.finish();
    let mut first_failure = None;
    for (r, m) in members.iter().enumerate() {
        if let Some(e) = &m.failure {
            first_failure.get_or_insert_with(|| format!("member {r}: {e}"));
            emit(
                out,
                &json!({"record": "error", "member": r, "step": sim.step, "t": sim.t, "message": e}),
            )?;
        }
    }
    let secs = wall.elapsed().as_secs_f64();
    let status = match (&first_failure, interrupted) {
        (Some(_), _) => "failed",
        (None, true) => "interrupted",
        _ => "completed",
    };
    let finals: Vec<Value> = members
        .iter()
        .map(|m| {
            m.diag
                .as_deref()
                .and_then(|d| serde_json::from_str(d).ok())
                .unwrap_or(Value::Null)
        })
        .collect();
    let k = members.len();
    let mut summary = json!({
            "record": "summary",
            "status": status,
            "members": k,
            "steps": sim.step,
            "frames": frames,
            "t": sim.t,
            "wall_s": secs,
            "particle_steps_per_s": (sim.step - resumed_at.unwrap_or(0)) as f64 * (k * base.n_particles) as f64 / secs,
            "stage_wait_s_member0": waits_json(waits),
            "stage_cost_member0": stage_cost_json(&busy, frames, base.n_particles),
            "final": finals.first().cloned().unwrap_or(Value::Null),
            "final_members": finals,
            "share_bytes_per_member": members.first().map(|m| m.shares.iter().map(|(_, b)| b.len()).sum::<usize>()),
    });
    if let Some(s) = resumed_at {
        summary["resumed_from_step"] = json!(s);
    }
    emit(out, &summary)?;
    Ok(match (first_failure, interrupted) {
        (Some(e), _) => StreamEnd::Failed(e),
        (None, true) => StreamEnd::Interrupted {
            step: sim.step,
            t: sim.t,
        },
        _ => StreamEnd::Completed,
    })
}

/// Each member's scene: `base` with the member's seed.
pub fn member_scenes(base: &Resolved, k: usize) -> Vec<Resolved> {
    member_seeds(base.scene.seed, k)
        .into_iter()
        .map(|s| {
            let mut c = base.clone();
            c.scene.seed = s;
            c
        })
        .collect()
}

/// Every member's state as one checkpoint payload (member 0's in the main fields).
fn payload(members: &mut [Member], next_t: Option<f64>, wall_s: f64) -> Result<Payload, String> {
    let mut states = Vec::with_capacity(members.len());
    for m in members.iter_mut() {
        states.push(m.save(next_t, wall_s)?);
    }
    let first = states.remove(0);
    Ok(Payload {
        engine: first.engine,
        stages: first.stages,
        driver: first.driver,
        members: states,
    })
}

/// A K-member ensemble in this process: after each step of member 0 every other
/// member takes the same step, on the caller's thread pool; member 0 writes to
/// `out`. Each member is bit for bit the single run of its seed. With a run
/// directory in `ctl`, checkpoints hold every member (on the run's schedule, on
/// SIGINT/SIGTERM and at the end) and a resume continues all of them.
pub fn stream_ensemble(
    base: &Resolved,
    opts: &StreamOptions,
    k: usize,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let cfgs = member_scenes(base, k);
    let resume = ctl.dir.as_mut().and_then(|d| d.resume.take());
    let prior_wall_s = resume.as_ref().map_or(0.0, |p| p.driver.wall_s);
    let next_checkpoint_t = resume.as_ref().and_then(|p| p.driver.next_checkpoint_t);
    let mut states: Vec<Option<MemberState>> = match resume {
        Some(p) => {
            if p.members.len() + 1 != k {
                return Ok(StreamEnd::Failed(format!(
                    "cannot resume: the checkpoint holds {} members, the run has {k}",
                    p.members.len() + 1
                )));
            }
            std::iter::once(MemberState {
                engine: p.engine,
                stages: p.stages,
                driver: p.driver,
            })
            .chain(p.members)
            .map(Some)
            .collect()
        }
        None => (0..k).map(|_| None).collect(),
    };
    let resumed = states[0].is_some();
    let mut members = Vec::with_capacity(k);
    for (r, c) in cfgs.iter().enumerate() {
        match Member::new(c, opts, r == 0, states[r].take()) {
            Ok(m) => members.push(m),
            Err(e) => return Ok(StreamEnd::Failed(format!("member {r}: {e}"))),
        }
    }
    let resumed_at = resumed.then_some(members[0].sim.step);
    match resumed_at {
        Some(step) => {
            let mut msg = format!(
                "resumed all {k} members from the checkpoint at step {step}, t = {}",
                members[0].sim.t
            );
            if let Some(n) = ctl.dir.as_ref().and_then(|d| d.resume_notice.as_ref()) {
                msg.push_str(&format!("; {n}"));
            }
            emit(
                out,
                &json!({"record": "notice", "message": msg, "step": step, "t": members[0].sim.t}),
            )?
        }
        None => emit(out, &header(base, opts, k))?,
    }
    let mut ckpt = ctl
        .dir
        .as_ref()
        .map(|d| CheckpointClock::new(&d.spec.checkpoint, next_checkpoint_t));
    let progress = Progress::new(
        ctl.progress,
        base.t_end,
        members[0].sim.t,
        base.scene.time.max_steps,
    );
    let stop = ctl.stop.clone();
    let mut interrupted = false;
    let mut checkpointed_at = None;
    let walls = |w: &Instant| prior_wall_s + w.elapsed().as_secs_f64();
    while members[0].running() {
        let mut all = 0;
        for m in members.iter_mut() {
            all |= m.advance(stop.as_deref(), out)?;
        }
        let (step, t, dt) = (
            members[0].sim.step,
            members[0].sim.t,
            members[0].sim.last_dt,
        );
        progress.update(step, t, dt, None);
        if all & DUE != 0 {
            let msgs: Vec<MemberMsg> = members.iter_mut().map(|m| m.message(false)).collect();
            write_report(base, opts, &members[0], &msgs, false, out)?;
        }
        if all & FAILED != 0 {
            break;
        }
        if let (Some(d), Some(c)) = (&ctl.dir, ckpt.as_mut()) {
            if c.due(step, t) {
                let p = payload(&mut members, c.next_t, walls(&wall)).map_err(io::Error::other)?;
                match write_payload(step, t, p, d, out, false) {
                    Ok(()) => checkpointed_at = Some(step),
                    Err(e) => emit(
                        out,
                        &json!({"record": "notice", "message": format!("{e}; the previous checkpoint is kept and the run goes on"), "step": step}),
                    )?,
                }
            }
        }
        if all & STOP != 0 {
            interrupted = true;
            break;
        }
    }
    progress.finish();
    let (step, t) = (members[0].sim.step, members[0].sim.t);
    let next_t = ckpt.as_ref().and_then(|c| c.next_t);
    if interrupted && checkpointed_at != Some(step) {
        if let Some(d) = &ctl.dir {
            let p = payload(&mut members, next_t, walls(&wall)).map_err(io::Error::other)?;
            if let Err(e) = write_payload(step, t, p, d, out, false) {
                emit(
                    out,
                    &json!({"record": "error", "step": step, "t": t, "message": e}),
                )?;
            }
        }
    }
    // The finished checkpoint's states, taken before the close consumes member 0.
    let finished = match (&ctl.dir, interrupted) {
        (Some(_), false) => payload(&mut members, next_t, walls(&wall)).ok(),
        _ => None,
    };
    let msgs: Vec<MemberMsg> = members.iter_mut().map(|m| m.message(true)).collect();
    let root = members.swap_remove(0);
    drop(members);
    let how = Ending {
        interrupted,
        wall,
        resumed_at,
    };
    let end = write_close(base, opts, root, &msgs, how, out)?;
    if let (Some(d), Some(p)) = (&ctl.dir, finished) {
        if let Err(e) = write_payload(step, t, p, d, out, true) {
            eprintln!("sphturb: the final checkpoint: {e}");
        }
    }
    if interrupted {
        if let Some(d) = &ctl.dir {
            eprintln!(
                "sphturb: interrupted at step {step}; continue with `sphturb resume {}`",
                d.dir.root.display()
            );
        }
    }
    Ok(end)
}

/// One member of an ensemble whose members are processes (MPI ranks): the same
/// loop as [`stream_ensemble`], the bits and the shares over `link`. `cfg` is this
/// member's scene ([`member_scenes`]); only member 0 writes to `out`.
pub fn stream_member(
    base: &Resolved,
    cfg: &Resolved,
    opts: &StreamOptions,
    link: &mut dyn Link,
    stop: Option<&AtomicBool>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let root = link.rank() == 0;
    let mut me = match Member::new(cfg, opts, root, None) {
        Ok(m) => m,
        Err(e) => return Ok(StreamEnd::Failed(e)),
    };
    if root {
        emit(out, &header(base, opts, link.size()))?;
    }
    let mut interrupted = false;
    let gather = |link: &mut dyn Link, m: &MemberMsg| -> io::Result<Option<Vec<MemberMsg>>> {
        match link.gather(encode(m)).map_err(io::Error::other)? {
            Some(all) => Ok(Some(decode(all).map_err(io::Error::other)?)),
            None => Ok(None),
        }
    };
    while me.running() {
        let bits = me.advance(stop, out)?;
        let all = link.or_all(bits).map_err(io::Error::other)?;
        if all & DUE != 0 {
            let msg = me.message(false);
            if let Some(msgs) = gather(link, &msg)? {
                write_report(base, opts, &me, &msgs, false, out)?;
            }
        }
        if all & FAILED != 0 {
            me.failure
                .get_or_insert_with(|| "another ensemble member failed".into());
            break;
        }
        if all & STOP != 0 {
            interrupted = true;
            break;
        }
    }
    let msg = me.message(true);
    match gather(link, &msg)? {
        Some(msgs) => {
            let how = Ending {
                interrupted,
                wall,
                resumed_at: None,
            };
            write_close(base, opts, me, &msgs, how, out)
        }
        None => Ok(match me.failure {
            Some(e) => StreamEnd::Failed(e),
            None if interrupted => StreamEnd::Interrupted {
                step: me.sim.step,
                t: me.sim.t,
            },
            None => StreamEnd::Completed,
        }),
    }
}
