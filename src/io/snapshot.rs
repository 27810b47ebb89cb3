//! Particle snapshots on request (`stream --out DIR --snapshot-every K`), for users who
//! want to look at the flow (paper Fig. 1), in the formats `--snapshot-format` names
//! (default `npy,vtk`).
//!
//! Every K steps, in `DIR/snapshots/`:
//! * `npy`: `step_NNNNNNNNNN/` with `x.npy`, `v.npy`, `a.npy` (shape (N, 3)), `rho.npy`
//!   (shape (N,)), float64, rows in permanent-id order (row i is particle i on every
//!   snapshot), and `meta.json` (step, t, Δt, N, L, c_s, what each file holds);
//!   `a` is a′ = a^p + a^v, the acceleration without the forcing.
//! * `vtk`: `step_NNNNNNNNNN.vtk`, the same fields as a legacy-VTK binary POLYDATA file
//!   (points, one vertex cell each; point data `velocity`, `acceleration`, `density`,
//!   `id`), which ParaView opens directly and groups into a time series.
//! * `hdf5`: `step_NNNNNNNNNN.hdf5` in the Gadget/SWIFT layout (`gadget_hdf5.rs`), which
//!   yt and h5py read; it adds pressure, internal energy, smoothing length, masses, ids
//!   and, in forced runs, the forcing.
//!
//! On resume, snapshots newer than the checkpoint are deleted (they would be written
//! again, identically).

use crate::io::npy::write_f64;
use crate::sph::engine::Simulation;
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A snapshot file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Npy,
    Vtk,
    Hdf5,
}

impl Format {
    /// The formats written when none is named (what snapshots always were).
    pub const DEFAULT: [Format; 2] = [Format::Npy, Format::Vtk];

    /// Parses one `--snapshot-format` entry.
    pub fn parse(s: &str) -> Result<Format, String> {
        match s.trim() {
            "npy" => Ok(Format::Npy),
            "vtk" => Ok(Format::Vtk),
            "hdf5" | "h5" => Ok(Format::Hdf5),
            other => Err(format!(
                "unknown snapshot format `{other}`; allowed: npy, vtk, hdf5 (a comma list)"
            )),
        }
    }
}

fn name(step: u64) -> String {
    format!("step_{step:010}")
}

/// The fields of a snapshot in permanent-id order, (N, 3) arrays row-major.
pub struct Fields {
    pub x: Vec<f64>,
    pub v: Vec<f64>,
    /// a′ = a^p + a^v, the acceleration without the forcing.
    pub a: Vec<f64>,
    /// a^v alone (viscous runs only).
    pub a_viscous: Option<Vec<f64>>,
    /// The Kida–Orszag force per mass (forced runs only).
    pub force: Option<Vec<f64>>,
    pub rho: Vec<f64>,
}

impl Fields {
    /// Gathers the current state of `sim` into id order.
    pub fn of(sim: &Simulation) -> Fields {
        let n = sim.p.n;
        let rows = |f: &[Vec<f64>; 3]| -> Vec<f64> {
            let mut comp = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for c in 0..3 {
                sim.by_id(&f[c], &mut comp[c]);
            }
            (0..n)
                .flat_map(|i| [comp[0][i], comp[1][i], comp[2][i]])
                .collect()
        };
        let mut a = rows(&sim.p.acc_p);
        let a_viscous = sim.p.viscous().then(|| rows(&sim.p.acc_v));
        if let Some(av) = &a_viscous {
            for (s, t) in a.iter_mut().zip(av) {
                *s += t;
            }
        }
        let mut rho = vec![0.0; n];
        sim.by_id(&sim.p.rho, &mut rho);
        Fields {
            x: rows(&sim.p.x),
            v: rows(&sim.p.v),
            a,
            a_viscous,
            force: sim.p.forced().then(|| rows(&sim.p.force)),
            rho,
        }
    }
}

/// Writes the snapshot of the current state under `dir` in each of `formats`;
/// returns the path of the first file or folder written.
pub fn write(sim: &Simulation, dir: &Path, formats: &[Format]) -> std::io::Result<PathBuf> {
    fs::create_dir_all(dir)?;
    let f = Fields::of(sim);
    let mut first = None;
    for format in formats {
        let path = match format {
            Format::Npy => write_npy(sim, dir, &f)?,
            Format::Vtk => {
                let p = dir.join(format!("{}.vtk", name(sim.step)));
                write_vtk(&p, sim.t, &f.x, &f.v, &f.a, &f.rho)?;
                p
            }
            Format::Hdf5 => {
                let p = dir.join(format!("{}.hdf5", name(sim.step)));
                write_hdf5(sim, &p, &f)?;
                p
            }
        };
        first.get_or_insert(path);
    }
    Ok(first.unwrap_or_else(|| dir.to_path_buf()))
}

fn write_npy(sim: &Simulation, dir: &Path, f: &Fields) -> std::io::Result<PathBuf> {
    let n = sim.p.n;
    let base = dir.join(name(sim.step));
    fs::create_dir_all(&base)?;
    write_f64(&base.join("x.npy"), &[n, 3], &f.x)?;
    write_f64(&base.join("v.npy"), &[n, 3], &f.v)?;
    write_f64(&base.join("a.npy"), &[n, 3], &f.a)?;
    write_f64(&base.join("rho.npy"), &[n], &f.rho)?;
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
    Ok(base)
}

/// Writes the current state of `sim` as one Gadget-layout HDF5 file at `path`.
pub fn write_hdf5(sim: &Simulation, path: &Path, f: &Fields) -> std::io::Result<()> {
    let eos = sim.eos;
    let pressure: Vec<f64> = f.rho.iter().map(|&r| eos.pressure(r)).collect();
    let energy: Vec<f64> = f.rho.iter().map(|&r| eos.internal_energy(r)).collect();
    let s = crate::io::gadget_hdf5::Snapshot {
        step: sim.step,
        t: sim.t,
        dt: sim.last_dt,
        box_size: sim.cfg.l,
        mass: sim.p.mass,
        rho0: sim.cfg.rho0,
        cs: sim.eos.cs,
        h: sim.cfg.h,
        nu: sim.cfg.nu,
        x: &f.x,
        v: &f.v,
        a: &f.a,
        a_viscous: f.a_viscous.as_deref(),
        force: f.force.as_deref(),
        rho: &f.rho,
        pressure: &pressure,
        internal_energy: &energy,
    };
    crate::io::gadget_hdf5::write(path, &s)
        .map_err(|e| std::io::Error::other(format!("cannot write {}: {e}", path.display())))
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
        let num = rest.trim_end_matches(".vtk").trim_end_matches(".hdf5");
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
