//! Recorded frames: `sphturb stream --from DIR` feeds arrays written by another code
//! (or a synthetic process) through the same stages.
//!
//! DIR holds NumPy arrays: `t.npy` (T,) and `v.npy` (T, N, 3), and optionally
//! `a.npy` (T, N, 3; the acceleration with the forcing already subtracted),
//! `rho.npy` (T, N) and `x.npy` (T, N, 3, in a box [0, 2π)³), float32 or float64, C
//! order. Frames are read one at a time. Shapes must agree (a clear error says which
//! file disagrees); a stage whose inputs are missing is skipped with a notice.
//!
//! Values are validated like a scene's fields, never passed on silently: an empty
//! recording (T = 0 or N = 0), non-finite or non-increasing times (`open`), and, as
//! each frame is read, a non-finite velocity, acceleration or position, or a density
//! that is not finite and > 0, are refused with an error naming the file, the frame
//! and the particle index of the first bad value and what is allowed. Non-uniform
//! times are refused by the stages that need fixed lags (`structure`), with the
//! largest deviation named.

use crate::io::npy::{NpyArray, NpyError};
use crate::pipeline::{Frame, Needs};
use std::path::Path;

pub struct Recorded {
    pub t: Vec<f64>,
    pub n: usize,
    v: NpyArray,
    a: Option<NpyArray>,
    rho: Option<NpyArray>,
    x: Option<NpyArray>,
    buf: Vec<f64>,
}

fn bad(file: &str, message: String) -> NpyError {
    NpyError {
        path: file.to_string(),
        message,
    }
}

/// The first particle of frame `k` whose value fails `ok`, as an error.
fn check_values(
    file: &str,
    k: usize,
    comps: &[&[f64]],
    ok: fn(f64) -> bool,
    allowed: &str,
) -> Result<(), NpyError> {
    for (c, a) in comps.iter().enumerate() {
        if let Some(i) = a.iter().position(|&x| !ok(x)) {
            let which = if comps.len() > 1 {
                format!(", component {c}")
            } else {
                String::new()
            };
            return Err(bad(
                file,
                format!(
                    "frame {k}, particle {i}{which}: value {} is not allowed; {allowed}",
                    a[i]
                ),
            ));
        }
    }
    Ok(())
}

fn mismatch(file: &str, shape: &[usize], want: String) -> NpyError {
    NpyError {
        path: file.to_string(),
        message: format!("shape {shape:?} does not match: expected {want}"),
    }
}

impl Recorded {
    pub fn open(dir: &Path) -> Result<Recorded, NpyError> {
        let mut tf = NpyArray::open(&dir.join("t.npy"))?;
        if tf.shape.len() != 1 {
            return Err(mismatch("t.npy", &tf.shape, "(T,)".into()));
        }
        let nt = tf.shape[0];
        if nt == 0 {
            return Err(bad(
                "t.npy",
                "the recording is empty (T = 0 frames); need at least one frame".into(),
            ));
        }
        let mut t = vec![0.0; nt];
        for (k, tk) in t.iter_mut().enumerate() {
            let mut one = [0.0];
            tf.read_frame(k, &mut one)?;
            *tk = one[0];
        }
        if let Some(k) = t.iter().position(|x| !x.is_finite()) {
            return Err(bad(
                "t.npy",
                format!(
                    "frame {k}: time {} is not finite; times must be finite and increasing",
                    t[k]
                ),
            ));
        }
        if let Some(k) = t.windows(2).position(|w| w[1] <= w[0]) {
            return Err(bad(
                "t.npy",
                format!(
                    "frame {}: time {} is not after frame {}'s {}; times must increase",
                    k + 1,
                    t[k + 1],
                    k,
                    t[k]
                ),
            ));
        }
        let v = NpyArray::open(&dir.join("v.npy"))?;
        if v.shape.len() != 3 || v.shape[0] != nt || v.shape[2] != 3 {
            return Err(mismatch("v.npy", &v.shape, format!("({nt}, N, 3)")));
        }
        let n = v.shape[1];
        if n == 0 {
            return Err(bad(
                "v.npy",
                "the recording has no particles (N = 0)".into(),
            ));
        }
        let optional = |name: &str, dims: usize| -> Result<Option<NpyArray>, NpyError> {
            let p = dir.join(name);
            if !p.exists() {
                return Ok(None);
            }
            let arr = NpyArray::open(&p)?;
            let ok = if dims == 3 {
                arr.shape == [nt, n, 3]
            } else {
                arr.shape == [nt, n]
            };
            if !ok {
                let want = if dims == 3 {
                    format!("({nt}, {n}, 3)")
                } else {
                    format!("({nt}, {n})")
                };
                return Err(mismatch(name, &arr.shape, want));
            }
            Ok(Some(arr))
        };
        Ok(Recorded {
            t,
            n,
            v,
            a: optional("a.npy", 3)?,
            rho: optional("rho.npy", 2)?,
            x: optional("x.npy", 3)?,
            buf: Vec::new(),
        })
    }

    /// What the recorded arrays can provide.
    pub fn provides(&self) -> Needs {
        Needs {
            velocity: true,
            acceleration: self.a.is_some(),
            forcing: false,
            density: self.rho.is_some(),
            position: self.x.is_some(),
            globals: false,
        }
    }

    /// The largest relative deviation of a time step from the first, and its frame.
    pub fn spacing_deviation(&self) -> Option<(usize, f64)> {
        if self.t.len() < 3 {
            return None;
        }
        let d = self.t[1] - self.t[0];
        self.t
            .windows(2)
            .enumerate()
            .map(|(k, w)| (k + 1, ((w[1] - w[0]) - d).abs() / d))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Uniform spacing of the times (relative tolerance 1e-9)?
    pub fn evenly_spaced(&self) -> bool {
        if self.t.len() < 2 {
            return true;
        }
        let d = self.t[1] - self.t[0];
        d > 0.0
            && self
                .t
                .windows(2)
                .all(|w| ((w[1] - w[0]) - d).abs() <= 1e-9 * d)
    }

    fn read3(
        arr: &mut NpyArray,
        k: usize,
        n: usize,
        buf: &mut Vec<f64>,
    ) -> Result<[Vec<f64>; 3], NpyError> {
        buf.resize(3 * n, 0.0);
        arr.read_frame(k, buf)?;
        let mut out = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for i in 0..n {
            for c in 0..3 {
                out[c][i] = buf[3 * i + c];
            }
        }
        Ok(out)
    }

    /// Frame `k` with the fields `needs` asks for (and the recording has).
    pub fn frame(&mut self, k: usize, needs: Needs, cs: f64) -> Result<Frame, NpyError> {
        let dt = if self.t.len() > 1 {
            if k > 0 {
                self.t[k] - self.t[k - 1]
            } else {
                self.t[1] - self.t[0]
            }
        } else {
            0.0
        };
        let n = self.n;
        let mut f = Frame {
            step: k as u64,
            t: self.t[k],
            dt,
            cs,
            rho0: 1.0,
            ..Frame::default()
        };
        let finite: fn(f64) -> bool = f64::is_finite;
        fn three(a: &[Vec<f64>; 3]) -> [&[f64]; 3] {
            [&a[0][..], &a[1][..], &a[2][..]]
        }
        if needs.velocity {
            f.v = Self::read3(&mut self.v, k, n, &mut self.buf)?;
            check_values(
                "v.npy",
                k,
                &three(&f.v),
                finite,
                "velocities must be finite",
            )?;
        }
        if needs.acceleration {
            if let Some(a) = self.a.as_mut() {
                f.a = Self::read3(a, k, n, &mut self.buf)?;
                check_values(
                    "a.npy",
                    k,
                    &three(&f.a),
                    finite,
                    "accelerations must be finite",
                )?;
            }
        }
        if needs.position {
            if let Some(x) = self.x.as_mut() {
                f.x = Self::read3(x, k, n, &mut self.buf)?;
                check_values("x.npy", k, &three(&f.x), finite, "positions must be finite")?;
            }
        }
        if needs.density {
            if let Some(r) = self.rho.as_mut() {
                let mut v = vec![0.0; n];
                r.read_frame(k, &mut v)?;
                check_values(
                    "rho.npy",
                    k,
                    &[&v[..]],
                    |x| x.is_finite() && x > 0.0,
                    "densities must be finite and > 0",
                )?;
                f.rho = v;
            }
        }
        Ok(f)
    }
}
