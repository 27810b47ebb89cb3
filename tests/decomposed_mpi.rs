//! One run's box split over MPI ranks (feature `mpi`; `.ci/run` runs this file):
//! `mpirun -n 2 sphturb run SCENE` writes the diagnostics of `sphturb run SCENE
//! --domains 2` (the same algorithm in one process) bit for bit, and those of the
//! undecomposed run to round-off; `stream` likewise, into a run directory whose
//! checkpoints resume bit for bit over two ranks or in one process; what it cannot
//! do is refused on every rank.
#![cfg(feature = "mpi")]

mod common;

use common::mpirun;
use serde_json::Value;

/// `common::decomposition_scene` (16³, forced, viscous, Cullen–Dehnen AV, from a
/// Taylor–Green start), 60 adaptive steps with a diagnostics record every 10.
fn scene() -> String {
    common::decomposition_scene().replace("end = 100.0", "end = 100.0\nmax_steps = 60")
        + "[output]\nevery_steps = 10\n"
}

/// `text` as the scene file NAME in its own scratch directory: (its guard, the path).
fn scene_file(name: &str, text: &str) -> (common::Scratch, String) {
    let dir = common::Scratch::dir(&format!("dd-{name}"));
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    (dir, p.display().to_string())
}

fn records<'a>(lines: &'a [Value], kind: &str) -> Vec<&'a Value> {
    lines.iter().filter(|l| l["record"] == kind).collect()
}

/// The largest relative difference over the numbers of two diag records.
fn worst(a: &Value, b: &Value) -> f64 {
    let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
    let mut m: f64 = 0.0;
    for (k, x) in a {
        if let (Some(x), Some(y)) = (x.as_f64(), b[k].as_f64()) {
            let scale = x.abs().max(y.abs());
            if scale > 1e-9 {
                m = m.max((x - y).abs() / scale);
            }
        }
    }
    m
}

#[test]
fn two_ranks_write_the_in_process_decomposition_bit_for_bit() {
    let (_scene_dir, sc) = scene_file("dd.toml", &scene());
    let (code, mpi, err) = mpirun(2, &["run", &sc, "--threads", "1"]);
    assert_eq!(code, Some(0), "{err}");
    let run = |args: &[&str]| {
        let (code, lines, err) = common::sphturb_json(args);
        assert_eq!(code, Some(0), "{err}");
        lines
    };
    let local = run(&["run", &sc, "--domains", "2", "--threads", "1"]);
    let whole = run(&["run", &sc, "--threads", "1"]);
    let (dm, dl, dw) = (
        records(&mpi, "diag"),
        records(&local, "diag"),
        records(&whole, "diag"),
    );
    assert_eq!(dm.len(), 7, "diag records at steps 0, 10, …, 60");
    assert_eq!(dm, dl, "mpirun -n 2 against --domains 2");
    assert_eq!(records(&mpi, "header")[0]["domains"], 2);
    let sm = records(&mpi, "summary")[0];
    let sl = records(&local, "summary")[0];
    assert_eq!(sm["final"], sl["final"]);
    assert_eq!(sm["steps"], 60);
    // Rank 0's share of the communication: its own domain's ghosts and messages.
    let (xm, xl) = (&sm["decomposition"], &sl["decomposition"]);
    assert_eq!(xm["ghosts"].as_array().unwrap().len(), 1);
    assert_eq!(xm["ghosts"][0], xl["ghosts"][0]);
    assert!(xm["exchanged_values"].as_u64().unwrap() > 0);
    assert!(xm["resplits"].as_u64().unwrap() > 0);
    // Against the undecomposed run: the same physics to round-off (the pair sums
    // add in another order), the artificial viscosity's budget included.
    for (a, b) in dw.iter().zip(&dm) {
        let w = worst(a, b);
        assert!(w < 1e-9, "step {}: {w:e}", a["step"]);
    }
    assert!(dm[6]["av_dissipated"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_mach_controlled_run_follows_one_c_s_over_the_ranks() {
    let (_scene_dir, sc) = scene_file("dd-mach.toml", &common::forced_mach_control(12, 120, 3));
    let (code, mpi, err) = mpirun(2, &["run", &sc, "--threads", "1"]);
    assert_eq!(code, Some(0), "{err}");
    let (code, local, err) = common::sphturb_json(&["run", &sc, "--domains", "2"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(records(&mpi, "diag"), records(&local, "diag"));
    let (sm, sl) = (records(&mpi, "summary")[0], records(&local, "summary")[0]);
    assert_eq!(sm["cs_final"], sl["cs_final"]);
    assert_ne!(sm["cs_final"], 5.0, "the control must change c_s");
}

#[test]
fn what_the_ranks_cannot_split_is_refused_on_every_rank() {
    let (_scene_dir, sc) = scene_file("dd-ok.toml", &scene());
    let (code, _, err) = mpirun(2, &["run", &sc, "--domains", "2"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`--domains`"), "{err}");
    // 8³ in three slabs: each narrower than the halo h + skin.
    let (_small_dir, small) = scene_file("dd-small.toml", &common::forced_fixed_dt(8, 10, 1));
    let (code, _, err) = mpirun(3, &["run", &small]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`ranks`") && err.contains("halo"), "{err}");
}

#[test]
fn a_stream_over_two_ranks_writes_the_in_process_split_stream_bit_for_bit() {
    let (_scene_dir, sc) = scene_file("dd-stream.toml", &common::forced_fixed_dt(12, 120, 5));
    let args = [
        "stream",
        sc.as_str(),
        "--stages",
        "global,structure,acceleration,density,spectrum",
        "--lags",
        "1,2,4",
        "--every",
        "40",
        "--batch",
        "5",
        "--threads",
        "1",
    ];
    let (code, mpi, err) = mpirun(2, &args);
    assert_eq!(code, Some(0), "{err}");
    let local_args: Vec<&str> = args.iter().copied().chain(["--domains", "2"]).collect();
    let (code, local, err) = common::sphturb_json(&local_args);
    assert_eq!(code, Some(0), "{err}");
    let body = |l: &[Value]| -> Vec<Value> {
        l.iter()
            .filter(|r| r["record"] == "stats" || r["record"] == "diag")
            .cloned()
            .collect()
    };
    // Reports at frames 40, 80, 120 (five stages and a diag each) and the final ones.
    assert_eq!(body(&mpi).len(), 3 * 6 + 5);
    assert_eq!(body(&mpi), body(&local));
    let s = mpi.last().unwrap();
    assert_eq!(
        (s["status"].as_str(), s["frames"].as_u64()),
        (Some("completed"), Some(120))
    );
    assert_eq!(mpi[0]["domains"], 2);
}

#[test]
fn sigterm_to_mpirun_stops_every_rank_at_one_step_and_rank_0_writes_the_summary() {
    let (_scene_dir, sc) = scene_file("dd-long.toml", &common::forced_fixed_dt(12, 1_000_000, 5));
    let dir = common::Scratch::dir("dd-term");
    let out = dir.join("stats.jsonl");
    let mut c = std::process::Command::new("mpirun");
    c.args(["-n", "2", "--oversubscribe"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .arg(env!("CARGO_BIN_EXE_sphturb"))
        .args([
            "stream",
            &sc,
            "--lags",
            "1,2,4",
            "--every",
            "20",
            "--threads",
            "1",
            "-o",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    let mut child = c.spawn().unwrap();
    let t0 = std::time::Instant::now();
    // Wait for the first reports (the ranks are stepping), then stop mpirun.
    while std::fs::read_to_string(&out).map_or(0, |s| s.lines().count()) < 10 {
        assert!(t0.elapsed().as_secs() < 60, "no reports");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let st = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    child.wait().unwrap();
    // Rank 0 writes the file itself (mpirun's forwarding of stdout may be cut as it
    // tears the job down): the last line is the summary of the agreed stop.
    let text = std::fs::read_to_string(&out).unwrap();
    let last: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["record"], "summary", "{last}");
    assert_eq!(last["status"], "interrupted");
    assert!(last["frames"].as_u64().unwrap() > 20);
}

#[test]
fn a_split_run_directory_killed_and_resumed_over_two_ranks_or_in_one_process_is_bit_for_bit() {
    let (dir, sc) = common::split_resume_dir("dd-dir");
    let path = |n: &str| dir.join(n).display().to_string();
    let p = |s: &String| std::path::PathBuf::from(s);
    // The in-process reference (`--domains 2`) and the same run over two ranks.
    let reference = path("reference");
    let mut args = common::split_dir_args(&sc, &reference);
    args.extend(["--domains", "2"]);
    let (code, _, err) = common::sphturb_json(&args);
    assert_eq!(code, Some(0), "{err}");
    let expected = common::dir_stats(&p(&reference));
    let ranks = path("ranks");
    let (code, _, err) = mpirun(2, &common::split_dir_args(&sc, &ranks));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(&p(&ranks)) == expected,
        "mpirun -n 2 --out: stats differ from --domains 2's"
    );
    // kill -9 to mpirun after the first checkpoint: nothing is written on the way out.
    let cut = path("cut");
    let mut cmd = std::process::Command::new("mpirun");
    cmd.args(["-n", "2", "--oversubscribe"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .arg(env!("CARGO_BIN_EXE_sphturb"))
        .args(common::split_dir_args(&sc, &cut));
    let mut child = common::until_checkpoint(&mut cmd, &p(&cut));
    child.kill().unwrap();
    child.wait().unwrap();
    let text = std::fs::read_to_string(p(&cut).join("stats.jsonl")).unwrap();
    assert!(
        !text.contains(r#""record":"summary""#),
        "the run ended before it was killed: make it longer"
    );
    // Another R is refused by name; the same R resumes, over two ranks and (a copy)
    // in one process holding both domains.
    let copy = path("cut-copy");
    let st = std::process::Command::new("cp")
        .args(["-r", &cut, &copy])
        .status()
        .unwrap();
    assert!(st.success());
    let (code, _, err) = mpirun(3, &["resume", "--quiet", &cut]);
    assert_ne!(code, Some(0));
    assert!(err.contains("split into 2 domains"), "{err}");
    let (code, _, err) = mpirun(2, &["resume", "--quiet", "--threads", "1", &cut]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(&p(&cut)) == expected,
        "resumed under mpirun -n 2: stats differ from the uninterrupted run's"
    );
    // Snapshots after the checkpoint were deleted and written again: every byte the
    // in-process run's.
    let snaps = common::dir_snapshots(&p(&reference));
    assert_eq!(snaps.len(), 6 * 7);
    assert!(
        common::dir_snapshots(&p(&ranks)) == snaps,
        "mpirun -n 2 snapshots"
    );
    assert!(
        common::dir_snapshots(&p(&cut)) == snaps,
        "resumed snapshots"
    );
    let (code, _, err) = common::sphturb_json(&["resume", "--quiet", "--threads", "2", &copy]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(&p(&copy)) == expected,
        "resumed in one process: stats differ from the uninterrupted run's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
