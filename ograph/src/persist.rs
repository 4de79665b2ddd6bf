//! Saving and loading the whole graph: versioned, checksummed, written atomically.

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

use crate::config::OGraphConfig;
use crate::error::{OGraphError, Result};
use crate::graph::{Column, Node, NodeId, OGraph};
use crate::spill::MemoryBudget;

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
        let (len, crc) = parse_header(bytes, path)?;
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
        check_parts(&file.config, &file.nodes, &file.edges, file.last_node, path)?;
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

    /// Loads a graph saved by [`save`](Self::save) under a memory budget: the file is read
    /// as a stream (its checksum first, then the columns one by one), and the tiles of
    /// columns already loaded go to the spill file as soon as the budget is exceeded, so a
    /// graph far larger than the budget loads in about the budget plus a few strips of tiles
    /// (those NTR growth still reads). The graph is the one [`load`](Self::load) gives, with
    /// `budget` set ([`set_memory_budget`](Self::set_memory_budget)) and held
    /// ([`evict_to_budget`](Self::evict_to_budget) done); `None` is [`load`](Self::load).
    ///
    /// # Errors
    /// As [`load`](Self::load), and [`OGraphError::CorruptFile`] for columns out of key order
    /// ([`save`](Self::save) writes them sorted); [`OGraphError::InvalidConfig`] for a budget
    /// of 0 bytes, [`OGraphError::Io`] if the spill file cannot be created or written.
    pub fn load_within(path: &Path, budget: Option<&MemoryBudget>) -> Result<Self> {
        let Some(budget) = budget else {
            return Self::load(path);
        };
        let io = |source| OGraphError::Io {
            path: path.to_path_buf(),
            source,
        };
        let corrupt = |message: String| OGraphError::CorruptFile {
            path: path.to_path_buf(),
            message,
        };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let size = file.metadata().map_err(io)?.len();
        let mut header = vec![0u8; usize::try_from(size).map_or(HEADER_LEN, |s| s.min(HEADER_LEN))];
        file.read_exact(&mut header).map_err(io)?;
        let (len, crc) = parse_header(&header, path)?;
        let payload_len = size - HEADER_LEN as u64;
        if payload_len != len {
            return Err(corrupt(format!(
                "truncated: {payload_len} payload bytes, header says {len}"
            )));
        }
        // The checksum before any content is trusted, in a first pass.
        let mut hasher = crc32fast::Hasher::new();
        let mut chunk = vec![0u8; 1 << 20];
        loop {
            let n = file.read(&mut chunk).map_err(io)?;
            if n == 0 {
                break;
            }
            hasher.update(&chunk[..n]);
        }
        drop(chunk);
        if hasher.finalize() != crc {
            return Err(corrupt("checksum mismatch".into()));
        }
        file.seek(SeekFrom::Start(HEADER_LEN as u64)).map_err(io)?;
        let mut r = CountingReader {
            inner: std::io::BufReader::with_capacity(1 << 16, file),
            read: 0,
        };
        // The fields of `GraphFile` in order, as `write_payload` writes them.
        let config: OGraphConfig = decode_piece(&mut r, path, "the configuration")?;
        let nodes: Vec<Node> = decode_piece(&mut r, path, "the nodes")?;
        let edges: Vec<(NodeId, NodeId)> = decode_piece(&mut r, path, "the edges")?;
        check_parts(&config, &nodes, &edges, None, path)?;
        let mut g = OGraph::from_parts(config, nodes, edges, FxHashMap::default(), 0, None, None)?;
        g.set_memory_budget(Some(budget.clone()))?;
        let reach = g.growth_reach_strips();
        let columns: u64 = decode_piece(&mut r, path, "the column count")?;
        // Strips (tile x) loaded whose seeds have not grown yet, with their columns.
        let mut pending: BTreeMap<i32, Vec<[i32; 2]>> = BTreeMap::new();
        let mut previous: Option<[i32; 2]> = None;
        for i in 0..columns {
            let (key, column): ([i32; 2], Column) =
                decode_piece(&mut r, path, &format!("column {i} of {columns}"))?;
            if previous.is_some_and(|p| p >= key) {
                return Err(corrupt(format!(
                    "column {key:?} is out of key order (or appears twice)"
                )));
            }
            if column.windows(2).any(|w| w[0].0 >= w[1].0) {
                return Err(corrupt(format!("column {key:?} is not sorted")));
            }
            previous = Some(key);
            let strip = crate::spill::tile_of(key)[0];
            if pending.last_key_value().is_some_and(|(&s, _)| s < strip) {
                // Every strip before `strip` is complete: grow the seeds whose reach lies in
                // complete strips, then evict what no later seed reads.
                grow_and_evict(&mut g, &mut pending, strip - 1 - reach, reach)?;
            }
            pending.entry(strip).or_default().push(key);
            g.voxel_count += column.len();
            g.columns.insert(key, column);
        }
        grow_and_evict(&mut g, &mut pending, i32::MAX, reach)?;
        g.cycle = decode_piece(&mut r, path, "the cycle")?;
        g.last_node = decode_piece(&mut r, path, "the last node")?;
        g.last_time = decode_piece(&mut r, path, "the last time")?;
        if r.read != len {
            return Err(corrupt(format!("{} trailing bytes", len - r.read)));
        }
        if g.last_node.is_some_and(|n| n as usize >= g.nodes.len()) {
            return Err(corrupt("the newest node is missing".into()));
        }
        g.evict_to_budget()?;
        Ok(g)
    }
}

/// Grows NTR from the seeds of the pending strips up to `through` (their reach is loaded),
/// then evicts within the strips no later seed reads (`reach` strips before the first still
/// pending).
fn grow_and_evict(
    g: &mut OGraph,
    pending: &mut BTreeMap<i32, Vec<[i32; 2]>>,
    through: i32,
    reach: i32,
) -> Result<()> {
    while let Some(entry) = pending.first_entry() {
        if *entry.key() > through {
            break;
        }
        let columns = entry.remove();
        g.grow_from_columns(&columns);
    }
    let Some(&first) = pending.keys().next() else {
        return g.evict_strips_through(i32::MAX);
    };
    g.evict_strips_through(first.saturating_sub(reach).saturating_sub(1))
}

/// A reader that counts the bytes read through it.
struct CountingReader<R> {
    inner: R,
    read: u64,
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

/// Decodes one piece of a streamed payload; `what` names it in the error.
fn decode_piece<T: serde::de::DeserializeOwned>(
    r: &mut impl Read,
    path: &Path,
    what: &str,
) -> Result<T> {
    bincode::serde::decode_from_std_read(r, bincode::config::standard()).map_err(|e| {
        OGraphError::CorruptFile {
            path: path.to_path_buf(),
            message: format!("decoding {what} failed: {e}"),
        }
    })
}

/// Checks the magic and version of a file's header (`bytes` starts with it); returns the
/// payload length and CRC-32 it gives.
fn parse_header(bytes: &[u8], path: &Path) -> Result<(u64, u32)> {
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
    Ok((len, u32::from_le_bytes(b4)))
}

/// Checks what a file's config, nodes, edges and newest node say of each other.
fn check_parts(
    config: &OGraphConfig,
    nodes: &[Node],
    edges: &[(NodeId, NodeId)],
    last_node: Option<NodeId>,
    path: &Path,
) -> Result<()> {
    let corrupt = |message: String| OGraphError::CorruptFile {
        path: path.to_path_buf(),
        message,
    };
    config
        .validate()
        .map_err(|e| corrupt(format!("invalid config: {e}")))?;
    for (i, n) in nodes.iter().enumerate() {
        if n.id as usize != i || !n.position.iter().all(|v| v.is_finite()) {
            return Err(corrupt(format!("node {i} is inconsistent")));
        }
    }
    let n_nodes = nodes.len();
    if edges
        .iter()
        .any(|&(a, b)| a as usize >= n_nodes || b as usize >= n_nodes)
        || last_node.is_some_and(|n| n as usize >= n_nodes)
    {
        return Err(corrupt("an edge names a missing node".into()));
    }
    Ok(())
}
