//! The resume state: what an [`OnlineSession`](crate::OnlineSession) with a checkpoint
//! directory saves at every graph cycle besides `graph.og` and `model/`, so that
//! [`OnlineSession::resume`](crate::OnlineSession::resume) and `run --resume` continue the
//! collision-map log and the local map instead of starting them empty.
//!
//! One file per graph cycle, `DIR/resume-CYCLE.state` (`CYCLE` the graph's cycle count after
//! the update, six digits), written atomically *before* `graph.og` of that cycle; once
//! `graph.og` is in place the states of other cycles are removed. So at any moment of a
//! kill the directory holds the state that belongs to the graph on disk (the resumed run
//! looks for the one whose cycle is the graph's), and at most one more.
//!
//! Format: an 8-byte magic `TRAVRSM\0`, the format version (u32 LE, now 1), the payload
//! length (u64 LE), the payload's CRC-32 (u32 LE), then the bincode payload
//! ([`ResumeState`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::frontend::FrontEndState;

const MAGIC: &[u8; 8] = b"TRAVRSM\0";
/// Format version of resume-state files; bumped on any change of the stored layout.
pub const RESUME_FORMAT_VERSION: u32 = 1;
const HEADER_LEN: usize = 8 + 4 + 8 + 4;

/// A session's state right after a graph cycle, besides the graph and the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResumeState {
    /// The graph's cycle count after the update this state follows (`OGraph::cycle`).
    pub graph_cycle: u64,
    /// The front end: collision-map log, local map, newest pose, cycle and snapshot clocks.
    pub front: FrontEndState,
    /// The operator's collision flag in force.
    pub collision: bool,
    /// Time of the newest input handled, seconds: a resumed session skips every input
    /// before it…
    pub skip_time: f64,
    /// …and the first `skip_count` inputs at exactly `skip_time` (those handled already).
    pub skip_count: u64,
    /// Per graph node, the update cycle of its cube when it was last submitted to the learner
    /// (what marks a cube `changed` in the next submission), sorted by node.
    pub submitted: Vec<(u32, u64)>,
}

/// `DIR/resume-CYCLE.state`.
pub fn state_path(dir: &Path, graph_cycle: u64) -> PathBuf {
    dir.join(format!("resume-{graph_cycle:06}.state"))
}

/// The resume-state files in `dir`, with their cycles, sorted by cycle.
pub fn state_files(dir: &Path) -> Vec<(u64, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let cycle = name.strip_prefix("resume-")?.strip_suffix(".state")?;
            Some((cycle.parse().ok()?, e.path()))
        })
        .collect();
    found.sort();
    found
}

impl ResumeState {
    /// The state in the file format (header + payload).
    ///
    /// # Errors
    /// Encoding failed (it does not for a valid state).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let payload = bincode::serde::encode_to_vec(self, bincode::config::standard())
            .context("resume state: encoding failed")?;
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&RESUME_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        Ok(out)
    }

    /// Decodes a state from [`to_bytes`](Self::to_bytes) output; `path` names the source in
    /// errors.
    ///
    /// # Errors
    /// `PATH: …` for a wrong magic or version, a truncated payload, a checksum mismatch, or
    /// content that does not decode or is inconsistent (a non-finite time, states out of order).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let p = path.display();
        if bytes.len() < HEADER_LEN || &bytes[..8] != MAGIC {
            bail!("{p}: not a resume state (missing header)");
        }
        let le4 = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let version = le4(&bytes[8..12]);
        if version != RESUME_FORMAT_VERSION {
            bail!(
                "{p}: resume-state format version {version}, this build reads {RESUME_FORMAT_VERSION}"
            );
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(len8);
        let payload = &bytes[HEADER_LEN..];
        if payload.len() as u64 != len {
            bail!(
                "{p}: truncated: {} payload bytes, header says {len}",
                payload.len()
            );
        }
        if crc32fast::hash(payload) != le4(&bytes[20..24]) {
            bail!("{p}: checksum mismatch");
        }
        let (state, used): (Self, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| anyhow::anyhow!("{p}: decoding failed: {e}"))?;
        if used != payload.len() {
            bail!("{p}: {} trailing bytes", payload.len() - used);
        }
        let f = &state.front;
        let times = [
            f.start,
            f.cycle_start,
            f.last_time,
            f.snapshot_times.0,
            f.snapshot_times.1,
        ];
        if !state.skip_time.is_finite() || times.iter().flatten().any(|t| !t.is_finite()) {
            bail!("{p}: a non-finite time");
        }
        Ok(state)
    }

    /// Writes the state to `path` atomically and durably ([`crate::durable`]).
    ///
    /// # Errors
    /// As [`crate::durable::write_atomic`].
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::durable::write_atomic(path, &self.to_bytes()?)
    }

    /// Reads a state saved by [`save`](Self::save).
    ///
    /// # Errors
    /// The file cannot be read, or as [`from_bytes`](Self::from_bytes).
    pub fn load(path: &Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
        Self::from_bytes(&bytes, path)
    }
}
