//! Particle snapshots on request (`stream --out DIR --snapshot-every K`), for users who
//! want to look at the flow (paper Fig. 1).
//!
//! Every K steps, in `DIR/snapshots/`:
//! * `step_NNNNNNNNNN/` with `x.npy`, `v.npy`, `a.npy` (shape (N, 3)), `rho.npy`
//!   (shape (N,)), float64, rows in permanent-id order (row i is particle i on every
//!   snapshot), and `meta.json` (step, t, Δt, N, L, c_s, what each file holds);
//!   `a` is a′ = a^p + a^v, the acceleration without the forcing.
//! * `step_NNNNNNNNNN.vtk`: the same fields as a legacy-VTK binary POLYDATA file
//!   (points, one vertex cell each; point data `velocity`, `acceleration`, `density`,
//!   `id`), which ParaView opens directly and groups into a time series.
//!
//! On resume, snapshots newer than the checkpoint are deleted (they would be written
//! again, identically).

use crate::io::npy::write_f64;
use crate::sph::engine::Simulation;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

fn name(step: u64) -> String {
    format!("step_{step:010}")
}

/// Writes the snapshot of the current state under `dir`.
pub fn write(sim: &Simulation, dir: &Path) -> std::io::Result<PathBuf> {
    let n = sim.p.n;
    let base = dir.join(name(sim.step));
    fs::create_dir_all(&base)?;
    let rows = |f: &[Vec<f64>; 3]| -> Vec<f64> {
        let mut comp = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for c in 0..3 {
            sim.by_id(&f[c], &mut comp[c]);
        }
        (0..n)
            .flat_map(|i| [comp[0][i], comp[1][i], comp[2][i]])
            .collect()
    };
    let x = rows(&sim.p.x);
    let v = rows(&sim.p.v);
    let mut a = rows(&sim.p.acc_p);
    if sim.p.viscous() {
        for (s, t) in a.iter_mut().zip(rows(&sim.p.acc_v)) {
            *s += t;
        }
    }
    let mut rho = vec![0.0; n];
    sim.by_id(&sim.p.rho, &mut rho);
    write_f64(&base.join("x.npy"), &[n, 3], &x)?;
    write_f64(&base.join("v.npy"), &[n, 3], &v)?;
    write_f64(&base.join("a.npy"), &[n, 3], &a)?;
    write_f64(&base.join("rho.npy"), &[n], &rho)?;
    let meta = serde_json::json!({
        "step": sim.step,
        "t": sim.t,
        "dt": sim.last_dt,
        "n_particles": n,
        "box": sim.cfg.l,
        "cs": sim.cfg.cs,
        "files": {
            "x.npy": "positions in [0, L)^3, shape (N, 3)",
            "v.npy": "velocities, shape (N, 3)",
            "a.npy": "acceleration without the forcing, a^p + a^v, shape (N, 3)",
            "rho.npy": "summation density (eq 6), shape (N,)",
        },
        "order": "row i is the particle with permanent id i (its index on the initial lattice)",
    });
    fs::write(
        base.join("meta.json"),
        serde_json::to_string_pretty(&meta).expect("meta serialises") + "\n",
    )?;
    write_vtk(
        &dir.join(format!("{}.vtk", name(sim.step))),
        sim.t,
        &x,
        &v,
        &a,
        &rho,
    )?;
    Ok(base)
}

/// Legacy VTK (binary, big-endian) POLYDATA with one vertex per particle.
pub fn write_vtk(
    path: &Path,
    t: f64,
    x: &[f64],
    v: &[f64],
    a: &[f64],
    rho: &[f64],
) -> std::io::Result<()> {
    let n = rho.len();
    let mut w = BufWriter::new(fs::File::create(path)?);
    write!(
        w,
        "# vtk DataFile Version 3.0\nsphturb snapshot t = {t}\nBINARY\nDATASET POLYDATA\nPOINTS {n} double\n"
    )?;
    let f64s = |w: &mut BufWriter<fs::File>, d: &[f64]| -> std::io::Result<()> {
        for v in d {
            w.write_all(&v.to_be_bytes())?;
        }
        Ok(())
    };
    f64s(&mut w, x)?;
    write!(w, "\nVERTICES {n} {}\n", 2 * n)?;
    for i in 0..n as i32 {
        w.write_all(&1i32.to_be_bytes())?;
        w.write_all(&i.to_be_bytes())?;
    }
    write!(w, "\nPOINT_DATA {n}\nVECTORS velocity double\n")?;
    f64s(&mut w, v)?;
    write!(w, "\nVECTORS acceleration double\n")?;
    f64s(&mut w, a)?;
    write!(w, "\nSCALARS density double 1\nLOOKUP_TABLE default\n")?;
    f64s(&mut w, rho)?;
    write!(w, "\nSCALARS id int 1\nLOOKUP_TABLE default\n")?;
    for i in 0..n as i32 {
        w.write_all(&i.to_be_bytes())?;
    }
    writeln!(w)?;
    w.flush()
}

/// Deletes snapshots taken after `step` (on resume from a checkpoint at `step`);
/// returns how many were removed.
pub fn prune_after(dir: &Path, step: u64) -> std::io::Result<usize> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(0);
    };
    let mut removed = 0;
    for e in entries {
        let e = e?;
        let fname = e.file_name().to_string_lossy().to_string();
        let Some(rest) = fname.strip_prefix("step_") else {
            continue;
        };
        let num = rest.trim_end_matches(".vtk");
        if let Ok(s) = num.parse::<u64>() {
            if s > step {
                let p = e.path();
                if p.is_dir() {
                    fs::remove_dir_all(&p)?;
                    removed += 1;
                } else {
                    fs::remove_file(&p)?;
                }
            }
        }
    }
    Ok(removed)
}
