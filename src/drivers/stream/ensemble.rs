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

use super::gate::Gate;
use super::options::StreamOptions;
use super::records::stream_header;
use super::records::{emit, stage_cost_json, stats_records, waits_json};
use super::schedule::Reporter;
use super::stages::build_stages;
use super::StreamEnd;
use crate::io::checkpoint::DriverState;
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
    /// Member `rank` of an ensemble of `base`: the scene with the member's seed.
    pub fn new(cfg: &'a Resolved, opts: &'a StreamOptions, root: bool) -> Result<Self, String> {
        let pipe = Pipeline::new(build_stages(cfg, opts)?, opts.mode);
        Ok(Member {
            cfg,
            opts,
            root,
            sim: Simulation::new(cfg),
            needs: pipe.needs(),
            pipe,
            rep: Reporter::new(opts),
            gate: Gate::new(opts, &DriverState::default()),
            failure: None,
            max_steps: cfg.scene.time.max_steps.unwrap_or(u64::MAX),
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

/// The final merged reports, each member's failure and the summary (member 0);
/// how the ensemble ended.
fn write_close(
    base: &Resolved,
    opts: &StreamOptions,
    root: Member,
    members: &[MemberMsg],
    interrupted: bool,
    wall: Instant,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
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
    emit(
        out,
        &json!({
            "record": "summary",
            "status": status,
            "members": k,
            "steps": sim.step,
            "frames": frames,
            "t": sim.t,
            "wall_s": secs,
            "particle_steps_per_s": sim.step as f64 * (k * base.n_particles) as f64 / secs,
            "stage_wait_s_member0": waits_json(waits),
            "stage_cost_member0": stage_cost_json(&busy, frames, base.n_particles),
            "final": finals.first().cloned().unwrap_or(Value::Null),
            "final_members": finals,
        }),
    )?;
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

/// A K-member ensemble in this process: after each step of member 0 every other
/// member takes the same step, on the caller's thread pool; member 0 writes to
/// `out`. Each member is bit for bit the single run of its seed.
pub fn stream_ensemble(
    base: &Resolved,
    opts: &StreamOptions,
    k: usize,
    stop: Option<&AtomicBool>,
    out: &mut dyn Write,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let cfgs = member_scenes(base, k);
    let mut members = Vec::with_capacity(k);
    for (r, c) in cfgs.iter().enumerate() {
        match Member::new(c, opts, r == 0) {
            Ok(m) => members.push(m),
            Err(e) => return Ok(StreamEnd::Failed(e)),
        }
    }
    emit(out, &header(base, opts, k))?;
    let mut interrupted = false;
    while members[0].running() {
        let mut all = 0;
        for m in members.iter_mut() {
            all |= m.advance(stop, out)?;
        }
        if all & DUE != 0 {
            let msgs: Vec<MemberMsg> = members.iter_mut().map(|m| m.message(false)).collect();
            write_report(base, opts, &members[0], &msgs, false, out)?;
        }
        if all & FAILED != 0 {
            break;
        }
        if all & STOP != 0 {
            interrupted = true;
            break;
        }
    }
    let msgs: Vec<MemberMsg> = members.iter_mut().map(|m| m.message(true)).collect();
    let root = members.swap_remove(0);
    drop(members);
    write_close(base, opts, root, &msgs, interrupted, wall, out)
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
    let mut me = match Member::new(cfg, opts, root) {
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
        Some(msgs) => write_close(base, opts, me, &msgs, interrupted, wall, out),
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
