//! Checkpoints: one directory with weights, config, scaler, feature names and metadata.
//!
//! Layout of `DIR/`:
//! - `weights.bpk`: the network's parameters and BatchNorm running statistics (burn's
//!   burnpack record, f32 stored verbatim, so a load is bit-exact);
//! - `checkpoint.json`: format version, [`TravNetConfig`], [`StandardScaler`], feature-set
//!   names, [`ModelMetadata`], and the FNV-1a hash and length of `weights.bpk`.
//!
//! Saving writes a temporary sibling directory and renames it into place, so a reader never
//! sees a half-written checkpoint.

use std::fs;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::data::StandardScaler;
use crate::error::{Result, TravNetError};
use crate::model::{ModelMetadata, TravModel};
use crate::unet::TravNetConfig;

/// Version of the checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 1;
const WEIGHTS: &str = "weights.bpk";
const MANIFEST: &str = "checkpoint.json";

#[derive(Serialize, Deserialize)]
struct Manifest {
    version: u32,
    config: TravNetConfig,
    scaler: StandardScaler,
    feature_names: Vec<String>,
    metadata: ModelMetadata,
    weights_fnv1a: u64,
    weights_len: u64,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TravNetError + '_ {
    move |source| TravNetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> TravNetError {
    TravNetError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

impl TravModel {
    /// Saves the model into directory `dir` atomically (replacing an existing checkpoint).
    ///
    /// # Errors
    /// [`TravNetError::Io`] on file-system errors, [`TravNetError::Checkpoint`] when the
    /// weights cannot be encoded.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        let name = dir
            .file_name()
            .ok_or_else(|| bad(dir, "checkpoint path has no directory name"))?
            .to_string_lossy()
            .to_string();
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&parent).map_err(io(&parent))?;
        let unique = format!(
            "{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        );
        let tmp = parent.join(format!(".{name}.tmp-{unique}"));
        fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        let result = self.write_into(&tmp).and_then(|()| {
            let old = parent.join(format!(".{name}.old-{unique}"));
            let had_old = dir.exists();
            if had_old {
                fs::rename(dir, &old).map_err(io(dir))?;
            }
            fs::rename(&tmp, dir).map_err(io(dir))?;
            if had_old {
                fs::remove_dir_all(&old).map_err(io(&old))?;
            }
            Ok(())
        });
        if result.is_err() {
            let _ = fs::remove_dir_all(&tmp);
        }
        result
    }

    fn write_into(&self, dir: &Path) -> Result<()> {
        let weights = dir.join(WEIGHTS);
        self.net
            .clone()
            .save_file(&weights)
            .map_err(|e| bad(&weights, format!("cannot write weights: {e}")))?;
        let bytes = fs::read(&weights).map_err(io(&weights))?;
        let manifest = Manifest {
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            scaler: self.scaler.clone(),
            feature_names: self.feature_names.clone(),
            metadata: self.metadata.clone(),
            weights_fnv1a: fnv1a(&bytes),
            weights_len: bytes.len() as u64,
        };
        let path = dir.join(MANIFEST);
        let json = serde_json::to_vec_pretty(&manifest)
            .map_err(|e| bad(&path, format!("cannot encode manifest: {e}")))?;
        fs::write(&path, json).map_err(io(&path))
    }

    /// Loads a checkpoint saved by [`TravModel::save`] onto `device`.
    ///
    /// # Errors
    /// [`TravNetError::Checkpoint`] for a missing, truncated, corrupt or incompatible
    /// checkpoint; [`TravNetError::Io`] on read errors.
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let dir = dir.as_ref();
        let path = dir.join(MANIFEST);
        let json = fs::read(&path).map_err(|e| bad(&path, format!("cannot read manifest: {e}")))?;
        let m: Manifest = serde_json::from_slice(&json)
            .map_err(|e| bad(&path, format!("corrupt manifest: {e}")))?;
        if m.version != CHECKPOINT_VERSION {
            return Err(bad(
                &path,
                format!(
                    "unsupported version {} (expected {CHECKPOINT_VERSION})",
                    m.version
                ),
            ));
        }
        let weights = dir.join(WEIGHTS);
        let bytes =
            fs::read(&weights).map_err(|e| bad(&weights, format!("cannot read weights: {e}")))?;
        if bytes.len() as u64 != m.weights_len || fnv1a(&bytes) != m.weights_fnv1a {
            return Err(bad(
                &weights,
                "weights do not match the manifest's length and hash (corrupt or truncated)",
            ));
        }
        if m.scaler.n_features() != m.config.in_features
            || m.feature_names.len() != m.config.in_features
            || m.scaler.std.len() != m.scaler.mean.len()
        {
            return Err(bad(
                &path,
                "scaler, feature names and config disagree on the feature count",
            ));
        }
        let device = device.clone().without_autodiff();
        let net = m
            .config
            .try_init(&device)
            .map_err(|e| bad(&path, format!("invalid config: {e}")))?;
        let weights_path = weights.clone();
        let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            net.try_load_file(&weights_path)
        }))
        .map_err(|_| bad(&weights, "weights decoder panicked"))?
        .map_err(|e| bad(&weights, format!("cannot decode weights: {e}")))?;
        TravModel::new(
            loaded,
            m.config,
            m.scaler,
            m.feature_names,
            m.metadata,
            device,
        )
    }

    /// Loads a checkpoint and checks that its feature set equals `feature_names`.
    ///
    /// # Errors
    /// As [`TravModel::load`], and [`TravNetError::FeatureSetMismatch`].
    pub fn load_for_features(
        dir: impl AsRef<Path>,
        device: &Device,
        feature_names: &[String],
    ) -> Result<Self> {
        let model = Self::load(dir, device)?;
        model.check_features(feature_names)?;
        Ok(model)
    }
}
