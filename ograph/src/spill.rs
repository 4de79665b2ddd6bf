//! A memory budget for the graph: when the voxels held in memory exceed it, the tiles of
//! voxel columns the updates have left alone longest are written to a spill file and dropped
//! from memory; reads bring them back from the file, unchanged bit for bit.
//!
//! A tile is [`TILE`] × [`TILE`] voxel columns (1.6 m × 1.6 m at 0.1 m): one index entry per
//! tile keeps the index small beside the voxels it stands for. A tile read back and not
//! changed since keeps its record, so evicting it again writes nothing; a changed one is
//! written anew (the spill file only grows by changed tiles, and is deleted with the graph).

use std::path::PathBuf;

#[cfg(feature = "persistence")]
pub(crate) use file::Spill;

/// Columns per tile side.
pub const TILE: i32 = 16;

/// The tile of a column.
pub(crate) fn tile_of(column: [i32; 2]) -> [i32; 2] {
    [column[0].div_euclid(TILE), column[1].div_euclid(TILE)]
}

/// The columns of a tile, in key order.
#[cfg(feature = "persistence")]
pub(crate) fn tile_columns(tile: [i32; 2]) -> impl Iterator<Item = [i32; 2]> {
    let (x0, y0) = (tile[0] * TILE, tile[1] * TILE);
    (x0..x0 + TILE).flat_map(move |x| (y0..y0 + TILE).map(move |y| [x, y]))
}

/// A graph memory budget ([`OGraph::set_memory_budget`](crate::OGraph::set_memory_budget)).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryBudget {
    /// Bytes the graph may hold in memory ([`GraphMemory::bytes`](crate::GraphMemory::bytes)).
    /// Nodes, edges, the node index and the tiles the newest update touched are never
    /// evicted, so a budget below them is exceeded by them.
    pub bytes: usize,
    /// The directory of the spill file (created if missing; the file is removed when the
    /// graph is dropped).
    pub spill_dir: PathBuf,
}

/// Where an evicted tile's record lies in the spill file, and what it holds.
#[cfg(feature = "persistence")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TileRecord {
    pub offset: u64,
    pub len: u64,
    pub columns: usize,
    pub voxels: usize,
}

#[cfg(feature = "persistence")]
mod file {
    use std::fs::File;
    use std::io::{Read, Seek, SeekFrom, Write};
    use std::path::{Path, PathBuf};
    use std::sync::{Arc, Mutex};

    use rustc_hash::FxHashMap;

    use super::{MemoryBudget, TileRecord};
    use crate::error::{OGraphError, Result};
    use crate::graph::Column;

    /// The spill file, shared by clones of a graph: records are only appended, never rewritten,
    /// so every clone's index stays valid.
    #[derive(Debug)]
    struct SpillFile {
        path: PathBuf,
        file: Mutex<File>,
    }

    impl Drop for SpillFile {
        fn drop(&mut self) {
            // Unix: unlinked when created.
            #[cfg(not(unix))]
            let _ = std::fs::remove_file(&self.path);
        }
    }

    /// The spill state of a graph with a budget.
    #[derive(Clone, Debug)]
    pub(crate) struct Spill {
        pub budget: usize,
        file: Arc<SpillFile>,
        /// Tiles not in memory.
        pub evicted: FxHashMap<[i32; 2], TileRecord>,
        /// Tiles in memory whose record in the file is still what memory holds.
        pub clean: FxHashMap<[i32; 2], TileRecord>,
    }

    fn io_err(path: &Path) -> impl Fn(std::io::Error) -> OGraphError + '_ {
        move |source| OGraphError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    impl Spill {
        /// A new, empty spill file in `budget.spill_dir`.
        pub fn create(budget: &MemoryBudget) -> Result<Self> {
            let dir = &budget.spill_dir;
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
            static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let path = dir.join(format!("ograph-spill-{}-{n}.bin", std::process::id()));
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create_new(true)
                .open(&path)
                .map_err(io_err(&path))?;
            // On Unix the open file needs no name: unlinked now, it disappears with the last
            // handle, so a killed process leaves no spill file behind (elsewhere `Drop` removes
            // it).
            #[cfg(unix)]
            std::fs::remove_file(&path).map_err(io_err(&path))?;
            Ok(Self {
                budget: budget.bytes,
                file: Arc::new(SpillFile {
                    path,
                    file: Mutex::new(file),
                }),
                evicted: FxHashMap::default(),
                clean: FxHashMap::default(),
            })
        }

        /// The spill file.
        pub fn path(&self) -> &Path {
            &self.file.path
        }

        /// Bytes of the evicted tiles' records.
        pub fn evicted_bytes(&self) -> u64 {
            self.evicted.values().map(|r| r.len).sum()
        }

        /// Appends the record of `columns` (a tile's, in key order) and returns where it lies.
        pub fn write(&self, columns: &[([i32; 2], Column)]) -> Result<TileRecord> {
            let bytes = bincode::serde::encode_to_vec(columns, bincode::config::standard())
                .map_err(|e| OGraphError::CorruptFile {
                    path: self.file.path.clone(),
                    message: format!("encoding a tile failed: {e}"),
                })?;
            let path = &self.file.path;
            let mut f = self.file.file.lock().map_err(|_| spill_poisoned(path))?;
            let offset = f.seek(SeekFrom::End(0)).map_err(io_err(path))?;
            f.write_all(&bytes).map_err(io_err(path))?;
            Ok(TileRecord {
                offset,
                len: bytes.len() as u64,
                columns: columns.len(),
                voxels: columns.iter().map(|(_, c)| c.len()).sum(),
            })
        }

        /// The columns of the record `r`, in key order.
        pub fn read(&self, r: &TileRecord) -> Result<Vec<([i32; 2], Column)>> {
            let path = &self.file.path;
            let mut bytes = vec![0u8; usize::try_from(r.len).unwrap_or(usize::MAX)];
            {
                let mut f = self.file.file.lock().map_err(|_| spill_poisoned(path))?;
                f.seek(SeekFrom::Start(r.offset)).map_err(io_err(path))?;
                f.read_exact(&mut bytes).map_err(io_err(path))?;
            }
            let (columns, used): (Vec<([i32; 2], Column)>, usize) =
                bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).map_err(
                    |e| OGraphError::CorruptFile {
                        path: path.clone(),
                        message: format!("a tile record at byte {} does not decode: {e}", r.offset),
                    },
                )?;
            if used != bytes.len() || columns.len() != r.columns {
                return Err(OGraphError::CorruptFile {
                    path: path.clone(),
                    message: format!("the tile record at byte {} is inconsistent", r.offset),
                });
            }
            Ok(columns)
        }
    }

    fn spill_poisoned(path: &Path) -> OGraphError {
        OGraphError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other("the spill file's lock is poisoned"),
        }
    }
}
