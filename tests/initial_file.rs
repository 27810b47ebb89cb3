//! Initial conditions from files (`[init] kind = "file"`, `scene/initial_file.rs`).

use sphturb::io::npy::write_f64;
use sphturb::scene::{Resolved, Scene};
use sphturb::sph::engine::Simulation;
use std::path::{Path, PathBuf};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sphturb-initfile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const N: usize = 12;

fn taylor_green(extra: &[String]) -> Result<Resolved, sphturb::error::SceneError> {
    let mut sets = vec![format!("particles.n={N}"), "time.end=1".to_string()];
    sets.extend(extra.iter().cloned());
    Scene::load(Some("configs/taylor-green.toml"), &sets)?.resolve()
}

/// A field in id order, (N, 3) row-major.
fn rows(sim: &Simulation, f: &[Vec<f64>; 3]) -> Vec<f64> {
    let n = sim.p.n;
    let mut out = vec![0.0; 3 * n];
    let mut c_by_id = vec![0.0; n];
    for c in 0..3 {
        sim.p.gather_by_id(&f[c], &mut c_by_id);
        for k in 0..n {
            out[3 * k + c] = c_by_id[k];
        }
    }
    out
}

fn write_state(dir: &Path, x: &[f64], v: &[f64]) {
    let n = x.len() / 3;
    write_f64(&dir.join("x.npy"), &[n, 3], x).unwrap();
    write_f64(&dir.join("v.npy"), &[n, 3], v).unwrap();
}

fn from_file(dir: &Path, extra: &[&str]) -> Result<Resolved, sphturb::error::SceneError> {
    let mut sets = vec![
        "init.kind=\"file\"".to_string(),
        format!("init.path=\"{}\"", dir.display()),
        "init.amplitude=".to_string(),
    ];
    sets.extend(extra.iter().map(|s| s.to_string()));
    taylor_green(&sets)
}

#[test]
fn taylor_green_given_as_a_file_steps_as_the_built_in_one() {
    let built_in = taylor_green(&[]).unwrap();
    let mut a = Simulation::new(&built_in);
    let dir = tmpdir("tg");
    write_state(&dir, &rows(&a, &a.p.x), &rows(&a, &a.p.v));
    let cfg = from_file(&dir, &[]).unwrap();
    assert_eq!(cfg.n_particles, N * N * N);
    assert_eq!(cfg.mass, built_in.mass, "uniform masses ρ0 L³/N");
    let mut b = Simulation::new(&cfg);
    for step in 0..=5 {
        if step > 0 {
            a.step().unwrap();
            b.step().unwrap();
        }
        // Bit for bit: the same positions give the same cell order and sums.
        assert_eq!(rows(&a, &a.p.x), rows(&b, &b.p.x), "x after {step} steps");
        assert_eq!(rows(&a, &a.p.v), rows(&b, &b.p.v), "v after {step} steps");
        assert_eq!(a.p.id, b.p.id);
    }
    assert!(a.t > 0.0 && a.t == b.t);
}

fn refusal(dir: &Path, extra: &[&str]) -> String {
    match from_file(dir, extra) {
        Ok(_) => panic!("accepted {}", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_initial_files_are_refused_with_the_file_and_what_is_wrong() {
    let n3 = N * N * N;
    let good: Vec<f64> = (0..3 * n3).map(|i| (i % 97) as f64 * 0.05).collect();
    let zero = vec![0.0; 3 * n3];

    let missing = tmpdir("missing");
    let m = refusal(&missing, &[]);
    assert!(
        m.contains("init.path") && m.contains("x.npy") && m.contains("missing"),
        "{m}"
    );

    let shape = tmpdir("shape");
    write_f64(&shape.join("x.npy"), &[n3, 2], &good[..2 * n3]).unwrap();
    write_f64(&shape.join("v.npy"), &[n3, 3], &zero).unwrap();
    let m = refusal(&shape, &[]);
    assert!(m.contains("x.npy") && m.contains("expected (N, 3)"), "{m}");

    let count = tmpdir("count");
    write_state(&count, &good[..3 * 1000], &zero[..3 * 1000]);
    let m = refusal(&count, &[]);
    assert!(
        m.contains("1000 particles") && m.contains(&n3.to_string()),
        "{m}"
    );

    let nan = tmpdir("nan");
    let mut v = zero.clone();
    v[3 * 17 + 2] = f64::NAN;
    write_state(&nan, &good, &v);
    let m = refusal(&nan, &[]);
    assert!(
        m.contains("v.npy") && m.contains("row 17") && m.contains("finite"),
        "{m}"
    );

    let outside = tmpdir("outside");
    let mut x = good.clone();
    x[3 * 5] = 7.0;
    write_state(&outside, &x, &zero);
    let m = refusal(&outside, &[]);
    assert!(
        m.contains("x.npy") && m.contains("row 5") && m.contains("not wrapped"),
        "{m}"
    );

    // A pilot run would need pilot_n³ particles.
    let ok = tmpdir("pilot");
    write_state(&ok, &good, &zero);
    assert!(from_file(&ok, &[]).is_ok());
    let m = refusal(
        &ok,
        &[
            "forcing.model=\"kida-orszag\"",
            "forcing.fc=0.0",
            "forcing.fr=0.01",
            "eos.target_mach=1",
            "eos.cs=",
            "eos.pilot_dynamical_times=1",
        ],
    );
    assert!(m.contains("eos.pilot_dynamical_times"), "{m}");
}
