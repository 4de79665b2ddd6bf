//! Checkpoints: one directory with weights, config, scaler, feature names and metadata.
//!
//! Layout of a model's `DIR/` ([`TravModel::save`]):
//! - `weights.bpk`: the network's parameters and BatchNorm running statistics (burn's
//!   burnpack record, f32 stored verbatim, so a load is bit-exact);
//! - `checkpoint.json`: format version, [`TravNetConfig`], [`StandardScaler`], feature-set
//!   names, [`ModelMetadata`], and the FNV-1a hash and length of `weights.bpk`.
//!
//! Layout of an ensemble's `DIR/` ([`Ensemble::save`]): an ensemble of one member is saved in
//! exactly the model layout above, so every tool that loads a [`TravModel`] loads it. An
//! ensemble of K > 1 members holds
//! - `member-0/` … `member-{K-1}/`: each member in the model layout;
//! - `ensemble.json`: format version ([`ENSEMBLE_CHECKPOINT_VERSION`]), the members' feature
//!   names, and per member the FNV-1a hash and length of its `checkpoint.json` (which in turn
//!   hashes its weights), so a replaced, missing or truncated member file is detected.
//!
//! [`Ensemble::load`] reads either layout (a model directory loads as an ensemble of one).
//!
//! Saving writes a temporary sibling directory, syncs it, and renames it into place, so a
//! reader never sees a half-written checkpoint; a save killed at any moment leaves the
//! previous complete checkpoint or the new one (see [`recover_interrupted_save`]).

use std::fs;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::data::StandardScaler;
use crate::error::{Result, TravNetError};
use crate::model::{Ensemble, ModelMetadata, TravModel};
use crate::unet::TravNetConfig;

/// Version of the checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 1;
/// Version of the ensemble manifest (`ensemble.json`) of a K > 1 ensemble checkpoint.
pub const ENSEMBLE_CHECKPOINT_VERSION: u32 = 1;
const WEIGHTS: &str = "weights.bpk";
const MANIFEST: &str = "checkpoint.json";
const ENSEMBLE_MANIFEST: &str = "ensemble.json";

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

#[derive(Serialize, Deserialize)]
struct EnsembleManifest {
    version: u32,
    feature_names: Vec<String>,
    members: Vec<MemberEntry>,
}

/// One member of an ensemble checkpoint: the hash and length of its `checkpoint.json`.
#[derive(Serialize, Deserialize)]
struct MemberEntry {
    checkpoint_fnv1a: u64,
    checkpoint_len: u64,
}

fn member_dir(i: usize) -> String {
    format!("member-{i}")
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

/// The parent directory and the directory name of a checkpoint path.
fn parent_and_name(dir: &Path) -> Result<(PathBuf, String)> {
    let name = dir
        .file_name()
        .ok_or_else(|| bad(dir, "checkpoint path has no directory name"))?
        .to_string_lossy()
        .to_string();
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((parent, name))
}

/// The siblings of `dir` an interrupted save leaves, whose names start with `.NAME.KIND-`
/// (`KIND` `tmp`: a new version being written; `old`: the previous version moved aside).
fn interrupted_siblings(dir: &Path, kind: &str) -> Vec<PathBuf> {
    let Ok((parent, name)) = parent_and_name(dir) else {
        return Vec::new();
    };
    let prefix = format!(".{name}.{kind}-");
    let Ok(entries) = fs::read_dir(&parent) else {
        return Vec::new();
    };
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    found.sort();
    found
}

/// Whether `dir` holds a checkpoint manifest (a model's or an ensemble's).
fn holds_checkpoint(dir: &Path) -> bool {
    dir.join(MANIFEST).is_file() || dir.join(ENSEMBLE_MANIFEST).is_file()
}

/// The previous version of checkpoint `dir` that a save killed between its two renames left
/// aside (`dir` itself is then missing), if any.
fn moved_aside(dir: &Path) -> Option<PathBuf> {
    if dir.exists() {
        return None;
    }
    interrupted_siblings(dir, "old")
        .into_iter()
        .rev()
        .find(|p| holds_checkpoint(p))
}

/// Puts back the checkpoint `dir` after a save that was killed while the previous version was
/// moved aside (the only moment of a save when `dir` is missing): returns whether it did.
/// Saves and loads call it themselves; call it before testing whether `dir` exists.
///
/// # Errors
/// [`TravNetError::Io`] if the rename fails.
pub fn recover_interrupted_save(dir: &Path) -> Result<bool> {
    let Some(old) = moved_aside(dir) else {
        return Ok(false);
    };
    fs::rename(&old, dir).map_err(io(dir))?;
    sync_dir(dir.parent().unwrap_or(Path::new(".")))?;
    Ok(true)
}

/// Syncs a file or directory to disk (a directory: its entries, so renames into it are durable).
fn sync_dir(path: &Path) -> Result<()> {
    let path = if path.as_os_str().is_empty() {
        Path::new(".")
    } else {
        path
    };
    fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// Syncs every file and directory under `dir`, `dir` last.
fn sync_tree(dir: &Path) -> Result<()> {
    for entry in fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path.is_dir() {
            sync_tree(&path)?;
        } else {
            sync_dir(&path)?;
        }
    }
    sync_dir(dir)
}

/// Writes a directory with `write` into a temporary sibling of `dir`, syncs it, then renames
/// it into place (replacing an existing `dir`: moved aside to `.NAME.old-…`, the new one
/// renamed in, the old one removed), and syncs the parent, so a reader sees the old directory
/// or the new one. A save killed between the two renames leaves `dir` missing and the old
/// version aside: loads read it there and the next save (or [`recover_interrupted_save`])
/// puts it back; leftovers of killed saves (`.NAME.tmp-…`, `.NAME.old-…`) are removed after
/// the next successful save. Only an empty directory or a checkpoint is replaced: a file or
/// a directory of anything else is an error, and stays as it was. One process saves a given
/// `dir` at a time.
fn save_atomically(dir: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    recover_interrupted_save(dir)?;
    if dir.exists() {
        if !dir.is_dir() {
            return Err(bad(
                dir,
                "is a file, not a checkpoint directory; nothing was written",
            ));
        }
        let empty = fs::read_dir(dir).map_err(io(dir))?.next().is_none();
        if !empty && !holds_checkpoint(dir) {
            return Err(bad(
                dir,
                "holds files but no checkpoint (checkpoint.json or ensemble.json): refusing to \
                 replace it; choose a new or empty directory",
            ));
        }
    }
    let (parent, name) = parent_and_name(dir)?;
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
    let result = write(&tmp).and_then(|()| sync_tree(&tmp)).and_then(|()| {
        let old = parent.join(format!(".{name}.old-{unique}"));
        let had_old = dir.exists();
        if had_old {
            fs::rename(dir, &old).map_err(io(dir))?;
        }
        if let Err(e) = fs::rename(&tmp, dir) {
            if had_old {
                let _ = fs::rename(&old, dir);
            }
            return Err(io(dir)(e));
        }
        sync_dir(&parent)?;
        if had_old {
            fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        Ok(())
    });
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
        return result;
    }
    for stale in interrupted_siblings(dir, "tmp")
        .into_iter()
        .chain(interrupted_siblings(dir, "old"))
    {
        let _ = fs::remove_dir_all(&stale);
    }
    Ok(())
}

/// The directory a load reads for checkpoint `dir`: `dir`, or the previous version a killed
/// save left aside while `dir` is missing.
fn readable(dir: &Path) -> PathBuf {
    moved_aside(dir).unwrap_or_else(|| dir.to_path_buf())
}

impl TravModel {
    /// Saves the model into directory `dir` atomically (replacing an existing checkpoint).
    ///
    /// # Errors
    /// [`TravNetError::Io`] on file-system errors, [`TravNetError::Checkpoint`] when the
    /// weights cannot be encoded.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        save_atomically(dir.as_ref(), |tmp| self.write_into(tmp))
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
        let dir = &readable(dir.as_ref());
        let path = dir.join(MANIFEST);
        if !path.exists() && dir.join(ENSEMBLE_MANIFEST).exists() {
            return Err(bad(
                &path,
                "missing: the directory holds an ensemble of several models \
                 (ensemble.json); load it with Ensemble::load",
            ));
        }
        let json = fs::read(&path).map_err(|e| bad(&path, format!("cannot read manifest: {e}")))?;
        let weights = dir.join(WEIGHTS);
        let bytes =
            fs::read(&weights).map_err(|e| bad(&weights, format!("cannot read weights: {e}")))?;
        Self::decode(&json, bytes, &path, &weights, device)
    }

    /// Reads a checkpoint from the bytes of its two files, `checkpoint.json` (`manifest`) and
    /// `weights.bpk` (`weights`), as [`TravModel::save`] writes them, onto `device`: for a
    /// model embedded in a program (`include_bytes!`) or received over a network. `name`
    /// stands for the checkpoint directory in errors.
    ///
    /// # Errors
    /// [`TravNetError::Checkpoint`] (naming `name/checkpoint.json` or `name/weights.bpk`) for a
    /// corrupt, truncated or incompatible checkpoint, exactly as [`TravModel::load`].
    ///
    /// # Examples
    /// ```
    /// use trav_net::{TravModel, TravNetConfig, default_cpu_device};
    /// let device = default_cpu_device();
    /// let names: Vec<String> = (0..4).map(|i| format!("f{i}")).collect();
    /// let config = TravNetConfig::new().with_in_features(4).with_base_width(4);
    /// let model = TravModel::untrained(config, names, &device)?;
    /// let dir = std::env::temp_dir().join(format!("trav-net-doc-bytes-{}", std::process::id()));
    /// model.save(&dir)?;
    /// let manifest = std::fs::read(dir.join("checkpoint.json"))?;
    /// let weights = std::fs::read(dir.join("weights.bpk"))?;
    /// let same = TravModel::from_bytes(&manifest, weights.clone(), "doc model", &device)?;
    /// assert_eq!(same.feature_names, model.feature_names);
    /// // One byte short: refused, naming the file.
    /// let err = TravModel::from_bytes(&manifest, weights[1..].to_vec(), "doc model", &device);
    /// assert!(err.unwrap_err().to_string().contains("doc model/weights.bpk"));
    /// # std::fs::remove_dir_all(&dir)?;
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn from_bytes(
        manifest: &[u8],
        weights: Vec<u8>,
        name: impl AsRef<Path>,
        device: &Device,
    ) -> Result<Self> {
        let name = name.as_ref();
        Self::decode(
            manifest,
            weights,
            &name.join(MANIFEST),
            &name.join(WEIGHTS),
            device,
        )
    }

    /// The checks and the decoding of [`TravModel::load`] and [`TravModel::from_bytes`];
    /// `path` and `weights` name the two files in errors.
    fn decode(
        json: &[u8],
        bytes: Vec<u8>,
        path: &Path,
        weights: &Path,
        device: &Device,
    ) -> Result<Self> {
        let m: Manifest = serde_json::from_slice(json)
            .map_err(|e| bad(path, format!("corrupt manifest: {e}")))?;
        if m.version != CHECKPOINT_VERSION {
            return Err(bad(
                path,
                format!(
                    "unsupported version {} (expected {CHECKPOINT_VERSION})",
                    m.version
                ),
            ));
        }
        if bytes.len() as u64 != m.weights_len || fnv1a(&bytes) != m.weights_fnv1a {
            return Err(bad(
                weights,
                "weights do not match the manifest's length and hash (corrupt or truncated)",
            ));
        }
        if m.scaler.n_features() != m.config.in_features
            || m.feature_names.len() != m.config.in_features
            || m.scaler.std.len() != m.scaler.mean.len()
        {
            return Err(bad(
                path,
                "scaler, feature names and config disagree on the feature count",
            ));
        }
        // Every weight takes at least one byte of the weights file: a stored config asking for
        // more is refused before `try_init` allocates them (a corrupt width of 2^32 would
        // otherwise abort on allocation).
        m.config.validate().map_err(|e| bad(path, e.to_string()))?;
        if m.config.weight_count_up_to(bytes.len()).is_none() {
            return Err(bad(
                path,
                format!(
                    "config (base_width {}, levels {}, convs_per_level {}, in_features {}) \
                     has more weights than the {}-byte weights file holds",
                    m.config.base_width,
                    m.config.levels,
                    m.config.convs_per_level,
                    m.config.in_features,
                    bytes.len()
                ),
            ));
        }
        let device = device.clone().without_autodiff();
        let net = m
            .config
            .try_init(&device)
            .map_err(|e| bad(path, e.to_string()))?;
        let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            let record =
                burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))?;
            net.try_load_record(record)
        }))
        .map_err(|_| bad(weights, "weights decoder panicked"))?
        .map_err(|e| bad(weights, format!("cannot decode weights: {e}")))?;
        TravModel::new(
            loaded,
            m.config,
            m.scaler,
            m.feature_names,
            m.metadata,
            &device,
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

/// Why `member` (index `i`) cannot sit in one ensemble with `first` (member 0), if it cannot.
///
/// Members must read the same features in the same order and share the architecture; they
/// may differ in `seed` (each member of an online ensemble starts from its own), scaler and
/// metadata.
fn member_mismatch(first: &TravModel, member: &TravModel, i: usize) -> Option<String> {
    if member.feature_names != first.feature_names {
        return Some(format!(
            "member {i}'s feature names {:?} differ from member 0's {:?}",
            member.feature_names, first.feature_names
        ));
    }
    let seedless = |c: &TravNetConfig| c.clone().with_seed(0);
    if seedless(&member.config) != seedless(&first.config) {
        return Some(format!(
            "member {i}'s network config {:?} differs from member 0's {:?} (beyond the seed)",
            member.config, first.config
        ));
    }
    None
}

impl Ensemble {
    /// Saves the ensemble into directory `dir` atomically (replacing an existing checkpoint).
    ///
    /// One member is saved exactly as [`TravModel::save`] saves it (so [`TravModel::load`]
    /// reads it); K > 1 members go to `dir/member-0/` … `dir/member-{K-1}/` in that layout,
    /// plus `dir/ensemble.json` with the hash of every member's `checkpoint.json` (the
    /// crate docs' *Checkpoints* section describes the layout).
    ///
    /// # Errors
    /// [`TravNetError::Empty`] for an ensemble without members; [`TravNetError::Checkpoint`]
    /// (naming `dir`) when the members differ in feature names or network config (beyond the
    /// seed), or when weights cannot be encoded; [`TravNetError::Io`] on file-system errors.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        let Some(first) = self.members.first() else {
            return Err(TravNetError::Empty { what: "ensemble" });
        };
        for (i, m) in self.members.iter().enumerate().skip(1) {
            if let Some(reason) = member_mismatch(first, m, i) {
                return Err(bad(dir, format!("cannot save the ensemble: {reason}")));
            }
        }
        if self.members.len() == 1 {
            return first.save(dir);
        }
        save_atomically(dir, |tmp| {
            let mut members = Vec::with_capacity(self.members.len());
            for (i, m) in self.members.iter().enumerate() {
                let sub = tmp.join(member_dir(i));
                fs::create_dir_all(&sub).map_err(io(&sub))?;
                m.write_into(&sub)?;
                let manifest = sub.join(MANIFEST);
                let bytes = fs::read(&manifest).map_err(io(&manifest))?;
                members.push(MemberEntry {
                    checkpoint_fnv1a: fnv1a(&bytes),
                    checkpoint_len: bytes.len() as u64,
                });
            }
            let manifest = EnsembleManifest {
                version: ENSEMBLE_CHECKPOINT_VERSION,
                feature_names: first.feature_names.clone(),
                members,
            };
            let path = tmp.join(ENSEMBLE_MANIFEST);
            let json = serde_json::to_vec_pretty(&manifest)
                .map_err(|e| bad(&path, format!("cannot encode manifest: {e}")))?;
            fs::write(&path, json).map_err(io(&path))
        })
    }

    /// Loads an ensemble saved by [`Ensemble::save`], or a model directory saved by
    /// [`TravModel::save`] as an ensemble of one, onto `device`.
    ///
    /// # Errors
    /// [`TravNetError::Checkpoint`] naming the file and the problem: no checkpoint in `dir`, a
    /// missing, truncated, corrupt or replaced member file, an unsupported version, members
    /// that differ in feature names or network config; [`TravNetError::Io`] on read errors.
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let dir = &readable(dir.as_ref());
        let path = dir.join(ENSEMBLE_MANIFEST);
        if !path.exists() {
            if !dir.join(MANIFEST).exists() {
                return Err(bad(
                    dir,
                    format!("no checkpoint: neither {ENSEMBLE_MANIFEST} nor {MANIFEST} found"),
                ));
            }
            return Ok(Self {
                members: vec![TravModel::load(dir, device)?],
            });
        }
        let json = fs::read(&path).map_err(|e| bad(&path, format!("cannot read manifest: {e}")))?;
        let m: EnsembleManifest = serde_json::from_slice(&json)
            .map_err(|e| bad(&path, format!("corrupt manifest: {e}")))?;
        if m.version != ENSEMBLE_CHECKPOINT_VERSION {
            return Err(bad(
                &path,
                format!(
                    "unsupported version {} (expected {ENSEMBLE_CHECKPOINT_VERSION})",
                    m.version
                ),
            ));
        }
        if m.members.is_empty() {
            return Err(bad(&path, "the manifest lists no members"));
        }
        let k = m.members.len();
        let mut members: Vec<TravModel> = Vec::with_capacity(k);
        for (i, entry) in m.members.iter().enumerate() {
            let sub = dir.join(member_dir(i));
            let manifest = sub.join(MANIFEST);
            if !manifest.exists() {
                return Err(bad(
                    &manifest,
                    format!("missing: member {i} of the {k} that {ENSEMBLE_MANIFEST} lists"),
                ));
            }
            let bytes = fs::read(&manifest)
                .map_err(|e| bad(&manifest, format!("cannot read manifest: {e}")))?;
            if bytes.len() as u64 != entry.checkpoint_len || fnv1a(&bytes) != entry.checkpoint_fnv1a
            {
                return Err(bad(
                    &manifest,
                    format!(
                        "member {i} does not match {ENSEMBLE_MANIFEST}'s length and hash \
                         (corrupt, truncated or replaced)"
                    ),
                ));
            }
            let model = TravModel::load(&sub, device)?;
            if let Some(first) = members.first() {
                if let Some(reason) = member_mismatch(first, &model, i) {
                    return Err(bad(&manifest, reason));
                }
            } else if model.feature_names != m.feature_names {
                return Err(bad(
                    &manifest,
                    format!(
                        "member 0's feature names {:?} differ from {ENSEMBLE_MANIFEST}'s {:?}",
                        model.feature_names, m.feature_names
                    ),
                ));
            }
            members.push(model);
        }
        Ok(Self { members })
    }

    /// Loads an ensemble (as [`Ensemble::load`]) and checks that its feature set equals
    /// `feature_names`.
    ///
    /// # Errors
    /// As [`Ensemble::load`], and [`TravNetError::FeatureSetMismatch`].
    pub fn load_for_features(
        dir: impl AsRef<Path>,
        device: &Device,
        feature_names: &[String],
    ) -> Result<Self> {
        let ensemble = Self::load(dir, device)?;
        for m in &ensemble.members {
            m.check_features(feature_names)?;
        }
        Ok(ensemble)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::fs;
    use std::path::Path;

    use super::{interrupted_siblings, recover_interrupted_save};
    use crate::{TravModel, TravNetConfig, default_cpu_device};

    fn model(seed: u64) -> TravModel {
        let config = TravNetConfig::new()
            .with_in_features(2)
            .with_base_width(4)
            .with_convs_per_level(1)
            .with_seed(seed);
        TravModel::untrained(config, vec!["a".into(), "b".into()], &default_cpu_device()).unwrap()
    }

    fn seed_of(dir: &Path) -> u64 {
        TravModel::load(dir, &default_cpu_device())
            .unwrap()
            .config
            .seed
    }

    #[test]
    fn a_save_killed_between_its_renames_leaves_the_previous_checkpoint_readable() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("model");
        model(1).save(&dir).unwrap();
        // What a kill between the two renames of the next save leaves: the previous version
        // moved aside, the new one complete in its temporary directory, no `model/`.
        model(2).save(root.path().join("next")).unwrap();
        fs::rename(root.path().join("next"), root.path().join(".model.tmp-9-9")).unwrap();
        fs::rename(&dir, root.path().join(".model.old-9-9")).unwrap();
        assert!(!dir.exists());
        assert_eq!(seed_of(&dir), 1, "a load reads the previous version aside");
        assert_eq!(
            crate::Ensemble::load(&dir, &default_cpu_device())
                .unwrap()
                .members[0]
                .config
                .seed,
            1
        );
        // The next save puts it back, replaces it, and removes the leftovers.
        model(3).save(&dir).unwrap();
        assert_eq!(seed_of(&dir), 3);
        assert!(interrupted_siblings(&dir, "tmp").is_empty());
        assert!(interrupted_siblings(&dir, "old").is_empty());
    }

    #[test]
    fn recovery_puts_the_previous_version_back_and_is_a_no_op_otherwise() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("model");
        assert!(
            !recover_interrupted_save(&dir).unwrap(),
            "nothing saved yet"
        );
        model(4).save(&dir).unwrap();
        assert!(!recover_interrupted_save(&dir).unwrap(), "complete");
        fs::rename(&dir, root.path().join(".model.old-1-2")).unwrap();
        // A half-written temporary directory is never taken for a checkpoint.
        fs::create_dir(root.path().join(".model.old-0-1")).unwrap();
        assert!(recover_interrupted_save(&dir).unwrap());
        assert_eq!(seed_of(&dir), 4);
    }
}
