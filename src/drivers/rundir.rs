//! The run directory of `sphturb stream --out DIR`: one place for everything a long
//! run writes, so that `sphturb resume DIR` and `sphturb report DIR` need nothing else.
//!
//! | path | what |
//! | --- | --- |
//! | `scene.toml` | the resolved scene, every default filled in (the run's definition) |
//! | `run.json` | the stream options, checkpoint and snapshot plan, pilot and Mach-pilot results, build, command line |
//! | `stats.jsonl` | the JSON-lines records (header, stats, diag, notice, error, summary) |
//! | `checkpoint.bin` | the latest checkpoint (`checkpoint.rs`) |
//! | `checkpoint.prev.bin` | the one before it, kept until the new one is complete |
//! | `snapshots/step_NNNNNNNNNN/` | particle fields on request (`snapshot.rs`) |
//! | `report/` | `report.md` and the SVG figures (`report.rs`) |
//! | `calibration.json` | before the first step only: the command and the calibrations that finished (`calibrating.rs`) |
//!
//! Invariants: a directory is only created empty (or, with `--force`, over an earlier
//! run directory — never over an unrelated non-empty directory); `scene.toml` and
//! `run.json` are written once, before the first step, and their text's fingerprint
//! is what every checkpoint of the run carries.

use crate::drivers::pilot::{MachPilot, PilotReport};
use crate::drivers::stream::StreamOptions;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RunDirError {
    #[error("run directory {path} is not empty ({entries} entries); choose a new directory, pass --force to replace an earlier run, or `sphturb resume {path}` to continue it")]
    NotEmpty { path: String, entries: usize },
    #[error(
        "refusing --force on {path}: it holds no run.json, so it is not an sphturb run directory"
    )]
    NotRunDir { path: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("run directory {path} was stopped during its calibration (pilot, Δt probe or Mach pilot; calibration.json holds what finished): `sphturb resume {path}` continues it, or pass --force to start over")]
    Calibrating { path: String },
    #[error("run directory {path} lacks {what}")]
    Missing { path: String, what: String },
    #[error("malformed {path}: {what}")]
    Malformed { path: String, what: String },
}

/// The file a stream's calibration keeps before the first step (`calibrating.rs`).
pub const CALIBRATION_FILE: &str = "calibration.json";

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// When checkpoints are written (any that is set; at least one is, with `--out`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct CheckpointPlan {
    pub every_steps: Option<u64>,
    pub every_time: Option<f64>,
    pub every_wall_s: Option<f64>,
}

/// A run split into domains (`--domains R`, or `mpirun -n R` without `--ensemble`):
/// how many, and how the cuts follow the particles (`--balance`). A checkpoint
/// then holds every domain's state, and the run resumes over the same R, in one
/// process or over R ranks.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct SplitSpec {
    pub domains: usize,
    pub balance: crate::sph::domain::Balance,
}

/// What a new run directory is to hold besides the scene and the stream's options.
#[derive(Clone, Debug, Default)]
pub struct DirPlan {
    pub checkpoint: CheckpointPlan,
    pub snapshot_every: Option<u64>,
    pub snapshot_formats: Option<Vec<crate::io::snapshot::Format>>,
    pub split: Option<SplitSpec>,
}

/// What the run is: everything that decides its results besides the scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSpec {
    pub options: StreamOptions,
    pub checkpoint: CheckpointPlan,
    /// Write particle snapshots every this many steps.
    pub snapshot_every: Option<u64>,
    /// The snapshot formats; absent (the default `npy,vtk`) in run.json when not named,
    /// so that runs made before the option keep their fingerprint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snapshot_formats: Option<Vec<crate::io::snapshot::Format>>,
    pub pilot: Option<PilotReport>,
    /// The Mach pilot's result (`eos.mach_pilot`); absent without one, so that runs
    /// made before it keep their fingerprint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mach_pilot: Option<MachPilot>,
    /// The run's split into domains; absent for one domain, so that runs made before
    /// it keep their fingerprint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitSpec>,
}

impl RunSpec {
    /// The snapshot formats to write.
    pub fn formats(&self) -> &[crate::io::snapshot::Format] {
        self.snapshot_formats
            .as_deref()
            .unwrap_or(&crate::io::snapshot::Format::DEFAULT)
    }

    /// The text the fingerprint covers: the spec without what does not change the
    /// results (thread count, stage threading, wall-clock schedules).
    pub fn identity_text(&self) -> String {
        let mut s = self.clone();
        s.options.threads = 0;
        s.options.mode = crate::pipeline::Mode::Inline;
        s.checkpoint.every_wall_s = None;
        serde_json::to_string(&s).expect("spec serialises")
    }
}

#[derive(Clone, Debug)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn scene(&self) -> PathBuf {
        self.root.join("scene.toml")
    }
    pub fn run_json(&self) -> PathBuf {
        self.root.join("run.json")
    }
    pub fn stats(&self) -> PathBuf {
        self.root.join("stats.jsonl")
    }
    pub fn checkpoint(&self) -> PathBuf {
        self.root.join("checkpoint.bin")
    }
    pub fn snapshots(&self) -> PathBuf {
        self.root.join("snapshots")
    }
    pub fn report(&self) -> PathBuf {
        self.root.join("report")
    }

    /// Creates (or, with `force`, empties an earlier run's) directory.
    pub fn create(root: &Path, force: bool) -> Result<RunDir, RunDirError> {
        let dir = RunDir {
            root: root.to_path_buf(),
        };
        if root.exists() {
            // The run's own calibration record (`calibrating.rs`) does not count.
            let entries = fs::read_dir(root)
                .map_err(io(root))?
                .filter(|e| {
                    e.as_ref()
                        .map(|e| e.file_name() != CALIBRATION_FILE)
                        .unwrap_or(true)
                })
                .count();
            if entries > 0 {
                if !force {
                    return Err(RunDirError::NotEmpty {
                        path: root.display().to_string(),
                        entries,
                    });
                }
                if !dir.run_json().exists() {
                    return Err(RunDirError::NotRunDir {
                        path: root.display().to_string(),
                    });
                }
                fs::remove_dir_all(root).map_err(io(root))?;
            }
        }
        fs::create_dir_all(root).map_err(io(root))?;
        Ok(dir)
    }

    /// Opens an existing run directory (for resume and report).
    pub fn open(root: &Path) -> Result<RunDir, RunDirError> {
        let dir = RunDir {
            root: root.to_path_buf(),
        };
        for (p, what) in [
            (dir.scene(), "scene.toml"),
            (dir.run_json(), "run.json"),
            (dir.stats(), "stats.jsonl"),
        ] {
            if !p.exists() {
                return Err(RunDirError::Missing {
                    path: root.display().to_string(),
                    what: what.into(),
                });
            }
        }
        Ok(dir)
    }

    /// Writes the scene text and the run description (once, at the start).
    pub fn write_definition(
        &self,
        scene_toml: &str,
        spec: &RunSpec,
        command: &[String],
    ) -> Result<(), RunDirError> {
        fs::write(self.scene(), scene_toml).map_err(io(&self.scene()))?;
        let doc = serde_json::json!({
            "spec": spec,
            "build": crate::buildinfo::build_info(),
            "command": command,
            "fingerprint": crate::io::checkpoint::fingerprint(scene_toml, &spec.identity_text()),
        });
        let text = serde_json::to_string_pretty(&doc).expect("run.json serialises");
        fs::write(self.run_json(), text + "\n").map_err(io(&self.run_json()))
    }

    /// The scene text and the run spec, as written at the start.
    pub fn read_definition(&self) -> Result<(String, RunSpec), RunDirError> {
        let scene = fs::read_to_string(self.scene()).map_err(io(&self.scene()))?;
        let text = fs::read_to_string(self.run_json()).map_err(io(&self.run_json()))?;
        let malformed = |what: String| RunDirError::Malformed {
            path: self.run_json().display().to_string(),
            what,
        };
        let doc: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        let spec: RunSpec = serde_json::from_value(doc["spec"].clone())
            .map_err(|e| malformed(format!("field `spec`: {e}")))?;
        Ok((scene, spec))
    }
}

/// The scene as the run directory stores it: a comment line, then every field.
pub fn scene_text(scene: &crate::scene::Scene) -> String {
    let b = crate::buildinfo::build_info();
    format!(
        "# Resolved scene, every default filled in; written by sphturb {} ({}).\n{}",
        b.version,
        b.git_revision,
        toml::to_string(scene).expect("a scene serialises to TOML")
    )
}
