//! Initial conditions from files (`[init] kind = "file"`, `path = "DIR"`): a particle
//! state made elsewhere — another code's snapshot, a relaxed glass, a custom field.
//!
//! DIR holds `x.npy` and `v.npy`, float64 or float32 arrays of shape (N, 3) in C order
//! (what `numpy.save` writes, and what `stream --out DIR --snapshot-every K` writes in
//! each snapshot). Rules:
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

/// Reads and checks DIR/x.npy and DIR/v.npy for a scene of `n`³ particles in a box
/// of side `l`.
pub fn load(dir: &str, n: usize, l: f64) -> Result<InitialState, SceneError> {
    let dir = Path::new(dir);
    let count = n * n * n;
    let x = read_rows(&dir.join("x.npy"), count, |r| {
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
    })?;
    let v = read_rows(&dir.join("v.npy"), count, |r| {
        match r.iter().position(|v| !v.is_finite()) {
            Some(c) => Err(format!(
                "velocity component {c} is {}; must be finite",
                r[c]
            )),
            None => Ok(()),
        }
    })?;
    Ok(InitialState { x, v })
}
