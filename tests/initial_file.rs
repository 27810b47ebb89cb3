//! Initial conditions from files (`[init] kind = "file"`, `scene/initial_file.rs`).

use sphturb::io::npy::write_f64;
use sphturb::scene::{Resolved, Scene};
use sphturb::sph::engine::Simulation;
use std::path::{Path, PathBuf};

mod common;

fn tmpdir(name: &str) -> common::Scratch {
    common::Scratch::dir(&format!("initfile-{name}"))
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
    steps_bit_for_bit(&mut a, &mut b, 5);
    assert_eq!(a.p.id, b.p.id);
    assert!(a.t > 0.0 && a.t == b.t);
}

/// Steps both engines `steps` times; positions and velocities in id order must agree
/// bit for bit after every step (the same positions give the same cell order and sums).
fn steps_bit_for_bit(a: &mut Simulation, b: &mut Simulation, steps: usize) {
    for step in 0..=steps {
        if step > 0 {
            a.step().unwrap();
            b.step().unwrap();
        }
        assert_eq!(rows(a, &a.p.x), rows(b, &b.p.x), "x after {step} steps");
        assert_eq!(rows(a, &a.p.v), rows(b, &b.p.v), "v after {step} steps");
    }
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

// ---- HDF5 (Gadget/SWIFT layout, `io/gadget_hdf5.rs`) ----

use sphturb::io::gadget_hdf5;
use sphturb::io::snapshot::{write_hdf5, Fields};

fn hdf5_at(dir: &Path, name: &str, sim: &Simulation) -> PathBuf {
    let path = dir.join(name);
    write_hdf5(sim, &path, &Fields::of(sim)).unwrap();
    path
}

/// The forced quick scene at n³ particles after `steps` steps.
fn quick_forced(n: usize, steps: usize) -> (Resolved, Simulation) {
    let cfg = Scene::load(
        Some("configs/quick-16-ma0.1.toml"),
        &[format!("particles.n={n}")],
    )
    .unwrap()
    .resolve()
    .unwrap();
    let mut sim = Simulation::new(&cfg);
    for _ in 0..steps {
        sim.step().unwrap();
    }
    (cfg, sim)
}

#[test]
fn hdf5_snapshot_reads_back_as_the_engines_arrays_in_id_order() {
    // A forced scene, so that the forcing dataset is written too.
    let (cfg, sim) = quick_forced(10, 3);
    let dir = tmpdir("h5-read");
    let path = hdf5_at(&dir, "snap.hdf5", &sim);
    let f = gadget_hdf5::open(&path).unwrap();
    let n = sim.p.n;
    let vec3 = |name: &str| -> Vec<f64> {
        gadget_hdf5::read_vec3(&f, name)
            .unwrap()
            .into_iter()
            .flatten()
            .collect()
    };
    let scalar = |name: &str| f.dataset(name).unwrap().read_f64().unwrap();
    assert_eq!(vec3("PartType0/Coordinates"), rows(&sim, &sim.p.x));
    assert_eq!(vec3("PartType0/Velocities"), rows(&sim, &sim.p.v));
    let a: Vec<f64> = rows(&sim, &sim.p.acc_p)
        .iter()
        .zip(rows(&sim, &sim.p.acc_v))
        .map(|(p, v)| p + v)
        .collect();
    assert_eq!(vec3("PartType0/Acceleration"), a, "a′ = a^p + a^v");
    assert_eq!(
        vec3("PartType0/ForcingAcceleration"),
        rows(&sim, &sim.p.force)
    );
    let mut rho = vec![0.0; n];
    sim.p.gather_by_id(&sim.p.rho, &mut rho);
    assert_eq!(scalar("PartType0/Density"), rho);
    let p: Vec<f64> = rho.iter().map(|&r| sim.eos.pressure(r)).collect();
    assert_eq!(scalar("PartType0/Pressure"), p, "Tait p(ρ), eq 5");
    let u: Vec<f64> = rho.iter().map(|&r| sim.eos.internal_energy(r)).collect();
    assert_eq!(scalar("PartType0/InternalEnergy"), u);
    assert_eq!(scalar("PartType0/Masses"), vec![cfg.mass; n]);
    assert_eq!(scalar("PartType0/SmoothingLength"), vec![cfg.h; n]);
    let ids = f
        .dataset("PartType0/ParticleIDs")
        .unwrap()
        .read_u64()
        .unwrap();
    assert_eq!(ids, (0..n as u64).collect::<Vec<_>>());

    let header = f.group("Header").unwrap().attrs().unwrap();
    let num = |k: &str| -> Vec<f64> {
        let a = &header[k];
        a.to_f64s()
            .or_else(|| {
                a.to_u64s()
                    .map(|v| v.into_iter().map(|x| x as f64).collect())
            })
            .or_else(|| {
                a.to_i64s()
                    .map(|v| v.into_iter().map(|x| x as f64).collect())
            })
            .or_else(|| a.as_f64().map(|x| vec![x]))
            .or_else(|| a.as_u64().map(|x| vec![x as f64]))
            .or_else(|| a.as_i64().map(|x| vec![x as f64]))
            .unwrap_or_else(|| panic!("{k}: {a:?}"))
    };
    assert_eq!(
        num("BoxSize"),
        vec![cfg.l],
        "scalar BoxSize (yt reads only that)"
    );
    assert_eq!(num("Time"), vec![sim.t]);
    assert_eq!(
        num("NumPart_ThisFile"),
        vec![n as f64, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
    assert_eq!(
        num("NumPart_Total"),
        vec![n as f64, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
    assert_eq!(num("MassTable")[0], cfg.mass);
    assert_eq!(num("NumFilesPerSnapshot"), vec![1.0]);
    assert_eq!(num("Dimension"), vec![3.0]);
    assert_eq!(num("Step"), vec![3.0]);
}

#[test]
fn unforced_run_restarted_from_its_hdf5_snapshot_follows_the_run_that_wrote_it() {
    let cfg = taylor_green(&["time.fixed_dt=0.02".to_string()]).unwrap();
    let mut a = Simulation::new(&cfg);
    for _ in 0..5 {
        a.step().unwrap();
    }
    let dir = tmpdir("h5-restart");
    let path = hdf5_at(&dir, "step5.hdf5", &a);
    let restart = taylor_green(&[
        "time.fixed_dt=0.02".to_string(),
        "init.kind=\"file\"".to_string(),
        format!("init.path=\"{}\"", path.display()),
        "init.amplitude=".to_string(),
    ])
    .unwrap();
    let mut b = Simulation::new(&restart);
    assert_eq!(
        rows(&a, &a.p.x),
        rows(&b, &b.p.x),
        "the state read back exactly"
    );
    assert_eq!(rows(&a, &a.p.v), rows(&b, &b.p.v));
    let vmax = rows(&a, &a.p.v).iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for step in 1..=10 {
        a.step().unwrap();
        b.step().unwrap();
        let dv = rows(&a, &a.p.v)
            .iter()
            .zip(rows(&b, &b.p.v))
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        let dx = rows(&a, &a.p.x)
            .iter()
            .zip(rows(&b, &b.p.x))
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        // Round-off (tolerance 1e-14 relative): the restart sorts the particles into
        // cells anew, so sums run in another order, nothing more.
        // Measured: |Δv| ≤ 3e-17 (vmax 0.093), |Δx| ≤ 1.1e-16 over the 10 steps. Without
        // the file's a^v (computed from v instead of the half-step velocity) |Δv| is
        // 2.7e-8 after one step: that is what the ViscousAcceleration dataset is for.
        assert!(
            dv <= 1e-14 * vmax && dx <= 1e-14 * cfg.l,
            "step {step}: |Δv| {dv:e}, |Δx| {dx:e}"
        );
    }
}

#[test]
fn malformed_hdf5_initial_files_are_refused_with_the_dataset_and_what_is_wrong() {
    use hdf5_pure::{AttrValue, FileBuilder};
    let n3 = N * N * N;
    let good: Vec<f64> = (0..3 * n3).map(|i| (i % 97) as f64 * 0.05).collect();
    let zero = vec![0.0; 3 * n3];
    let dir = tmpdir("h5-bad");
    let write = |name: &str, build: &dyn Fn(&mut hdf5_pure::GroupBuilder)| -> PathBuf {
        let mut b = FileBuilder::new();
        let mut h = b.create_group("Header");
        h.set_attr("BoxSize", AttrValue::F64(2.0 * std::f64::consts::PI));
        b.add_group(h.finish());
        let mut g = b.create_group("PartType0");
        build(&mut g);
        b.add_group(g.finish());
        let p = dir.join(name);
        b.write(&p).unwrap();
        p
    };
    let refused = |p: &Path| refusal(p, &[]);
    let ds = |g: &mut hdf5_pure::GroupBuilder, name: &str, d: &[f64], cols: u64| {
        g.create_dataset(name)
            .with_f64_data(d)
            .with_shape(&[d.len() as u64 / cols, cols]);
    };

    let ok = write("ok.hdf5", &|g| {
        ds(g, "Coordinates", &good, 3);
        ds(g, "Velocities", &zero, 3);
    });
    assert!(from_file(&ok, &[]).is_ok());

    let m = refused(&dir.join("absent.hdf5"));
    assert!(m.contains("absent.hdf5") && m.contains("missing"), "{m}");

    // Each malformed file: its contents and what the refusal must say.
    type Build<'a> = Box<dyn Fn(&mut hdf5_pure::GroupBuilder) + 'a>;
    let count = n3.to_string();
    let cases: Vec<(&str, Build, Vec<&str>)> = vec![
        (
            "novel.hdf5",
            Box::new(|g| ds(g, "Coordinates", &good, 3)),
            vec!["/PartType0/Velocities is missing"],
        ),
        (
            "shape.hdf5",
            Box::new(|g| {
                ds(g, "Coordinates", &good[..2 * n3], 2);
                ds(g, "Velocities", &zero, 3);
            }),
            vec!["/PartType0/Coordinates", "expected (N, 3)"],
        ),
        (
            "int.hdf5",
            Box::new(|g| {
                g.create_dataset("Coordinates")
                    .with_i64_data(&vec![1i64; 3 * n3])
                    .with_shape(&[n3 as u64, 3]);
                ds(g, "Velocities", &zero, 3);
            }),
            vec!["/PartType0/Coordinates", "floating point"],
        ),
        (
            "count.hdf5",
            Box::new(|g| {
                ds(g, "Coordinates", &good[..3000], 3);
                ds(g, "Velocities", &zero[..3000], 3);
            }),
            vec!["1000 particles", &count],
        ),
        (
            "nan.hdf5",
            Box::new(|g| {
                let mut v = zero.clone();
                v[3 * 17 + 1] = f64::INFINITY;
                ds(g, "Coordinates", &good, 3);
                ds(g, "Velocities", &v, 3);
            }),
            vec!["/PartType0/Velocities, row 17", "finite"],
        ),
        (
            "outside.hdf5",
            Box::new(|g| {
                let mut x = good.clone();
                x[3 * 5 + 2] = -0.1;
                ds(g, "Coordinates", &x, 3);
                ds(g, "Velocities", &zero, 3);
            }),
            vec!["row 5", "not wrapped"],
        ),
    ];
    for (name, build, expect) in &cases {
        let m = refused(&write(name, build.as_ref()));
        assert!(expect.iter().all(|e| m.contains(e)), "{name}: {m}");
    }

    let mut b = FileBuilder::new();
    let mut h = b.create_group("Header");
    h.set_attr("BoxSize", AttrValue::F64Array(vec![1.0, 1.0, 1.0]));
    b.add_group(h.finish());
    let mut g = b.create_group("PartType0");
    ds(&mut g, "Coordinates", &zero, 3);
    ds(&mut g, "Velocities", &zero, 3);
    b.add_group(g.finish());
    let p = dir.join("box.hdf5");
    b.write(&p).unwrap();
    let m = refused(&p);
    assert!(m.contains("/Header/BoxSize is [1.0, 1.0, 1.0]"), "{m}");

    std::fs::write(dir.join("text.hdf5"), "not hdf5").unwrap();
    let m = refused(&dir.join("text.hdf5"));
    assert!(m.contains("not a readable HDF5 file"), "{m}");
}

/// The values `h5dump` (the HDF5 C library's tool) prints for a dataset or attribute.
fn h5dump(path: &Path, what: &[&str]) -> Option<Vec<f64>> {
    let out = std::process::Command::new("h5dump")
        .args(["-y", "-w", "0", "-m", "%.17g"])
        .args(what)
        .arg(path)
        .output()
        .ok()?;
    assert!(out.status.success(), "h5dump {what:?} failed: {out:?}");
    let text = String::from_utf8(out.stdout).unwrap();
    let data = &text[text.find("DATA {").expect("a DATA block") + 6..];
    let data = &data[..data.find('}').unwrap()];
    Some(
        data.split([',', '\n', ' '])
            .filter(|s| !s.trim().is_empty())
            .map(|s| s.trim().parse::<f64>().unwrap())
            .collect(),
    )
}

#[test]
fn the_hdf5_c_library_reads_the_snapshot_as_written() {
    let (cfg, sim) = quick_forced(8, 1);
    let dir = tmpdir("h5-c");
    let path = hdf5_at(&dir, "snap.hdf5", &sim);
    let Some(x) = h5dump(&path, &["-d", "/PartType0/Coordinates"]) else {
        // .ci/run installs hdf5-tools; elsewhere the check needs it on PATH.
        assert!(
            std::env::var_os("CI").is_none(),
            "h5dump (Debian: hdf5-tools) is missing on CI"
        );
        eprintln!("h5dump not found: the C-library check is skipped here");
        return;
    };
    assert_eq!(x, rows(&sim, &sim.p.x));
    assert_eq!(
        h5dump(&path, &["-d", "/PartType0/Velocities"]).unwrap(),
        rows(&sim, &sim.p.v)
    );
    let mut rho = vec![0.0; sim.p.n];
    sim.p.gather_by_id(&sim.p.rho, &mut rho);
    assert_eq!(h5dump(&path, &["-d", "/PartType0/Density"]).unwrap(), rho);
    assert_eq!(
        h5dump(&path, &["-d", "/PartType0/ParticleIDs"]).unwrap(),
        (0..sim.p.n).map(|i| i as f64).collect::<Vec<_>>()
    );
    assert_eq!(
        h5dump(&path, &["-a", "/Header/BoxSize"]).unwrap(),
        vec![cfg.l]
    );
    assert_eq!(h5dump(&path, &["-a", "/Header/Time"]).unwrap(), vec![sim.t]);
    assert_eq!(
        h5dump(&path, &["-a", "/Header/NumPart_ThisFile"]).unwrap(),
        vec![sim.p.n as f64, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
}

#[test]
fn an_hdf5_file_from_the_c_library_chunked_and_compressed_is_read_as_its_npy_twin() {
    // tests/data/h5py-8: written by h5py (scripts/make-h5py-fixture.py) as SWIFT would
    // (BoxSize × 3, float32, chunked, shuffle + deflate), beside the same arrays as .npy.
    let cfg = |path: &str| {
        taylor_green(&[
            "particles.n=8".to_string(),
            "init.kind=\"file\"".to_string(),
            format!("init.path=\"{path}\""),
            "init.amplitude=".to_string(),
        ])
        .unwrap()
    };
    let h5 = cfg("tests/data/h5py-8/state.hdf5");
    let npy = cfg("tests/data/h5py-8");
    let (a, b) = (h5.initial.unwrap(), npy.initial.unwrap());
    assert_eq!(a.x.len(), 512);
    assert!(
        a.x == b.x && a.v == b.v,
        "the HDF5 and .npy readers disagree"
    );
    assert!(a.viscous_acc.is_none(), "a foreign file has no a^v to take");
    assert!(a.x.iter().flatten().any(|&c| c > 6.0) && a.max_speed() > 0.1);
}

#[test]
fn taylor_green_given_as_an_hdf5_file_steps_as_the_built_in_one() {
    let built_in = taylor_green(&[]).unwrap();
    let mut a = Simulation::new(&built_in);
    let dir = tmpdir("tg-h5");
    let path = hdf5_at(&dir, "tg.hdf5", &a);
    let cfg = from_file(&path, &[]).unwrap();
    let mut b = Simulation::new(&cfg);
    steps_bit_for_bit(&mut a, &mut b, 5);
}
