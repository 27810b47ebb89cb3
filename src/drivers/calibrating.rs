//! The run directory while a stream calibrates, before its first step: the pilot
//! (`eos.pilot_dynamical_times`), the Δt probe (`dt_probe.rs`) and the Mach pilot
//! (`eos.mach_pilot`) each run a simulation of their own — minutes at 32³ and above —
//! and a run stopped among them once left nothing behind.
//!
//! With `--out DIR` the directory is created before the first calibration and holds
//! `calibration.json`: the command line, the scene text before any calibration, and
//! each calibration's result as it completes (written whole through a temporary file
//! and a rename, so a kill leaves the previous version). `sphturb resume DIR` on such
//! a directory runs the recorded command again, reusing every recorded result — the
//! calibrations are deterministic, so the run is the one an uninterrupted command
//! gives, bit for bit — and the file is removed once `scene.toml` and `run.json` are
//! written. Not under mpirun (ranks would race on the directory): there the
//! directory appears at the first step, as before. [`calibrate`] runs the sequence
//! (pilot → probe → Mach pilot), reusing and recording each step.

use crate::drivers::pilot::{MachPilot, MachPilotError, PilotReport};
use crate::drivers::progress::Progress;
use crate::drivers::rundir::RunDirError;
use crate::error::Unstable;
use crate::scene::calibration::DtProbe;
use crate::scene::Resolved;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};

/// The file an interrupted calibration leaves (the run directory's layout,
/// `rundir.rs`).
pub use crate::drivers::rundir::CALIBRATION_FILE as FILE;

/// What `calibration.json` holds.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Calibrations {
    /// The command line that started the run.
    pub command: Vec<String>,
    /// The scene text before any calibration (the `scene.toml` form).
    pub scene: String,
    pub pilot: Option<PilotReport>,
    pub dt_probe: Option<DtProbe>,
    pub mach_pilot: Option<MachPilot>,
}

/// A run directory in its calibration phase.
pub struct CalibratingDir {
    root: PathBuf,
    pub record: Calibrations,
}

/// Whether a directory holds only an interrupted calibration.
pub fn is_calibrating(root: &Path) -> bool {
    root.join(FILE).exists() && !root.join("run.json").exists()
}

/// Reads an interrupted calibration's record.
pub fn read(root: &Path) -> Result<Calibrations, RunDirError> {
    let path = root.join(FILE);
    let text = fs::read_to_string(&path).map_err(|source| RunDirError::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RunDirError::Malformed {
        path: path.display().to_string(),
        what: e.to_string(),
    })
}

impl CalibratingDir {
    /// A new run's directory (refused when non-empty unless `force` and it is an
    /// sphturb run directory, as `RunDir::create`), or, with `resumed`, the one an
    /// interrupted calibration of this scene left, its results kept.
    pub fn begin(
        root: &Path,
        force: bool,
        resumed: bool,
        command: &[String],
        scene: &str,
    ) -> Result<CalibratingDir, RunDirError> {
        if resumed {
            let record = read(root)?;
            // The first line names the build that wrote it; the scene is the rest.
            let body = |t: &str| -> String {
                t.lines()
                    .filter(|l| !l.starts_with('#'))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            if body(&record.scene) != body(scene) {
                return Err(RunDirError::Malformed {
                    path: root.join(FILE).display().to_string(),
                    what: "its scene is not the one the recorded command loads now (the scene file changed since): start a new run".into(),
                });
            }
            return Ok(CalibratingDir {
                root: root.to_path_buf(),
                record,
            });
        }
        if is_calibrating(root) && force {
            fs::remove_dir_all(root).map_err(|source| RunDirError::Io {
                path: root.display().to_string(),
                source,
            })?;
        }
        if is_calibrating(root) {
            return Err(RunDirError::Calibrating {
                path: root.display().to_string(),
            });
        }
        crate::drivers::rundir::RunDir::create(root, force)?;
        let dir = CalibratingDir {
            root: root.to_path_buf(),
            record: Calibrations {
                command: command.to_vec(),
                scene: scene.to_string(),
                ..Calibrations::default()
            },
        };
        dir.save()?;
        Ok(dir)
    }

    /// Writes the record whole (temporary file, then rename).
    pub fn save(&self) -> Result<(), RunDirError> {
        let path = self.root.join(FILE);
        let tmp = self.root.join(format!("{FILE}.tmp"));
        let text = serde_json::to_string_pretty(&self.record).expect("calibrations serialise");
        let io = |p: &Path| {
            let p = p.display().to_string();
            move |source| RunDirError::Io { path: p, source }
        };
        fs::write(&tmp, text + "\n").map_err(io(&tmp))?;
        fs::rename(&tmp, &path).map_err(io(&path))
    }
}

/// Removes the record once the run's definition is written (no error when absent).
pub fn finish(root: &Path) -> Result<(), RunDirError> {
    let path = root.join(FILE);
    match fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(RunDirError::Io {
            path: path.display().to_string(),
            source: e,
        }),
        _ => Ok(()),
    }
}

/// The calibrations a stream runs before its first step, in order: the pilot (where
/// the scene asks, `eos.pilot_dynamical_times`), the Δt probe (`probe`), the Mach
/// pilot (where the scene asks, `eos.mach_pilot`) over the window from `from`, for
/// `members` lock-stepped members, its bar on stderr with `progress`.
pub struct Plan {
    pub probe: bool,
    pub from: f64,
    pub members: usize,
    pub progress: bool,
}

/// Why a stream's calibration stopped.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("{0}")]
    Pilot(Unstable),
    #[error("the probe run that fixes Δt went unstable: {0}")]
    Probe(Unstable),
    #[error(transparent)]
    MachPilot(#[from] MachPilotError),
    #[error(transparent)]
    Dir(#[from] RunDirError),
}

/// Runs the calibrations of `plan` on `cfg` in order, each reused where `dir` has
/// recorded it and recorded there as it finishes; returns the calibrated scene (with
/// the probe's fixed Δt and record, `dt_probe`, where it probed).
pub fn calibrate(
    cfg: Resolved,
    mut dir: Option<&mut CalibratingDir>,
    plan: &Plan,
) -> Result<Resolved, CalibrateError> {
    use crate::drivers::pilot;
    let recorded = dir.as_ref().map(|d| d.record.clone()).unwrap_or_default();
    let mut cfg = match &recorded.pilot {
        Some(p) => pilot::apply(&cfg, p),
        None => {
            let c = pilot::calibrate(&cfg).map_err(CalibrateError::Pilot)?;
            if let (Some(d), Some(p)) = (dir.as_deref_mut(), &c.pilot) {
                d.record.pilot = Some(p.clone());
                d.save()?;
            }
            c
        }
    };
    if plan.probe {
        let p = match recorded.dt_probe {
            Some(p) => p,
            None => {
                let p = crate::drivers::dt_probe::probe(&cfg).map_err(CalibrateError::Probe)?;
                if let Some(d) = dir.as_deref_mut() {
                    d.record.dt_probe = Some(p);
                    d.save()?;
                }
                p
            }
        };
        cfg.scene.time.fixed_dt = Some(p.fixed_dt);
        cfg.dt_probe = Some(p);
    }
    Ok(match &recorded.mach_pilot {
        Some(m) => pilot::apply_mach(&cfg, m),
        None => {
            let progress = match (plan.progress, cfg.scene.eos.mach_pilot) {
                (true, true) => Progress::new(true, cfg.t_end, 0.0, None).labelled(&format!(
                    "Mach pilot ({}³ × {})",
                    cfg.mach_pilot_n(),
                    plan.members
                )),
                _ => Progress::silent(),
            };
            let c = pilot::mach_pilot_with_progress(&cfg, plan.from, plan.members, &progress)?;
            if let (Some(d), Some(m)) = (dir, &c.mach_pilot) {
                d.record.mach_pilot = Some(m.clone());
                d.save()?;
            }
            c
        }
    })
}
