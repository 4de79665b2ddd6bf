//! Saving and loading the whole graph: versioned, checksummed, written atomically.

use std::collections::BTreeMap;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use crate::config::OGraphConfig;
use crate::error::{OGraphError, Result};
use crate::graph::{Column, Node, NodeId, OGraph};

/// File magic of saved graphs.
const MAGIC: &[u8; 8] = b"OGRAPH\0\x01";
/// Format version of saved graphs; bumped on any change of the stored layout.
pub const FORMAT_VERSION: u32 = 4;
/// Header: magic, version (u32), payload length (u64), CRC-32 of the payload (u32).
const HEADER_LEN: usize = 8 + 4 + 8 + 4;

/// The stored form: every field of the graph, columns sorted so files are deterministic.
#[derive(Serialize, Deserialize)]
struct GraphFile {
    config: OGraphConfig,
    nodes: Vec<Node>,
    edges: Vec<(NodeId, NodeId)>,
    columns: Vec<([i32; 2], Column)>,
    cycle: u64,
    last_node: Option<NodeId>,
    last_time: Option<f64>,
}

/// Encoding of one piece of the payload, whatever its type.
mod erased {
    /// A value bincode encodes with the graph file's configuration.
    pub trait Encode {
        fn encode(&self) -> std::result::Result<Vec<u8>, bincode::error::EncodeError>;
    }

    impl<T: serde::Serialize> Encode for T {
        fn encode(&self) -> std::result::Result<Vec<u8>, bincode::error::EncodeError> {
            bincode::serde::encode_to_vec(self, bincode::config::standard())
        }
    }
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp-{}", std::process::id()));
    path.with_file_name(name)
}

impl OGraph {
    /// The graph encoded in the file format (header + payload), evicted tiles included
    /// (read back: the whole graph is in memory for the call; [`save`](Self::save) is not).
    ///
    /// # Errors
    /// [`OGraphError::CorruptFile`] if encoding fails (it does not for a valid graph); as
    /// [`get`](Self::get) for an evicted tile.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let loaded = self.load_evicted(self.evicted_tiles())?;
        let mut columns: Vec<([i32; 2], Column)> = self
            .columns
            .iter()
            .map(|(k, v)| (*k, v.clone()))
            .chain(loaded)
            .collect();
        columns.sort_unstable_by_key(|(k, _)| *k);
        let file = GraphFile {
            config: self.config.clone(),
            nodes: self.nodes.clone(),
            edges: self.edges.clone(),
            columns,
            cycle: self.cycle,
            last_node: self.last_node,
            last_time: self.last_time,
        };
        let payload =
            bincode::serde::encode_to_vec(&file, bincode::config::standard()).map_err(|e| {
                OGraphError::CorruptFile {
                    path: PathBuf::new(),
                    message: format!("encoding failed: {e}"),
                }
            })?;
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        Ok(out)
    }

    /// Decodes a graph from [`to_bytes`](Self::to_bytes) output; `path` only names the source
    /// in errors.
    ///
    /// # Errors
    /// [`OGraphError::CorruptFile`] for a wrong magic or version, a truncated payload, a
    /// checksum mismatch, undecodable or inconsistent content.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let corrupt = |message: String| OGraphError::CorruptFile {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < HEADER_LEN || &bytes[..8] != MAGIC {
            return Err(corrupt("missing ograph header".into()));
        }
        let mut b4 = [0u8; 4];
        let mut b8 = [0u8; 8];
        b4.copy_from_slice(&bytes[8..12]);
        let version = u32::from_le_bytes(b4);
        if version != FORMAT_VERSION {
            return Err(corrupt(format!(
                "format version {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        b8.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(b8);
        b4.copy_from_slice(&bytes[20..24]);
        let crc = u32::from_le_bytes(b4);
        let payload = &bytes[HEADER_LEN..];
        if payload.len() as u64 != len {
            return Err(corrupt(format!(
                "truncated: {} payload bytes, header says {len}",
                payload.len()
            )));
        }
        if crc32fast::hash(payload) != crc {
            return Err(corrupt("checksum mismatch".into()));
        }
        let (file, used): (GraphFile, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| corrupt(format!("decoding failed: {e}")))?;
        if used != payload.len() {
            return Err(corrupt(format!("{} trailing bytes", payload.len() - used)));
        }
        file.config
            .validate()
            .map_err(|e| corrupt(format!("invalid config: {e}")))?;
        for (i, n) in file.nodes.iter().enumerate() {
            if n.id as usize != i || !n.position.iter().all(|v| v.is_finite()) {
                return Err(corrupt(format!("node {i} is inconsistent")));
            }
        }
        let n_nodes = file.nodes.len();
        if file
            .edges
            .iter()
            .any(|&(a, b)| a as usize >= n_nodes || b as usize >= n_nodes)
            || file.last_node.is_some_and(|n| n as usize >= n_nodes)
        {
            return Err(corrupt("an edge names a missing node".into()));
        }
        let mut columns = FxHashMap::default();
        for (k, col) in file.columns {
            if col.windows(2).any(|w| w[0].0 >= w[1].0) {
                return Err(corrupt(format!("column {k:?} is not sorted")));
            }
            if columns.insert(k, col).is_some() {
                return Err(corrupt(format!("column {k:?} appears twice")));
            }
        }
        OGraph::from_parts(
            file.config,
            file.nodes,
            file.edges,
            columns,
            file.cycle,
            file.last_node,
            file.last_time,
        )
    }

    /// Writes the payload of [`to_bytes`](Self::to_bytes) to `out` in pieces (the columns a
    /// strip of tiles at a time, evicted ones read back for their strip only), so that saving
    /// holds at most one strip beyond the graph's memory; returns its length and CRC-32.
    fn write_payload(&self, out: &mut impl Write) -> Result<(u64, u32)> {
        let encode_err = |e: bincode::error::EncodeError| OGraphError::CorruptFile {
            path: PathBuf::new(),
            message: format!("encoding failed: {e}"),
        };
        let mut crc = crc32fast::Hasher::new();
        let mut len = 0u64;
        let mut io_error = None;
        let mut emit = |bytes: Vec<u8>| {
            crc.update(&bytes);
            len += bytes.len() as u64;
            if io_error.is_none()
                && let Err(e) = out.write_all(&bytes)
            {
                io_error = Some(e);
            }
        };
        let enc = |v: &dyn erased::Encode| v.encode().map_err(encode_err);
        // The fields of `GraphFile` in order; bincode writes a struct as its fields one after
        // another and a sequence as its length (u64) and its elements, so the pieces are the
        // bytes `to_bytes` writes.
        emit(enc(&self.config)?);
        emit(enc(&self.nodes)?);
        emit(enc(&self.edges)?);
        let evicted = self.evicted_tiles();
        let mut strips: BTreeMap<i32, Vec<[i32; 2]>> = BTreeMap::new();
        for t in &evicted {
            strips.entry(t[0]).or_default().push(*t);
        }
        for c in self.columns.keys() {
            strips.entry(crate::spill::tile_of(*c)[0]).or_default();
        }
        let total = self.memory().columns as u64;
        emit(enc(&total)?);
        let mut resident_by_strip: BTreeMap<i32, Vec<[i32; 2]>> = BTreeMap::new();
        for c in self.columns.keys() {
            resident_by_strip
                .entry(crate::spill::tile_of(*c)[0])
                .or_default()
                .push(*c);
        }
        let mut written = 0u64;
        for (tx, tiles) in &strips {
            let loaded = self.load_evicted(tiles.iter().copied())?;
            let mut cols: Vec<(&[i32; 2], &Column)> = resident_by_strip
                .get(tx)
                .into_iter()
                .flatten()
                .filter_map(|c| self.columns.get_key_value(c))
                .chain(&loaded)
                .collect();
            cols.sort_unstable_by_key(|(c, _)| **c);
            for (c, col) in cols {
                emit(enc(&(c, col))?);
                written += 1;
            }
        }
        if written != total {
            return Err(OGraphError::CorruptFile {
                path: PathBuf::new(),
                message: format!("{written} columns written, {total} counted"),
            });
        }
        emit(enc(&self.cycle)?);
        emit(enc(&self.last_node)?);
        emit(enc(&self.last_time)?);
        if let Some(source) = io_error {
            return Err(OGraphError::Io {
                path: PathBuf::new(),
                source,
            });
        }
        Ok((len, crc.finalize()))
    }

    /// Saves the whole graph to `path` (evicted tiles included: the same bytes as
    /// [`to_bytes`](Self::to_bytes), written a strip of tiles at a time): written to a
    /// temporary file beside it, synced, renamed over `path`, and the directory synced, so a
    /// crash mid-save leaves the previous file intact and a completed save survives a power
    /// loss.
    ///
    /// # Errors
    /// [`OGraphError::Io`] if writing fails; as [`get`](Self::get) for an evicted tile.
    pub fn save(&self, path: &Path) -> Result<()> {
        let tmp = tmp_path(path);
        let io = |source| OGraphError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::File::create(&tmp).map_err(io)?;
        let payload = (|| -> Result<(u64, u32)> {
            let mut w = std::io::BufWriter::new(&mut file);
            w.write_all(&[0u8; HEADER_LEN]).map_err(io)?;
            let (len, crc) = self.write_payload(&mut w).map_err(|e| match e {
                OGraphError::Io { source, .. } => io(source),
                other => other,
            })?;
            w.flush().map_err(io)?;
            Ok((len, crc))
        })();
        let (len, crc) = match payload {
            Ok(p) => p,
            Err(e) => {
                drop(file);
                let _ = std::fs::remove_file(&tmp);
                return Err(e);
            }
        };
        let write = || -> std::io::Result<()> {
            let mut f = file;
            f.seek(SeekFrom::Start(0))?;
            let mut header = Vec::with_capacity(HEADER_LEN);
            header.extend_from_slice(MAGIC);
            header.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
            header.extend_from_slice(&len.to_le_bytes());
            header.extend_from_slice(&crc.to_le_bytes());
            f.write_all(&header)?;
            f.sync_all()?;
            drop(f);
            std::fs::rename(&tmp, path)?;
            // The rename itself is durable once the directory is synced.
            if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty())
                && let Ok(d) = std::fs::File::open(dir)
            {
                d.sync_all()?;
            }
            Ok(())
        };
        write().map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            OGraphError::Io {
                path: path.to_path_buf(),
                source,
            }
        })
    }

    /// Loads a graph saved by [`save`](Self::save); updating it further gives the same graph
    /// as never having stopped.
    ///
    /// # Errors
    /// [`OGraphError::Io`] if the file cannot be read; [`OGraphError::CorruptFile`] as
    /// [`from_bytes`](Self::from_bytes).
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| OGraphError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }
}
