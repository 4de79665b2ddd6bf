//! Saving and loading a whole map: versioned, checksummed, written atomically.

use std::io::Write;
use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::chunk::Chunk;
use crate::config::VoxMapConfig;
use crate::csv::tmp_path;
use crate::error::{Result, VoxMapError};
use crate::key::ChunkKey;
use crate::map::VoxelMap;

const MAGIC: &[u8; 8] = b"VOXMAP\0\x01";
/// Format version of saved maps.
const VERSION: u32 = 1;

#[derive(Serialize)]
struct FileRef<'a> {
    config: &'a VoxMapConfig,
    center: Option<Point3<f64>>,
    bounds: Option<(ChunkKey, ChunkKey)>,
    chunks: Vec<(ChunkKey, &'a Chunk)>,
}

#[derive(Deserialize)]
struct FileOwned {
    config: VoxMapConfig,
    center: Option<Point3<f64>>,
    bounds: Option<(ChunkKey, ChunkKey)>,
    chunks: Vec<(ChunkKey, Chunk)>,
}

impl VoxelMap {
    /// The whole map (configuration, local-map state and every chunk) in the file format of
    /// [`save`](Self::save): magic, format version, payload length, CRC-32, payload.
    ///
    /// # Errors
    /// [`VoxMapError::CorruptFile`] if encoding fails (it does not for a valid map).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let (chunks, bounds) = self.raw_parts();
        let file = FileRef {
            config: self.config(),
            center: self.center(),
            bounds,
            chunks,
        };
        let payload =
            bincode::serde::encode_to_vec(&file, bincode::config::standard()).map_err(|e| {
                VoxMapError::CorruptFile {
                    path: std::path::PathBuf::new(),
                    message: format!("encoding failed: {e}"),
                }
            })?;
        let mut out = Vec::with_capacity(24 + payload.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        Ok(out)
    }

    /// Saves the whole map (configuration, local-map state and every chunk).
    ///
    /// The file is written to a temporary file beside `path`, synced, renamed over `path`,
    /// and the directory synced: a crash mid-save leaves the previous file intact.
    ///
    /// # Errors
    /// [`VoxMapError::Io`] if writing fails.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        let tmp = tmp_path(path);
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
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
        write().map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            VoxMapError::io(path, e)
        })
    }

    /// Loads a map saved by [`save`](Self::save).
    ///
    /// # Errors
    /// [`VoxMapError::Io`] if the file cannot be read; [`VoxMapError::CorruptFile`] if it is
    /// not a voxmap file, has another format version, fails its checksum or does not decode.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| VoxMapError::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Decodes a map from [`to_bytes`](Self::to_bytes) output; `path` only names the source
    /// in errors.
    ///
    /// # Errors
    /// [`VoxMapError::CorruptFile`] as [`load`](Self::load).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let corrupt = |message: String| VoxMapError::CorruptFile {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 24 || &bytes[..8] != MAGIC {
            return Err(corrupt("missing voxmap header".into()));
        }
        let le4 = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let version = le4(&bytes[8..12]);
        if version != VERSION {
            return Err(corrupt(format!(
                "format version {version}, this build reads {VERSION}"
            )));
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(len8) as usize;
        let crc = le4(&bytes[20..24]);
        let payload = &bytes[24..];
        if payload.len() != len {
            return Err(corrupt(format!(
                "truncated: {} payload bytes, header says {len}",
                payload.len()
            )));
        }
        if crc32fast::hash(payload) != crc {
            return Err(corrupt("checksum mismatch".into()));
        }
        let (file, _): (FileOwned, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| corrupt(format!("decoding failed: {e}")))?;
        file.config
            .validate()
            .map_err(|e| corrupt(format!("stored configuration: {e}")))?;
        if let Some((k, _)) = file
            .chunks
            .iter()
            .find(|(_, c)| !c.matches(&file.config.layers))
        {
            return Err(corrupt(format!(
                "chunk {k:?} does not match the layer configuration"
            )));
        }
        VoxelMap::from_raw_parts(path, file.config, file.chunks, file.bounds, file.center)
    }
}
