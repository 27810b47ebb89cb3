//! The ensemble over MPI (feature `mpi`; `.ci/run` runs this file): `mpirun -n 2
//! sphturb stream SCENE --ensemble 2` writes, bit for bit, the final reports of the
//! in-process ensemble, and the ranks refuse a member count that is not theirs.
#![cfg(feature = "mpi")]

mod common;

use serde_json::Value;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sphturb");

fn mpirun(n: usize, args: &[&str]) -> (Option<i32>, Vec<Value>, String) {
    let mut c = Command::new("mpirun");
    c.args(["-n", &n.to_string(), "--oversubscribe"]);
    // Open MPI refuses root without this (CI runs as root).
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
    let o = c
        .arg(BIN)
        .args(args)
        .output()
        .expect("mpirun (openmpi-bin) is needed for the mpi feature's tests");
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    (
        o.status.code(),
        lines,
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

fn finals(lines: &[Value]) -> Vec<(String, Value)> {
    common::final_reports(lines)
}

#[test]
fn two_ranks_write_the_in_process_ensemble_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("sphturb-mpi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
    assert!(err.contains("one member per rank"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
