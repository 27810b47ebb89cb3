//! The ensemble over MPI (feature `mpi`; `.ci/run` runs this file): `mpirun -n 2
//! sphturb stream SCENE --ensemble 2` writes, bit for bit, the final reports of the
//! in-process ensemble, and the ranks refuse a member count they cannot split; an
//! ensemble of 4 over 2 ranks writes its run directory as the in-process one does,
//! stops on SIGTERM with every member checkpointed, and resumes — under mpirun or in
//! one process — to the uninterrupted run's bytes.
#![cfg(feature = "mpi")]

mod common;

use serde_json::Value;
use std::process::Command;

use common::mpirun;

const BIN: &str = env!("CARGO_BIN_EXE_sphturb");

fn finals(lines: &[Value]) -> Vec<(String, Value)> {
    common::final_reports(lines)
}

#[test]
fn two_ranks_write_the_in_process_ensemble_bit_for_bit() {
    let dir = common::Scratch::dir("mpi");
    let sc = dir.join("scene.toml");
    std::fs::write(&sc, common::forced_fixed_dt(8, 90, 7)).unwrap();
    let sc = sc.display().to_string();
    let args = [
        "stream",
        sc.as_str(),
        "--ensemble",
        "2",
        "--stages",
        "global,structure,structure-unforced,acceleration,density,spectrum",
        "--lags",
        "1,2,4",
        "--every",
        "30",
        "--batch",
        "5",
        "--spectrum-every",
        "10",
    ];
    let (code, mpi, err) = mpirun(2, &args);
    assert_eq!(code, Some(0), "{err}");
    // One header, one summary: only rank 0 writes.
    assert_eq!(mpi.iter().filter(|l| l["record"] == "header").count(), 1);
    assert_eq!(mpi.iter().filter(|l| l["record"] == "summary").count(), 1);
    assert_eq!(mpi.last().unwrap()["members"], 2);
    let (code, local, err) = common::sphturb_json(&args);
    assert_eq!(code, Some(0), "{err}");
    let (a, b) = (finals(&mpi), finals(&local));
    assert_eq!(a.len(), 6);
    assert_eq!(a, b, "MPI and in-process ensembles differ");
    // Three members on two ranks: refused by name.
    let mut wrong = args.to_vec();
    wrong[3] = "3";
    let (code, _, err) = mpirun(2, &wrong);
    assert_ne!(code, Some(0));
    assert!(err.contains("a multiple of 2"), "{err}");
    // A Mach-controlled scene: the members' shared c_s schedule over the ranks.
    let mach = dir.join("mach.toml");
    std::fs::write(&mach, common::forced_mach_control(8, 120, 7)).unwrap();
    let mach = mach.display().to_string();
    let margs = [
        "stream",
        &mach,
        "--ensemble",
        "2",
        "--stages",
        "global,structure",
        "--lags",
        "1,2",
        "--every",
        "40",
        "--threads",
        "1",
    ];
    let (code, mpi, err) = mpirun(2, &margs);
    assert_eq!(code, Some(0), "{err}");
    let (code, local, err) = common::sphturb_json(&margs);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(finals(&mpi), finals(&local), "shared Mach control over MPI");
    let last = |l: &[Value]| l.last().unwrap()["final_members"].clone();
    assert_eq!(last(&mpi), last(&local));
    let _ = std::fs::remove_dir_all(&dir);
}

fn dir_args<'a>(scene: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "stream",
        scene,
        "--ensemble",
        "4",
        "--out",
        out,
        "--stages",
        "global,structure,acceleration,density,spectrum",
        "--lags",
        "1,2,4,8",
        "--every",
        "20",
        "--checkpoint-every",
        "20",
        "--quiet",
        "--threads",
        "1",
    ]
}

#[test]
fn four_members_on_two_ranks_write_stop_and_resume_the_run_directory_bit_for_bit() {
    let dir = common::Scratch::dir("mpi-dir");
    let sc = dir.join("scene.toml");
    std::fs::write(&sc, common::forced_fixed_dt(8, 200, 7)).unwrap();
    let sc = sc.display().to_string();
    let path = |n: &str| dir.join(n).display().to_string();
    // The in-process reference.
    let reference = path("reference");
    let (code, _, err) = common::sphturb_json(&dir_args(&sc, &reference));
    assert_eq!(code, Some(0), "{err}");
    let expected = common::dir_stats(std::path::Path::new(&reference));
    assert!(expected.len() > 10, "{} stats records", expected.len());
    // Two members per rank, to the end.
    let whole = path("whole");
    let (code, _, err) = mpirun(2, &dir_args(&sc, &whole));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(std::path::Path::new(&whole)) == expected,
        "the MPI run directory's stats differ from the in-process one's"
    );
    // SIGTERM to mpirun (which passes it to the ranks) after the first checkpoint.
    let cut = path("cut");
    let mut c = Command::new("mpirun");
    c.args(["-n", "2", "--oversubscribe"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .arg(BIN)
        .args(dir_args(&sc, &cut))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    let mut child = c.spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !dir.join("cut/checkpoint.bin").exists() {
        assert!(t0.elapsed().as_secs() < 60, "no checkpoint");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    child.wait().unwrap();
    let cut_stats = common::dir_stats(std::path::Path::new(&cut));
    assert!(
        cut_stats.len() < expected.len(),
        "the run ended before it was stopped: make it longer"
    );
    // The stopped directory resumed in one process, and (a copy) under mpirun.
    let copy = path("cut-copy");
    let st = Command::new("cp")
        .args(["-r", &cut, &copy])
        .status()
        .unwrap();
    assert!(st.success());
    let (code, _, err) = common::sphturb_json(&["resume", "--quiet", "--threads", "1", &cut]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(std::path::Path::new(&cut)) == expected,
        "resumed in one process: stats differ from the uninterrupted run's"
    );
    let (code, _, err) = mpirun(2, &["resume", "--quiet", "--threads", "1", &copy]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        common::dir_stats(std::path::Path::new(&copy)) == expected,
        "resumed under mpirun: stats differ from the uninterrupted run's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
