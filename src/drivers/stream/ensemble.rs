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
//! One loop ([`stream_member`]) drives the [`Member`]s wherever they live: each process
//! steps its own in turn on the caller's thread pool (no member waits on another's
//! threads, and K members cost K times one), and the processes meet over a [`Link`]:
//! in one process the trivial [`Solo`] ([`stream_ensemble`]), over MPI ranks K/R
//! members each (feature `mpi`). With a run directory (member 0's
//! process holds it) member 0's checkpoint clock adds a bit to the step's OR, every
//! process sends its members' states to member 0's, which writes one checkpoint; a
//! resume scatters them back, so a directory resumes in one process or over any R
//! that divides K.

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
/// Member 0's checkpoint clock: every member's state is saved after this step.
pub const CHECKPOINT: u8 = 8;

/// How the members of an ensemble talk: collective calls that every member makes
/// in the same order.
pub trait Link {
    /// This member's index, 0 ≤ rank < size; member 0 writes.
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    /// The bitwise OR of every member's `bits`, on every member.
    fn or_all(&mut self, bits: u8) -> Result<u8, String>;
    /// Every process's bytes, in process order, on process 0 (None on the others).
    fn gather(&mut self, mine: Vec<u8>) -> Result<Option<Vec<Vec<u8>>>, String>;
    /// Process 0's `parts` (one per process, `Some` there, `None` elsewhere): each
    /// process's own part.
    fn scatter(&mut self, parts: Option<Vec<Vec<u8>>>) -> Result<Vec<u8>, String>;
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
    members: &[&[(String, Vec<u8>)]],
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
        for (s, (name, bytes)) in shells.iter_mut().zip(m.iter()) {
            s.merge(bytes)
                .map_err(|e| format!("stage {name}, member {r}: {e}"))?;
        }
    }
    let mut reports: Vec<(&'static str, Value)> =
        shells.iter().map(|s| (s.name(), s.report())).collect();
    if members.len() >= 2 {
        add_member_scatter(cfg, opts, members, &shells, &mut reports)?;
    }
    Ok(reports)
}

/// Puts a `member_scatter` block (`stats/member_scatter.rs`) into the merged report of
/// every stage with headlines: each member's share reported alone, in fresh stages.
fn add_member_scatter(
    cfg: &Resolved,
    opts: &StreamOptions,
    members: &[&[(String, Vec<u8>)]],
    shells: &[Box<dyn crate::pipeline::Stage>],
    reports: &mut [(&'static str, Value)],
) -> Result<(), String> {
    let mut own: Vec<Vec<Value>> = vec![Vec::with_capacity(members.len()); shells.len()];
    for m in members {
        let mut fresh = build_stages(cfg, opts)?;
        for (i, (s, (_, bytes))) in fresh.iter_mut().zip(m.iter()).enumerate() {
            if shells[i].headlines().is_empty() {
                continue;
            }
            s.merge(bytes)?;
            own[i].push(s.report());
        }
    }
    for ((shell, (_, merged)), own) in shells.iter().zip(reports.iter_mut()).zip(&own) {
        let heads = shell.headlines();
        if !heads.is_empty() {
            merged["member_scatter"] =
                crate::stats::member_scatter::member_scatter(heads, merged, own);
        }
    }
    Ok(())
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
        let mut sim = sim;
        // One c_s schedule for every member: the ensemble feeds the control.
        sim.shared_mach = true;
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

    /// One step of the engine (the Mach control left to the ensemble); the bits
    /// this member contributes.
    fn step(&mut self, stop: Option<&AtomicBool>) -> u8 {
        let mut bits = 0;
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            bits |= STOP;
        }
        if let Err(u) = self.sim.step() {
            self.failure = Some(u.to_string());
            bits |= FAILED;
        }
        bits
    }

    /// The step's frame (after the shared Mach control); the bits it contributes.
    /// Member 0's gate notices go to `out`; the others' are dropped.
    fn frame(&mut self, out: &mut dyn Write) -> io::Result<u8> {
        let mut bits = 0;
        if self.failure.is_some() {
            return Ok(bits);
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
    let shares: Vec<&[(String, Vec<u8>)]> = members.iter().map(|m| &m.shares[..]).collect();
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
    if base.mach_control().is_some() {
        head["ensemble"]["mach_control"] =
            json!("shared: one c_s schedule for every member, fed the members' mean v'^2");
    }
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

/// The members of one ensemble that this process holds, and where they sit in it.
struct Locals<'a> {
    members: Vec<Member<'a>>,
}

impl Locals<'_> {
    fn running(&self) -> bool {
        self.members[0].running()
    }

    fn clock(&self) -> (u64, f64, f64) {
        let s = &self.members[0].sim;
        (s.step, s.t, s.last_dt)
    }

    /// The members' states, encoded for member 0's process.
    fn states(&mut self, next_t: Option<f64>, wall_s: f64) -> Result<Vec<u8>, String> {
        let mut v = Vec::with_capacity(self.members.len());
        for m in self.members.iter_mut() {
            v.push(m.save(next_t, wall_s)?);
        }
        Ok(postcard::to_stdvec(&v).expect("member states serialise"))
    }

    fn messages(&mut self, end: bool) -> Vec<u8> {
        let v: Vec<MemberMsg> = self.members.iter_mut().map(|m| m.message(end)).collect();
        postcard::to_stdvec(&v).expect("a member's message serialises")
    }
}

/// The Mach control of every member fed the members' mean v′² (summed in member
/// order on member 0's process and sent back), while it is active — the same steps
/// for all, as the members step in lock step on one Δt. The mean of one member is
/// its own v′²: an ensemble of one is the single run.
fn share_mach(link: &mut dyn Link, locals: &mut Locals, k: usize) -> io::Result<()> {
    let mine: Option<Vec<f64>> = locals.members.iter_mut().map(|m| m.sim.mach_v2()).collect();
    let Some(mine) = mine else {
        return Ok(());
    };
    let parts = link
        .gather(postcard::to_stdvec(&mine).expect("f64s serialise"))
        .map_err(io::Error::other)?;
    let sums = parts
        .map(|p| -> Result<Vec<Vec<u8>>, String> {
            let all: Vec<f64> = flatten(p, "v′²")?;
            let mean = all.iter().fold(0.0, |a, &b| a + b) / k as f64;
            let b = postcard::to_stdvec(&mean).expect("f64 serialises");
            Ok(vec![b; link.size()])
        })
        .transpose()
        .map_err(io::Error::other)?;
    let mean: f64 = postcard::from_bytes(&link.scatter(sums).map_err(io::Error::other)?)
        .map_err(|e| io::Error::other(format!("the ensemble's v′² does not decode: {e}")))?;
    for m in locals.members.iter_mut() {
        m.sim.apply_shared_mach(mean);
    }
    Ok(())
}

/// Every process's part, in process order, flattened (member order).
fn flatten<T: serde::de::DeserializeOwned>(
    parts: Vec<Vec<u8>>,
    what: &str,
) -> Result<Vec<T>, String> {
    let mut all = Vec::new();
    for (r, b) in parts.iter().enumerate() {
        let v: Vec<T> = postcard::from_bytes(b)
            .map_err(|e| format!("process {r}'s {what} do not decode: {e}"))?;
        all.extend(v);
    }
    Ok(all)
}

/// The gathered member states as one checkpoint payload (member 0's in the main fields).
fn payload(mut states: Vec<MemberState>) -> Payload {
    let first = states.remove(0);
    Payload {
        engine: first.engine,
        stages: first.stages,
        driver: first.driver,
        members: states,
    }
}

/// A checkpoint of every member: each process's states to member 0's, which writes.
fn checkpoint_all(
    link: &mut dyn Link,
    locals: &mut Locals,
    ctl: &Control,
    next_t: Option<f64>,
    wall_s: f64,
    finished: bool,
    out: &mut Sink,
) -> io::Result<Result<(), String>> {
    let mine = locals.states(next_t, wall_s).map_err(io::Error::other)?;
    let Some(parts) = link.gather(mine).map_err(io::Error::other)? else {
        return Ok(Ok(()));
    };
    let states: Vec<MemberState> = flatten(parts, "member states").map_err(io::Error::other)?;
    let (step, t, _) = locals.clock();
    let d = ctl
        .dir
        .as_ref()
        .expect("member 0's process holds the run directory");
    Ok(write_payload(step, t, payload(states), d, out, finished))
}

/// Each process's members' states from member 0's process: `Some` per member when
/// resuming, `None` when starting; an error (on every process) when the checkpoint
/// does not fit the ensemble.
fn distribute_states(
    link: &mut dyn Link,
    ctl: &mut Control,
    k: usize,
    per: usize,
) -> io::Result<Result<Vec<Option<MemberState>>, String>> {
    type Part = Result<Option<Vec<MemberState>>, String>;
    let parts: Option<Vec<Vec<u8>>> = (link.rank() == 0).then(|| {
        let resume = ctl.dir.as_mut().and_then(|d| d.resume.take());
        let split: Vec<Part> = match resume {
            None => (0..link.size()).map(|_| Ok(None)).collect(),
            Some(p) if p.members.len() + 1 != k => {
                let e = format!(
                    "cannot resume: the checkpoint holds {} members, the run has {k}",
                    p.members.len() + 1
                );
                (0..link.size()).map(|_| Err(e.clone())).collect()
            }
            Some(p) => {
                let mut all: Vec<MemberState> = std::iter::once(MemberState {
                    engine: p.engine,
                    stages: p.stages,
                    driver: p.driver,
                })
                .chain(p.members)
                .collect();
                let mut split = Vec::new();
                while !all.is_empty() {
                    let rest = all.split_off(per.min(all.len()));
                    split.push(Ok(Some(std::mem::replace(&mut all, rest))));
                }
                split
            }
        };
        split
            .iter()
            .map(|x| postcard::to_stdvec(x).expect("member states serialise"))
            .collect()
    });
    let mine = link.scatter(parts).map_err(io::Error::other)?;
    let part: Part = postcard::from_bytes(&mine)
        .map_err(|e| io::Error::other(format!("the members' states do not decode: {e}")))?;
    Ok(part.map(|o| match o {
        Some(v) => v.into_iter().map(Some).collect(),
        None => (0..per).map(|_| None).collect(),
    }))
}

/// The ensemble loop, wherever its members live: this process steps its `per`
/// members (k/size of them, members rank·per … rank·per + per − 1) in turn on
/// the caller's thread pool, the processes agree on the step's bits over `link`
/// (and add member 0's checkpoint clock), and at reports, checkpoints and the end
/// every process sends its members' shares or states to member 0's, which writes.
/// In one process (`link` = [`Solo`]) every member is local; over MPI each rank
/// holds k/R. The run directory (`ctl.dir`) lives with member 0's process.
pub fn stream_member(
    base: &Resolved,
    opts: &StreamOptions,
    k: usize,
    link: &mut dyn Link,
    ctl: &mut Control,
    out: &mut Sink,
) -> io::Result<StreamEnd> {
    let wall = Instant::now();
    let (rank, size) = (link.rank(), link.size());
    if !k.is_multiple_of(size) {
        return Ok(StreamEnd::Failed(format!(
            "an ensemble of {k} members cannot be split evenly over {size} processes"
        )));
    }
    let per = k / size;
    let root = rank == 0;
    // Every process agrees whether there are checkpoints (the directory is member 0's).
    let checkpoints = link
        .or_all(ctl.dir.is_some() as u8)
        .map_err(io::Error::other)?
        != 0;
    let prior_wall_s = ctl
        .dir
        .as_ref()
        .and_then(|d| d.resume.as_ref())
        .map_or(0.0, |p| p.driver.wall_s);
    let next_checkpoint_t = ctl
        .dir
        .as_ref()
        .and_then(|d| d.resume.as_ref())
        .and_then(|p| p.driver.next_checkpoint_t);
    let states = match distribute_states(link, ctl, k, per)? {
        Ok(s) => s,
        Err(e) => return Ok(StreamEnd::Failed(e)),
    };
    let resumed = states[0].is_some();
    let cfgs = member_scenes(base, k);
    let mut built = Ok(Vec::with_capacity(per));
    for (i, st) in states.into_iter().enumerate() {
        let r = rank * per + i;
        if let Ok(v) = built.as_mut() {
            match Member::new(&cfgs[r], opts, r == 0, st) {
                Ok(m) => v.push(m),
                Err(e) => built = Err(format!("member {r}: {e}")),
            }
        }
    }
    let all = link
        .or_all(if built.is_err() { FAILED } else { 0 })
        .map_err(io::Error::other)?;
    let members = match built {
        Ok(v) if all & FAILED == 0 => v,
        Ok(_) => {
            return Ok(StreamEnd::Failed(
                "another ensemble member failed to start".into(),
            ))
        }
        Err(e) => return Ok(StreamEnd::Failed(e)),
    };
    let mut locals = Locals { members };
    let resumed_at = resumed.then_some(locals.clock().0);
    if root {
        match resumed_at {
            Some(step) => {
                let t = locals.clock().1;
                let mut msg =
                    format!("resumed all {k} members from the checkpoint at step {step}, t = {t}");
                if let Some(n) = ctl.dir.as_ref().and_then(|d| d.resume_notice.as_ref()) {
                    msg.push_str(&format!("; {n}"));
                }
                emit(
                    out,
                    &json!({"record": "notice", "message": msg, "step": step, "t": t}),
                )?
            }
            None => emit(out, &header(base, opts, k))?,
        }
    }
    let mut ckpt = ctl
        .dir
        .as_ref()
        .map(|d| CheckpointClock::new(&d.spec.checkpoint, next_checkpoint_t));
    let progress = Progress::new(
        root && ctl.progress,
        base.t_end,
        locals.clock().1,
        base.scene.time.max_steps,
    );
    let stop = ctl.stop.clone();
    let mut interrupted = false;
    let mut others_failed = false;
    let mut checkpointed_at = None;
    let walls = |w: &Instant| prior_wall_s + w.elapsed().as_secs_f64();
    let gather_msgs = |link: &mut dyn Link,
                       locals: &mut Locals,
                       end: bool|
     -> io::Result<Option<Vec<MemberMsg>>> {
        match link
            .gather(locals.messages(end))
            .map_err(io::Error::other)?
        {
            Some(parts) => Ok(Some(flatten(parts, "messages").map_err(io::Error::other)?)),
            None => Ok(None),
        }
    };
    while locals.running() {
        let mut bits = 0;
        for m in locals.members.iter_mut() {
            bits |= m.step(stop.as_deref());
        }
        share_mach(link, &mut locals, k)?;
        for m in locals.members.iter_mut() {
            bits |= m.frame(out)?;
        }
        let (step, t, dt) = locals.clock();
        if let Some(c) = ckpt.as_mut() {
            if c.due(step, t) {
                bits |= CHECKPOINT;
            }
        }
        let all = link.or_all(bits).map_err(io::Error::other)?;
        progress.update(step, t, dt, None);
        if all & DUE != 0 {
            if let Some(msgs) = gather_msgs(link, &mut locals, false)? {
                write_report(base, opts, &locals.members[0], &msgs, false, out)?;
            }
        }
        if all & FAILED != 0 {
            others_failed = true;
            break;
        }
        if all & CHECKPOINT != 0 {
            let next_t = ckpt.as_ref().and_then(|c| c.next_t);
            match checkpoint_all(link, &mut locals, ctl, next_t, walls(&wall), false, out)? {
                Ok(()) => checkpointed_at = Some(step),
                Err(e) => emit(
                    out,
                    &json!({"record": "notice", "message": format!("{e}; the previous checkpoint is kept and the run goes on"), "step": step}),
                )?,
            }
        }
        if all & STOP != 0 {
            interrupted = true;
            break;
        }
    }
    progress.finish();
    let (step, t, _) = locals.clock();
    let next_t = ckpt.as_ref().and_then(|c| c.next_t);
    // Every process knows whether member 0 checkpointed at this step.
    let fresh = link
        .or_all((checkpointed_at == Some(step)) as u8)
        .map_err(io::Error::other)?
        != 0;
    if checkpoints && interrupted && !fresh {
        if let Err(e) = checkpoint_all(link, &mut locals, ctl, next_t, walls(&wall), false, out)? {
            emit(
                out,
                &json!({"record": "error", "step": step, "t": t, "message": e}),
            )?;
        }
    }
    // The finished checkpoint's states, taken before the close consumes member 0.
    let finished = if checkpoints && !interrupted {
        let mine = locals
            .states(next_t, walls(&wall))
            .map_err(io::Error::other)?;
        link.gather(mine)
            .map_err(io::Error::other)?
            .map(|parts| flatten::<MemberState>(parts, "member states"))
            .transpose()
            .map_err(io::Error::other)?
    } else {
        None
    };
    let msgs = gather_msgs(link, &mut locals, true)?;
    let me = locals.members.swap_remove(0);
    drop(locals);
    let end = match msgs {
        Some(msgs) => {
            let how = Ending {
                interrupted,
                wall,
                resumed_at,
            };
            write_close(base, opts, me, &msgs, how, out)?
        }
        None => match me.failure {
            Some(e) => StreamEnd::Failed(e),
            None if others_failed => StreamEnd::Failed("another ensemble member failed".into()),
            None if interrupted => StreamEnd::Interrupted { step, t },
            None => StreamEnd::Completed,
        },
    };
    if let (Some(d), Some(states)) = (&ctl.dir, finished) {
        if let Err(e) = write_payload(step, t, payload(states), d, out, true) {
            eprintln!("sphturb: the final checkpoint: {e}");
        }
    }
    if interrupted && root {
        if let Some(d) = &ctl.dir {
            eprintln!(
                "sphturb: interrupted at step {step}; continue with `sphturb resume {}`",
                d.dir.root.display()
            );
        }
    }
    Ok(end)
}

/// The [`Link`] of an ensemble held whole by one process.
pub struct Solo;

impl Link for Solo {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn or_all(&mut self, bits: u8) -> Result<u8, String> {
        Ok(bits)
    }
    fn gather(&mut self, mine: Vec<u8>) -> Result<Option<Vec<Vec<u8>>>, String> {
        Ok(Some(vec![mine]))
    }
    fn scatter(&mut self, parts: Option<Vec<Vec<u8>>>) -> Result<Vec<u8>, String> {
        parts
            .and_then(|mut p| (p.len() == 1).then(|| p.remove(0)))
            .ok_or_else(|| "a process alone scatters one part to itself".to_string())
    }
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
    stream_member(base, opts, k, &mut Solo, ctl, out)
}
