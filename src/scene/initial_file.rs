//! Initial conditions from files (`[init] kind = "file"`, `path = ...`): a particle
//! state made elsewhere — another code's snapshot, a relaxed glass, a custom field.
//!
//! `path` is either
//! * a directory holding `x.npy` and `v.npy`, float64 or float32 arrays of shape (N, 3)
//!   in C order (what `numpy.save` writes, and what `stream --out DIR --snapshot-every K`
//!   writes in each snapshot), or
//! * an HDF5 file (`.hdf5`, `.h5`) in the Gadget/SWIFT layout (`io/gadget_hdf5.rs`,
//!   what `--snapshot-format hdf5` writes, and what Gadget, SWIFT or an h5py script
//!   writes): `/PartType0/Coordinates` and `/PartType0/Velocities`, floating point,
//!   shape (N, 3); the other datasets are not read (density is summed again from the
//!   positions, eq 6) except `/PartType0/ViscousAcceleration`, which sphturb writes
//!   for viscous runs and a restart needs (see [`InitialState::viscous_acc`]; taken
//!   only when the file's `/Header` ν and kernel support equal the scene's). A `/Header/BoxSize` (scalar or three values) other than L
//!   (beyond 1e-9 L) is refused. The file's `Time`
//!   is not taken: the run starts at t = 0 (continuing a run in time is what
//!   checkpoints are for).
//!
//! Rules:
//! * N must be n³ of the scene (`particles.n`): the kernel support, Δx and the cell
//!   grid derive from n, so a file of another size is refused, not re-sized;
//! * every position in [0, L) per component (L = 2π): a position outside the box is
//!   refused, never wrapped (a wrapped coordinate hides a unit or offset error);
//! * every value finite;
//! * particle k of the file gets the permanent id k; masses are uniform, ρ0 L³/N.
//!
//! A relative DIR is taken from the current directory. Every refusal names the file,
//! the row and what is allowed.

use crate::error::SceneError;
use crate::io::npy::NpyArray;
use std::path::Path;

/// The positions and velocities read from the files, per particle.
#[derive(Clone, PartialEq)]
pub struct InitialState {
    pub x: Vec<[f64; 3]>,
    pub v: Vec<[f64; 3]>,
    /// The viscous acceleration the first half-kick uses, when the file carries it
    /// (sphturb's HDF5 snapshots of viscous runs: `/PartType0/ViscousAcceleration`).
    /// The leapfrog's second kick evaluates a^v with the half-step velocity, so a^v
    /// is state, not a function of (x, v): with it a run restarted from a snapshot
    /// follows the run that wrote it to round-off; without it the engine computes
    /// a^v(x, v).
    pub viscous_acc: Option<Vec<[f64; 3]>>,
}

impl std::fmt::Debug for InitialState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "InitialState({} particles)", self.x.len())
    }
}

impl InitialState {
    /// The largest particle speed |v| (for `check`'s Δt estimate).
    pub fn max_speed(&self) -> f64 {
        self.v
            .iter()
            .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
            .fold(0.0, f64::max)
    }
}

fn bad(file: &Path, what: String) -> SceneError {
    SceneError::invalid("init.path", file.display(), &what)
}

/// Reads one (N, 3) array with N = `n_expected`, each row checked by `ok`.
fn read_rows(
    file: &Path,
    n_expected: usize,
    ok: impl Fn(&[f64; 3]) -> Result<(), String>,
) -> Result<Vec<[f64; 3]>, SceneError> {
    if !file.exists() {
        return Err(bad(
            file,
            "the file is missing (init.kind = \"file\" needs DIR/x.npy and DIR/v.npy)".into(),
        ));
    }
    let mut a = NpyArray::open(file).map_err(|e| bad(file, e.message))?;
    if a.shape.len() != 2 || a.shape[1] != 3 {
        return Err(bad(file, format!("shape {:?}; expected (N, 3)", a.shape)));
    }
    if a.shape[0] != n_expected {
        return Err(bad(
            file,
            format!(
                "{} particles; the scene's particles.n gives n³ = {n_expected} (set particles.n to the file's cube root)",
                a.shape[0]
            ),
        ));
    }
    let mut row = [0.0; 3];
    let mut out = Vec::with_capacity(n_expected);
    for k in 0..n_expected {
        a.read_frame(k, &mut row)
            .map_err(|e| bad(file, e.message))?;
        ok(&row).map_err(|m| bad(file, format!("row {k}: {m}")))?;
        out.push(row);
    }
    Ok(out)
}

fn position_ok(l: f64) -> impl Fn(&[f64; 3]) -> Result<(), String> {
    move |r| {
        for (c, &v) in r.iter().enumerate() {
            if !v.is_finite() {
                return Err(format!("position component {c} is {v}; must be finite"));
            }
            if !(0.0..l).contains(&v) {
                return Err(format!(
                    "position component {c} is {v}; allowed: 0 ≤ x < L = {l} (positions are not wrapped)"
                ));
            }
        }
        Ok(())
    }
}

fn velocity_ok(r: &[f64; 3]) -> Result<(), String> {
    match r.iter().position(|v| !v.is_finite()) {
        Some(c) => Err(format!(
            "velocity component {c} is {}; must be finite",
            r[c]
        )),
        None => Ok(()),
    }
}

/// Whether `path` names an HDF5 file rather than a directory of .npy files.
pub fn is_hdf5(path: &Path) -> bool {
    matches!(
        path.extension().and_then(|e| e.to_str()),
        Some("hdf5" | "h5" | "he5")
    )
}

/// The scene's viscous term: a file's a^v is taken only when it was made with the
/// same ν and kernel support h (its `/Header` says so); otherwise a^v(x, v) is
/// computed.
#[derive(Clone, Copy, Debug)]
pub struct Viscous {
    pub nu: Option<f64>,
    pub h: f64,
}

/// Reads and checks the initial state at `path` (a directory of .npy files or an HDF5
/// file) for a scene of `n`³ particles in a box of side `l`.
pub fn load(path: &str, n: usize, l: f64, viscous: Viscous) -> Result<InitialState, SceneError> {
    let path = Path::new(path);
    if is_hdf5(path) {
        return load_hdf5(path, n * n * n, l, viscous);
    }
    let count = n * n * n;
    let x = read_rows(&path.join("x.npy"), count, position_ok(l))?;
    let v = read_rows(&path.join("v.npy"), count, velocity_ok)?;
    Ok(InitialState {
        x,
        v,
        viscous_acc: None,
    })
}

/// `/PartType0/Coordinates` and `Velocities` of a Gadget-layout HDF5 file.
fn load_hdf5(
    file: &Path,
    count: usize,
    l: f64,
    viscous: Viscous,
) -> Result<InitialState, SceneError> {
    use crate::io::gadget_hdf5 as h5;
    if !file.is_file() {
        return Err(bad(
            file,
            "the file is missing (init.kind = \"file\" with an .hdf5 path reads a Gadget-layout snapshot)"
                .into(),
        ));
    }
    let f = h5::open(file).map_err(|e| bad(file, e))?;
    if let Some(b) = h5::header_f64s(&f, "BoxSize") {
        if b.iter().any(|&b| b.is_nan() || (b - l).abs() > 1e-9 * l) {
            return Err(bad(
                file,
                format!(
                    "/Header/BoxSize is {b:?}; the scene's box is L = {l} (within 1e-9 L; the box is not rescaled)"
                ),
            ));
        }
    }
    let rows = |name: &str, ok: &dyn Fn(&[f64; 3]) -> Result<(), String>| {
        let r = h5::read_vec3(&f, name).map_err(|e| bad(file, e))?;
        if r.len() != count {
            return Err(bad(
                file,
                format!(
                    "dataset /{name} has {} particles; the scene's particles.n gives n³ = {count} (set particles.n to the file's cube root)",
                    r.len()
                ),
            ));
        }
        for (k, row) in r.iter().enumerate() {
            ok(row).map_err(|m| bad(file, format!("dataset /{name}, row {k}: {m}")))?;
        }
        Ok(r)
    };
    let x = rows("PartType0/Coordinates", &position_ok(l))?;
    let v = rows("PartType0/Velocities", &velocity_ok)?;
    let same_term = viscous.nu.is_some()
        && h5::header_f64s(&f, "KinematicViscosity") == viscous.nu.map(|nu| vec![nu])
        && h5::header_f64s(&f, "KernelSupport") == Some(vec![viscous.h]);
    let viscous_acc = match f.dataset(h5::VISCOUS_ACCELERATION) {
        Ok(_) if same_term => Some(rows(h5::VISCOUS_ACCELERATION, &|r: &[f64; 3]| match r
            .iter()
            .position(|a| !a.is_finite())
        {
            Some(c) => Err(format!("component {c} is {}; must be finite", r[c])),
            None => Ok(()),
        })?),
        _ => None,
    };
    Ok(InitialState { x, v, viscous_acc })
}
