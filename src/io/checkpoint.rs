//! Checkpoint files: what they hold, how they are written and how they are refused.
//!
//! Layout (all integers little-endian):
//!
//! | bytes | what |
//! | --- | --- |
//! | 8 | magic `SPHTCKPT` |
//! | 4 | format version ([`FORMAT`]) |
//! | 4 | length H of the header |
//! | H | header: JSON ([`Header`]: program, build, scene fingerprint, step, t, stats offset) |
//! | 8 | length P of the payload |
//! | P | payload: postcard-encoded [`Payload`] (engine state, stage states, driver state) |
//! | 4 | CRC-32 of every byte before it |
//!
//! Writing is atomic: the file is written to a temporary name and fsynced, the current
//! checkpoint (if any) is linked to the `.prev.bin` name, the temporary file renamed
//! over the current name, and the directory fsynced; the current name always holds
//! a complete checkpoint, and the previous one is kept until the new one is complete. Reading checks, in order: the file is long enough, the magic, the
//! format, the checksum, the program version and build, the scene fingerprint — and
//! refuses with a [`CheckpointError`] that says which and why. Nothing is resumed from a
//! file that fails any of them.

use crate::buildinfo::{build_info, BuildInfo};
use serde::{Deserialize, Serialize};
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const MAGIC: &[u8; 8] = b"SPHTCKPT";
/// Bumped whenever the payload's layout or meaning changes (2: half neighbour list;
/// 4: the neighbour counts left the particle state; 6: the stages' states carry
/// what an ensemble merge needs — member count, particles per frame — and the
/// payload an ensemble's other members; 7: the particles carry the previous ρ of
/// the Morris–Monaghan switch; 8: the Cullen–Dehnen switch carries the previous ρ
/// too and its previous ∇·v is the density-change estimate; 9: the global stage
/// carries the |k| ≤ 6 fit's series; 10: and the close-pair ratio's; 11: the spectrum
/// stage carries its normalised-interpolation estimator; 12: and that estimator's
/// per-shell and shell-step errors).
pub const FORMAT: u32 = 12;

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("no checkpoint at {0}")]
    Missing(PathBuf),
    #[error("cannot read checkpoint {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("checkpoint {path} is truncated: {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("{path} is not an sphturb checkpoint (bad magic bytes)")]
    NotCheckpoint { path: PathBuf },
    #[error("checkpoint {path} is corrupt: {what}")]
    Corrupt { path: PathBuf, what: String },
    #[error("checkpoint {path} was written by an incompatible program: {what}")]
    Incompatible { path: PathBuf, what: String },
    #[error("checkpoint {path} belongs to another run: {what}")]
    Foreign { path: PathBuf, what: String },
}

/// The readable part of a checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Header {
    pub program: String,
    pub git_revision: String,
    pub rustc: String,
    pub rustflags: String,
    pub target: String,
    /// [`fingerprint`] of the run's scene and options.
    pub fingerprint: String,
    pub step: u64,
    pub t: f64,
    /// Bytes of the stats file that belong to the run up to this checkpoint.
    pub stats_offset: u64,
    /// The run had ended (completed or failed) when this was written.
    pub finished: bool,
}

impl Header {
    pub fn new(fingerprint: String, step: u64, t: f64, stats_offset: u64) -> Header {
        let b = build_info();
        Header {
            program: format!("sphturb {}", b.version),
            git_revision: b.git_revision.to_string(),
            rustc: b.rustc.to_string(),
            rustflags: b.rustflags.to_string(),
            target: b.target.to_string(),
            fingerprint,
            step,
            t,
            stats_offset,
            finished: false,
        }
    }
}

/// The state a resume needs beyond the engine and the stages.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct DriverState {
    /// Frames pushed to the stages so far.
    pub frames: u64,
    /// Next report time (`--every-time`).
    pub next_report_t: Option<f64>,
    /// The `--start auto` detector.
    pub detector: crate::stats::stationarity::DetectorState,
    /// When the statistics started (`--start auto`).
    pub started: Option<f64>,
    /// Next checkpoint time (`--checkpoint-every-time`).
    pub next_checkpoint_t: Option<f64>,
    /// Wall seconds of the earlier segments of the run.
    pub wall_s: f64,
    /// Snapshots written so far.
    pub snapshots: u64,
}

/// Everything below the header.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Payload {
    pub engine: Vec<u8>,
    pub stages: Vec<(String, Vec<u8>)>,
    pub driver: DriverState,
    /// An ensemble's members 1…K−1 (member 0 is the fields above); empty for one run.
    pub members: Vec<MemberState>,
}

/// One ensemble member's state in a checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MemberState {
    pub engine: Vec<u8>,
    pub stages: Vec<(String, Vec<u8>)>,
    pub driver: DriverState,
}

/// FNV-1a (64 bit) of the run's scene text and options text: two runs with the same
/// fingerprint simulate the same thing.
pub fn fingerprint(scene_toml: &str, options_json: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in scene_toml
        .bytes()
        .chain(std::iter::once(0u8))
        .chain(options_json.bytes())
    {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The encoded file (see the module header).
pub fn encode(header: &Header, payload: &Payload) -> Vec<u8> {
    let head = serde_json::to_vec(header).expect("header serialises");
    let body = postcard::to_stdvec(payload).expect("payload serialises");
    let mut out = Vec::with_capacity(28 + head.len() + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend_from_slice(&(head.len() as u32).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&body);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Decodes and checks a file's bytes: structure and checksum only (see [`check`]).
pub fn decode(path: &Path, bytes: &[u8]) -> Result<(Header, Payload), CheckpointError> {
    let trunc = |what: &str| CheckpointError::Truncated {
        path: path.to_path_buf(),
        what: format!("{what} ({} bytes in the file)", bytes.len()),
    };
    if bytes.len() < 8 {
        return Err(trunc("shorter than the magic bytes"));
    }
    if &bytes[..8] != MAGIC {
        return Err(CheckpointError::NotCheckpoint {
            path: path.to_path_buf(),
        });
    }
    if bytes.len() < 16 {
        return Err(trunc("ends inside the preamble"));
    }
    let format = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if format != FORMAT {
        return Err(CheckpointError::Incompatible {
            path: path.to_path_buf(),
            what: format!("checkpoint format {format}, this program reads format {FORMAT}"),
        });
    }
    let hl = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    let body_at = 16 + hl + 8;
    if bytes.len() < body_at {
        return Err(trunc("ends inside the header"));
    }
    let bl = u64::from_le_bytes(bytes[16 + hl..body_at].try_into().expect("8 bytes")) as usize;
    let expected = body_at.checked_add(bl).and_then(|v| v.checked_add(4));
    match expected {
        Some(e) if bytes.len() == e => {}
        Some(e) if bytes.len() < e => {
            return Err(trunc(&format!("the payload needs {e} bytes")));
        }
        _ => {
            return Err(CheckpointError::Corrupt {
                path: path.to_path_buf(),
                what: format!(
                    "the lengths it records do not add up to its size ({} bytes)",
                    bytes.len()
                ),
            })
        }
    }
    let n = bytes.len();
    let stored = u32::from_le_bytes(bytes[n - 4..].try_into().expect("4 bytes"));
    let crc = crc32fast::hash(&bytes[..n - 4]);
    if crc != stored {
        return Err(CheckpointError::Corrupt {
            path: path.to_path_buf(),
            what: format!("checksum mismatch (stored {stored:08x}, computed {crc:08x})"),
        });
    }
    let corrupt = |what: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        what,
    };
    let header: Header = serde_json::from_slice(&bytes[16..16 + hl])
        .map_err(|e| corrupt(format!("header does not parse: {e}")))?;
    let payload: Payload = postcard::from_bytes(&bytes[body_at..body_at + bl])
        .map_err(|e| corrupt(format!("payload does not decode: {e}")))?;
    Ok((header, payload))
}

/// Refuses a checkpoint from another program version or build (unless
/// `allow_build_change`, which still needs the same version), or from another run.
pub fn check(
    path: &Path,
    header: &Header,
    fingerprint: &str,
    allow_build_change: bool,
) -> Result<(), CheckpointError> {
    let b: BuildInfo = build_info();
    let program = format!("sphturb {}", b.version);
    let incompatible = |what: String| CheckpointError::Incompatible {
        path: path.to_path_buf(),
        what,
    };
    if header.program != program {
        return Err(incompatible(format!(
            "written by {}, this is {program}",
            header.program
        )));
    }
    if !allow_build_change {
        for (what, theirs, ours) in [
            ("git revision", header.git_revision.as_str(), b.git_revision),
            ("compiler", header.rustc.as_str(), b.rustc),
            ("build flags", header.rustflags.as_str(), b.rustflags),
            ("target", header.target.as_str(), b.target),
        ] {
            if theirs != ours {
                return Err(incompatible(format!(
                    "{what} `{theirs}`, this binary has `{ours}`; a different build may not continue bit for bit (pass --allow-build-change to resume anyway)"
                )));
            }
        }
    }
    if header.fingerprint != fingerprint {
        return Err(CheckpointError::Foreign {
            path: path.to_path_buf(),
            what: format!(
                "its scene and options fingerprint is {}, this run directory's is {fingerprint}",
                header.fingerprint
            ),
        });
    }
    Ok(())
}

/// Reads and decodes a checkpoint file.
pub fn read(path: &Path) -> Result<(Header, Payload), CheckpointError> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CheckpointError::Missing(path.to_path_buf()))
        }
        Err(e) => {
            return Err(CheckpointError::Io {
                path: path.to_path_buf(),
                source: e,
            })
        }
    };
    decode(path, &bytes)
}

/// The name the previous checkpoint is kept under.
pub fn previous_path(path: &Path) -> PathBuf {
    path.with_extension("prev.bin")
}

/// Writes `bytes` to `path` atomically, keeping the old file as [`previous_path`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("bin.tmp");
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    if path.exists() {
        // The current file becomes the previous one without ever leaving `path`
        // empty: a second link to it, renamed over the old previous file.
        let prev = previous_path(path);
        let prev_tmp = prev.with_extension("bin.tmp");
        let _ = fs::remove_file(&prev_tmp);
        if fs::hard_link(path, &prev_tmp).is_err() {
            fs::copy(path, &prev_tmp)?;
        }
        fs::rename(&prev_tmp, &prev)?;
    }
    // Atomic replacement: `path` names the old or the new file, never neither.
    fs::rename(&tmp, path)?;
    if let Some(dir) = path.parent() {
        // The renames are durable once the directory is.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}
